"""What the paper reproduction measured: one run, and all of them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["PaperResults", "RunResult"]


@dataclass
class RunResult:
    """One controller on one scenario, with its metrics.

    Attributes:
        key: Identifier, e.g. ``"s2/circle/ipdsmc/w50"``.
        preset: Scenario preset. reference: Reference name. controller: Controller name.
        gains: Gains that differ from :data:`baselines.PAPER_GAINS`.
        env: Other environment keywords (dt, params, ...), as text.
        metrics: ``rmse``, ``late_rmse``, ``max_abs`` (each 3 values: x [m], y [m], φ [rad]),
            ``chattering`` [N·m/s], ``diverged``, ``max_abs_s`` (sliding variable, if any).
    """

    key: str
    preset: str
    reference: str
    controller: str
    gains: dict[str, Any]
    env: dict[str, Any]
    metrics: dict[str, Any]
    trace: dict[str, np.ndarray] = field(default_factory=dict, repr=False)


@dataclass
class PaperResults:
    """Everything the reproduction measured."""

    duration: float
    late_from: float
    runs: dict[str, RunResult]
    claims: list[dict[str, Any]]
    sweep: dict[str, Any]
    sensitivity: dict[str, list[dict[str, Any]]]
    disturbance_bound: list[float]
    alpha_implied: list[float]
    wall_s: float = 0.0
