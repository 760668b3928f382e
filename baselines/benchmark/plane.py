"""Every benchmark row on the tracking-vs-chattering plane, beside iPDSMC's Pareto front.

    python -m baselines.benchmark.plane --csv results/benchmark.csv \\
        --pareto results/tuning/ipdsmc_pareto/pareto.json --out results/plots/tracking_vs_chattering.png

J's two parts (:func:`baselines.cost.cost_parts`, default weights): the tracking part
RMSE pos/1 cm + RMSE φ/1° and the chattering part chattering/1000 N·m/s, mean over each suite's
benchmark episodes. The front is the Pareto-optimal iPDSMC gains of a multi-objective study
(``mecanum-tune --controller ipdsmc --multi-objective``, its ``pareto.json``), re-run here on the
*same* benchmark episodes as the rows (so the points are comparable; the study's own values are on
its training episodes). A row below or left of the front does better than any iPDSMC gains on that
suite; a row on it has traded one part for the other.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..cli_kit import Parser, number, usage_errors, write_errors
from ..cli_kit import path as path_arg
from ..cost import row_cost_parts
from ..gains import PAPER_GAINS
from ..io import atomic_write_json, atomic_write_text, check_writable_dir, file_sha256, provenance, read_json
from ..suites import SUITES, suite_specs
from .evaluate import evaluate_policy_on
from .policies import controller_entry
from .report import csv_text, read_csv
from .run import MAX_DURATION

__all__ = ["DEFAULT_SUITES", "front_rows", "main", "plot_plane", "suite_means"]

#: The suites of the figure: the noise the tuner trains on, and the randomised plant.
DEFAULT_SUITES: tuple[str, ...] = ("noisy", "randomized")


def front_rows(pareto: Mapping[str, Any], *, suites: Sequence[str], n_seeds: int, duration: float,
               points: int = 12) -> list[dict[str, Any]]:
    """Benchmark rows of Pareto-optimal iPDSMC gains of ``pareto`` (a ``pareto.json``) on ``suites``.

    ``points`` trials evenly spaced along the front (sorted by its first objective) are run, the
    front's two ends included; all of them when the front is shorter."""
    rows: list[dict[str, Any]] = []
    specs = suite_specs(suites)
    trials = list(pareto.get("trials", []))
    if len(trials) > points:
        trials = [trials[i] for i in sorted({round(x) for x in np.linspace(0, len(trials) - 1, points)})]
    for trial in trials:
        params = {k[len("param_"):]: float(v) for k, v in trial.items() if k.startswith("param_")}
        gains = {**PAPER_GAINS["ipdsmc"], **params}
        entry = controller_entry(f"front trial {trial['trial']}", "ipdsmc", gains)
        rows.extend(evaluate_policy_on(entry, specs, n_seeds=n_seeds, duration=duration, keep_traces=False)[0])
    return rows


def suite_means(rows: Sequence[Mapping[str, Any]], suite: str) -> dict[str, tuple[float, float]]:
    """(mean tracking part, mean chattering part) of J per policy on ``suite``, in row order."""
    out: dict[str, tuple[float, float]] = {}
    for pol in dict.fromkeys(r["policy"] for r in rows if r["suite"] == suite):
        pr = [r for r in rows if r["suite"] == suite and r["policy"] == pol]
        track, chat = row_cost_parts(pr)
        ok = np.isfinite(track) & np.isfinite(chat)
        if ok.any():
            out[pol] = (float(track[ok].mean()), float(chat[ok].mean()))
    return out


def plot_plane(rows: Sequence[Mapping[str, Any]], front: Sequence[Mapping[str, Any]], path: str | Path, *,
               suites: Sequence[str]) -> Path:
    """One panel per suite: the rows as labelled points, the front as a line (PNG at ``path``)."""
    from ..plots import new_figure, save_figure

    fig = new_figure(figsize=(6.5 * len(suites), 5.5), dpi=110, layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(suites)))
    for ax, suite in zip(axes, suites):
        pts = sorted(suite_means(front, suite).values(), key=lambda p: p[1])
        if pts:
            ax.plot([p[1] for p in pts], [p[0] for p in pts], "-", color="0.6", lw=1.5, marker=".",
                    label="iPDSMC Pareto front (re-run on these episodes)")
        for i, (pol, (track, chat)) in enumerate(suite_means(rows, suite).items()):
            ax.scatter([chat], [track], s=34, color=f"C{i % 10}", marker="osD^v"[(i // 10) % 5], zorder=3, label=pol)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("chattering part of J (chattering / 1000 N·m/s)")
        ax.set_ylabel("tracking part of J (RMSE pos/1 cm + RMSE φ/1°)")
        ax.set_title(f"suite {suite}", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    axes[-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    return save_figure(fig, path)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m baselines.benchmark.plane --csv CSV --pareto PARETO.json --out PNG``."""
    ap = Parser(prog="python -m baselines.benchmark.plane", description=__doc__.split("\n\n")[0])
    ap.add_argument("--csv", type=path_arg, default=Path("results/benchmark.csv"), help="benchmark CSV (the rows)")
    ap.add_argument("--pareto", type=path_arg, required=True, help="pareto.json of a multi-objective iPDSMC study")
    ap.add_argument("--out", type=path_arg, default=Path("runs") / "plane.png", help="the PNG")
    ap.add_argument("--front-csv", type=path_arg, default=None,
                    help="also write the front's benchmark rows here (default: next to the PNG, <out>.front.csv)")
    ap.add_argument("--suites", nargs="+", default=list(DEFAULT_SUITES), choices=list(SUITES))
    ap.add_argument("--seeds", type=number(int, 1, 256), default=40,
                    help="episodes per randomised suite (the benchmark's)")
    ap.add_argument("--duration", type=number(float, 0, MAX_DURATION, low_open=True), default=20.0,
                    help="episode length [s] (the benchmark's)")
    ap.add_argument("--points", type=number(int, 2, 200), default=12,
                    help="front trials re-run (evenly spaced along the front)")
    args = ap.parse_args(argv)
    suites = list(dict.fromkeys(args.suites))
    with usage_errors(ap):
        rows = read_csv(args.csv) if args.csv.is_file() else None
        if rows is None:
            raise ValueError(f"--csv {args.csv} does not exist")
        pareto = read_json(args.pareto, what="Pareto file")
        if not isinstance(pareto, dict) or not isinstance(pareto.get("trials"), list) or not pareto["trials"]:
            raise ValueError(f"--pareto {args.pareto} must be a pareto.json with a non-empty 'trials' list")
        check_writable_dir(args.out.parent, name="--out's folder")
        if args.front_csv is not None:
            check_writable_dir(args.front_csv.parent, name="--front-csv's folder")
    front = front_rows(pareto, suites=suites, n_seeds=args.seeds, duration=args.duration, points=args.points)
    with write_errors(ap):
        path = plot_plane(rows, front, args.out, suites=suites)
        front_csv = args.front_csv or args.out.with_suffix(".front.csv")
        atomic_write_text(front_csv, csv_text(front))
        prov_path = args.out.with_suffix(".provenance.json")
        atomic_write_json(prov_path, {**provenance(["python -m baselines.benchmark.plane", *(argv or sys.argv[1:])]),
                                      "csv": str(args.csv), "csv_sha256": file_sha256(args.csv),
                                      "pareto": str(args.pareto), "pareto_sha256": file_sha256(args.pareto),
                                      "files": {p.name: file_sha256(p) for p in (path, front_csv)}})
    n = len({r["policy"] for r in front})
    print(f"wrote {path} and {front_csv} ({n} of the front's {len(pareto['trials'])} points, on {', '.join(suites)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
