"""Reproduce the paper's experiments (Figs. 3-8), its four claims, and an ω0 sweep.

``python -m baselines.paper`` (or ``mecanum-paper``) runs, on MecanumTrack-v0 at dt = 1 ms:

* scenario 1 (preset ``ideal``): step (eq. 57) and circle (eq. 58) references — Figs. 3, 4;
* scenario 2 (preset ``disturbed``, eq. 59 on the wheels): the same — Figs. 5, 6;
* scenario 3: the disturbed circle with ω0 = 50 rad/s instead of 100 — Figs. 7, 8;
* a sweep of ω0 for iPD and iPDSMC (ideal and disturbed circle), the paper's actual argument;
* sensitivity runs that show what the claims depend on: the classical SMC's switching gain, the
  Coulomb friction, the sample time, the α of the ultra-local model and the iPD/iPDSMC gains.

It writes the figures (PNG), ``claims.md`` (the claims with the numbers that decide them, and every
run's metrics) and ``metrics.json`` into the output directory (``results/paper`` by default). Each
claim is decided by fixed criteria (:data:`CRITERIA`), from late-time RMSE, i.e. after the start-up
transient, which λ, Kp and Kd set and ω0 hardly affects. Every policy sees the same realisation of
each scenario (paired comparison; the paper's presets are deterministic).
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mecanum_env.dynamics import accel
from mecanum_env.params import RobotParams

from .policies import PAPER_GAINS, make_policy
from .rollout import Rollout, rollout

__all__ = [
    "CRITERIA",
    "DEFAULT_OMEGA0",
    "DEFAULT_OUT",
    "PaperResults",
    "RunResult",
    "evaluate_claims",
    "main",
    "reproduce",
    "run_metrics",
]

DEFAULT_OUT = Path("results/paper")
#: ω0 values of the sweep [rad/s].
DEFAULT_OMEGA0: tuple[float, ...] = (5.0, 7.0, 10.0, 15.0, 20.0, 30.0, 50.0, 70.0, 100.0, 150.0, 200.0, 400.0)
AXES = ("x", "y", "phi")
PAPER_CONTROLLERS = ("ipd", "smc", "ipdsmc")

#: The fixed criteria that decide the claims (all on late-time RMSE per axis, m / m / rad).
CRITERIA: dict[str, float] = {
    # "tracks without steady-state error": late RMSE below 5 mm and 5 mrad on every axis, no
    # divergence (about 1 % of the circle's 0.6 m radius and 0.6 rad heading amplitude)
    "track_tol_position": 5e-3,
    "track_tol_heading": 5e-3,
    # "no remarkable difference": the larger late RMSE at most 1.5 times the smaller on every axis
    # (axes where both are below the floor are equal)
    "close_ratio": 1.5,
    # "degrades significantly": late RMSE grows by at least 1.5 times (worst axis) from ω0 = 100 to 50
    "degrade_ratio": 1.5,
    # "holds its performance": late RMSE grows by at most 1.25 times (worst axis)
    "hold_ratio": 1.25,
    # errors below this are numerical zeros (m, rad)
    "floor": 1e-5,
}

_LABELS = {"ipd": "iPD", "smc": "SMC", "ipdsmc": "iPDSMC", "computed_torque": "computed torque"}
_COLORS = {"ipd": "tab:blue", "smc": "tab:green", "ipdsmc": "tab:red", "computed_torque": "tab:gray"}


@dataclass
class RunResult:
    """One controller on one scenario, with its metrics.

    Attributes:
        key: Identifier, e.g. ``"s2/circle/ipdsmc/w50"``.
        preset: Scenario preset. reference: Reference name. controller: Controller name.
        gains: Gains that differ from :data:`baselines.PAPER_GAINS`.
        env: Other environment keywords (dt, params, ...), as text.
        metrics: ``rmse``, ``late_rmse``, ``max_abs`` (each 3 values: x [m], y [m], φ [rad]),
            ``chattering`` [N·m/s], ``diverged``, ``max_abs_s`` (sliding variable, if any).
    """

    key: str
    preset: str
    reference: str
    controller: str
    gains: dict[str, Any]
    env: dict[str, Any]
    metrics: dict[str, Any]
    trace: dict[str, np.ndarray] = field(default_factory=dict, repr=False)


@dataclass
class PaperResults:
    """Everything the reproduction measured."""

    duration: float
    late_from: float
    runs: dict[str, RunResult]
    claims: list[dict[str, Any]]
    sweep: dict[str, Any]
    sensitivity: dict[str, list[dict[str, Any]]]
    disturbance_bound: list[float]
    alpha_implied: list[float]
    wall_s: float = 0.0


def run_metrics(r: Rollout, *, late_from: float) -> list[dict[str, Any]]:
    """Metrics of each episode of a rollout.

    Args:
        r: A rollout recorded with ``error`` and ``tau``.
        late_from: Start of the late-time window [s].

    Returns:
        One dict per episode: ``rmse``, ``late_rmse``, ``max_abs`` (x, y, φ), ``chattering`` (mean
        over wheels of the applied torque's total variation per second [N·m/s]; a smooth law gives
        about its mean |τ̇|, a switching law orders of magnitude more), ``diverged``, and
        ``max_abs_s`` where the controller has a sliding variable.
    """
    err = r["error"].astype(np.float64)
    tau = r["tau"].astype(np.float64)
    late = r.t >= late_from
    out = []
    for i in range(err.shape[1]):
        n = int(r.length[i])
        e = err[:n, i]
        lm = late[:n]
        t_span = n * r.dt
        tv = np.abs(np.diff(tau[:n, i], axis=0)).sum(axis=0) / t_span
        m: dict[str, Any] = {
            "rmse": np.sqrt(np.mean(e**2, axis=0)).tolist(),
            "late_rmse": (np.sqrt(np.mean(e[lm] ** 2, axis=0)) if lm.any() else np.full(3, np.nan)).tolist(),
            "max_abs": np.max(np.abs(e), axis=0).tolist(),
            "chattering": float(tv.mean()),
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


# -- claims ---------------------------------------------------------------------------------------
def _tol() -> np.ndarray:
    c = CRITERIA
    return np.array([c["track_tol_position"], c["track_tol_position"], c["track_tol_heading"]])


def _tracks(m: Mapping[str, Any]) -> bool:
    return (not m["diverged"]) and bool(np.all(np.asarray(m["late_rmse"]) <= _tol()))


def _ratios(a: Sequence[float], b: Sequence[float]) -> np.ndarray:
    """a/b per axis, 1 where both are below the floor."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    floor = CRITERIA["floor"]
    both = (a < floor) & (b < floor)
    return np.where(both, 1.0, np.maximum(a, floor) / np.maximum(b, floor))


