"""PNG plots of the benchmark: per-scenario traces, RMSE by suite, robustness sweeps.

Figures are :class:`matplotlib.figure.Figure` objects, never pyplot: no backend is chosen and no
global figure state is touched, so a library caller's own matplotlib setup is left alone.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mecanum_env.optional import try_import

from .io import atomic_write_bytes

with try_import("matplotlib", extra="plot") as _mpl:
    from matplotlib.figure import Figure

__all__ = ["new_figure", "plot_rmse_box", "plot_scenario", "plot_sweeps", "save_figure"]


def new_figure(**kwargs: Any) -> Any:
    """A pyplot-free :class:`matplotlib.figure.Figure` (ImportError naming the 'plot' extra without it)."""
    _mpl.check()
    return Figure(**kwargs)


def save_figure(fig: Any, path: str | Path, *, dpi: int = 110, **kwargs: Any) -> Path:
    """Write ``fig`` as a PNG to ``path`` atomically (parent folders created)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, **kwargs)
    return atomic_write_bytes(path, buf.getvalue())


def _save(fig: Any, path: Path) -> None:
    save_figure(fig, path, bbox_inches="tight")


def _decimate(n: int, max_points: int = 2000) -> slice:
    return slice(None, None, max(1, n // max_points))


def plot_scenario(key: str, traces: Mapping[str, Mapping[str, Any]], out_dir: Path) -> Path:
    """XY paths over the reference, per-axis errors, wheel torques and F̂ vs. the true lumped term.

    Args:
        key: ``suite/scenario``; the file is ``<out_dir>/<suite>_<scenario>.png``.
        traces: policy label -> trace dict with ``t`` (T,), ``state`` (T, 6), ``q_ref`` (T, 3),
            ``error`` (T, 3), ``tau`` (T, 4), ``limit`` [N·m], ``F_hat``/``F_true`` (T, 3) or None.
        out_dir: Folder of the PNG.
    """
    fig = new_figure(figsize=(16, 9))
    axes = fig.subplots(2, 3)
    ax_xy, ax_ex, ax_ey = axes[0]
    ax_ep, ax_tau, ax_f = axes[1]
    first = next(iter(traces.values()))
    sl = _decimate(len(first["t"]))
    ax_xy.plot(first["q_ref"][sl, 0], first["q_ref"][sl, 1], "k--", lw=1.5, label="reference")
    for label, tr in traces.items():
        s = _decimate(len(tr["t"]))
        t = tr["t"][s]
        ax_xy.plot(tr["state"][s, 0], tr["state"][s, 1], lw=1, label=label)
        ax_ex.plot(t, tr["error"][s, 0] * 1e3, lw=1, label=label)
        ax_ey.plot(t, tr["error"][s, 1] * 1e3, lw=1, label=label)
        ax_ep.plot(t, tr["error"][s, 2] * 1e3, lw=1, label=label)
    # torques and observer of the first observer-based policy (one policy keeps the panel readable)
    obs_label = next((lab for lab, tr in traces.items() if tr.get("F_hat") is not None), None)
    tau_label = obs_label or next(iter(traces))
    tr = traces[tau_label]
    s = _decimate(len(tr["t"]))
    for i in range(4):
        ax_tau.plot(tr["t"][s], tr["tau"][s, i], lw=0.8, label=f"wheel {i + 1}")
    if np.isfinite(tr["limit"]):
        for sign in (1, -1):
            ax_tau.axhline(sign * tr["limit"], color="r", ls=":", lw=1)
    ax_tau.set_title(f"wheel torques: {tau_label}")
    if obs_label is not None and traces[obs_label].get("F_true") is not None:
        tr = traces[obs_label]
        for i, axis in enumerate(("x", "y", "φ")):
            ax_f.plot(tr["t"][s], tr["F_true"][s, i], lw=1.2, label=f"F {axis} (true)")
            ax_f.plot(tr["t"][s], tr["F_hat"][s, i], lw=0.8, ls="--", label=f"F̂ {axis}")
        ax_f.set_title(f"lumped term: {obs_label}")
        ax_f.legend(fontsize=7, ncol=2, loc="upper right")
    else:
        ax_f.set_visible(False)
    ax_xy.set(xlabel="x [m]", ylabel="y [m]", title=f"{key}: paths")
    ax_xy.axis("equal")
    ax_ex.set(xlabel="t [s]", ylabel="e_x [mm]", title="x error")
    ax_ey.set(xlabel="t [s]", ylabel="e_y [mm]", title="y error")
    ax_ep.set(xlabel="t [s]", ylabel="e_φ [mrad]", title="heading error")
    ax_tau.set(xlabel="t [s]", ylabel="τ [N·m]")
    ax_f.set(xlabel="t [s]", ylabel="F [m/s², rad/s²]")
    # fixed corners: "best" scans every line's points for each legend, a third of the plot's cost
    ax_xy.legend(fontsize=7, loc="upper right")
    ax_ex.legend(fontsize=7, loc="upper right")
    ax_tau.legend(fontsize=7, loc="upper right")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out_dir / (key.replace("/", "_") + ".png")
    save_figure(fig, path)  # tight_layout has fitted the figure: no second draw for a tight bounding box
    return path


def plot_rmse_box(rows: Sequence[Mapping[str, Any]], policies: Sequence[str], suites: Sequence[str], path: Path) -> Path:
    """Box plot of the position RMSE [mm] per policy, one panel per suite (log scale)."""
    suites = [s for s in suites if any(r["suite"] == s for r in rows)]
    fig = new_figure(figsize=(4 * len(suites), 4.5))
    axes = fig.subplots(1, len(suites), squeeze=False)
    for ax, suite in zip(axes[0], suites):
        data, labels = [], []
        for pol in policies:
            v = np.array([r["rmse_pos"] for r in rows if r["suite"] == suite and r["policy"] == pol], float) * 1e3
            v = v[np.isfinite(v)]
            if v.size:
                data.append(v)
                labels.append(pol)
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=60, ha="right", fontsize=7)
        ax.set_yscale("log")
        ax.set_title(suite)
        ax.set_ylabel("RMSE position [mm]")
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    _save(fig, path)
    return path


def plot_sweeps(rows: Sequence[Mapping[str, Any]], table: Mapping[str, tuple[str, list[float], Any]],
                out_dir: Path) -> list[Path]:
    """Mean position RMSE [mm] against each swept factor, one line per policy (one PNG per factor)."""
    paths = []
    for factor, (label, values, _) in table.items():
        fr = [r for r in rows if r.get("factor") == factor]
        if not fr:
            continue
        fig = new_figure(figsize=(6, 4))
        ax = fig.subplots()
        for pol in dict.fromkeys(r["policy"] for r in fr):
            means = []
            for v in values:
                x = np.array([r["rmse_pos"] for r in fr if r["policy"] == pol and r["value"] == v], float)
                means.append(np.nanmean(x) * 1e3 if x.size and np.isfinite(x).any() else np.nan)
            ax.plot(values, means, "o-", label=pol)
        ax.set(xlabel=label, ylabel="mean RMSE position [mm]", title=f"sweep: {factor}", yscale="log")
        if factor in ("omega0", "period", "friction", "noise") and min(values) > 0:
            ax.set_xscale("log")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
        fig.tight_layout()
        p = out_dir / f"sweep_{factor}.png"
        _save(fig, p)
        paths.append(p)
    return paths
