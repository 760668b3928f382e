"""Reproduce the paper's experiments (Figs. 3-8), its four claims, and an ω0 sweep.

``mecanum-paper`` (or ``python -m baselines.paper``) runs, on MecanumTrack-v0 at dt = 1 ms, the
paper's scenarios 1-3, an ω0 sweep and sensitivity runs, and writes the figures, ``claims.md``
and ``metrics.json``. Each claim is decided by fixed criteria (:data:`CRITERIA`) from late-time
RMSE, i.e. after the start-up transient.

Modules: :mod:`~baselines.paper.experiments` (the runs), :mod:`~baselines.paper.claims` (the
verdicts), :mod:`~baselines.paper.report` (JSON and Markdown), :mod:`~baselines.paper.figures`,
:mod:`~baselines.paper.cli`.
"""

from __future__ import annotations

from .claims import CRITERIA, evaluate_claims
from .experiments import DEFAULT_OMEGA0, reproduce, run_metrics, sweep_slopes
from .report import claims_markdown, metrics_document, write_results
from .results import PaperResults, RunResult

__all__ = ["CRITERIA", "DEFAULT_OMEGA0", "PaperResults", "RunResult", "claims_markdown", "evaluate_claims",
           "main", "metrics_document", "reproduce", "run_metrics", "sweep_slopes", "write_results"]


def main(argv: list[str] | None = None) -> int:
    """``mecanum-paper`` (see :mod:`baselines.paper.cli`)."""
    from .cli import main as _main

    return _main(argv)
