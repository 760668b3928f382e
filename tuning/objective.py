"""The tuning cost: gains → closed-loop episodes on the vector env → one robust number per trial.

Pure of Optuna: :func:`evaluate` takes a list of gain sets (one per trial) and runs *all* their
episodes as one batch of MecanumTrack-v0's native vector env, with per-robot gains (robot
``j·E + i`` is trial ``j`` on episode ``i``). Every trial sees the same ``E`` episodes (common
random numbers: seeds ``SEED_BASE[use] + i``, the same plant, disturbance, noise stream and
reference), so trials differ only by their gains. A caller that wants pruning passes
``on_checkpoint``, which gets the trials' running costs every ``report_every`` seconds of
simulated time and returns the trials to stop.

## Cost of one episode (:class:`CostSpec`)
    J = rmse_pos / 0.01 m + rmse_phi / 0.0175 rad + w_chat · chattering / 1000 N·m/s

- ``rmse_pos``: RMS of the true Euclidean position error ‖(e_x, e_y)‖ [m]; ``rmse_phi``: RMS of
  the wrapped heading error [rad] (:func:`baselines.metrics.rmse`); the *true* errors, not the
  noisy measurements.
- ``chattering``: Σ_k Σ_i |τ_i[k+1] − τ_i[k]| / ((P−1)·dt) [N·m/s] of the applied wheel torques
  (:func:`baselines.metrics.chattering_index`). With sensor noise, a larger ω0 (or Kd, λ, k2)
  feeds more noise into the torque; this term is what makes a large ω0 cost something.
- The scales say what is worth what: 1 cm of position RMS = 1° of heading RMS =
  1000 N·m/s of chattering (w_chat = 1). The paper's iPD on the training set scores about
  0.6 + 0.2 + 0.4: doubling its ω0 to 200 rad/s buys 0.3 mm of RMS and costs 700 N·m/s.
- A diverged episode (the env's divergence termination: position error > 1 m, heading error > 1.5
  rad or a non-finite state) and a non-finite control both count as *failed*: J = 1000·(2 − t_f/T),
  t_f the time of failure, T the horizon. That is above any episode that survives (at most
  100 + 86 + 160·w_chat, with errors within the bounds and |Δτ| ≤ 2·20 N·m per wheel and step)
  and ranks an early failure below a late one.

## Cost of a trial
The robust mean over its E episodes: ``(1 − ρ)·mean(J) + ρ·CVaR_α(J)`` with ρ = 0.5 and
CVaR_α the mean of the worst ⌈α·E⌉ episodes (α = 0.25: the worst 4 of 16). The multi-objective
study uses the same aggregate of its two parts: tracking (J without the chattering term) and
chattering (the chattering term alone), each with the failure penalty.

Intermediate values (for pruning) are the same cost over the part of the horizon simulated so far.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import mecanum_env  # noqa: F401  (registers MecanumTrack-v0)
from mecanum_env import ENV_ID

__all__ = [
    "CostSpec",
    "EvalSpec",
    "TrialResult",
    "episode_costs",
    "evaluate",
    "holdout_seeds",
    "robust_mean",
    "train_seeds",
]


@dataclass(frozen=True)
class CostSpec:
    """Weights of the cost (see the module docstring)."""

    position_scale: float = 0.01  #: m of position RMS worth one cost unit
    heading_scale: float = math.radians(1.0)  #: rad of heading RMS worth one cost unit
    chatter_scale: float = 1000.0  #: N·m/s of chattering index worth one cost unit (times the weight)
    chatter_weight: float = 1.0  #: w_chat
    fail_penalty: float = 1000.0  #: J of a failed episode is fail_penalty·(2 − t_f/T)
    cvar_alpha: float = 0.25  #: CVaR over the worst ⌈α·E⌉ episodes
    cvar_weight: float = 0.5  #: ρ

    def __post_init__(self) -> None:
        for name in ("position_scale", "heading_scale", "chatter_scale", "fail_penalty"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(self.chatter_weight) and self.chatter_weight >= 0):
            raise ValueError(f"chatter_weight must be a finite number >= 0, got {self.chatter_weight!r}")
        if not 0 < self.cvar_alpha <= 1:
            raise ValueError(f"cvar_alpha must be in (0, 1], got {self.cvar_alpha!r}")
        if not 0 <= self.cvar_weight <= 1:
            raise ValueError(f"cvar_weight must be in [0, 1], got {self.cvar_weight!r}")

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def _train_options() -> dict[str, Any]:
    from baselines.suites import TRAIN_OPTIONS

    return dict(TRAIN_OPTIONS)


@dataclass(frozen=True)
class EvalSpec:
    """Which episodes a trial runs: ``episodes`` seeds from ``SEED_BASE[use]`` of ``options``."""

    episodes: int = 16
    duration: float = 30.0  #: s
    dt: float = 1e-3  #: control period [s] (1 kHz)
    use: str = "tune"  #: key of baselines.suites.SEED_BASE
    options: Mapping[str, Any] = field(default_factory=_train_options)  #: reset options (TRAIN_OPTIONS)
    report_every: float = 5.0  #: s of simulated time between intermediate values

    def __post_init__(self) -> None:
        if int(self.episodes) != self.episodes or self.episodes < 1:
            raise ValueError(f"episodes must be an integer >= 1, got {self.episodes!r}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be a number of seconds > 0, got {self.duration!r}")
        if not (math.isfinite(self.dt) and 0 < self.dt <= 0.1):
            raise ValueError(f"dt must be in (0, 0.1] s, got {self.dt!r}")
        if not (math.isfinite(self.report_every) and self.report_every > 0):
            raise ValueError(f"report_every must be a number of seconds > 0, got {self.report_every!r}")
        from baselines.suites import SEED_BASE

        if self.use not in SEED_BASE:
            raise ValueError(f"unknown seed use {self.use!r}; valid: {list(SEED_BASE)}")

    @property
    def seeds(self) -> list[int]:
        from baselines.suites import SEED_BASE

        return [SEED_BASE[self.use] + i for i in range(int(self.episodes))]

    @property
    def steps(self) -> int:
        return max(1, round(self.duration / self.dt))

    def to_dict(self) -> dict[str, Any]:
        return {"episodes": int(self.episodes), "duration": float(self.duration), "dt": float(self.dt),
                "use": self.use, "seeds": [self.seeds[0], self.seeds[-1]], "options": _jsonable(self.options),
                "report_every": float(self.report_every)}


def _jsonable(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in sorted(x.items())}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return repr(x)


def train_seeds(episodes: int) -> list[int]:
    """The tuning seeds (``SEED_BASE["tune"] + i``)."""
    return EvalSpec(episodes=episodes, use="tune").seeds


def holdout_seeds(episodes: int) -> list[int]:
    """The held-out seeds (``SEED_BASE["tune_holdout"] + i``), never seen by the search."""
    return EvalSpec(episodes=episodes, use="tune_holdout").seeds


@dataclass
class TrialResult:
    """The outcome of one gain set.

    Attributes:
        cost: The trial's robust cost (lower is better); at a checkpoint if ``pruned_at``.
        tracking: Robust aggregate of the tracking part (multi-objective objective 1).
        chattering: Robust aggregate of the chattering part (objective 2).
        episode_cost: J of each episode, (E,).
        rmse_pos, rmse_phi, chattering_index: Per-episode metrics, (E,) [m, rad, N·m/s].
        failed: Per-episode failure flags, (E,).
        fail_time: Time of failure [s] (NaN where the episode did not fail), (E,).
        pruned_at: Simulated time [s] at which the caller stopped the trial, or None.
    """

    cost: float
    tracking: float
    chattering: float
    episode_cost: np.ndarray
    rmse_pos: np.ndarray
    rmse_phi: np.ndarray
    chattering_index: np.ndarray
    failed: np.ndarray
    fail_time: np.ndarray
    pruned_at: float | None = None

    def summary(self) -> dict[str, Any]:
        """Means across episodes, for trial attributes and the tuned-gains file."""
        ok = ~self.failed

        def mean_ok(x: np.ndarray) -> float | None:
            return float(np.mean(x[ok])) if ok.any() else None

        return {"cost": float(self.cost), "tracking": float(self.tracking), "chattering": float(self.chattering),
                "rmse_pos_m": mean_ok(self.rmse_pos), "rmse_phi_rad": mean_ok(self.rmse_phi),
                "chattering_Nm_per_s": mean_ok(self.chattering_index), "n_failed": int(self.failed.sum()),
                "n_episodes": int(self.failed.size), "pruned_at_s": self.pruned_at}


def robust_mean(x: np.ndarray, cost: CostSpec) -> np.ndarray:
    """(1 − ρ)·mean + ρ·CVaR_α over the last axis (episodes)."""
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[-1]
    k = max(1, math.ceil(cost.cvar_alpha * n - 1e-9))
    worst = -np.sort(-x, axis=-1)[..., :k]
    return (1.0 - cost.cvar_weight) * x.mean(axis=-1) + cost.cvar_weight * worst.mean(axis=-1)


def episode_costs(rmse_pos: np.ndarray, rmse_phi: np.ndarray, chattering: np.ndarray, failed: np.ndarray,
                  fail_time: np.ndarray, horizon: float, cost: CostSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-episode (J, tracking part, chattering part), with the failure penalty applied to all three."""
    track = rmse_pos / cost.position_scale + rmse_phi / cost.heading_scale
    chat = cost.chatter_weight * chattering / cost.chatter_scale
    total = track + chat
    bad = np.asarray(failed, dtype=bool) | ~np.isfinite(total)
    frac = np.clip(np.nan_to_num(np.asarray(fail_time, dtype=np.float64) / horizon, nan=0.0), 0.0, 1.0)
    penalty = cost.fail_penalty * (2.0 - frac)
    return (np.where(bad, penalty, total), np.where(bad, penalty, track), np.where(bad, penalty, chat))


