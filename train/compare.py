"""Paired tables of residual rows against their bases, from a benchmark CSV (docs/rl.md's tables).

    python -m train.compare runs/bench-rl/base/benchmark.csv runs/bench-rl/models/benchmark.csv \\
        --pair "iPDSMC + residual SAC" "iPDSMC (paper)" \\
        --pair "iPDSMC (tuned) + residual PPO" "iPDSMC (tuned)" --out results/rl/paired.md

For each pair and suite: the paired mean difference of position RMSE with its 95% bootstrap interval
(:func:`baselines.metrics.paired_difference`, episodes matched by scenario and seed), the same for
J (:func:`baselines.cost.episode_cost`, the tuner's per-episode cost, default weights), the win rate,
and the ratios (candidate ÷ base, means over the suite's episodes) of the late-window RMSE, the
chattering index and the effort, with the verdicts of the goals in docs/rl.md: *better* (CI below 0),
*worse* (CI above 0), late ≤ 1.5×, chattering and effort ≤ 1.5×.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.cli_kit import Parser, usage_errors, write_errors
from baselines.cli_kit import path as path_arg

__all__ = ["RATIO_LIMIT", "compare", "main", "read_rows"]

#: The goals' bound on late-window RMSE, chattering and effort, candidate ÷ base.
RATIO_LIMIT = 1.5


def read_rows(path: str | Path) -> list[dict[str, Any]]:
    """The benchmark CSV's rows, numbers as floats."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k, v in r.items():
            if k == "failed":
                r[k] = float(str(v).strip().lower() in ("true", "1", "1.0"))
            elif k not in ("policy", "suite", "scenario", "reference", "seed"):
                try:
                    r[k] = float(v)
                except (TypeError, ValueError):
                    pass
    return rows


def compare(rows: Sequence[dict[str, Any]], candidate: str, base: str, *, seed: int = 0) -> list[dict[str, Any]]:
    """Per-suite paired statistics of ``candidate`` against ``base`` (module docstring).

    Raises:
        ValueError: A label with no rows.
    """
    from baselines import metrics as M
    from baselines.cost import row_costs

    for label in (candidate, base):
        if not any(r["policy"] == label for r in rows):
            raise ValueError(f"no rows of policy {label!r} in the CSV; present: {sorted({r['policy'] for r in rows})}")
    rng = np.random.default_rng(seed)
    out = []
    for suite in dict.fromkeys(r["suite"] for r in rows):
        c = {(r["scenario"], r["seed"]): r for r in rows if r["suite"] == suite and r["policy"] == candidate}
        b = {(r["scenario"], r["seed"]): r for r in rows if r["suite"] == suite and r["policy"] == base}
        keys = sorted(set(c) & set(b))
        if not keys:
            continue

        def col(d: dict, name: str, scale: float = 1.0) -> np.ndarray:
            return np.array([d[k][name] for k in keys], dtype=np.float64) * scale

        d = M.paired_difference(col(c, "rmse_pos", 1e3), col(b, "rmse_pos", 1e3), n_boot=2000, rng=rng,
                                nan_policy="omit")
        jc, jb = (row_costs([x[k] for k in keys]) for x in (c, b))
        dj = M.paired_difference(jc, jb, n_boot=2000, rng=rng, nan_policy="omit")
        ratio = {m: float(np.nanmean(col(c, m)) / np.nanmean(col(b, m))) for m in ("late_rmse_pos", "chattering",
                                                                                   "effort")}
        out.append({"suite": suite, "n": d.n, "base_mm": float(np.nanmean(col(b, "rmse_pos", 1e3))),
                    "cand_mm": float(np.nanmean(col(c, "rmse_pos", 1e3))), "diff": d.mean, "low": d.low,
                    "high": d.high, "win": d.win_rate, "late_base_mm": float(np.nanmean(col(b, "late_rmse_pos", 1e3))),
                    "late_cand_mm": float(np.nanmean(col(c, "late_rmse_pos", 1e3))),
                    "late_ratio": ratio["late_rmse_pos"], "chatter_ratio": ratio["chattering"],
                    "effort_ratio": ratio["effort"], "failed": int(np.nansum(col(c, "failed"))),
                    "base_J": float(np.nanmean(jb)), "cand_J": float(np.nanmean(jc)), "diff_J": dj.mean,
                    "low_J": dj.low, "high_J": dj.high})
    return out


