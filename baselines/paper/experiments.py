"""The paper's experiments on MecanumTrack-v0 at dt = 1 ms: scenarios 1-3, the ω0 sweep, sensitivity runs.

* scenario 1 (preset ``ideal``): step (eq. 57) and circle (eq. 58) references — Figs. 3, 4;
* scenario 2 (preset ``disturbed``, eq. 59 on the wheels): the same — Figs. 5, 6;
* scenario 3: the disturbed circle with ω0 = 50 rad/s instead of 100 — Figs. 7, 8;
* a sweep of ω0 for iPD and iPDSMC (ideal and disturbed circle), the paper's actual argument;
* sensitivity runs that show what the claims depend on: the classical SMC's switching gain, the
  Coulomb friction, the sample time, the α of the ultra-local model and the iPD/iPDSMC gains.

Every policy sees the same realisation of each scenario (paired comparison; the paper's presets
are deterministic). :func:`reproduce` computes; writing is :func:`baselines.paper.report.write_results`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mecanum_env.dynamics import accel
from mecanum_env.params import RobotParams

from .. import metrics as M
from ..policies import make_policy
from ..rollout import Rollout, rollout
from .claims import evaluate_claims, fmt_axes
from .results import PaperResults, RunResult

__all__ = ["DEFAULT_OMEGA0", "reproduce", "run_metrics", "sweep_slopes"]

#: ω0 values of the sweep [rad/s].
DEFAULT_OMEGA0: tuple[float, ...] = (5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 50.0, 70.0, 100.0, 150.0, 200.0, 400.0)
#: Traces for the figures are kept at 100 Hz (the runs are at dt = 1 ms).
TRACE_STEP = 10


def run_metrics(r: Rollout, *, late_from: float) -> list[dict[str, Any]]:
    """Metrics of each episode of a rollout.

    Args:
        r: A rollout recorded with ``error`` and ``tau``.
        late_from: Start of the late-time window [s].

    Returns:
        One dict per episode: ``rmse``, ``late_rmse``, ``max_abs`` (x, y, φ), ``chattering``
        (:func:`baselines.metrics.chattering_index`: the total variation of the applied torques
        summed over the four wheels, per second [N·m/s]; a smooth law gives about Σ_i mean |τ̇_i|, a
        switching law orders of magnitude more), ``diverged``, and ``max_abs_s`` where the
        controller has a sliding variable.
    """
    err = r["error"].astype(np.float64)
    late = r.t >= late_from
    chatter = M.chattering_index(r["tau"].astype(np.float64), dt=r.dt, length=np.asarray(r.length, dtype=np.int64))
    out = []
    for i in range(err.shape[1]):
        n = int(r.length[i])
        e = err[:n, i]
        lm = late[:n]
        m: dict[str, Any] = {
            "rmse": np.sqrt(np.mean(e**2, axis=0)).tolist(),
            "late_rmse": (np.sqrt(np.mean(e[lm] ** 2, axis=0)) if lm.any() else np.full(3, np.nan)).tolist(),
            "max_abs": np.max(np.abs(e), axis=0).tolist(),
            "chattering": float(chatter[i]),
            "diverged": bool(r.diverged[i]),
        }
        if "s" in r.components:
            m["max_abs_s"] = np.nanmax(np.abs(r.components["s"][:n, i].astype(np.float64)), axis=0).tolist()
            m["max_abs_s_late"] = np.nanmax(np.abs(r.components["s"][:n, i][lm].astype(np.float64)),
                                            axis=0).tolist() if lm.any() else [math.nan] * 3
        out.append(m)
    return out


def _simulate(controller: str, *, preset: str, reference: str, duration: float, rows: int = 1,
              dt: float = 1e-3, env: Mapping[str, Any] | None = None, **gains: Any) -> Rollout:
    policy = make_policy(controller, dt=dt, **gains)
    kwargs = {"preset": preset, "reference": reference, "dt": dt, **dict(env or {})}
    comps = ("s",) if controller in ("ipdsmc", "smc") else False
    return rollout(policy, seeds=[0] * rows, env_kwargs=kwargs, duration=duration, record_components=comps,
                   record=("state", "error", "tau", "tau_disturbance", "q_ref"))


def _per_robot(values: Sequence[float]) -> np.ndarray:
    return np.repeat(np.asarray(values, dtype=np.float64)[:, None], 3, axis=1)


def _trace(r: Rollout, i: int, step: int) -> dict[str, np.ndarray]:
    n = int(r.length[i])
    return {"t": r.t[:n:step], "state": r["state"][:n:step, i].astype(np.float64),
            "q_ref": r["q_ref"][:n:step, i].astype(np.float64), "error": r["error"][:n:step, i].astype(np.float64)}


def _disturbance_bound(r: Rollout) -> list[float]:
    """max |q̈| per axis that the recorded τ_d alone gives the nominal robot at rest (friction off)."""
    p = RobotParams().replace(viscous_friction=0.0, coulomb_friction=0.0)
    n = int(r.length[0])
    phi = r["state"][:n, 0, 2].astype(np.float64)
    q = np.stack([np.zeros_like(phi), np.zeros_like(phi), phi], -1)
    d = accel(q, np.zeros_like(q), r["tau_disturbance"][:n, 0].astype(np.float64), p)
    return np.max(np.abs(d), axis=0).tolist()


def sweep_slopes(sweep: Mapping[str, Any], *, lo: float = 20.0, hi: float = 200.0) -> dict[str, float]:
    """Log-log slope of the late position RMSE against ω0 over [lo, hi] rad/s, per preset and controller.

    A LESO error that shrinks like 1/ω0 gives −1 for the linear iPD and −1/β for the iPDSMC inside its
    power-law band (|s| < 1, where ṡ ≈ F̃ − k2|s|^β sign(s)).
    """
    w = np.asarray(sweep["omega0"], dtype=np.float64)
    sel = (w >= lo) & (w <= hi)
    out: dict[str, float] = {}
    if sel.sum() < 2:
        return out
    for key, ms in sweep.items():
        if key == "omega0" or not isinstance(ms, list) or len(ms) != w.size:
            continue
        pos = np.array([math.hypot(m["late_rmse"][0], m["late_rmse"][1]) for m in ms])
        out[key] = float(np.polyfit(np.log(w[sel]), np.log(pos[sel]), 1)[0])
    return out



#: The longest episode of the reproduction [s] (the benchmark's bound).
MAX_DURATION = 600.0


def _log_default(msg: str) -> None:
    print(msg, flush=True)


def _check_args(duration: float, sweep: bool, omega0_values: Sequence[float]) -> list[float]:
    from ..policies import MAX_GAIN

    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and 15.0 <= duration <= MAX_DURATION):
        raise ValueError(f"duration must be in [15, {MAX_DURATION:g}] s (the step turns at 10 s), got {duration!r}")
    try:
        w0s = [float(w) for w in omega0_values]
    except (TypeError, ValueError):
        raise ValueError(f"omega0_values must be numbers in (0, {MAX_GAIN:g}] rad/s, got {omega0_values!r}") from None
    # the controllers refuse a gain beyond MAX_GAIN: caught here, not after the scenarios ran (40 s)
    if sweep and (not w0s or not all(math.isfinite(w) and 0 < w <= MAX_GAIN for w in w0s)):
        raise ValueError(f"omega0_values must be numbers in (0, {MAX_GAIN:g}] rad/s, got {list(omega0_values)!r}")
    return w0s


def _scenarios(duration: float, late_from: float, say: Callable[[str], None]) -> tuple[dict[str, RunResult], list[float]]:
    """Scenarios 1-3 for the four controllers; scenario 3 (ω0 = 50) rides along as a second robot."""
    runs: dict[str, RunResult] = {}
    dist_bound: list[float] = []

    def add(key: str, r: Rollout, i: int, *, preset: str, reference: str, controller: str,
            gains: Mapping[str, Any]) -> RunResult:
        runs[key] = RunResult(key=key, preset=preset, reference=reference, controller=controller,
                              gains=dict(gains), env={}, metrics=run_metrics(r, late_from=late_from)[i],
                              trace=_trace(r, i, TRACE_STEP))
        return runs[key]

    for sc, preset in (("s1", "ideal"), ("s2", "disturbed")):
        for ref in ("step", "circle"):
            for ctl in ("ipd", "smc", "ipdsmc", "computed_torque"):
                t0 = time.perf_counter()
                with_s3 = ctl in ("ipd", "ipdsmc") and sc == "s2" and ref == "circle"
                extra = {"rows": 2, "omega0": _per_robot([100.0, 50.0])} if with_s3 else {}
                r = _simulate(ctl, preset=preset, reference=ref, duration=duration, **extra)
                res = add(f"{sc}/{ref}/{ctl}", r, 0, preset=preset, reference=ref, controller=ctl, gains={})
                if with_s3:
                    add(f"s3/{ref}/{ctl}", r, 1, preset=preset, reference=ref, controller=ctl, gains={"omega0": 50.0})
                if sc == "s2" and not dist_bound:
                    dist_bound = _disturbance_bound(r)
                say(f"{res.key:24s} late RMSE {fmt_axes(res.metrics['late_rmse'])} mm/mrad "
                    f"({time.perf_counter() - t0:.1f} s)")
    return runs, dist_bound


def _omega0_sweep(w0s: Sequence[float], runs: Mapping[str, RunResult], *, duration: float, late_from: float,
                  say: Callable[[str], None]) -> dict[str, Any]:
    sweep_res: dict[str, Any] = {"omega0": list(w0s)}
    for preset in ("ideal", "disturbed"):
        for ctl in ("ipd", "ipdsmc"):
            t0 = time.perf_counter()
            r = _simulate(ctl, preset=preset, reference="circle", duration=duration, rows=len(w0s),
                          omega0=_per_robot(w0s))
            sweep_res[f"{preset}/{ctl}"] = run_metrics(r, late_from=late_from)
            say(f"sweep {preset}/{ctl}: {len(w0s)} values of ω0 ({time.perf_counter() - t0:.1f} s)")
        sweep_res[f"{preset}/computed_torque"] = runs[f"{'s1' if preset == 'ideal' else 's2'}/circle/"
                                                     "computed_torque"].metrics
    sweep_res["slopes"] = sweep_slopes(sweep_res)
    return sweep_res


def reproduce(*, duration: float = 30.0, out_dir: str | Path | None = None, sweep: bool = True,
              sensitivity: bool = True, omega0_values: Sequence[float] = DEFAULT_OMEGA0, figures: bool = True,
              log: Callable[[str], None] | None = _log_default) -> PaperResults:
    """Run the experiments and decide the claims; write the results only if ``out_dir`` is given.

    Args:
        duration: Length of every episode [s]; the late-time window is its last third. At least 15 s
            (the step reference turns at 10 s).
        out_dir: Where to write (:func:`baselines.paper.report.write_results`: figures, ``claims.md``,
            ``metrics.json``), checked for writing before any run; None (default) writes nothing.
        sweep: Run the ω0 sweep.
        sensitivity: Run the sensitivity experiments.
        omega0_values: ω0 values of the sweep [rad/s].
        figures: Write the PNG figures (needs matplotlib).
        log: Progress messages (None: silent).

    Returns:
        A :class:`~baselines.paper.results.PaperResults`.
    """
    w0s = _check_args(duration, sweep, omega0_values)
    if out_dir is not None:
        from ..io import check_writable_dir

        out_dir = check_writable_dir(out_dir, name="out_dir")
    say = log or (lambda _m: None)
    t_start = time.perf_counter()
    late_from = duration * 2.0 / 3.0
    runs, dist_bound = _scenarios(duration, late_from, say)
    claims = evaluate_claims(runs)
    sweep_res = _omega0_sweep(w0s, runs, duration=duration, late_from=late_from, say=say) if sweep else {}
    sens = _sensitivity(duration=duration, late_from=late_from, say=say) if sensitivity else {}
    res = PaperResults(duration=float(duration), late_from=late_from, runs=runs, claims=claims, sweep=sweep_res,
                       sensitivity=sens, disturbance_bound=dist_bound, alpha_implied=_implied_alpha(),
                       wall_s=time.perf_counter() - t_start)
    if out_dir is not None:
        from .report import write_results

        write_results(res, out_dir, figures=figures)
        say(f"wrote {out_dir}/ ({time.perf_counter() - t_start:.0f} s)")
    return res


def _implied_alpha() -> list[float]:
    from ..allocation import Geometry, implied_alpha

    p = RobotParams()
    g = Geometry(half_width=p.half_width, half_length=p.half_length, wheel_radius=p.wheel_radius)
    return implied_alpha(g, mass=p.mass, yaw_inertia=p.yaw_inertia, wheel_inertia=p.wheel_inertia).tolist()


def _sensitivity(*, duration: float, late_from: float, say: Callable[[str], None]) -> dict[str, list[dict[str, Any]]]:
    out: dict[str, list[dict[str, Any]]] = {}
    rows: list[dict[str, Any]] = []
    # claim 2: the SMC's switching gain against the disturbance bound
    ks = [0.1, 0.2, 0.3, 0.4, 0.5, 0.8, 1.6]
    for ref in ("step", "circle"):
        r = _simulate("smc", preset="disturbed", reference=ref, duration=duration, rows=len(ks), k=_per_robot(ks))
        for k, m in zip(ks, run_metrics(r, late_from=late_from)):
            rows.append({"reference": ref, "k": k, **m})
    out["smc_k"] = rows
    say("sensitivity: SMC switching gain")
    w0 = _per_robot([100.0, 50.0])

    def pair(tag: str, ctl: str, value: Any, env: Mapping[str, Any] | None = None, dt: float = 1e-3,
             **gains: Any) -> list[dict[str, Any]]:
        r = _simulate(ctl, preset="disturbed", reference="circle", duration=duration, rows=2, dt=dt, env=env,
                      omega0=w0, **gains)
        ms = run_metrics(r, late_from=late_from)
        return [{"controller": ctl, tag: value, "omega0": w, **m} for w, m in zip((100.0, 50.0), ms)]

    # claims 3-4: Coulomb friction (the main source of the LESO's error besides τ_d)
    rows = []
    for scale in (0.0, 0.5, 1.0, 2.0):
        params = RobotParams().replace(coulomb_friction=10.0 * scale)
        for ctl in ("ipd", "ipdsmc"):
            rows += pair("coulomb_N", ctl, 10.0 * scale, env={"params": params})
    out["friction"] = rows
    say("sensitivity: Coulomb friction")
    rows = []
    for dt in (1e-3, 2e-3, 5e-3, 1e-2):
        for ctl in ("ipd", "ipdsmc"):
            rows += pair("dt", ctl, dt, dt=dt)
    out["sample_time"] = rows
    say("sensitivity: sample time")
    rows = []
    alpha = _implied_alpha()
    for label, a in (("paper 1.2", 1.2), ("implied", alpha)):
        for ctl in ("ipd", "ipdsmc"):
            rows += pair("alpha", ctl, label, alpha=a)
    out["alpha"] = rows
    say("sensitivity: alpha")
    rows = []
    for kp in (1.0, 9.0, 36.0):
        rows += pair("kp", "ipd", kp, kp=kp, kd=2.0 * math.sqrt(kp))
    for k2 in (0.4, 0.8, 3.2):
        rows += pair("k2", "ipdsmc", k2, k2=k2)
    for gamma in (1.5, 3.0):  # γ = 2 is the row k2 = 0.8 above
        rows += pair("gamma", "ipdsmc", gamma, gamma=gamma)
    out["gains"] = rows
    say("sensitivity: gains")
    return out

