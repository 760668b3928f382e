"""What every single-robot environment shares, whatever integrates its plant.

A single environment is a :class:`~mecanum_env.batch.RobotBatch` of one robot: the batch draws the
episode (scenario, reference, noise stream), keeps the state and writes the observation, reward and
``info``. :class:`SingleRobotEnv` holds that batch and everything around it that does not depend on
the physics: the argument checks, the spaces, the reset's order (every check before the generator is
re-seeded or anything changes), the action check, the step's result, the trail and the rendered
frame, and the views of the current episode. :class:`~mecanum_env.env.MecanumTrackEnv` (eq. 13) and
:class:`~mecanum_env.mujoco.env.MecanumTrackMuJoCoEnv` (MuJoCo) add only their plant.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .batch import RobotBatch, episode_config
from .observation import OBS_DIM
from .params import RobotParams
from .scenarios import ScenarioConfig
from .validation import check_seed, real_array, show

__all__ = ["RENDER_MODES", "SingleRobotEnv", "time_limited"]

#: The render modes of the single environments.
RENDER_MODES = ("rgb_array",)
_IDX0 = np.zeros(1, dtype=np.int64)
_F32, _F64 = np.dtype(np.float32), np.dtype(np.float64)  # native byte order: compared by identity


class SingleRobotEnv(gym.Env):
    """Base of the single-robot environments: one robot of a :class:`RobotBatch` (see module doc).

    Subclasses call :meth:`_setup` in their constructor; in ``reset`` :meth:`_episode` (checks),
    their own plant preparation between :meth:`_begin`'s ``reset_rows`` and its result (the
    ``on_reset`` hook), and in ``step`` :meth:`_action` and, after integrating, :meth:`_outcome`.
    """

    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES), "render_fps": 1000.0}
    _b: RobotBatch

    def _setup(self, *, preset: str | ScenarioConfig, overrides: Mapping[str, Any], dt: float, substeps: int,
               max_torque: float, reward_weights: Mapping[str, float] | None, max_position_error: float,
               max_heading_error: float, render_mode: str | None) -> None:
        """Everything but the plant, from checked timing (``dt``, ``substeps``) and torque bound.

        Raises:
            ValueError: ``render_mode`` is not None or one of :data:`RENDER_MODES`, or an override is
                not a valid scenario option (before anything is set).
        """
        if render_mode is not None and not (isinstance(render_mode, str) and render_mode in RENDER_MODES):
            raise ValueError(f"render_mode must be None or one of {list(RENDER_MODES)}, got {show(render_mode)}")
        self._preset = preset
        self._overrides = dict(overrides)
        self.config, _ = episode_config(preset, self._overrides, None)  # validates the overrides now
        self._base_config = self.config  # the episode without reset options (checked once, here)
        self.dt = float(dt)
        self.substeps = substeps
        self.max_torque = float(max_torque)
        self.render_mode = render_mode
        # one frame per control period: RecordVideo's clips play in real time at any dt
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / self.dt}
        self.action_space = spaces.Box(-self.max_torque, self.max_torque, shape=(4,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float32)
        self._b = RobotBatch(1, dt=self.dt, substeps=substeps, action_bound=self.max_torque,
                             reward_weights=reward_weights, max_position_error=max_position_error,
                             max_heading_error=max_heading_error)
        self.reward_weights = dict(self._b.reward_weights)
        self._needs_reset = True
        self._trail: list[tuple[float, float]] = []

    # -- the steps of reset and step ---------------------------------------------------------------
    def _episode(self, seed: Any, options: Mapping[str, Any] | None) -> tuple[int | None, ScenarioConfig, Any]:
        """The checked seed and the episode's (config, initial state) from ``reset``'s options."""
        seed = check_seed("seed", seed)  # a Python int: Gymnasium refuses numpy integers
        if options is None or (isinstance(options, Mapping) and not options):
            return seed, self._base_config, None
        cfg, init = episode_config(self._preset, self._overrides, options)
        return seed, cfg, init

    def _begin(self, seed: int | None, cfg: ScenarioConfig, init: Any) -> tuple[np.ndarray, dict[str, Any]]:
        """Re-seed, draw the episode into the batch, let the plant follow (:meth:`_on_reset`) and
        return ``reset``'s result."""
        super().reset(seed=seed)
        b = self._b
        b.reset_rows(_IDX0, cfg, [self.np_random], init)
        self.config = cfg
        self._on_reset()
        self._trail = [(float(b.state[0, 0]), float(b.state[0, 1]))]
        info = {"t": 0.0, "state": b.state[0].copy(), "reference": b.ref_names[0], "params": self.true_params}
        self._needs_reset = False  # last: a reset that raised leaves the env needing one
        return b.obs[0].copy(), info

    def _on_reset(self) -> None:
        """The plant's own preparation of the episode the batch has just drawn (none by default)."""

    def _action(self, action: np.ndarray) -> np.ndarray:
        """The action, after the checks a step makes before it changes anything: a float32 or float64
        ndarray of shape (4,) as given (the step reads it before it returns, and keeps nothing of it),
        anything else as a new float64 (4,)."""
        if self._needs_reset:
            raise gym.error.ResetNeeded("call reset() before step()")
        # the common case without the conversions below: a step runs this every control period
        if type(action) is np.ndarray and action.shape == (4,) and (action.dtype is _F64 or action.dtype is _F32):
            return action
        a = real_array("action", action, "4 real wheel torques [N·m]")  # no silent conversion
        a = np.asarray(a, dtype=np.float64)
        if a.shape != (4,):
            raise ValueError(f"action must have shape (4,) (wheel torques [N·m]), got {a.shape}")
        return a

    def _outcome(self) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """``step``'s result once the batch holds the new state and scores (:meth:`RobotBatch.single_outcome`)."""
        b = self._b
        out = b.single_outcome()
        self._needs_reset = out[2] or out[3]
        if self.render_mode is not None:
            self._trail.append((float(b.state[0, 0]), float(b.state[0, 1])))
        return out

    # -- rendering and views -----------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        """A 400×400 RGB top-down frame (``render_mode="rgb_array"``; None otherwise)."""
        if self.render_mode != "rgb_array":
            return None
        from .render import render_frame

        b = self._b
        return render_frame(b.state[0], b.ref[0], float(b.t[0]), self._trail, self.true_params)

    @property
    def true_params(self) -> RobotParams:
        """The true physical parameters of the current episode."""
        return RobotParams.from_array(self._b.plant[0])

    @property
    def state(self) -> np.ndarray:
        """The true planar state (x, y, φ, ẋ, ẏ, φ̇) [m, m, rad, m/s, m/s, rad/s], a copy."""
        return self._b.state[0].copy()

    @property
    def reference_row(self) -> np.ndarray:
        """The packed reference of the current episode (see :mod:`mecanum_env.references`)."""
        return self._b.ref[0].copy()


def time_limited(cls: type[gym.Env]) -> Callable[..., gym.Env]:
    """A registration entry point: ``cls(**kwargs)`` inside a ``TimeLimit`` of its own ``max_episode_steps``.

    ``gym.make`` applies a registered ``max_episode_steps`` whatever ``duration`` or ``dt`` it is given;
    the ids are registered without one and this entry point sets the env's own, so that the TimeLimit,
    ``env.spec.max_episode_steps`` (TimeAwareObservation reads it) and the env's own end agree for
    every episode length. ``gym.make(..., max_episode_steps=n)`` still adds Gymnasium's TimeLimit at n.
    """

    def make(**kwargs: Any) -> gym.Env:
        env = cls(**kwargs)
        return gym.wrappers.TimeLimit(env, env.max_episode_steps)

    make.metadata = cls.metadata  # type: ignore[attr-defined]  (gym.make reads the render modes there)
    make.__name__ = make.__qualname__ = f"make_{cls.__name__}"
    make.__doc__ = f"``{cls.__name__}(**kwargs)`` in a TimeLimit of its own episode length."
    return make
