"""The benchmark's outputs: the CSV (one row per policy × scenario × seed) and the Markdown tables."""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import metrics as M
from ..cost import legend, row_costs
from ..io import atomic_write_text
from .policies import REFERENCE_POLICY

__all__ = ["CSV_FIRST", "csv_text", "fmt", "make_table", "read_csv", "write_csv"]

#: The identifying columns of a CSV row; the metrics (:data:`baselines.metrics.EPISODE_KEYS`) follow.
CSV_FIRST: tuple[str, ...] = ("policy", "suite", "scenario", "seed", "reference")


def csv_text(rows: Sequence[Mapping[str, Any]], *, first: Sequence[str] = CSV_FIRST) -> str:
    """The rows as CSV text: columns ``first`` then :data:`~baselines.metrics.EPISODE_KEYS`."""
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=[*first, *M.EPISODE_KEYS], extrasaction="ignore", lineterminator="\r\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def write_csv(rows: Sequence[Mapping[str, Any]], path: str | os.PathLike[str], *,
              first: Sequence[str] = CSV_FIRST) -> Path:
    """Write :func:`csv_text` of the rows to ``path`` atomically."""
    return atomic_write_text(path, csv_text(rows, first=first))


def read_csv(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """Rows of a benchmark CSV with numbers as floats, ``seed`` as int and ``failed`` as bool."""
    out = []
    with open(path, newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            row: dict[str, Any] = dict(r)
            for k in M.EPISODE_KEYS:
                if k in row:
                    row[k] = row[k] == "True" if k == "failed" else float(row[k])
            if "seed" in row:
                row["seed"] = int(row["seed"])
            out.append(row)
    return out


def fmt(x: float | None, digits: int = 3) -> str:
    """A number for a table: ``digits`` significant digits, exponent form outside [1e-3, 1e4), '–' if missing."""
    if x is None or not np.isfinite(x):
        return "–"
    if x != 0 and (abs(x) < 1e-3 or abs(x) >= 1e4):
        return f"{x:.2e}"
    return f"{x:.{digits}g}"


def _ci(values: np.ndarray, rng: np.random.Generator, scale: float = 1.0) -> str:
    vals = values[np.isfinite(values)] * scale
    if vals.size == 0:
        return "–"
    if vals.size == 1:
        return fmt(float(vals[0]))
    ci = M.bootstrap_ci(vals, n_boot=2000, rng=rng)
    return f"{fmt(ci.mean)} [{fmt(ci.low)}, {fmt(ci.high)}]"


def _col(rows: Sequence[Mapping[str, Any]], key: str) -> np.ndarray:
    return np.array([float(r[key]) for r in rows], dtype=np.float64)


def _nanmean(x: np.ndarray) -> float:
    """Mean of the finite values, NaN (without a warning) when there are none."""
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else float("nan")


_LEGEND = ("Position errors in mm, heading errors in mrad; mean over episodes with a bootstrap 95% interval; "
           "CVaR₂₀ = mean of the worst 20% of episodes; chattering = total variation of the wheel torques, "
           "summed over the four wheels, per second [N·m/s]; effort = mean Σ τ² [(N·m)²]; sat = share of "
           "samples at the torque limit; F̂ err = RMS observer error on x [m/s²]. Failed episodes (diverged) "
           "count in 'fail' and are scored on the part before divergence. " + legend() + "; mean over "
           "episodes with its bootstrap 95% interval.")



def _suite_table(srows: Sequence[Mapping[str, Any]], policies: Sequence[str], rng: np.random.Generator) -> list[str]:
    out = [("| policy | RMSE pos [mm] | J | CVaR₂₀ pos [mm] | late RMSE pos [mm] | RMSE φ [mrad] | max pos [mm] "
            "| chattering | effort | sat | fail | F̂ err x |"),
           "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for pol in policies:
        pr = [r for r in srows if r["policy"] == pol]
        if not pr:
            continue
        rp = _col(pr, "rmse_pos")
        out.append(
            f"| {pol} | {_ci(rp, rng, 1e3)} | {_ci(row_costs(pr), rng)} "
            f"| {fmt(M.cvar(rp * 1e3, alpha=0.2, nan_policy='omit'))} "
            f"| {fmt(_nanmean(_col(pr, 'late_rmse_pos')) * 1e3)} | {fmt(_nanmean(_col(pr, 'rmse_phi')) * 1e3)} "
            f"| {fmt(_nanmean(_col(pr, 'max_pos')) * 1e3)} | {fmt(_nanmean(_col(pr, 'chattering')))} "
            f"| {fmt(_nanmean(_col(pr, 'effort')))} | {fmt(_nanmean(_col(pr, 'saturation')), 2)} "
            f"| {np.mean(_col(pr, 'failed')):.0%} | {fmt(_nanmean(_col(pr, 'obs_err_x')))} |")
    return out + [""]


def _paired_table(srows: Sequence[Mapping[str, Any]], policies: Sequence[str], reference: str,
                  rng: np.random.Generator) -> list[str]:
    ref = {(r["scenario"], r["seed"]): r for r in srows if r["policy"] == reference}
    if not ref:
        return []
    out = [(f"Paired against {reference} (RMSE pos in mm and J; negative = better than {reference}; "
            "win rate = share of episodes where the policy's RMSE is lower):"), "",
           "| policy | RMSE pos difference [95% CI] | J difference [95% CI] | win rate | pairs |",
           "|---|---|---|---:|---:|"]
    for pol in policies:
        if pol == reference:
            continue
        pr = {(r["scenario"], r["seed"]): r for r in srows if r["policy"] == pol}
        keys = sorted(set(pr) & set(ref))
        if not keys:
            continue
        a = np.array([pr[k]["rmse_pos"] for k in keys]) * 1e3
        b = np.array([ref[k]["rmse_pos"] for k in keys]) * 1e3
        d = M.paired_difference(a, b, n_boot=2000, rng=rng, nan_policy="omit")
        dj = M.paired_difference(row_costs([pr[k] for k in keys]), row_costs([ref[k] for k in keys]), n_boot=2000,
                                 rng=rng, nan_policy="omit")
        out.append(f"| {pol} | {fmt(d.mean)} [{fmt(d.low)}, {fmt(d.high)}] "
                   f"| {fmt(dj.mean)} [{fmt(dj.low)}, {fmt(dj.high)}] | {d.win_rate:.0%} | {d.n} |")
    return out + [""]


def _per_scenario_table(srows: Sequence[Mapping[str, Any]], policies: Sequence[str],
                        scen: Sequence[str]) -> list[str]:
    out = ["Per scenario (mean RMSE pos [mm] / RMSE φ [mrad]):", "",
           "| policy | " + " | ".join(scen) + " |", "|---|" + "---:|" * len(scen)]
    for pol in policies:
        cells = []
        for s in scen:
            pr = [r for r in srows if r["policy"] == pol and r["scenario"] == s]
            if not pr:
                cells.append("–")
                continue
            cells.append(f"{fmt(_nanmean(_col(pr, 'rmse_pos')) * 1e3)} / {fmt(_nanmean(_col(pr, 'rmse_phi')) * 1e3)}"
                         + (" (failed)" if any(r["failed"] for r in pr) else ""))
        if any(c != "–" for c in cells):
            out.append(f"| {pol} | " + " | ".join(cells) + " |")
    return out + [""]


def _budget_table(policies: Sequence[str], budgets: Mapping[str, Mapping[str, Any] | None]) -> list[str]:
    out = ["## What each row cost to obtain", "",
           ("Tuned rows: the study (trials × training episodes, then the held-out re-evaluation); learned rows: "
            "the training run (agent steps; evaluation episodes during training not counted) on top of what their "
            "base cost; simulated robot-seconds of the plant at 1 kHz; wall time on the machine that ran it "
            "('–': not recorded)."), "",
           "| policy | how | evaluations or agent steps | simulated robot-s | wall [s] |", "|---|---|---|---:|---:|"]
    for pol in policies:
        b = budgets.get(pol)
        if not b:
            out.append(f"| {pol} | fixed gains (nothing tuned or learned) | – | 0 | 0 |")
            continue
        robot_s, wall = b.get("robot_s"), b.get("wall_s")
        out.append(f"| {pol} | {b.get('method', '–')} | {b.get('evaluations', '–')} "
                   f"| {'–' if robot_s is None else f'{float(robot_s):,.0f}'} "
                   f"| {'–' if wall is None else f'{float(wall):,.0f}'} |")
    return out + [""]


def make_table(rows: Sequence[Mapping[str, Any]], *, policies: Sequence[str], suites: Sequence[str],
               reference: str = REFERENCE_POLICY, meta: Mapping[str, Any] | None = None,
               budgets: Mapping[str, Mapping[str, Any] | None] | None = None) -> str:
    """The Markdown report: per-suite tables (mean [95% CI], CVaR, ...) and paired differences.

    Args:
        rows: CSV rows (:func:`baselines.benchmark.evaluate_policy_on`).
        policies: Labels, in table order.
        suites: Suite names, in table order (suites without rows are skipped).
        reference: The policy of the paired comparisons.
        meta: ``key: value`` lines under the title (command, provenance, wall time).
        budgets: What each policy cost to obtain, by label (``method``, ``evaluations``, ``robot_s``,
            ``wall_s``; a policy without one is a fixed-gain row); None: no budget table.
    """
    rng = np.random.default_rng(0)
    out = ["# mecanum-track benchmark", ""]
    if meta:
        out += [f"- {k}: {v}" for k, v in meta.items()] + [""]
    out += [_LEGEND, ""]
    for suite in suites:
        srows = [r for r in rows if r["suite"] == suite]
        if not srows:
            continue
        scen = sorted({r["scenario"] for r in srows})
        n_ep = len({(r["scenario"], r["seed"]) for r in srows})
        out += [f"## Suite `{suite}` ({n_ep} episodes: {', '.join(scen)})", ""]
        out += _suite_table(srows, policies, rng)
        if reference in policies:
            out += _paired_table(srows, policies, reference, rng)
        if len(scen) > 1:
            out += _per_scenario_table(srows, policies, scen)
    if budgets is not None:
        out += _budget_table(policies, budgets)
    return "\n".join(out)
