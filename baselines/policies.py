"""The controllers as scripted policies with Stable-Baselines3's ``predict`` signature.

``make_policy("ipdsmc", **gains)`` builds a :class:`ControllerPolicy` around one of the controllers,
with the paper's gains (:data:`PAPER_GAINS`) for everything not given. The policy drives a single
environment (obs (19,) → action (4,)) or a batch ((N, 19) → (N, 4)), so
``stable_baselines3.common.evaluation.evaluate_policy``, :func:`baselines.rollout.rollout` and any
Gymnasium loop can run it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .allocation import Geometry
from .controllers import IPD, IPDSMC, Controller
from .gains import PAPER_GAINS
from .model_based import ClassicalSMC, ComputedTorque

__all__ = ["CONTROLLERS", "PAPER_GAINS", "ControllerPolicy", "make_policy"]

CONTROLLERS: tuple[str, ...] = ("ipd", "smc", "ipdsmc", "computed_torque")

#: Keyword options other than gains that each controller takes.
_OPTIONS: dict[str, tuple[str, ...]] = {"ipd": ("observer",), "ipdsmc": ("observer",), "smc": ("model",),
                                        "computed_torque": ("model",)}
_CLASSES: dict[str, type[Controller]] = {"ipd": IPD, "smc": ClassicalSMC, "ipdsmc": IPDSMC,
                                         "computed_torque": ComputedTorque}


class ControllerPolicy:
    """A controller behind SB3's ``predict``.

    Args:
        controller: The stateful controller (:attr:`controller`).
        name: Its name in :data:`CONTROLLERS` (for reports).

    The batch size is fixed by the first call (or :meth:`reset`); ``episode_start`` (N,) resets the
    rows flagged (their observer and memory) before computing their action.
    """

    def __init__(self, controller: Controller, *, name: str | None = None) -> None:
        if not isinstance(controller, Controller):
            raise ValueError(  # noqa: TRY004
                f"controller must be a baselines Controller, got {type(controller).__name__}")
        self.controller = controller
        self.name = name or controller.name

    @property
    def dt(self) -> float:
        """The controller's sample time [s]."""
        return self.controller.dt

    def reset(self, batch_size: int | None = None) -> None:
        """Reset the controller (see :meth:`baselines.controllers.Controller.reset`)."""
        self.controller.reset(batch_size)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """Wheel torques for observation(s).

        Args:
            observation: (19,) or (N, 19).
            state: Ignored (the controller keeps its own state); SB3 passes it.
            episode_start: Booleans (N,) (or one for a single observation): rows whose episode has just
                started are reset first.
            deterministic: Ignored: the controllers are deterministic.

        Returns:
            (actions float32 of shape (4,) or (N, 4) [N·m], None).
        """
        obs = np.asarray(observation)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        ctrl = self.controller
        if batch.ndim == 2 and ctrl.batch_size is None:
            ctrl.reset(batch_size=batch.shape[0])
        if episode_start is not None and ctrl.batch_size is not None:
            mask = np.asarray(episode_start, dtype=bool).reshape(-1)
            if mask.shape != (batch.shape[0],):
                raise ValueError(f"episode_start must have one flag per observation ({batch.shape[0]}), "
                                 f"got shape {np.shape(episode_start)}")
            if mask.shape == (ctrl.batch_size,) and mask.any():
                ctrl.reset(rows=mask)
        tau = ctrl(batch)
        act = tau.astype(np.float32)
        return (act[0] if single else act), None

    def __repr__(self) -> str:
        return f"ControllerPolicy({self.controller!r})"


def make_policy(name: str, *, dt: float = 1e-3, max_torque: float = 20.0, geometry: Geometry | None = None,
                **gains: Any) -> ControllerPolicy:
    """A scripted policy for one of :data:`CONTROLLERS`, with :data:`PAPER_GAINS` as defaults.

    Args:
        name: ``"ipd"``, ``"smc"``, ``"ipdsmc"`` or ``"computed_torque"``.
        dt: The controller's sample time [s]; must equal the environment's ``dt``.
        max_torque: Output limit per wheel [N·m].
        geometry: The allocation's geometry (model-free controllers only; default Table 3).
        **gains: ipd: ``kp, kd, omega0, alpha`` (+ ``observer="exact"|"euler"``); ipdsmc:
            ``lam, k1, k2, gamma, beta, omega0, alpha`` (+ ``observer``); smc: ``lam, k,
            boundary_layer`` (+ ``model``, the nominal RobotParams); computed_torque: ``kp, kd``
            (+ ``model``: the true plant, one RobotParams, a sequence or (N, N_PARAMS) rows).
            Each gain is a number, 3 values (x, y, φ) or an (N, 3) array (one row per robot).

    Raises:
        ValueError: Unknown controller or keyword, or a value out of its range (the message names it).
    """
    if name not in _CLASSES:
        raise ValueError(f"unknown controller {name!r}; valid: {list(CONTROLLERS)}")
    valid = tuple(PAPER_GAINS[name]) + _OPTIONS[name]
    unknown = sorted(set(gains) - set(valid))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown} for {name!r}; valid: {list(valid)}")
    if geometry is not None and name in ("smc", "computed_torque"):
        raise ValueError(f"{name!r} uses its model, not a geometry; pass model= instead")
    kwargs: dict[str, Any] = {**PAPER_GAINS[name], **gains}
    if name in ("ipd", "ipdsmc"):
        kwargs["geometry"] = geometry
    controller = _CLASSES[name](dt=dt, max_torque=max_torque, **kwargs)
    controller.per_robot_rows()  # raises if per-robot gains and models disagree
    return ControllerPolicy(controller, name=name)

