"""The controllers as scripted policies with Stable-Baselines3's ``predict`` signature.

``make_policy("ipdsmc", **gains)`` builds a :class:`ControllerPolicy` around one of the controllers,
with the paper's gains (:data:`PAPER_GAINS`) for everything not given. The policy drives a single
environment (obs (19,) → action (4,)) or a batch ((N, 19) → (N, 4)), so
``stable_baselines3.common.evaluation.evaluate_policy``, :func:`baselines.rollout.rollout` and any
Gymnasium loop can run it.
"""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from mecanum_env.env import MAX_ACTION_BOUND
from mecanum_env.observation import OBS_DIM
from mecanum_env.validation import check_number, real_array, show

from .allocation import Geometry
from .controller_registry import controller_names, controller_spec
from .controllers import Controller
from .gains import PAPER_GAINS, load_tuned_gains
from .observer import METHODS

__all__ = ["MAX_OBSERVATION", "PAPER_GAINS", "ControllerPolicy", "check_episode_start", "check_observation",
           "load_checked_gains", "make_policy"]



def __getattr__(name: str) -> Any:
    # CONTROLLERS is read from the registry on each access, so a controller registered later shows
    if name == "CONTROLLERS":
        return controller_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
        # everything is checked before any state changes: a rejected call resets no row and fixes no
        # batch size
        batch, single = check_observation(observation)
        ctrl = self.controller
        n = batch.shape[0]
        if ctrl.batch_size is not None and n != ctrl.batch_size:
            raise ValueError(f"observation must hold {ctrl.batch_size} rows (the batch size of the first call; "
                             f"reset() to change it), got {n}")
        mask = None if episode_start is None else check_episode_start(episode_start, n)
        if ctrl.batch_size is None:
            ctrl.reset(batch_size=n)
        if mask is not None and mask.any():
            ctrl.reset(rows=mask)
        tau = ctrl(batch)
        act = tau.astype(np.float32)
        return (act[0] if single else act), None

    def __repr__(self) -> str:
        return f"ControllerPolicy({self.controller!r})"


#: Largest |observation| a controller accepts: the env's float32 observation range. The control laws
#: stay finite far beyond it (measured: random observations to 1e100), but not to 1e308 (NaN torques).
MAX_OBSERVATION = float(np.finfo(np.float32).max)


def check_observation(observation: Any) -> tuple[np.ndarray, bool]:
    """Raw observations (19,) or (N, 19) as an (N, 19) batch and whether one was given, or a one-line error.

    Real numbers only (no bool, complex, string or object arrays), finite, |value| <= :data:`MAX_OBSERVATION`.
    """
    obs = real_array("observation", observation, "real numbers")
    if obs.ndim not in (1, 2) or obs.shape[-1] != OBS_DIM or (obs.ndim == 2 and obs.shape[0] == 0):
        raise ValueError(f"observation must have shape ({OBS_DIM},) or (N, {OBS_DIM}) with N >= 1, got {obs.shape}")
    if not np.all(np.isfinite(obs)) or np.any(np.abs(obs) > MAX_OBSERVATION):
        raise ValueError(f"observation must be finite with |value| <= {MAX_OBSERVATION:.4g} (the env's float32 "
                         "range)")
    return (obs[None] if obs.ndim == 1 else obs), obs.ndim == 1


def check_episode_start(episode_start: Any, n: int) -> np.ndarray:
    """Booleans (or 0/1), one per observation row."""
    arr = np.asarray(episode_start)
    if arr.dtype.kind not in "biu" or not np.all((arr == 0) | (arr == 1)) or arr.size != n or arr.ndim > 1:
        raise ValueError(f"episode_start must be {n} booleans (one per observation), got {show(episode_start)}")
    return arr.reshape(-1).astype(bool)


#: Largest |gain| make_policy accepts: far beyond any tuned value (the search spaces end at 1e3), and
#: small enough that no product in the control laws or the LESO (ω0³) can overflow.
MAX_GAIN = 1e6


def _check_gain_magnitude(key: str, value: Any) -> None:
    """Reject booleans, complex and gains beyond :data:`MAX_GAIN`; the controller checks the rest (form, range)."""
    msg = (f"{key} must be a real number, 3 values or an (N, 3) array, each |value| <= {MAX_GAIN:g}, "
           f"got {show(value)}")
    try:
        arr = np.asarray(value)
        vals = None if arr.dtype.kind in "bc" else np.asarray(arr, dtype=np.float64)
    except OverflowError:
        raise ValueError(msg) from None
    except (TypeError, ValueError):
        return  # not numbers: the controller's check names the expected form
    if vals is None or arr.dtype.kind not in "fiu" or np.any(np.abs(vals) > MAX_GAIN):  # "9", b"9": not numbers
        raise ValueError(msg)