def _fmt(v: Sequence[float], unit: float = 1e3) -> str:
    return "(" + ", ".join(f"{x * unit:.3g}" for x in v) + ")"


def evaluate_claims(runs: Mapping[str, RunResult]) -> list[dict[str, Any]]:
    """Decide the paper's four claims from the runs by :data:`CRITERIA`.

    Returns:
        One dict per claim: ``claim``, ``statement``, ``reproduced`` (bool), ``evidence`` (text with the
        numbers), ``checks`` (the sub-conditions and their outcome).
    """
    c = CRITERIA
    lr = {k: r.metrics["late_rmse"] for k, r in runs.items()}
    out = []
    # (1) ideal: all three track without steady-state error
    checks = {f"{ref}/{ctl}": _tracks(runs[f"s1/{ref}/{ctl}"].metrics)
              for ref in ("step", "circle") for ctl in PAPER_CONTROLLERS}
    ev = "; ".join(f"{k}: {_fmt(lr['s1/' + k])}" for k in checks)
    out.append({"claim": 1, "statement": "Ideal case: iPD, SMC and iPDSMC all track without steady-state error.",
                "reproduced": all(checks.values()), "checks": checks,
                "evidence": f"late RMSE (mm, mm, mrad) {ev}; criterion: every axis ≤ "
                            f"{c['track_tol_position'] * 1e3:g} mm / {c['track_tol_heading'] * 1e3:g} mrad"})
    # (2) disturbed: classical SMC fails, iPD and iPDSMC track
    checks = {}
    for ref in ("step", "circle"):
        checks[f"{ref}/smc fails"] = not _tracks(runs[f"s2/{ref}/smc"].metrics)
        for ctl in ("ipd", "ipdsmc"):
            checks[f"{ref}/{ctl} tracks"] = _tracks(runs[f"s2/{ref}/{ctl}"].metrics)
    ev = "; ".join(f"{ref}/{ctl}: {_fmt(lr[f's2/{ref}/{ctl}'])}" for ref in ("step", "circle")
                   for ctl in PAPER_CONTROLLERS)
    out.append({"claim": 2, "statement": "Under the eq. 59 disturbance the classical SMC fails while iPD and "
                                         "iPDSMC still track.",
                "reproduced": all(checks.values()), "checks": checks,
                "evidence": f"late RMSE (mm, mm, mrad) {ev}; SMC 'fails' = not within the tracking tolerance"})
    # (3) disturbed, ω0 = 100: iPD and iPDSMC close
    checks = {}
    parts = []
    for ref in ("step", "circle"):
        ratio = np.maximum(_ratios(lr[f"s2/{ref}/ipd"], lr[f"s2/{ref}/ipdsmc"]),
                           _ratios(lr[f"s2/{ref}/ipdsmc"], lr[f"s2/{ref}/ipd"]))
        checks[f"{ref}: ratio ≤ {c['close_ratio']:g}"] = bool(np.all(ratio <= c["close_ratio"]))
        whole = np.maximum(_ratios(runs[f"s2/{ref}/ipd"].metrics["rmse"], runs[f"s2/{ref}/ipdsmc"].metrics["rmse"]),
                           _ratios(runs[f"s2/{ref}/ipdsmc"].metrics["rmse"], runs[f"s2/{ref}/ipd"].metrics["rmse"]))
        parts.append(f"{ref}: iPD {_fmt(lr[f's2/{ref}/ipd'])} vs iPDSMC {_fmt(lr[f's2/{ref}/ipdsmc'])}, "
                     f"ratio {_fmt(ratio, 1)} (whole-run RMSE ratio, dominated by the start-up transient: "
                     f"{_fmt(whole, 1)})")
    out.append({"claim": 3, "statement": "At ω0 = 100 rad/s (disturbed) iPD and iPDSMC perform alike.",
                "reproduced": all(checks.values()), "checks": checks,
                "evidence": "late RMSE (mm, mm, mrad) " + "; ".join(parts)})
    # (4) disturbed circle, ω0 = 50: iPD degrades significantly, iPDSMC holds
    ipd100, ipd50 = lr["s2/circle/ipd"], lr["s3/circle/ipd"]
    smc100, smc50 = lr["s2/circle/ipdsmc"], lr["s3/circle/ipdsmc"]
    g_ipd = float(np.max(_ratios(ipd50, ipd100)))
    g_smc = float(np.max(_ratios(smc50, smc100)))
    vs = float(np.max(_ratios(ipd50, smc50)))
    checks = {f"iPD degrades (growth ≥ {c['degrade_ratio']:g})": g_ipd >= c["degrade_ratio"],
              f"iPD at 50 worse than iPDSMC at 50 (≥ {c['degrade_ratio']:g}×)": vs >= c["degrade_ratio"],
              f"iPDSMC holds (growth ≤ {c['hold_ratio']:g})": g_smc <= c["hold_ratio"]}
    out.append({"claim": 4, "statement": "At ω0 = 50 rad/s iPD degrades significantly while iPDSMC keeps its "
                                         "performance.",
                "reproduced": all(checks.values()), "checks": checks,
                "evidence": f"disturbed circle, late RMSE (mm, mm, mrad): iPD {_fmt(ipd100)} → {_fmt(ipd50)} "
                            f"(worst-axis growth {g_ipd:.2f}×); iPDSMC {_fmt(smc100)} → {_fmt(smc50)} "
                            f"(growth {g_smc:.2f}×); iPD/iPDSMC at ω0 = 50: {vs:.2f}×"})
    return out


