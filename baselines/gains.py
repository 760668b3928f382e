"""Gains: the paper's, and the tuned gains that ship with the package.

The paper's gains as the controller registry holds them (:data:`PAPER_GAINS`), and the one home of the shipped tuned-gains file :data:`SHIPPED_TUNED_GAINS`
(package data, so an installed wheel benchmarks the same tuned rows as the repository). The file is
what ``mecanum-tune`` writes (docs/tuning.md): ``{"schema": ..., "controllers": {name: {"gains":
{...}, ...provenance}}}``; :func:`load_tuned_gains` reads and validates it.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path

from .controller_registry import PAPER_GAINS_VIEW, controller_names
from .io import read_json

__all__ = ["PAPER_GAINS", "SHIPPED_TUNED_GAINS", "load_tuned_gains", "tuned_budgets", "tuned_controllers"]

#: ``{controller: gains}``: the paper's gains (Table 3) and, where it gives none, the documented choices
#: (docs/controllers.md), as each controller's :class:`~baselines.controller_registry.ControllerSpec`
#: registers them (a live view: a controller registered later shows).
PAPER_GAINS: Mapping[str, Mapping[str, float]] = PAPER_GAINS_VIEW

#: The tuned gains shipped with the package (written by the documented ``mecanum-tune`` run).
SHIPPED_TUNED_GAINS = Path(__file__).resolve().parent / "data" / "tuned_gains.json"


def tuned_controllers() -> tuple[str, ...]:
    """The controllers a tuned-gains file may hold: those registered with a tuned benchmark row."""
    return controller_names(lambda spec: spec.tuned_row is not None)


def load_tuned_gains(path: str | os.PathLike[str] | None = None) -> dict[str, dict[str, float]]:
    """The gains per controller of a tuned-gains file (default: the shipped one).

    Args:
        path: A file written by ``mecanum-tune``; None for :data:`SHIPPED_TUNED_GAINS`.

    Returns:
        ``{controller: {gain: value}}`` for the controllers the file holds (a subset of
        :func:`tuned_controllers`), each with exactly the gain names of :data:`PAPER_GAINS`.

    Raises:
        ValueError: One line naming the file if it is missing, not JSON, not of the expected
            structure, or holds an unknown controller, a missing or unknown gain or a non-finite value
            (:func:`baselines.policies.load_checked_gains` checks the controllers' ranges as well).
    """
    path = SHIPPED_TUNED_GAINS if path is None else Path(path)
    data = read_json(path, what="tuned-gains file")
    controllers = data.get("controllers") if isinstance(data, dict) else None
    if not isinstance(controllers, dict):
        raise ValueError(f"tuned-gains file {path} must be a JSON object with a 'controllers' object")
    out: dict[str, dict[str, float]] = {}
    for name, entry in controllers.items():
        if name not in tuned_controllers():
            raise ValueError(f"tuned-gains file {path}: unknown controller {name!r}; valid: {list(tuned_controllers())}")
        gains = entry.get("gains") if isinstance(entry, dict) else None
        if not isinstance(gains, dict):
            raise ValueError(f"tuned-gains file {path}: controllers.{name} must hold a 'gains' object")
        expected = set(PAPER_GAINS[name])
        if set(gains) != expected:
            raise ValueError(f"tuned-gains file {path}: controllers.{name}.gains must have exactly "
                             f"{sorted(expected)}, got {sorted(gains)}")
        for key, value in gains.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"tuned-gains file {path}: controllers.{name}.gains.{key} must be a finite "
                                 f"number, got {value!r}")
        out[name] = {k: float(v) for k, v in gains.items()}
    return out


def tuned_budgets(path: str | os.PathLike[str] | None = None) -> dict[str, dict[str, object]]:
    """What each controller's tuned gains cost to obtain, from the study records of a tuned-gains file.

    Returns:
        ``{controller: {"method", "evaluations", "robot_s", "wall_s"}}``: the trials × training episodes
        and the held-out re-evaluation (top trials and the reference), the simulated robot-seconds of
        both (every trial counted whole: pruned ones included) and the study's wall time [s] (None
        where the file does not record it). Controllers whose entry lacks the records are left out.
    """
    path = SHIPPED_TUNED_GAINS if path is None else Path(path)
    data = read_json(path, what="tuned-gains file")
    out: dict[str, dict[str, object]] = {}
    for name, entry in (data.get("controllers", {}) if isinstance(data, dict) else {}).items():
        try:
            study, ev = entry["study"], entry["evaluation"]
            n, tr, ho = int(study["n_trials"]), ev["train"], ev["holdout"]
            top = len(entry.get("candidates", [])) + 1
            robot_s = n * tr["episodes"] * tr["duration"] + top * ho["episodes"] * ho["duration"]
        except (KeyError, TypeError, ValueError):
            continue
        out[name] = {"method": f"mecanum-tune ({study.get('sampler', 'TPE')})",
                     "evaluations": (f"{n} trials × {tr['episodes']} episodes × {tr['duration']:g} s + "
                                     f"{top} × {ho['episodes']} held-out"),
                     "robot_s": float(robot_s), "wall_s": study.get("wall_s")}
    return out