def make_policy(name: str, *, dt: float = 1e-3, max_torque: float = 20.0, geometry: Geometry | None = None,
                **gains: Any) -> ControllerPolicy:
    """A scripted policy for one of :data:`CONTROLLERS`, with :data:`PAPER_GAINS` as defaults.

    Args:
        name: A registered controller (:mod:`baselines.controller_registry`): ``"ipd"``, ``"smc"``,
            ``"ipdsmc"``, ``"computed_torque"``, ``"ipdsmc_boost"`` and any registered since.
        dt: The controller's sample time [s]; must equal the environment's ``dt``.
        max_torque: Output limit per wheel [N·m].
        geometry: The allocation's geometry (model-free controllers only; default Table 3).
        **gains: ipd: ``kp, kd, omega0, alpha`` (+ ``observer="exact"|"euler"``); ipdsmc:
            ``lam, k1, k2, gamma, beta, omega0, alpha`` (+ ``observer``); smc: ``lam, k,
            boundary_layer`` (+ ``model``, the nominal RobotParams); computed_torque: ``kp, kd``
            (+ ``model``: the true plant, one RobotParams, a sequence or (N, N_PARAMS) rows);
            ipdsmc_boost: iPDSMC's plus ``boost_x, boost_y, boost_yaw, boost_gate`` (+ ``observer``,
            ``boost_hz``; :class:`baselines.boost.BoostedIPDSMC`).
            Each gain is a number, 3 values (x, y, φ) or an (N, 3) array (one row per robot).

    Raises:
        ValueError: Unknown controller or keyword, or a value out of its range (the message names it).
    """
    if not isinstance(name, str) or name not in controller_names():
        raise ValueError(f"unknown controller {show(name)}; valid: {list(controller_names())}")
    spec = controller_spec(name)
    valid = tuple(spec.paper_gains) + spec.options
    unknown = sorted(set(gains) - set(valid))
    if unknown:
        raise ValueError(f"unknown parameter(s) {unknown} for {name!r}; valid: {list(valid)}")
    if geometry is not None and not spec.model_free:
        raise ValueError(f"geometry must be None for {name!r} (it uses its model; pass model= instead)")
    # the controllers check these too; here booleans (True is 1 s) and the option names are caught
    # and numpy numbers (np.int64(20)) become the floats the controllers take
    dt = check_number("dt", dt, 0.0, 1.0, low_open=True, unit="s")
    max_torque = check_number("max_torque", max_torque, 0.0, MAX_ACTION_BOUND, low_open=True, unit="N·m")
    for key in spec.paper_gains:
        if key in gains:
            _check_gain_magnitude(key, gains[key])
    if geometry is not None and not isinstance(geometry, Geometry):
        raise ValueError(f"geometry must be a baselines.allocation.Geometry or None, got {show(geometry)}")
    if "observer" in gains and (not isinstance(gains["observer"], str) or gains["observer"] not in METHODS):
        raise ValueError(f"observer must be one of {list(METHODS)}, got {show(gains['observer'])}")
    kwargs: dict[str, Any] = {**spec.paper_gains, **gains}
    if spec.model_free:
        kwargs["geometry"] = geometry
    controller = spec.controller_class(dt=dt, max_torque=max_torque, **kwargs)
    controller.per_robot_rows()  # raises if per-robot gains and models disagree
    return ControllerPolicy(controller, name=name)


def load_checked_gains(path: str | os.PathLike[str] | None = None) -> dict[str, dict[str, float]]:
    """:func:`baselines.gains.load_tuned_gains`, and every controller built with its gains once.

    So a gain out of its controller's range is refused when the file is read, before a benchmark or
    a training has created anything, with the file and the key named.

    Raises:
        ValueError: One line naming the file (and ``controllers.<name>.gains`` with the gain).
    """
    tuned = load_tuned_gains(path)
    for name, gains in tuned.items():
        try:
            make_policy(name, **gains)
        except ValueError as exc:
            shown = path if path is not None else "(shipped)"
            raise ValueError(f"tuned-gains file {shown}: controllers.{name}.gains: {exc}") from None
    return tuned
