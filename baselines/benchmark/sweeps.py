"""One-factor-at-a-time robustness sweeps around the nominal robot with sensor noise on a circle."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from mecanum_env.scenarios import NOISE

from ..io import atomic_write_json, check_writable_dir, file_sha256, provenance
from ..registry import PolicyEntry
from ..suites import ScenarioSpec
from .evaluate import evaluate_policy_on
from .report import CSV_FIRST, write_csv
from .resume import OutputLock

__all__ = ["SWEEP_FIRST", "run_sweeps", "sweep_factors"]

#: The identifying columns of ``sweeps.csv``.
SWEEP_FIRST: tuple[str, ...] = ("factor", "value", *CSV_FIRST)


def sweep_factors() -> dict[str, tuple[str, list[float], Callable[[float], dict[str, Any]]]]:
    """The sweeps: name -> (axis label, values, value -> ``{"options", "dt"?, "overrides"?}``)."""
    base = dict(preset="ideal", reference="circle", **NOISE)
    return {
        "mass": ("mass scale", [0.5, 0.75, 1.0, 1.5, 2.0], lambda v: {"options": dict(base, mass_range=(v, v))}),
        "friction": ("friction scale (viscous and Coulomb)", [0.25, 0.5, 1.0, 2.0, 4.0],
                     lambda v: {"options": dict(base, viscous_range=(v, v), coulomb_range=(v, v))}),
        "disturbance": ("disturbance amplitude [N·m]", [0.0, 0.5, 1.0, 2.0, 4.0],
                        lambda v: {"options": dict(base, disturbance="random", disturbance_amplitude=(v, v))}),
        "noise": ("sensor noise scale", [0.0, 0.5, 1.0, 2.0, 4.0],
                  lambda v: {"options": dict(base, **{k: x * v for k, x in NOISE.items()})}),
        "period": ("control period [ms]", [0.5, 1.0, 2.0, 5.0, 10.0],
                   lambda v: {"options": dict(base), "dt": v * 1e-3}),
        "omega0": ("LESO bandwidth ω0 [rad/s]", [10.0, 25.0, 50.0, 100.0, 200.0],
                   lambda v: {"options": dict(base), "overrides": {"omega0": v}}),
    }


def run_sweeps(entries: Sequence[PolicyEntry], *, n_seeds: int, duration: float, out: str | os.PathLike[str],
               factors: Sequence[str] | None = None, plots: bool = True,
               origin: Mapping[str, Any] | None = None) -> list[dict[str, Any]]:
    """Run the sweeps; write ``<out>/sweeps.csv``, (``plots``) ``<out>/plots/sweep_<factor>.png`` and
    ``<out>/sweeps.provenance.json`` (``origin``, default :func:`baselines.io.provenance`, with the
    files' SHA-256).

    Args:
        entries: The policies.
        n_seeds: Episodes per sweep point, >= 1.
        duration: Episode length [s].
        out: Output folder.
        factors: Names of :func:`sweep_factors` (default all).
        plots: Write the PNG plots (needs matplotlib).

    Returns:
        The rows (the CSV's, with ``factor`` and ``value``).
    """
    table = sweep_factors()
    names = list(table) if factors is None else list(factors)
    unknown = [n for n in names if n not in table]
    if unknown:
        raise ValueError(f"factors: unknown {unknown}; valid: {list(table)}")
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or n_seeds < 1:
        raise ValueError(f"n_seeds must be an int >= 1, got {n_seeds!r}")
    out = check_writable_dir(out, name="out", create=True)
    with OutputLock(out):
        return _sweep(entries, table, names, n_seeds=n_seeds, duration=duration, out=out, plots=plots,
                      prov=dict(origin) if origin is not None else provenance())


def _sweep(entries: Sequence[PolicyEntry], table: Mapping[str, Any], names: Sequence[str], *, n_seeds: int,
           duration: float, out: Path, plots: bool, prov: Mapping[str, Any]) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = []
    for fname in names:
        _, values, fn = table[fname]
        for v in values:
            cfg = fn(v)
            spec = ScenarioSpec("sweep", f"{fname}={v:g}", cfg["options"], seed_offset=9000,
                                policy_overrides=cfg.get("overrides", {}))
            for entry in entries:
                r, _ = evaluate_policy_on(entry, [spec], n_seeds=n_seeds, duration=duration,
                                          dt=cfg.get("dt", 1e-3), keep_traces=False)
                for row in r:
                    row.update(factor=fname, value=v)
                rows.extend(r)
            print(f"  sweep {fname} = {v:g} done", file=sys.stderr)
    written = [write_csv(rows, out / "sweeps.csv", first=SWEEP_FIRST)]
    if plots:
        from ..plots import plot_sweeps

        written += plot_sweeps(rows, {k: table[k] for k in names}, out / "plots")
    atomic_write_json(out / "sweeps.provenance.json",
                      {**prov, "policies": [e.label for e in entries], "factors": names, "n_seeds": n_seeds,
                       "duration": duration, "files": {str(p.relative_to(out)): file_sha256(p) for p in written}})
    return rows
