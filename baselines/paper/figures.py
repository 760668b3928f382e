"""The paper reproduction's figures (Figs. 3-8, the ω0 sweep, the sensitivity runs), without pyplot."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..controller_registry import controller_spec
from ..plots import new_figure, save_figure
from .results import PaperResults

__all__ = ["write_figures"]



def _label(controller: str) -> str:
    """The controller's short name in the figures (its registered label)."""
    return controller_spec(controller).label


def _color(controller: str) -> str | None:
    """The controller's colour in the figures (its registered one)."""
    return controller_spec(controller).color

_THREE = ("ipd", "smc", "ipdsmc")


def _tracking_figure(res: PaperResults, keys: Sequence[str], title: str, path: Path) -> Path:
    """Path, pose against the reference and errors per axis of the runs ``keys``."""
    fig = new_figure(figsize=(13, 7.5), layout="constrained")
    gs = fig.add_gridspec(3, 3)
    ax_xy = fig.add_subplot(gs[:, 0])
    ax_q = [fig.add_subplot(gs[i, 1]) for i in range(3)]
    ax_e = [fig.add_subplot(gs[i, 2]) for i in range(3)]
    ref = res.runs[keys[0]].trace
    ax_xy.plot(ref["q_ref"][:, 0], ref["q_ref"][:, 1], "k--", lw=1.5, label="reference")
    for i in range(3):
        ax_q[i].plot(ref["t"], ref["q_ref"][:, i], "k--", lw=1.5, label="reference")
    for key in keys:
        run = res.runs[key]
        tr = run.trace
        lab = _label(run.controller) + (f" (ω0 = {run.gains['omega0']:g})" if "omega0" in run.gains else "")
        col = _color(run.controller)
        ax_xy.plot(tr["state"][:, 0], tr["state"][:, 1], "-", color=col, lw=1, label=lab)
        for i in range(3):
            ax_q[i].plot(tr["t"], tr["state"][:, i], "-", color=col, lw=1)
            ax_e[i].plot(tr["t"], tr["error"][:, i] * 1e3, "-", color=col, lw=1, label=lab)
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
    return save_figure(fig, path)