def _gain_arrays(gains_list: Sequence[Mapping[str, float]], episodes: int) -> dict[str, np.ndarray]:
    names = list(gains_list[0])
    for g in gains_list[1:]:
        if list(g) != names and set(g) != set(names):
            raise ValueError(f"every gain set must name the same gains; got {sorted(names)} and {sorted(g)}")
    out = {}
    for name in names:
        vals = np.repeat(np.array([float(g[name]) for g in gains_list]), episodes)
        out[name] = np.repeat(vals[:, None], 3, axis=1)  # (N, 3): per robot, the same on x, y, φ
    return out


class _Sums:
    """Running per-robot sums from which the metrics of any prefix of the episodes follow."""

    def __init__(self, n: int) -> None:
        self.e2_pos = np.zeros(n)
        self.e2_phi = np.zeros(n)
        self.dtau = np.zeros(n)
        self.count = np.zeros(n)
        self.failed = np.zeros(n, dtype=bool)
        self.fail_time = np.full(n, np.nan)

    def metrics(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        with np.errstate(all="ignore"):
            c = np.maximum(self.count, 1.0)
            rmse_pos = np.sqrt(self.e2_pos / c)
            rmse_phi = np.sqrt(self.e2_phi / c)
            chat = np.where(self.count > 1, self.dtau / (np.maximum(self.count - 1.0, 1.0) * dt), 0.0)
        return rmse_pos, rmse_phi, chat


def evaluate(controller: str, gains_list: Sequence[Mapping[str, float]], *, spec: EvalSpec | None = None,
             cost: CostSpec | None = None, seeds: Sequence[int] | None = None,
             on_checkpoint: Callable[[float, list[float]], Sequence[int]] | None = None,
             max_torque: float = 20.0) -> list[TrialResult]:
    """Run every gain set on the same episodes, all in one vector-env batch; return one result each.

    Args:
        controller: ``"ipdsmc"``, ``"ipd"``, ``"smc"`` (any name of :func:`baselines.make_policy`).
        gains_list: One dict of gains per trial (keywords of ``make_policy``; the same names each).
        spec: The episodes (default :class:`EvalSpec`: 16 training episodes of 30 s at 1 kHz).
        cost: The cost's weights (default :class:`CostSpec`).
        seeds: Override ``spec.seeds`` (e.g. the held-out seeds).
        on_checkpoint: Called every ``spec.report_every`` s of simulated time (not at the end) with the
            time and the running cost of each trial still running (``None`` for stopped ones);
            returns the indices of the trials to stop (their result is the cost at that time).
        max_torque: The controller's output limit [N·m] (as the benchmark builds the policies; the
            scenario's actuator limit clips further).

    Returns:
        One :class:`TrialResult` per gain set, in order.
    """
    from baselines import make_policy

    spec = spec or EvalSpec()
    cost = cost or CostSpec()
    if not gains_list:
        raise ValueError("gains_list must hold at least one gain set")
    seeds = list(spec.seeds if seeds is None else seeds)
    n_ep = len(seeds)
    n_tr = len(gains_list)
    n = n_ep * n_tr
    dt = spec.dt
    steps = spec.steps
    policy = make_policy(controller, dt=dt, max_torque=max_torque, **_gain_arrays(gains_list, n_ep))
    env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", dt=dt,
                       duration=steps * dt)
    report = max(1, round(spec.report_every / dt))
    sums = _Sums(n)
    stopped = np.zeros(n_tr, dtype=bool)
    pruned_at: list[float | None] = [None] * n_tr
    frozen: dict[int, tuple[float, float, float, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                            np.ndarray]] = {}
    try:
        obs, _ = env.reset(seed=[int(s) for s in seeds] * n_tr, options=dict(spec.options))
        alive = np.ones(n, dtype=bool)  # still accumulating (not failed, ended or stopped)
        alive_f = alive.astype(np.float64)
        episode_start = np.ones(n, dtype=bool)
        tau_last = None
        with np.errstate(all="ignore"):
            for k in range(steps):
                if not np.isfinite(obs).all():  # rows that failed last step; their control is ignored
                    obs = np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)
                act, _ = policy.predict(obs, episode_start=episode_start)
                episode_start[:] = False
                bad_act = ~np.isfinite(act).all(axis=1)
                if bad_act.any():
                    act = np.where(bad_act[:, None], 0.0, act)
                    newly = bad_act & alive
                    sums.failed[newly] = True
                    sums.fail_time[newly] = k * dt
                    alive &= ~newly
                    alive_f = alive.astype(np.float64)
                obs, _, term, trunc, info = env.step(act)
                err = info["error"]
                tau = info["tau_applied"]
                e2 = err * err
                sums.e2_pos += (e2[:, 0] + e2[:, 1]) * alive_f
                sums.e2_phi += e2[:, 2] * alive_f
                if tau_last is not None:
                    sums.dtau += np.abs(tau - tau_last).sum(axis=1) * alive_f
                sums.count += alive_f
                tau_last = tau
                ended = alive & (term | trunc)
                if ended.any():
                    div = ended & term
                    sums.failed[div] = True
                    sums.fail_time[div] = (k + 1) * dt
                    alive &= ~ended
                    alive_f = alive.astype(np.float64)
                if on_checkpoint is not None and (k + 1) % report == 0 and k + 1 < steps:
                    t = (k + 1) * dt
                    running = [None if stopped[j] else c for j, c in enumerate(_trial_costs(sums, dt, t, n_tr, n_ep, cost)[0])]
                    for j in on_checkpoint(t, running):
                        j = int(j)
                        if 0 <= j < n_tr and not stopped[j]:
                            stopped[j] = True
                            pruned_at[j] = t
                            frozen[j] = _trial_snapshot(sums, dt, t, j, n_ep, cost)
                            alive[j * n_ep:(j + 1) * n_ep] = False
                            alive_f = alive.astype(np.float64)
                if not alive.any():
                    break
    finally:
        env.close()
    results = []
    horizon = steps * dt
    for j in range(n_tr):
        snap = frozen.get(j) or _trial_snapshot(sums, dt, horizon, j, n_ep, cost)
        c, tr, ch, J, rp, rf, ci, fl, ft = snap
        results.append(TrialResult(cost=c, tracking=tr, chattering=ch, episode_cost=J, rmse_pos=rp, rmse_phi=rf,
                                   chattering_index=ci, failed=fl, fail_time=ft, pruned_at=pruned_at[j]))
    return results


def _trial_costs(sums: _Sums, dt: float, horizon: float, n_tr: int, n_ep: int, cost: CostSpec
                 ) -> tuple[list[float], np.ndarray]:
    rp, rf, ci = sums.metrics(dt)
    J, _, _ = episode_costs(rp, rf, ci, sums.failed, sums.fail_time, horizon, cost)
    agg = robust_mean(J.reshape(n_tr, n_ep), cost)
    return [float(v) for v in agg], J


def _trial_snapshot(sums: _Sums, dt: float, horizon: float, j: int, n_ep: int, cost: CostSpec):
    sl = slice(j * n_ep, (j + 1) * n_ep)
    rp, rf, ci = (a[sl].copy() for a in sums.metrics(dt))
    ft = sums.fail_time[sl].copy()
    fl = sums.failed[sl] | ~np.isfinite(rp + rf + ci)
    J, tr, ch = episode_costs(rp, rf, ci, fl, ft, horizon, cost)
    return (float(robust_mean(J, cost)), float(robust_mean(tr, cost)), float(robust_mean(ch, cost)), J, rp, rf, ci,
            fl, ft)
