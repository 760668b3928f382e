"""MecanumTrackAgent-v0: the plant at 1 kHz, the agent at 50 Hz, actions in [-1, 1], scaled observations.

:class:`AgentRateEnv` is the single-robot front end of an :class:`~mecanum_env.stepper.AgentStepper`
(one robot of a :class:`~mecanum_env.batch.RobotBatch`, as :class:`~mecanum_env.single.SingleRobotEnv`
is for the plant): what the agent sees, commands and is paid comes from its
:class:`~mecanum_env.stepper.AgentSide`. :class:`MecanumTrackAgentEnv` is the registered id, whose
side (:class:`TorqueSide`) commands the wheel torques directly; the residual agents of ``train``
use the same env with their own side.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from .batch import RobotBatch, episode_config
from .env import DEFAULT_DT, check_env_arguments, episode_steps
from .features import feature_names, scaled_features
from .scenarios import ScenarioConfig
from .single import RENDER_MODES, SingleRobotEnv, time_limited
from .stepper import AgentSide, AgentStepper, unit_torques
from .validation import check_int, check_number, real_array
from .vector_env import MAX_NUM_ENVS

__all__ = ["AGENT_ENV_ID", "make_agent_env", "DEFAULT_AGENT_DURATION", "DEFAULT_FRAME_SKIP", "AgentRateEnv",
           "MecanumTrackAgentEnv", "TorqueSide", "agent_episode_steps", "agent_stepper"]

AGENT_ENV_ID = "MecanumTrackAgent-v0"
#: Plant steps per agent step of ``MecanumTrackAgent-v0`` (50 Hz at the default 1 ms).
DEFAULT_FRAME_SKIP = 20
#: Episode length of ``MecanumTrackAgent-v0`` [s]: 1000 agent steps at the defaults.
DEFAULT_AGENT_DURATION = 20.0
#: ``MecanumTrackAgent-v0``'s torque bound [N·m] (a = ±1): the realistic preset's actuator limit.
DEFAULT_AGENT_MAX_TORQUE = 5.0
#: ``MecanumTrackAgent-v0``'s episodes: the realistic preset (randomised plant and loads, disturbances,
#: sensor noise, 5 N·m actuators) on one of these references, drawn per episode (the residual
#: agents' training distribution, ``baselines.suites.TRAIN_OPTIONS``).
DEFAULT_AGENT_PRESET = "realistic"
DEFAULT_AGENT_REFERENCES: tuple[str, ...] = ("circle", "figure_eight", "lemniscate", "random")
#: Reward of an agent step: ``−REWARD_SCALE·√(−r̄)`` (r̄ the mean plant reward of its hold, <= 0), and
#: ``DIVERGENCE_COST`` for every agent step a diverged episode had left.
REWARD_SCALE, DIVERGENCE_COST = 10.0, -100.0


def agent_episode_steps(duration: float, dt: float, frame_skip: int) -> int:
    """Agent steps of an episode: ``ceil(round(duration/dt) / frame_skip)`` (the last one may hold fewer)."""
    return -(-episode_steps(duration, dt) // int(frame_skip))


def _check_agent_arguments(frame_skip: Any, overrides: dict[str, Any], **env_args: Any) -> tuple[int, int]:
    """Checked ``frame_skip`` and RK4 substeps; sets the default duration in ``overrides``."""
    frame_skip = check_int("frame_skip", frame_skip, 1, 1000)
    substeps = check_env_arguments(**env_args)
    overrides.setdefault("duration", DEFAULT_AGENT_DURATION)
    overrides.setdefault("reference", DEFAULT_AGENT_REFERENCES)
    check_number("duration", overrides["duration"], 0.0, 1e6, low_open=True, unit="s")
    return frame_skip, substeps


def agent_stepper(num_envs: int, *, frame_skip: int = DEFAULT_FRAME_SKIP,
                  preset: str | ScenarioConfig = DEFAULT_AGENT_PRESET,
                  dt: float = DEFAULT_DT, substeps: int | None = None, max_torque: float = DEFAULT_AGENT_MAX_TORQUE,
                  reward_weights: Mapping[str, float] | None = None, max_position_error: float = 1.0,
                  max_heading_error: float = 1.5, side: Callable[[int, float, RobotBatch], AgentSide] | None = None,
                  **overrides: Any) -> AgentStepper:
    """N ``MecanumTrackAgent-v0`` robots as one stepper (``mecanum_env.sb3.agent_vec_env`` puts SB3 on it).

    Row i seeded with ``s`` is ``gym.make("MecanumTrackAgent-v0", **same)`` reset with seed ``s``, bit
    for bit. Arguments as for the env (``render_mode`` aside); ``side(frame_skip, max_torque, batch)``
    makes the agent's side (default :class:`TorqueSide`; a subclass may, e.g., also record the errors).
    """
    num_envs = check_int("num_envs", num_envs, 1, MAX_NUM_ENVS)
    frame_skip, substeps = _check_agent_arguments(frame_skip, overrides, dt=dt, substeps=substeps,
                                                  max_torque=max_torque, reward_weights=reward_weights,
                                                  max_position_error=max_position_error,
                                                  max_heading_error=max_heading_error)
    episode_config(preset, overrides, None)  # the scenario options, checked before any array is made
    batch = RobotBatch(num_envs, dt=float(dt), substeps=substeps, action_bound=float(max_torque),
                       reward_weights=reward_weights, max_position_error=max_position_error,
                       max_heading_error=max_heading_error)
    make_side = TorqueSide if side is None else side
    return AgentStepper(batch, make_side(frame_skip, float(max_torque), batch), preset=preset, overrides=overrides)


class AgentRateEnv(SingleRobotEnv):
    """One robot at the agent's rate (module docstring): subclasses call :meth:`_setup_agent` after ``_setup``."""

    _stepper: AgentStepper
    _side: AgentSide

    def _setup_agent(self, side: AgentSide) -> None:
        """Put ``side`` on the robot: the spaces, the stepper and the render rate follow from it."""
        self._side = side
        self._stepper = AgentStepper(self._b, side, preset=self._preset, overrides=self._overrides)
        self.action_space = self._stepper.action_space
        self.observation_space = self._stepper.observation_space
        self.metadata = {**self.metadata, "render_fps": 1.0 / self._stepper.step_period}

    @property
    def frame_skip(self) -> int:
        """Plant steps per agent step."""
        return int(self._side.period)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        _, info = self._begin(*self._episode(seed, options))  # every check first, then the draw
        self._stepper.start()
        return self._stepper.observation()[0], info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise gym.error.ResetNeeded("call reset() before step()")
        k = self._side.action_dim
        a = real_array("action", action, f"{k} real numbers in [-1, 1]")
        a = a.astype(np.float64).reshape(-1)
        if a.shape != (k,):
            raise ValueError(f"action must have shape ({k},), got {np.shape(action)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        reward, term, trunc, sinfo = self._stepper.step(a[None])
        _, _, _, _, info = self._b.single_outcome()  # the plant's info of the last plant step
        terminated, truncated = bool(term[0]), bool(trunc[0])
        done = terminated or truncated
        obs = (self._stepper.final_observation() if done else self._stepper.observation())[0]
        self._needs_reset = done
        if self.render_mode is not None:
            self._trail.append((float(self._b.state[0, 0]), float(self._b.state[0, 1])))
        n = int(sinfo["substeps"][0])
        info.update({key: val[0] for key, val in self._side.info().items()})
        info.update(r_env=float(sinfo["r_plant"][0]) / max(n, 1), substeps=n)
        return obs, float(reward[0]), terminated, truncated, info


class TorqueSide:
    """Direct wheel torques (``MecanumTrackAgent-v0``'s side): a ∈ [-1, 1]⁴ on ±max_torque, held.

    The torques are ``RescaleAction(env, -1, 1)``'s of the action (:func:`~mecanum_env.stepper.unit_torques`);
    the observation is :func:`~mecanum_env.features.scaled_features` with the previous action; the
    reward is ``−10·√(−r̄)`` per agent step, r̄ the plant reward averaged over the hold, and a
    divergence adds −100 for every agent step the episode had left (so diverging never pays).

    Args:
        period: Plant steps per agent step.
        max_torque: Torque of a = ±1 [N·m].
        batch: The robots (for the steps left at a divergence).
    """

    action_dim = 4

    def __init__(self, period: int, max_torque: float, batch: RobotBatch) -> None:
        self.period = int(period)
        self.obs_dim = len(feature_names(4))
        self._to_torque = unit_torques(max_torque)
        self._batch = batch
        self.last_action = np.zeros((0, 4))
        self._cmd = np.zeros((0, 4))

    def reset(self, n: int) -> None:
        self.last_action = np.zeros((n, 4))

    def reset_rows(self, mask: np.ndarray) -> None:
        self.last_action[mask] = 0.0

    def observe(self, obs: np.ndarray) -> np.ndarray:
        return scaled_features(obs, self.last_action)

    def final_observation(self, obs: np.ndarray) -> np.ndarray:
        return scaled_features(obs, self.last_action)

    def decide(self, action: np.ndarray) -> None:
        self.last_action = action.copy()
        self._cmd = np.ascontiguousarray(self._to_torque(action.astype(np.float32)), dtype=np.float64)

    def command(self, obs: np.ndarray, j: int) -> np.ndarray:
        return self._cmd

    def on_plant_step(self, batch: RobotBatch, alive: np.ndarray) -> None:
        pass

    def reward(self, total: np.ndarray, count: np.ndarray, terminated: np.ndarray) -> np.ndarray:
        mean = np.minimum(total / np.maximum(count, 1), 0.0)
        r = -REWARD_SCALE * np.sqrt(-mean)
        b = self._batch
        p = self.period
        left = -(-b.n_steps // p) + (b.k // -p)  # agent steps the episode had left: ceil(n/p) - ceil(k/p)
        return np.where(terminated, r + DIVERGENCE_COST * left, r)

    def info(self) -> dict[str, np.ndarray]:
        return {"tau_command": self._cmd.copy()}


class MecanumTrackAgentEnv(AgentRateEnv):
    """Trajectory tracking at the agent's rate: MecanumTrack-v0's plant with a 50 Hz agent.

    ## Description
    The plant, disturbances, sensor noise and reward of ``MecanumTrack-v0`` (its docstring), still at
    their 1 kHz control period ``dt``; the agent acts every ``frame_skip`` plant steps (20: 50 Hz) and
    its action is held in between, as Gymnasium's MuJoCo envs do with ``frame_skip``. Episodes are
    20 s (1000 agent steps) of the ``realistic`` preset (randomised plant and loads, wheel-torque
    disturbances, sensor noise, a 5 N·m actuator limit) on a circle, figure-eight, lemniscate or
    random smooth reference drawn per episode: the training distribution of the residual agents. The spaces are those RL code expects: actions in [-1, 1], observations
    scaled to order one, so PPO, SAC or a single-file PPO train on the id as it is.

    ## Action Space
    ``Box(-1, 1, (4,), float32)``: the wheel torques of wheels 1-4 as fractions of ``max_torque``
    (5 N·m): the torque is exactly ``RescaleAction(env, -1, 1)``'s of the action (actions beyond ±1
    are clipped to it), held for ``frame_skip`` plant steps. A non-finite action raises ``ValueError``.

    ## Observation Space
    ``Box(-10, 10, (18,), float32)``: the tracking error in the robot's frame, scaled and clipped
    (:mod:`mecanum_env.features`, names from :func:`~mecanum_env.features.feature_names`):

    | Index | Observation                                          | Scale (unit)    |
    |-------|------------------------------------------------------|-----------------|
    | 0-1   | position error R(φ)ᵀ(q_ref − q)_xy, body frame        | 0.02 m          |
    | 2     | heading error e_φ, wrapped                           | 0.02 rad        |
    | 3-4   | velocity error R(φ)ᵀ(q̇_ref − q̇)_xy, body frame        | 0.05 m/s        |
    | 5     | yaw-rate error                                       | 0.05 rad/s      |
    | 6-7   | sin φ, cos φ of the measured heading                 | 1               |
    | 8-13  | reference preview at 0.1 s and 0.3 s (mean rates)    | 0.2 m/s, rad/s  |
    | 14-17 | the previous action                                  | 1               |

    Measured (noisy) pose and velocity, as MecanumTrack-v0 observes them.

    ## Rewards
    Per agent step ``−10·√(−r̄)``, r̄ ≤ 0 the mean of MecanumTrack-v0's reward over the plant steps of
    the hold: linear in the tracking error, so it informs at every distance (position error e alone:
    −100·e/1 m, i.e. −1 at 1 cm, −10 at 10 cm, −100 at the 1 m divergence bound; heading 0.1 rad:
    −3.2). A divergence adds −100 for every agent step the episode had left, so ending early never
    pays. The paper's controllers score about −100 per 1000-step episode, zero torque below −30 000.

    ## Starting State
    MecanumTrack-v0's: at rest on the reference's start pose (the realistic preset adds no offset).

    ## Episode End
    - Truncation: after ``duration`` s, ``ceil(round(duration/dt)/frame_skip)`` agent steps
      (:attr:`max_episode_steps`, 1000 by default; the last one holds fewer plant steps where
      ``frame_skip`` does not divide the episode). ``gym.make`` gives any ``duration``, ``dt`` and
      ``frame_skip`` that TimeLimit and ``env.spec.max_episode_steps`` (TimeAwareObservation reads it).
    - Termination: MecanumTrack-v0's divergence (position error > 1 m, heading error > 1.5 rad, or a
      state the float32 observation cannot hold).

    ## Rendering
    ``render_mode="rgb_array"``: MecanumTrack-v0's top-down frame, one per agent step;
    ``metadata["render_fps"]`` is ``1/(dt·frame_skip)`` (50), so recorded clips play in real time.

    ## Arguments
    ``gym.make("MecanumTrackAgent-v0", frame_skip=20, duration=20.0, max_torque=5.0, preset="realistic",
    reference=("circle", "figure_eight", "lemniscate", "random"), dt=1e-3, ...)``: ``frame_skip`` plant steps per agent step (1 to 1000), and every argument of
    MecanumTrack-v0 (``preset``, ``dt``, ``substeps``, ``reward_weights``, divergence bounds,
    ``render_mode``, any ScenarioConfig field); ``reset(seed=..., options=...)`` takes its options.

    ## Info
    MecanumTrack-v0's info of the agent step's last plant step, plus ``tau_command`` (the held wheel
    torques [N·m]), ``r_env`` (r̄) and ``substeps`` (plant steps run).

    ## Version History
    - v0: initial version (frame_skip 20, 20 s realistic episodes on four references, ±5 N·m, 18 scaled
      features, −10·√(−r̄) reward).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 1.0 / (DEFAULT_DT * DEFAULT_FRAME_SKIP)}

    def __init__(self, *, frame_skip: int = DEFAULT_FRAME_SKIP, preset: str | ScenarioConfig = DEFAULT_AGENT_PRESET,
                 dt: float = DEFAULT_DT, substeps: int | None = None, max_torque: float = DEFAULT_AGENT_MAX_TORQUE,
                 reward_weights: Mapping[str, float] | None = None, max_position_error: float = 1.0,
                 max_heading_error: float = 1.5, render_mode: str | None = None, **overrides: Any) -> None:
        frame_skip, substeps = _check_agent_arguments(frame_skip, overrides, dt=dt, substeps=substeps,
                                                      max_torque=max_torque, reward_weights=reward_weights,
                                                      max_position_error=max_position_error,
                                                      max_heading_error=max_heading_error)
        self._setup(preset=preset, overrides=overrides, dt=dt, substeps=substeps, max_torque=max_torque,
                    reward_weights=reward_weights, max_position_error=max_position_error,
                    max_heading_error=max_heading_error, render_mode=render_mode)
        self._setup_agent(TorqueSide(frame_skip, self.max_torque, self._b))
        self._max_steps = agent_episode_steps(self.config.duration, self.dt, frame_skip)

    @property
    def max_episode_steps(self) -> int:
        """Agent steps after which the constructor's episodes truncate (see Episode End)."""
        return self._max_steps


#: ``MecanumTrackAgent-v0``'s entry point: the env in a TimeLimit of its own episode length.
make_agent_env = time_limited(MecanumTrackAgentEnv)
