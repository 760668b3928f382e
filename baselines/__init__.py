"""Scripted controllers for MecanumTrack-v0, and the reproduction of the paper's experiments.

Model-free (they know only the robot's geometry): iPD and iPDSMC on the ultra-local model with a
linear extended state observer (:mod:`baselines.controllers`, :mod:`baselines.observer`,
:mod:`baselines.allocation`). Model-based: the classical SMC on the nominal model and computed
torque on the true plant (:mod:`baselines.model_based`). :func:`make_policy` wraps any of them as a
policy with Stable-Baselines3's ``predict``.

The exports are loaded on first use, so that importing a model-free module (say
``baselines.controllers``) does not import the plant's dynamics through this package.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["CONTROLLERS", "PAPER_GAINS", "ControllerPolicy", "Geometry", "make_policy"]

_EXPORTS = {"make_policy": "policies", "ControllerPolicy": "policies", "PAPER_GAINS": "gains",
            "CONTROLLERS": "policies", "Geometry": "allocation"}


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
