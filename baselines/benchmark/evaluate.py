"""One policy on a list of scenarios: one batch of the vector env, one metrics row per episode."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from mecanum_env.params import RobotParams

from .. import metrics as M
from ..registry import PolicyEntry
from ..rollout import Rollout, rollout
from ..suites import ScenarioSpec

__all__ = ["LATE_WINDOW", "episodes", "evaluate_policy_on", "lumped_truth", "per_robot_overrides"]

#: Window of the late-time (steady-state) RMSE [s].
LATE_WINDOW = 5.0


def lumped_truth(policy: Any, data: Rollout) -> np.ndarray | None:
    """The true lumped term F = q̈ − α·u_applied of the policy's ultra-local model, (T, N, 3), or None.

    u_applied = ζ⁺(φ) τ_applied is the three-axis input that the policy's own allocation (its
    geometry) amounts to, at the true heading; α is the policy's. None for policies without an
    ultra-local model.
    """
    from ..allocation import unallocate

    ctrl = getattr(policy, "controller", None)
    alpha, geometry = getattr(ctrl, "alpha", None), getattr(ctrl, "geometry", None)
    if alpha is None or geometry is None or "qdd" not in data.data:
        return None
    alpha = np.asarray(alpha, dtype=np.float64)
    u = unallocate(data["tau"].astype(np.float64), data["state"][..., 2].astype(np.float64), geometry)
    return data["qdd"].astype(np.float64) - alpha * u


def episodes(specs: Iterable[ScenarioSpec], n_seeds: int) -> list[tuple[ScenarioSpec, int]]:
    """Every (scenario, seed) pair of ``specs`` for ``n_seeds`` episodes per randomised suite, in order."""
    return [(spec, s) for spec in specs for s in spec.seeds("benchmark", n_seeds)]


def per_robot_overrides(eps: Sequence[tuple[ScenarioSpec, int]], base: Mapping[str, Any]) -> dict[str, Any]:
    """Scenario overrides as per-robot gains (N, 3): the policy's own value where a scenario sets none."""
    names = sorted({k for spec, _ in eps for k in spec.policy_overrides})
    out: dict[str, Any] = {}
    for name in names:
        if name not in base:
            continue
        rows = np.tile(np.broadcast_to(np.asarray(base[name], dtype=np.float64), (3,)), (len(eps), 1))
        for i, (spec, _) in enumerate(eps):
            if name in spec.policy_overrides:
                rows[i] = spec.policy_overrides[name]
        out[name] = rows
    return out


def _trace(data: Rollout, i: int, limit: float, F_hat: np.ndarray | None,
           F_true: np.ndarray | None) -> dict[str, Any]:
    n = int(data.length[i])
    return {"t": data.t[:n], "state": data["state"][:n, i], "q_ref": data["q_ref"][:n, i],
            "error": data["error"][:n, i], "tau": data["tau"][:n, i], "limit": limit,
            "F_hat": None if F_hat is None else F_hat[:n, i],
            "F_true": None if F_true is None else F_true[:n, i]}


def evaluate_policy_on(entry: PolicyEntry, specs: Sequence[ScenarioSpec], *, n_seeds: int, duration: float,
                       dt: float = 1e-3, keep_traces: bool = True,
                       progress: Callable[[int], None] | None = None) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Run one policy on every episode of ``specs`` as one batch of the vector env.

    Scenario policy overrides (the paper's ω0 = 50 rad/s) become per-robot gains of the batch;
    policies without such a gain (RL models, SMC) run unchanged there.

    Args:
        entry: The policy's row; its ``make`` is called here (a model file is opened only now).
        specs: The scenarios.
        n_seeds: Episodes per randomised suite.
        duration: Episode length [s].
        dt: Control period [s].
        keep_traces: Keep the first episode of each scenario for the plots.
        progress: Called with the number of steps done.

    Returns:
        ``(rows, traces)``: one metrics row per episode (keys ``policy, suite, scenario, seed,
        reference`` and :data:`baselines.metrics.EPISODE_KEYS`), and the first episode of each
        scenario (full-rate arrays, ``suite/scenario`` -> trace) for the plots.
    """
    eps = episodes(specs, n_seeds)
    policy = entry.make(dt, per_robot_overrides(eps, entry.info.get("gains", {})))
    data = rollout(policy, seeds=[s for _, s in eps], env_kwargs={"dt": dt},
                   env_options=[dict(spec.options) for spec, _ in eps], duration=duration,
                   record=("state", "error", "tau", "qdd", "q_ref"), record_components=("F_hat",),
                   progress=progress)
    F_true = lumped_truth(policy, data)
    F_hat = data.components.get("F_hat")
    with_obs = F_true is not None and F_hat is not None
    limits = np.array([RobotParams.from_array(row).max_torque for row in data.params], dtype=np.float64)
    m = M.episode_metrics(data["error"], data["tau"], dt=data.dt, limit=limits, late_window=LATE_WINDOW,
                          length=data.length, diverged=data.diverged,
                          F_hat=F_hat if with_obs else None, F_true=F_true if with_obs else None)
    rows: list[dict[str, Any]] = []
    traces: dict[str, Any] = {}
    for i, (spec, seed) in enumerate(eps):
        row = {"policy": entry.label, "suite": spec.suite, "scenario": spec.name, "seed": seed,
               "reference": data.reference_names[i]}
        row.update({k: (bool(v[i]) if v.dtype == bool else float(v[i])) for k, v in m.items()})
        rows.append(row)
        if keep_traces and spec.key not in traces:
            traces[spec.key] = _trace(data, i, float(limits[i]), F_hat, F_true)
    return rows, traces