def _verdict(low: float, high: float) -> str:
    return "better" if high < 0 else "worse" if low > 0 else "not significant"


def _table(stats: list[dict[str, Any]], candidate: str, base: str) -> list[str]:
    lines = [f"**{candidate}** against **{base}** (same episodes; position RMSE in mm, negative = better):", "",
             "| suite | n | base | residual | paired difference [95% CI] | verdict | J base → residual "
             "| J paired difference [95% CI] | J verdict | wins | late base → residual (×) "
             "| chattering × | effort × | over 1.5× |",
             "|---|---:|---:|---:|---|---|---|---|---|---:|---|---:|---:|---|"]
    for s in stats:
        verdict = _verdict(s["low"], s["high"])
        flags = [("late", s["late_ratio"]), ("chattering", s["chatter_ratio"]), ("effort", s["effort_ratio"])]
        over = [n for n, v in flags if not v <= RATIO_LIMIT]
        lines.append(f"| {s['suite']} | {s['n']} | {s['base_mm']:.2f} | {s['cand_mm']:.2f} | {s['diff']:+.2f} "
                     f"[{s['low']:+.2f}, {s['high']:+.2f}] | {verdict} | {s['base_J']:.3f} → {s['cand_J']:.3f} "
                     f"| {s['diff_J']:+.3f} [{s['low_J']:+.3f}, {s['high_J']:+.3f}] | {_verdict(s['low_J'], s['high_J'])} "
                     f"| {s['win']:.0%} | {s['late_base_mm']:.2f} → "
                     f"{s['late_cand_mm']:.2f} ({s['late_ratio']:.2f}) | {s['chatter_ratio']:.2f} | "
                     f"{s['effort_ratio']:.2f} | {', '.join(over) or '–'} |")
    better = sum(s["high"] < 0 for s in stats)
    worse = sum(s["low"] > 0 for s in stats)
    better_j = sum(s["high_J"] < 0 for s in stats)
    worse_j = sum(s["low_J"] > 0 for s in stats)
    within = all(s["chatter_ratio"] <= RATIO_LIMIT and s["effort_ratio"] <= RATIO_LIMIT for s in stats)
    late_ok = all(s["late_ratio"] <= RATIO_LIMIT for s in stats)
    summary = (f"Better on {better} of {len(stats)} suites, worse on {worse} (in J: better on {better_j}, worse on "
               f"{worse_j}); late-window RMSE within 1.5× on "
               f"every suite: {'yes' if late_ok else 'no'}; chattering and effort within 1.5× everywhere: "
               f"{'yes' if within else 'no'}.")
    lines += ["", summary, ""]
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.compare CSV [CSV ...] --pair CANDIDATE BASE ... [--out MD]``."""
    from baselines.io import atomic_write_text, check_writable_dir

    ap = Parser(prog="python -m train.compare", description=__doc__.split("\n\n")[0])
    ap.add_argument("csv", type=Path, nargs="+", help="benchmark.csv files written by mecanum-bench (same seeds)")
    ap.add_argument("--pair", nargs=2, action="append", metavar=("CANDIDATE", "BASE"), required=True,
                    help="policy labels to compare (repeatable)")
    ap.add_argument("--out", type=path_arg, default=None, help="Markdown file to write (default: print only)")
    args = ap.parse_args(argv)
    for path in args.csv:
        if not path.is_file():
            ap.error(f"argument csv: {path} does not exist")
    if args.out is not None:
        with usage_errors(ap):
            check_writable_dir(args.out.parent, name="--out's folder")
    rows = [r for path in args.csv for r in read_rows(path)]
    lines: list[str] = [f"Source: {', '.join(map(str, args.csv))}", ""]
    with usage_errors(ap):
        for cand, base in args.pair:
            lines += _table(compare(rows, cand, base), cand, base)
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        with write_errors(ap):
            atomic_write_text(args.out, text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
