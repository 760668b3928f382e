"""Export of a multi-objective study's Pareto front (``pareto.csv`` and ``pareto.json``)."""

from __future__ import annotations

import csv
import io
import os
from collections.abc import Sequence
from pathlib import Path

import optuna

from baselines.io import atomic_write_json, atomic_write_text, provenance

from .config import TuneError
from .gainsfile import json_clean

__all__ = ["export_pareto"]


def export_pareto(study: optuna.Study, out_dir: str | os.PathLike[str], *,
                  command: Sequence[str] | None = None) -> list[Path]:
    """Write the Pareto-optimal trials of a multi-objective study as ``pareto.csv`` and ``pareto.json``.

    One row per trial of the front, sorted by the first objective: trial number, the objectives, the
    scalar cost and the parameters (``param_*``). ``pareto.json`` also records
    :func:`baselines.io.provenance` (of ``command``, default ``sys.argv``). Both files are written
    atomically.

    Returns:
        The two paths.

    Raises:
        TuneError: ``study`` has a single objective.
    """
    if len(study.directions) < 2:
        raise TuneError(f"study {study.study_name!r} has one objective: it has no Pareto front to export")
    out_dir = Path(out_dir)
    names = study.metric_names or [f"objective_{i}" for i in range(len(study.directions))]
    rows = [{"trial": t.number, **dict(zip(names, t.values)), "cost": t.user_attrs.get("cost"),
             **{f"param_{k}": v for k, v in sorted(t.params.items())}}
            for t in sorted(study.best_trials, key=lambda t: t.values[0])]
    cols = list(rows[0]) if rows else ["trial", *names, "cost"]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    writer.writeheader()
    writer.writerows({c: "" if r.get(c) is None else repr(r[c]) if isinstance(r[c], float) else r[c] for c in cols}
                     for r in rows)
    csv_path = atomic_write_text(out_dir / "pareto.csv", buf.getvalue())
    json_path = atomic_write_json(out_dir / "pareto.json", {"study": study.study_name, "objectives": names,
                                                            "trials": json_clean(rows), **provenance(command)})
    return [csv_path, json_path]
