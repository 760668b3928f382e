"""MecanumTrack-v0: trajectory tracking with a four-Mecanum-wheel robot."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .batch import DEFAULT_REWARD_WEIGHTS
from .scenarios import ScenarioConfig
from .single import RENDER_MODES, SingleRobotEnv, time_limited
from .validation import check_int, check_mapping, check_number

__all__ = ["MecanumTrackEnv", "make_env", "default_substeps", "episode_steps", "DEFAULT_DT"]

#: The default control period [s] (the paper's 1 kHz loop).
DEFAULT_DT = 1e-3

#: Largest RK4 step the default substep count allows [s] (the friction regularisation's stiffness
#: needs h·λ < 2.78; λ ≈ 500 1/s for the nominal robot, see docs/model.md).
MAX_RK4_STEP = 1e-3


def default_substeps(dt: float) -> int:
    """Fewest RK4 substeps that keep the step at or below :data:`MAX_RK4_STEP`."""
    return max(1, math.ceil(dt / MAX_RK4_STEP - 1e-9))


#: Shortest control period [s] the environments accept.
MIN_DT = 1e-6


def episode_steps(duration: float, dt: float) -> int:
    """Control steps of an episode of ``duration`` s at period ``dt`` s: ``max(1, round(duration/dt))``.

    The environment truncates after this many steps; ``MecanumTrack-v0`` is registered with the value
    of the default duration and ``dt`` as its ``max_episode_steps``.
    """
    return max(1, round(duration / dt))


def _check_timing(dt: float, substeps: int | None) -> int:
    # a 1 MHz control rate at most: an episode's step count (duration ≤ 1e6 s) then stays below 2^40,
    # far from any integer overflow (dt = 1e-300 overflowed, dt = 1e-13 failed at a long reset)
    dt = check_number("dt", dt, MIN_DT, 0.1, unit="s (the control period)")
    if substeps is None:
        return default_substeps(dt)
    return check_int("substeps", substeps, 1, 1000)


#: Largest action bound ``max_torque`` [N·m] and reward weight the environments accept.
MAX_ACTION_BOUND, MAX_REWARD_WEIGHT = 1e4, 1e6


def check_env_arguments(*, dt: Any, substeps: Any, max_torque: Any, reward_weights: Any,
                        max_position_error: Any, max_heading_error: Any) -> int:
    """Check the constructor arguments shared by the single and the vector environment.

    Returns:
        The number of RK4 substeps (the default for ``dt`` when ``substeps`` is None).

    Raises:
        ValueError: One line naming the first bad argument and its valid range.
    """
    substeps = _check_timing(dt, substeps)
    check_number("max_torque", max_torque, 0.0, MAX_ACTION_BOUND, low_open=True, unit="N·m")
    weights = check_mapping("reward_weights", reward_weights, f"a dict with keys {list(DEFAULT_REWARD_WEIGHTS)}")
    for key, val in weights.items():
        if key not in DEFAULT_REWARD_WEIGHTS:
            raise ValueError(f"unknown reward weight {key!r}; valid: {list(DEFAULT_REWARD_WEIGHTS)}")
        check_number(f"reward weight {key!r}", val, 0.0, MAX_REWARD_WEIGHT)
    check_number("max_position_error", max_position_error, 0.0, math.inf, low_open=True, unit="m", allow_inf=True)
    check_number("max_heading_error", max_heading_error, 0.0, math.inf, low_open=True, unit="rad", allow_inf=True)
    return substeps


class MecanumTrackEnv(SingleRobotEnv):
    """Trajectory tracking with a four-Mecanum-wheel mobile robot.

    ## Description
    The robot of Bui et al. (model-free iPDSMC paper): a 40 kg rigid body on four Mecanum wheels
    (Table 3), moving on a plane. Its dynamics are the paper's eq. (13), re-derived from the kinetic
    energy (docs/model.md): viscous and Coulomb wheel friction, wheel spin inertia, and a wheel-torque
    disturbance τ_d. The task is to follow a reference pose trajectory q_ref(t) = (x, y, φ)
    (the paper's step and circle, a figure-eight, a lemniscate or a random smooth path).
    Domain randomisation, disturbances, sensor noise and the actuator limit come from a
    :class:`~mecanum_env.scenarios.ScenarioConfig`, chosen by ``preset`` and overridable per episode.

    ## Action Space
    ``Box(-max_torque, max_torque, (4,), float32)``: the motor torques of wheels 1-4 [N·m]
    (wheel 1 rear-right, 2 rear-left, 3 front-left, 4 front-right; eq. 1). Commands beyond the
    actuator limit of the episode (and beyond ``max_torque``) are clipped; the applied torque is in ``info``.
    A non-finite action raises ``ValueError`` and leaves the state untouched.

    ## Observation Space
    ``Box(-inf, inf, (19,), float32)``; unpack it by name with :func:`mecanum_env.unpack`.

    | Index | Observation                                  | Unit         |
    |-------|----------------------------------------------|--------------|
    | 0-2   | measured pose x, y, φ (inertial frame)       | m, m, rad    |
    | 3-5   | measured velocity ẋ, ẏ, φ̇                    | m/s, rad/s   |
    | 6-8   | reference pose x_ref, y_ref, φ_ref           | m, m, rad    |
    | 9-11  | reference velocity                           | m/s, rad/s   |
    | 12-14 | reference acceleration                       | m/s², rad/s² |
    | 15-18 | wheel torques applied over the last period   | N·m          |

    Measurements carry white Gaussian noise with the scenario's standard deviations.

    ## Rewards
    ``r = r_tracking + r_effort + r_smoothness`` per control period, itemised in ``info``:

    - ``r_tracking = -(w_position·(e_x² + e_y²) + w_heading·e_φ²)`` on the *true* error
      e = q_ref − q (e_φ wrapped to [-π, π));
    - ``r_effort = -w_effort·mean((τ/max_torque)²)`` on the applied torque;
    - ``r_smoothness = -w_smoothness·mean((Δτ/max_torque)²)``, Δτ the change since the last period.

    Default weights: position 100 1/m², heading 10 1/rad², effort 0.01, smoothness 1. What they weigh:
    1 cm of position error costs 0.01 per step, 0.01 rad of heading 0.001; holding the full torque
    costs 0.01; a torque jump of ``max_torque`` on every wheel costs 1, so a chattering command is
    charged heavily. The reward is per *step*: returns scale with ``round(duration/dt)``. Typical
    30 s returns of the paper's controllers (8 seeds, ``python benchmarks/reward_scale.py``):

    | preset     | iPD    | SMC     | iPDSMC |
    |------------|--------|---------|--------|
    | ideal      | -23    | -273    | -32    |
    | disturbed  | -28    | -185    | -32    |
    | randomized | -105   | -3499   | -126   |
    | realistic  | -108   | -3534   | -132   |

    The SMC's -273 on ``ideal`` is almost all smoothness (-270.5: its sign(s) chatters), although
    its tracking term (-1.4) is the best; README.md has the per-term sums.

    ## Starting State
    At rest on the reference's start pose, plus a uniform offset of ±``position_offset`` m and
    ±``heading_offset`` rad (zero in the paper's presets); ``reset(options={"initial_state": ...})``
    sets it exactly (3 pose values, or 6 with the velocity).

    ## Episode End
    - Truncation: after ``duration`` s (``round(duration/dt)`` steps, :attr:`max_episode_steps`;
      30 s by default). ``MecanumTrack-v0`` is registered with ``max_episode_steps`` = 30 000, the
      default episode, so ``gym.make`` adds that TimeLimit (TimeAwareObservation and other
      TimeLimit-aware tools accept the env). With another ``duration`` or ``dt`` pass
      ``max_episode_steps=round(duration/dt)`` to ``gym.make`` as well, so that ``env.spec`` states
      the env's own limit (without it the env still truncates at its own limit, but ``env.spec``
      keeps 30 000, and a longer episode is cut at 30 000 steps). ``gym.make(..., max_episode_steps=n)``
      alone ends episodes after ``n`` steps. The native vector env ends episodes at ``duration``.
    - Termination (divergence): position error > ``max_position_error`` (1 m), wrapped heading
      error > ``max_heading_error`` (1.5 rad), or a state the float32 observation cannot hold
      (non-finite, or beyond ±3e38).

    ## Rendering
    ``render_mode="rgb_array"``: a 400×400 top-down frame (reference path, trail, robot, target
    point), about 3 ms each. ``metadata["render_fps"]`` is ``1/dt`` (1000 by default): one frame per
    control period, so ``RecordVideo`` clips play in real time (a 30 s episode is 30 000 frames).
    For a watchable real-time GIF or MP4 of a controller, ``mecanum-render`` keeps every
    ``1/(fps·dt)``-th frame (docs/ecosystem.md).

    ## Arguments
    ``gym.make("MecanumTrack-v0", preset="ideal", dt=1e-3, substeps=None, max_torque=20.0,
    reward_weights=None, max_position_error=1.0, max_heading_error=1.5, render_mode=None, **overrides)``

    - ``preset``: ``"ideal"`` (paper scenario 1), ``"disturbed"`` (scenario 2, eq. 59),
      ``"randomized"`` or ``"realistic"`` (randomised plant and loads, plus noise and a 5 N·m limit).
    - ``dt``: control period [s]; the torque is held over it. ``substeps``: RK4 steps per period
      (default: enough for steps of at most 1 ms).
    - ``max_torque``: the action space's bound [N·m].
    - ``**overrides``: any :class:`~mecanum_env.scenarios.ScenarioConfig` field (``reference``,
      ``params``, ``disturbance``, ``noise_velocity``, ``duration``, ...).

    ``reset(seed=..., options=...)`` takes the same fields, plus ``preset`` and ``initial_state``,
    for one episode; unknown keys and out-of-range values raise ``ValueError``.

    ## Info
    ``t`` [s], ``state`` (true x, y, φ, ẋ, ẏ, φ̇), ``qdd`` (true q̈ at the end of the period, under the
    held torque), ``tau_applied``, ``tau_disturbance`` (τ_d at ``t``), ``error`` (true e, wrapped),
    ``r_tracking``, ``r_effort``, ``r_smoothness``; at reset also ``reference`` (its name) and
    ``params`` (the true :class:`~mecanum_env.RobotParams`).

    ## Version History
    - v0: initial version.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 1.0 / DEFAULT_DT}

    def __init__(self, *, preset: str | ScenarioConfig = "ideal", dt: float = 1e-3, substeps: int | None = None,
                 max_torque: float = 20.0, reward_weights: Mapping[str, float] | None = None,
                 max_position_error: float = 1.0, max_heading_error: float = 1.5,
                 render_mode: str | None = None, **overrides: Any) -> None:
        substeps = check_env_arguments(dt=dt, substeps=substeps, max_torque=max_torque, reward_weights=reward_weights,
                                       max_position_error=max_position_error, max_heading_error=max_heading_error)
        self._setup(preset=preset, overrides=overrides, dt=dt, substeps=substeps, max_torque=max_torque,
                    reward_weights=reward_weights, max_position_error=max_position_error,
                    max_heading_error=max_heading_error, render_mode=render_mode)
        self._max_steps = episode_steps(self.config.duration, self.dt)
        self._act = self._b.action
        self._active = self._b.active

    # -- Gymnasium API ----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        # everything is checked before the generator is re-seeded or anything changes
        return self._begin(*self._episode(seed, options))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        self._act[0] = self._action(action)
        self._b.step(self._act, self._active)
        return self._outcome()

    # -- conveniences ----------------------------------------------------------------------------
    @property
    def max_episode_steps(self) -> int:
        """Steps after which the constructor's episodes truncate: ``round(duration/dt)``.

        A ``reset(options={"duration": ...})`` changes the length of that episode only.
        """
        return self._max_steps


#: ``MecanumTrack-v0``'s entry point: the env in a TimeLimit of its own episode length.
make_env = time_limited(MecanumTrackEnv)
