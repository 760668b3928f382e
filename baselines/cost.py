"""The one objective: the per-episode cost J that the tuner minimises and the benchmark reports.

    J = rmse_pos / 1 cm + rmse_φ / 1° + w_chat · chattering / (1000 N·m/s)

1 cm of position RMS = 1° of heading RMS = 1000 N·m/s of chattering index (w_chat = 1 by default):
docs/tuning.md gives the reasons for the scales. ``mecanum-tune`` adds a failure penalty and a robust
mean over episodes on top (:mod:`tuning.objective`); the benchmark reports J of every episode with
these default weights beside the RMSE, so tuned, learned and fixed rows are compared on the scale the
tuned rows were selected on.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["CHATTER_SCALE", "CHATTER_WEIGHT", "HEADING_SCALE", "POSITION_SCALE", "cost_parts", "episode_cost",
           "legend", "row_cost_parts", "row_costs"]

#: Position RMS worth one cost unit [m].
POSITION_SCALE = 0.01
#: Heading RMS worth one cost unit [rad] (1°).
HEADING_SCALE = math.radians(1.0)
#: Chattering index worth one cost unit (times the weight) [N·m/s].
CHATTER_SCALE = 1000.0
#: The default chattering weight w_chat.
CHATTER_WEIGHT = 1.0


def cost_parts(rmse_pos: ArrayLike, rmse_phi: ArrayLike, chattering: ArrayLike, *,
               position_scale: float = POSITION_SCALE, heading_scale: float = HEADING_SCALE,
               chatter_scale: float = CHATTER_SCALE,
               chatter_weight: float = CHATTER_WEIGHT) -> tuple[np.ndarray, np.ndarray]:
    """(tracking part, chattering part) of J per episode, each shaped like the inputs.

    Args:
        rmse_pos: Position RMSE [m]. rmse_phi: Heading RMSE [rad]. chattering: Chattering index [N·m/s].
        position_scale, heading_scale, chatter_scale, chatter_weight: The weights (module docstring).
    """
    track = np.asarray(rmse_pos, dtype=np.float64) / position_scale + np.asarray(rmse_phi, dtype=np.float64) / heading_scale
    chat = chatter_weight * np.asarray(chattering, dtype=np.float64) / chatter_scale
    return track, chat


def episode_cost(rmse_pos: ArrayLike, rmse_phi: ArrayLike, chattering: ArrayLike, **weights: float) -> np.ndarray:
    """J per episode (module docstring); keyword weights as for :func:`cost_parts`."""
    track, chat = cost_parts(rmse_pos, rmse_phi, chattering, **weights)
    return track + chat


def row_cost_parts(rows: Sequence[Mapping[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """(tracking part, chattering part) of J, default weights, of benchmark rows (R,) each.

    Each row is a mapping with ``rmse_pos`` [m], ``rmse_phi`` [rad] and ``chattering`` [N·m/s] (a
    benchmark CSV row, :func:`baselines.benchmark.read_csv`)."""
    def col(key: str) -> np.ndarray:
        return np.array([float(r[key]) for r in rows], dtype=np.float64)

    return cost_parts(col("rmse_pos"), col("rmse_phi"), col("chattering"))


def row_costs(rows: Sequence[Mapping[str, Any]]) -> np.ndarray:
    """J of each benchmark row (R,), default weights (:func:`row_cost_parts`)."""
    track, chat = row_cost_parts(rows)
    return track + chat


def legend() -> str:
    """J's definition with its default weights, for table legends."""
    return (f"J = RMSE pos/{POSITION_SCALE * 100:g} cm + RMSE φ/1° + {CHATTER_WEIGHT:g}·chattering/"
            f"{CHATTER_SCALE:g} N·m/s (the tuner's per-episode cost, without its failure penalty)")
