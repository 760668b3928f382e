"""The benchmark: every policy on the same seeded scenario suites, with metrics, paired statistics and plots.

Modules, one concern each:

- :mod:`~baselines.benchmark.policies`: the rows (scripted controllers, tuned gains, registered models);
- :mod:`~baselines.benchmark.evaluate`: one policy on a list of scenarios, one batch of the vector env;
- :mod:`~baselines.benchmark.run`: the driver (worker processes, resume, outputs);
- :mod:`~baselines.benchmark.resume`: resume state (JSON and npz, keyed by code and model hashes), the lock;
- :mod:`~baselines.benchmark.report`: the CSV and the Markdown tables;
- :mod:`~baselines.benchmark.sweeps`: the robustness sweeps;
- :mod:`~baselines.benchmark.readme`: the README's results table, generated from the CSV;
- :mod:`~baselines.benchmark.cli`: ``mecanum-bench``.

Every policy sees the same realisation of each episode (common random numbers), so the differences
against iPDSMC are paired.
"""

from __future__ import annotations

from ..registry import PolicyEntry
from .evaluate import LATE_WINDOW, evaluate_policy_on, lumped_truth
from .policies import (
    REFERENCE_CT_GAINS,
    REFERENCE_POLICY,
    controller_entry,
    default_policies,
    select_policies,
)
from .report import make_table, read_csv, write_csv
from .run import run_benchmark
from .sweeps import run_sweeps, sweep_factors

__all__ = [
    "LATE_WINDOW",
    "REFERENCE_CT_GAINS",
    "REFERENCE_POLICY",
    "PolicyEntry",
    "controller_entry",
    "default_policies",
    "evaluate_policy_on",
    "lumped_truth",
    "main",
    "make_table",
    "read_csv",
    "run_benchmark",
    "run_sweeps",
    "select_policies",
    "sweep_factors",
    "write_csv",
]


def main(argv: list[str] | None = None) -> int:
    """``mecanum-bench`` (see :mod:`baselines.benchmark.cli`)."""
    from .cli import main as _main

    return _main(argv)