def _omega50_errors(res: PaperResults, path: Path) -> Path:
    """Fig. 8: errors at ω0 = 50 against ω0 = 100 on the disturbed circle."""
    fig = new_figure(figsize=(9, 7.5), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    for ctl in ("ipd", "ipdsmc"):
        for key, ls, w in ((f"s3/circle/{ctl}", "-", 50), (f"s2/circle/{ctl}", ":", 100)):
            tr = res.runs[key].trace
            for i in range(3):
                axes[i].plot(tr["t"], tr["error"][:, i] * 1e3, ls, color=_color(ctl), lw=1,
                             label=f"{_label(ctl)} (ω0 = {w})")
    for i, (name, unit) in enumerate((("x", "mm"), ("y", "mm"), ("φ", "mrad"))):
        axes[i].set(ylabel=f"e_{name} [{unit}]")
        axes[i].axhline(0, color="k", lw=0.5)
        axes[i].axvline(res.late_from, color="k", lw=0.5, ls="--")
    axes[0].legend(loc="best", fontsize=8)
    axes[2].set(xlabel="t [s]")
    fig.suptitle("Fig. 8 — tracking error with ω0 = 50 rad/s (solid) and 100 rad/s (dotted), disturbed circle")
    return save_figure(fig, path)


def _late_pos_mm(metrics: dict[str, Any]) -> float:
    return math.hypot(metrics["late_rmse"][0], metrics["late_rmse"][1]) * 1e3


def _sweep_figure(res: PaperResults, path: Path) -> Path:
    """Late-time RMSE against ω0, ideal and disturbed circle."""
    w = np.asarray(res.sweep["omega0"])
    fig = new_figure(figsize=(12, 4.8), layout="constrained")
    axes = fig.subplots(1, 2)
    for ax, preset in zip(axes, ("ideal", "disturbed")):
        for ctl in ("ipd", "ipdsmc"):
            ms = res.sweep[f"{preset}/{ctl}"]
            ax.loglog(w, [_late_pos_mm(m) for m in ms], "o-", color=_color(ctl), label=f"{_label(ctl)} position [mm]")
            ax.loglog(w, [m["late_rmse"][2] * 1e3 for m in ms], "s--", color=_color(ctl), ms=4,
                      label=f"{_label(ctl)} heading [mrad]")
        ax.axhline(_late_pos_mm(res.sweep[f"{preset}/computed_torque"]), color=_color("computed_torque"), lw=1,
                   label="computed torque, position (no integral action)")
        for w_mark in (50, 100):
            ax.axvline(w_mark, color="k", lw=0.5, ls=":")
        ax.set(xlabel="LESO bandwidth ω0 [rad/s]", ylabel="late-time RMSE",
               title=f"circle, {'ideal' if preset == 'ideal' else 'eq. 59 disturbance'}")
        ax.grid(True, which="both", lw=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Tracking error vs. observer bandwidth (dt = 1 ms)")
    return save_figure(fig, path)


def _sensitivity_figure(res: PaperResults, path: Path) -> Path:
    """The SMC's switching gain, the Coulomb friction and the sample time against the late error."""
    fig = new_figure(figsize=(15, 4.5), layout="constrained")
    axes = fig.subplots(1, 3)
    ax = axes[0]
    for ref, mk in (("step", "o-"), ("circle", "s-")):
        rows = [r for r in res.sensitivity["smc_k"] if r["reference"] == ref]
        ax.semilogy([r["k"] for r in rows], [_late_pos_mm(r) for r in rows], mk, color=_color("smc"),
                    label=f"SMC, {ref}")
    if res.disturbance_bound:
        ax.axvline(max(res.disturbance_bound[:2]), color="k", ls="--", lw=1, label="max |d| of eq. 59")
    ax.set(xlabel="switching gain k [m/s²]", ylabel="late position RMSE [mm]", title="classical SMC, disturbed")
    ax.legend(fontsize=8)
    for ax, name, key, xlabel, logx in ((axes[1], "friction", "coulomb_N", "Coulomb friction f_i [N]", False),
                                         (axes[2], "sample_time", "dt", "sample time [s]", True)):
        for ctl in ("ipd", "ipdsmc"):
            for w, ls in ((100.0, "-"), (50.0, "--")):
                rows = [r for r in res.sensitivity[name] if r["controller"] == ctl and r["omega0"] == w]
                ax.plot([r[key] for r in rows], [_late_pos_mm(r) for r in rows], "o" + ls, color=_color(ctl),
                        label=f"{_label(ctl)}, ω0 = {w:g}")
        ax.set(xlabel=xlabel, ylabel="late position RMSE [mm]", title=f"{name.replace('_', ' ')}, disturbed circle")
        ax.set_yscale("log")
        if logx:
            ax.set_xscale("log")
        ax.legend(fontsize=8)
    return save_figure(fig, path)


def write_figures(res: PaperResults, out: str | Path) -> list[Path]:
    """Write every figure the results allow into ``out``; returns the files."""
    out = Path(out)
    paths = [
        _tracking_figure(res, [f"s1/step/{c}" for c in _THREE], "Fig. 3 — ideal conditions, step reference (eq. 57)",
                         out / "fig3_ideal_step.png"),
        _tracking_figure(res, [f"s1/circle/{c}" for c in _THREE],
                         "Fig. 4 — ideal conditions, circle reference (eq. 58)", out / "fig4_ideal_circle.png"),
        _tracking_figure(res, [f"s2/step/{c}" for c in _THREE], "Fig. 5 — disturbance of eq. 59, step reference",
                         out / "fig5_disturbed_step.png"),
        _tracking_figure(res, [f"s2/circle/{c}" for c in _THREE], "Fig. 6 — disturbance of eq. 59, circle reference",
                         out / "fig6_disturbed_circle.png"),
        _tracking_figure(res, ["s3/circle/ipd", "s3/circle/ipdsmc"], "Fig. 7 — circle with ω0 = 50 rad/s (disturbed)",
                         out / "fig7_omega50_circle.png"),
        _omega50_errors(res, out / "fig8_omega50_errors.png"),
    ]
    if res.sweep:
        paths.append(_sweep_figure(res, out / "fig_omega0_sweep.png"))
    if res.sensitivity:
        paths.append(_sensitivity_figure(res, out / "fig_sensitivity.png"))
    return paths
