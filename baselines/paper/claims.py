"""The paper's four claims, decided from the runs by fixed criteria (:data:`CRITERIA`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .results import RunResult

__all__ = ["CRITERIA", "PAPER_CONTROLLERS", "evaluate_claims", "fmt_axes"]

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




def fmt_axes(v: Sequence[float], unit: float = 1e3) -> str:
    """``(x, y, φ)`` scaled by ``unit`` (default m → mm, rad → mrad), 3 significant digits."""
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
    ev = "; ".join(f"{k}: {fmt_axes(lr['s1/' + k])}" for k in checks)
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
    ev = "; ".join(f"{ref}/{ctl}: {fmt_axes(lr[f's2/{ref}/{ctl}'])}" for ref in ("step", "circle")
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
        parts.append(f"{ref}: iPD {fmt_axes(lr[f's2/{ref}/ipd'])} vs iPDSMC {fmt_axes(lr[f's2/{ref}/ipdsmc'])}, "
                     f"ratio {fmt_axes(ratio, 1)} (whole-run RMSE ratio, dominated by the start-up transient: "
                     f"{fmt_axes(whole, 1)})")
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
                "evidence": f"disturbed circle, late RMSE (mm, mm, mrad): iPD {fmt_axes(ipd100)} → {fmt_axes(ipd50)} "
                            f"(worst-axis growth {g_ipd:.2f}×); iPDSMC {fmt_axes(smc100)} → {fmt_axes(smc50)} "
                            f"(growth {g_smc:.2f}×); iPD/iPDSMC at ω0 = 50: {vs:.2f}×"})
    return out