# -- the experiments ------------------------------------------------------------------------------
def _log_default(msg: str) -> None:
    print(msg, flush=True)


def reproduce(*, duration: float = 30.0, out_dir: Path | str | None = DEFAULT_OUT, sweep: bool = True,
              sensitivity: bool = True, omega0_values: Sequence[float] = DEFAULT_OMEGA0, figures: bool = True,
              log: Callable[[str], None] | None = _log_default) -> PaperResults:
    """Run the experiments, decide the claims and (if ``out_dir``) write figures and tables.

    Args:
        duration: Length of every episode [s]; the late-time window is its last third. At least 15 s
            (the step reference turns at 10 s).
        out_dir: Where to write; None writes nothing.
        sweep: Run the ω0 sweep.
        sensitivity: Run the sensitivity experiments.
        omega0_values: ω0 values of the sweep [rad/s].
        figures: Write the PNG figures (needs matplotlib).
        log: Progress messages (None: silent).

    Returns:
        A :class:`PaperResults`.
    """
    if not (math.isfinite(duration) and duration >= 15.0):
        raise ValueError(f"duration must be >= 15 s (the step turns at 10 s), got {duration!r}")
    w0s = [float(w) for w in omega0_values]
    if sweep and (not w0s or not all(math.isfinite(w) and w > 0 for w in w0s)):
        raise ValueError(f"omega0_values must be positive numbers, got {list(omega0_values)!r}")
    say = log or (lambda _m: None)
    t_start = time.perf_counter()
    late_from = duration * 2.0 / 3.0
    step = 10  # traces for the figures at 100 Hz (the runs are at dt = 1 ms)
    runs: dict[str, RunResult] = {}
    dist_bound: list[float] = []

    def add(key: str, r: Rollout, i: int, *, preset: str, reference: str, controller: str,
            gains: Mapping[str, Any], env: Mapping[str, Any] | None = None, keep_trace: bool = False) -> RunResult:
        m = run_metrics(r, late_from=late_from)[i]
        res = RunResult(key=key, preset=preset, reference=reference, controller=controller, gains=dict(gains),
                        env={k: str(v) for k, v in dict(env or {}).items()}, metrics=m,
                        trace=_trace(r, i, step) if keep_trace else {})
        runs[key] = res
        return res

    # scenarios 1-3
    for sc, preset in (("s1", "ideal"), ("s2", "disturbed")):
        for ref in ("step", "circle"):
            for ctl in ("ipd", "smc", "ipdsmc", "computed_torque"):
                t0 = time.perf_counter()
                with_s3 = ctl in ("ipd", "ipdsmc") and sc == "s2" and ref == "circle"
                # scenario 3 (ω0 = 50) rides along as a second robot
                extra = {"rows": 2, "omega0": _per_robot([100.0, 50.0])} if with_s3 else {}
                r = _simulate(ctl, preset=preset, reference=ref, duration=duration, **extra)
                res = add(f"{sc}/{ref}/{ctl}", r, 0, preset=preset, reference=ref, controller=ctl, gains={},
                          keep_trace=True)
                if with_s3:
                    add(f"s3/{ref}/{ctl}", r, 1, preset=preset, reference=ref, controller=ctl,
                        gains={"omega0": 50.0}, keep_trace=True)
                if sc == "s2" and not dist_bound:
                    dist_bound = _disturbance_bound(r)
                say(f"{res.key:24s} late RMSE {_fmt(res.metrics['late_rmse'])} mm/mrad "
                    f"({time.perf_counter() - t0:.1f} s)")
    claims = evaluate_claims(runs)

    sweep_res: dict[str, Any] = {}
    if sweep:
        sweep_res = {"omega0": w0s}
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

    sens: dict[str, list[dict[str, Any]]] = {}
    if sensitivity:
        sens = _sensitivity(duration=duration, late_from=late_from, say=say)

    alpha = _implied_alpha()
    res = PaperResults(duration=float(duration), late_from=late_from, runs=runs, claims=claims, sweep=sweep_res,
                       sensitivity=sens, disturbance_bound=dist_bound, alpha_implied=alpha,
                       wall_s=time.perf_counter() - t_start)
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        _write_json(res, out / "metrics.json")
        (out / "claims.md").write_text(_claims_markdown(res), encoding="utf-8")
        if figures:
            _figures(res, out)
        say(f"wrote {out}/ ({time.perf_counter() - t_start:.0f} s)")
    return res


def _implied_alpha() -> list[float]:
    from .allocation import Geometry, implied_alpha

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


# -- output ---------------------------------------------------------------------------------------
def _write_json(res: PaperResults, path: Path) -> None:
    doc = {"duration_s": res.duration, "late_from_s": res.late_from, "criteria": CRITERIA,
           "paper_gains": PAPER_GAINS, "alpha_implied": res.alpha_implied,
           "disturbance_bound": res.disturbance_bound, "claims": res.claims,
           "runs": {k: {"preset": r.preset, "reference": r.reference, "controller": r.controller,
                        "gains": r.gains, "env": r.env, **r.metrics} for k, r in res.runs.items()},
           "sweep": res.sweep, "sensitivity": res.sensitivity, "wall_s": res.wall_s}
    path.write_text(json.dumps(doc, indent=1, default=float), encoding="utf-8")


def _cell(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _claims_markdown(res: PaperResults) -> str:
    lines = ["# The paper's claims, measured", "",
             (f"Generated by `python -m baselines.paper --duration {res.duration:g}` (dt = 1 ms). Late-time "
              f"window: t ≥ {res.late_from:g} s. Errors in mm (x, y) and mrad (φ)."), "",
             "| # | claim | verdict | evidence |", "|---|---|---|---|"]
    for c in res.claims:
        verdict = "**reproduced**" if c["reproduced"] else "**not reproduced**"
        checks = ", ".join(f"{k}: {'yes' if v else 'no'}" for k, v in c["checks"].items())
        lines.append(f"| {c['claim']} | {c['statement']} | {verdict} | {c['evidence']}. Checks: {checks} |")
    lines += ["", "## Runs", "",
              "| run | RMSE x, y, φ | late RMSE x, y, φ | max \\|e\\| x, y, φ | chattering [N·m/s] | diverged |",
              "|---|---|---|---|---|---|"]
    for k, r in res.runs.items():
        m = r.metrics
        lines.append(f"| {k} | {_fmt(m['rmse'])} | {_fmt(m['late_rmse'])} | {_fmt(m['max_abs'])} | "
                     f"{m['chattering']:.3g} | {'yes' if m['diverged'] else 'no'} |")
    lines += ["", (f"Disturbance of eq. 59 as an acceleration of the nominal robot: max |d| per axis "
                   f"{_fmt(res.disturbance_bound, 1)} m/s², m/s², rad/s²."),
              (f"α implied by the allocation τ = ζ(φ)u on the nominal robot: {_fmt(res.alpha_implied, 1)} "
               "(paper: 1.2 on every axis)."), ""]
    if res.sweep:
        lines += ["## ω0 sweep (circle), late RMSE x, y, φ", "",
                  "| ω0 [rad/s] | ideal iPD | ideal iPDSMC | disturbed iPD | disturbed iPDSMC |",
                  "|---|---|---|---|---|"]
        for i, w in enumerate(res.sweep["omega0"]):
            cells = [_fmt(res.sweep[f"{p}/{c}"][i]["late_rmse"]) for p in ("ideal", "disturbed")
                     for c in ("ipd", "ipdsmc")]
            lines.append(f"| {w:g} | " + " | ".join(cells) + " |")
        slopes = res.sweep.get("slopes", {})
        if slopes:
            lines += ["", "Log-log slope of the late position RMSE against ω0 over 20-200 rad/s: "
                      + ", ".join(f"{k} {v:.2f}" for k, v in slopes.items()) + "."]
        lines.append("")
    for name, rows in res.sensitivity.items():
        if not rows:
            continue
        skip = ("rmse", "late_rmse", "max_abs", "chattering", "diverged", "max_abs_s", "max_abs_s_late")
        keys = list(dict.fromkeys(k for row in rows for k in row if k not in skip))
        lines += [f"## Sensitivity: {name} (disturbed), late RMSE x, y, φ", "",
                  "| " + " | ".join(keys) + " | late RMSE | max \\|e\\| | diverged |",
                  "|" + "---|" * (len(keys) + 3)]
        for row in rows:
            lines.append("| " + " | ".join(_cell(row.get(k, "–")) for k in keys)
                         + f" | {_fmt(row['late_rmse'])} | {_fmt(row['max_abs'])} | "
                           f"{'yes' if row['diverged'] else 'no'} |")
        lines.append("")
    lines.append(f"Wall time: {res.wall_s:.0f} s.")
    return "\n".join(lines) + "\n"


def _figures(res: PaperResults, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def tracking_figure(keys: Sequence[str], title: str, path: Path, *, dashed: Sequence[str] = ()) -> None:
        fig = plt.figure(figsize=(13, 7.5), layout="constrained")
        gs = fig.add_gridspec(3, 3)
        ax_xy = fig.add_subplot(gs[:, 0])
        ax_q = [fig.add_subplot(gs[i, 1]) for i in range(3)]
        ax_e = [fig.add_subplot(gs[i, 2]) for i in range(3)]
        ref = res.runs[keys[0]].trace
        ax_xy.plot(ref["q_ref"][:, 0], ref["q_ref"][:, 1], "k--", lw=1.5, label="reference")
        for i in range(3):
            ax_q[i].plot(ref["t"], ref["q_ref"][:, i], "k--", lw=1.5, label="reference")
        for key in list(keys) + list(dashed):
            run = res.runs[key]
            tr = run.trace
            ls = ":" if key in dashed else "-"
            lab = _LABELS[run.controller] + (f" (ω0 = {run.gains['omega0']:g})" if "omega0" in run.gains else "")
            if key in dashed:
                lab = _LABELS[run.controller] + " (ω0 = 100)"
            col = _COLORS[run.controller]
            ax_xy.plot(tr["state"][:, 0], tr["state"][:, 1], ls, color=col, lw=1, label=lab)
            for i in range(3):
                ax_q[i].plot(tr["t"], tr["state"][:, i], ls, color=col, lw=1)
                ax_e[i].plot(tr["t"], tr["error"][:, i] * 1e3, ls, color=col, lw=1, label=lab)
        ax_xy.set(xlabel="x [m]", ylabel="y [m]", title="path")
        ax_xy.set_aspect("equal", adjustable="datalim")
        ax_xy.legend(loc="best", fontsize=8)
        for i, (name, unit) in enumerate((("x", "m"), ("y", "m"), ("φ", "rad"))):
            ax_q[i].set(ylabel=f"{name} [{unit}]")
            ax_e[i].set(ylabel=f"e_{name} [m{unit}]")
            ax_e[i].axhline(0, color="k", lw=0.5)
        ax_q[2].set(xlabel="t [s]")
        ax_e[2].set(xlabel="t [s]")
        ax_q[0].set_title("pose vs. reference")
        ax_e[0].set_title("tracking error")
        ax_e[0].legend(loc="best", fontsize=8)
        fig.suptitle(title)
        fig.savefig(path, dpi=110)
        plt.close(fig)

    three = ("ipd", "smc", "ipdsmc")
    tracking_figure([f"s1/step/{c}" for c in three], "Fig. 3 — ideal conditions, step reference (eq. 57)",
                    out / "fig3_ideal_step.png")
    tracking_figure([f"s1/circle/{c}" for c in three], "Fig. 4 — ideal conditions, circle reference (eq. 58)",
                    out / "fig4_ideal_circle.png")
    tracking_figure([f"s2/step/{c}" for c in three], "Fig. 5 — disturbance of eq. 59, step reference",
                    out / "fig5_disturbed_step.png")
    tracking_figure([f"s2/circle/{c}" for c in three], "Fig. 6 — disturbance of eq. 59, circle reference",
                    out / "fig6_disturbed_circle.png")
    tracking_figure(["s3/circle/ipd", "s3/circle/ipdsmc"], "Fig. 7 — circle with ω0 = 50 rad/s (disturbed)",
                    out / "fig7_omega50_circle.png")

    # Fig. 8: errors at ω0 = 50 against ω0 = 100
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True, layout="constrained")
    for ctl in ("ipd", "ipdsmc"):
        for key, ls, w in ((f"s3/circle/{ctl}", "-", 50), (f"s2/circle/{ctl}", ":", 100)):
            tr = res.runs[key].trace
            for i in range(3):
                axes[i].plot(tr["t"], tr["error"][:, i] * 1e3, ls, color=_COLORS[ctl], lw=1,
                             label=f"{_LABELS[ctl]} (ω0 = {w})")
    for i, (name, unit) in enumerate((("x", "mm"), ("y", "mm"), ("φ", "mrad"))):
        axes[i].set(ylabel=f"e_{name} [{unit}]")
        axes[i].axhline(0, color="k", lw=0.5)
        axes[i].axvline(res.late_from, color="k", lw=0.5, ls="--")
    axes[0].legend(loc="best", fontsize=8)
    axes[2].set(xlabel="t [s]")
    fig.suptitle("Fig. 8 — tracking error with ω0 = 50 rad/s (solid) and 100 rad/s (dotted), disturbed circle")
    fig.savefig(out / "fig8_omega50_errors.png", dpi=110)
    plt.close(fig)

    if res.sweep:
        w = np.asarray(res.sweep["omega0"])
        fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), layout="constrained")
        for j, preset in enumerate(("ideal", "disturbed")):
            ax = axes[j]
            for ctl in ("ipd", "ipdsmc"):
                ms = res.sweep[f"{preset}/{ctl}"]
                pos = np.array([math.hypot(m["late_rmse"][0], m["late_rmse"][1]) for m in ms]) * 1e3
                hd = np.array([m["late_rmse"][2] for m in ms]) * 1e3
                ax.loglog(w, pos, "o-", color=_COLORS[ctl], label=f"{_LABELS[ctl]} position [mm]")
                ax.loglog(w, hd, "s--", color=_COLORS[ctl], ms=4, label=f"{_LABELS[ctl]} heading [mrad]")
            ct = res.sweep[f"{preset}/computed_torque"]["late_rmse"]
            ax.axhline(math.hypot(ct[0], ct[1]) * 1e3, color=_COLORS["computed_torque"], lw=1,
                       label="computed torque, position (no integral action)")
            for w_mark in (50, 100):
                ax.axvline(w_mark, color="k", lw=0.5, ls=":")
            ax.set(xlabel="LESO bandwidth ω0 [rad/s]", ylabel="late-time RMSE",
                   title=f"circle, {'ideal' if preset == 'ideal' else 'eq. 59 disturbance'}")
            ax.grid(True, which="both", lw=0.3)
            ax.legend(fontsize=8)
        fig.suptitle("Tracking error vs. observer bandwidth (dt = 1 ms)")
        fig.savefig(out / "fig_omega0_sweep.png", dpi=110)
        plt.close(fig)

    if res.sensitivity:
        fig, axes = plt.subplots(1, 3, figsize=(15, 4.5), layout="constrained")
        ax = axes[0]
        for ref, mk in (("step", "o-"), ("circle", "s-")):
            rows = [r for r in res.sensitivity["smc_k"] if r["reference"] == ref]
            ax.semilogy([r["k"] for r in rows], [math.hypot(*r["late_rmse"][:2]) * 1e3 for r in rows], mk,
                        color=_COLORS["smc"], label=f"SMC, {ref}")
        if res.disturbance_bound:
            ax.axvline(max(res.disturbance_bound[:2]), color="k", ls="--", lw=1, label="max |d| of eq. 59")
        ax.set(xlabel="switching gain k [m/s²]", ylabel="late position RMSE [mm]", title="classical SMC, disturbed")
        ax.legend(fontsize=8)
        for ax, name, key, xlabel, logx in ((axes[1], "friction", "coulomb_N", "Coulomb friction f_i [N]", False),
                                             (axes[2], "sample_time", "dt", "sample time [s]", True)):
            for ctl in ("ipd", "ipdsmc"):
                for w, ls in ((100.0, "-"), (50.0, "--")):
                    rows = [r for r in res.sensitivity[name] if r["controller"] == ctl and r["omega0"] == w]
                    xs = [r[key] for r in rows]
                    ys = [math.hypot(*r["late_rmse"][:2]) * 1e3 for r in rows]
                    ax.plot(xs, ys, "o" + ls, color=_COLORS[ctl], label=f"{_LABELS[ctl]}, ω0 = {w:g}")
            ax.set(xlabel=xlabel, ylabel="late position RMSE [mm]", title=f"{name.replace('_', ' ')}, disturbed circle")
            ax.set_yscale("log")
            if logx:
                ax.set_xscale("log")
            ax.legend(fontsize=8)
        fig.savefig(out / "fig_sensitivity.png", dpi=110)
        plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (``python -m baselines.paper``, ``mecanum-paper``)."""
    ap = argparse.ArgumentParser(prog="mecanum-paper", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=30.0, help="episode length [s] (>= 15; default 30)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output directory (default results/paper)")
    ap.add_argument("--omega0", type=str, default=",".join(f"{w:g}" for w in DEFAULT_OMEGA0),
                    help="comma-separated ω0 values of the sweep [rad/s]")
    ap.add_argument("--no-sweep", action="store_true", help="skip the ω0 sweep")
    ap.add_argument("--no-sensitivity", action="store_true", help="skip the sensitivity experiments")
    ap.add_argument("--no-figures", action="store_true", help="write the tables only")
    ap.add_argument("--quiet", action="store_true", help="no progress output")
    args = ap.parse_args(argv)
    try:
        w0s = [float(v) for v in args.omega0.split(",") if v.strip()]
    except ValueError:
        ap.error(f"--omega0 must be comma-separated numbers, got {args.omega0!r}")
    try:
        res = reproduce(duration=args.duration, out_dir=args.out, sweep=not args.no_sweep,
                        sensitivity=not args.no_sensitivity, omega0_values=w0s, figures=not args.no_figures,
                        log=None if args.quiet else _log_default)
    except ValueError as exc:
        ap.error(str(exc))
    for c in res.claims:
        print(f"claim {c['claim']}: {'reproduced' if c['reproduced'] else 'NOT reproduced'} — {c['evidence']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
