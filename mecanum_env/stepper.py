"""Steppers: N robots advanced together, behind one small protocol that every vectorised front end reads.

A :class:`Stepper` is what Stable-Baselines3's ``VecEnv`` (:class:`mecanum_env.sb3.StepperVecEnv`)
and the single agent-rate env (:class:`mecanum_env.agent_env.AgentRateEnv`) need from the robots,
and nothing more: ``reset`` (seeds and options per row), ``step`` (rewards, ends and per-row infos,
before any autoreset), ``final_observation`` (of the rows that just ended), ``restart`` (new episodes
in some rows) and ``observation``. Two implementations:

- :class:`PlantStepper`: one plant step (1 ms by default) per step, over the native
  :class:`~mecanum_env.vector_env.MecanumTrackVectorEnv`: ``MecanumTrack-v0`` rows.
- :class:`AgentStepper`: one agent step per step, the agent acting every ``period`` plant steps
  (Gymnasium MuJoCo's ``frame_skip``), over a :class:`~mecanum_env.batch.RobotBatch`: the plant,
  disturbances and noise stay at their own rate while an :class:`AgentSide` (what the agent sees, how
  its action becomes wheel torques, what it is paid) acts at the decision rate. The decimation loop is
  written here once: ``MecanumTrackAgent-v0`` (:mod:`mecanum_env.agent_env`, direct torques) and the
  residual agents of ``train`` (their own side) both run it, with one robot or N.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.wrappers import RescaleAction

from .batch import RobotBatch, episode_config
from .vector_env import MecanumTrackVectorEnv

__all__ = ["AgentSide", "AgentStepper", "PlantStepper", "Stepper", "unit_torques"]


class Stepper(Protocol):
    """N robots stepped together (see the module docstring).

    Attributes:
        num_envs: Number of rows N.
        observation_space: One row's observation space.
        action_space: One row's action space.
        step_period: Simulated time of one step [s] (``render_fps`` is its inverse).
        target: The object whose attributes the rows share (``VecEnv.get_attr`` reads them there).
    """

    num_envs: int
    observation_space: spaces.Box
    action_space: spaces.Box
    step_period: float
    target: Any

    def reset(self, seeds: Sequence[int | None], options: Sequence[Mapping[str, Any]] | None
              ) -> tuple[np.ndarray, list[dict[str, Any]]]:
        """Start every row: ``seeds[i]`` re-seeds row i's generator (None: keep it); per-row options or None.

        Returns the observations (N, D) and the rows' reset infos."""

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, Mapping[str, np.ndarray]]:
        """Advance every row under ``actions`` (N, k): rewards (N,), terminated (N,), truncated (N,) and
        per-row info arrays; no row is restarted."""

    def final_observation(self) -> np.ndarray:
        """The observations (N, D) of the state :meth:`step` ended in (rows that ended: their last one)."""

    def restart(self, mask: np.ndarray) -> list[dict[str, Any]]:
        """New episodes (the constructor's settings) in the rows flagged; their reset infos (one per flag)."""

    def observation(self) -> np.ndarray:
        """The observations (N, D) after :meth:`step` and :meth:`restart`."""


class _TorqueBox(gym.Env):
    """Only an action space: what :func:`unit_torques` hands to ``RescaleAction``."""

    def __init__(self, max_torque: float) -> None:
        self.action_space = spaces.Box(-max_torque, max_torque, shape=(4,), dtype=np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)


def unit_torques(max_torque: float) -> Callable[[np.ndarray], np.ndarray]:
    """The map of unit actions a ∈ [-1, 1] (any leading shape, last axis 4) to wheel torques [N·m] on ±max_torque.

    It is ``RescaleAction(env, -1, 1).action`` itself (Gymnasium's arithmetic in the action's dtype),
    so ``unit_actions=True`` and ``MecanumTrackAgent-v0`` command bit for bit what ``RescaleAction``
    makes of the same action; like it, nothing is clipped here (the plant clips at its bound).
    """
    with warnings.catch_warnings():  # Gymnasium's note that the [-1, 1] box is stored as float32
        warnings.simplefilter("ignore", UserWarning)
        return RescaleAction(_TorqueBox(float(max_torque)), -1.0, 1.0).action


class PlantStepper:
    """``MecanumTrack-v0`` rows: one plant step per step, over the native vector env.

    Args:
        num_envs: Number of robots.
        unit_actions: Actions in [-1, 1], turned into torques as ``RescaleAction(env, -1, 1)`` does
            (:func:`unit_torques`); otherwise the torque box [N·m].
        trails: Record each row's path (for rendering).
        **env_kwargs: As for ``gym.make("MecanumTrack-v0", ...)``.
    """

    def __init__(self, num_envs: int, *, unit_actions: bool = False, trails: bool = False,
                 **env_kwargs: Any) -> None:
        self.venv = MecanumTrackVectorEnv(num_envs, **env_kwargs)
        v = self.venv
        self.num_envs = v.num_envs
        self.observation_space = v.single_observation_space
        self.unit_actions = bool(unit_actions)
        self.action_space = (spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32) if self.unit_actions
                             else v.single_action_space)
        self._to_torque = unit_torques(v.max_torque) if self.unit_actions else None
        self.step_period = v.dt
        self.target = v
        self.t = np.zeros(self.num_envs)
        self.trails: list[list[tuple[float, float]]] | None = [[] for _ in range(self.num_envs)] if trails else None
        self._obs = np.zeros((self.num_envs, self.observation_space.shape[0]), dtype=np.float32)

    def reset(self, seeds: Sequence[int | None], options: Sequence[Mapping[str, Any]] | None
              ) -> tuple[np.ndarray, list[dict[str, Any]]]:
        if all(s is None for s in seeds):
            seed = None
        elif any(s is None for s in seeds):
            raise ValueError("seed() must give every robot a seed (or none)")
        else:
            seed = [int(s) for s in seeds]
        opts = {"env_options": [dict(o) for o in options]} if options is not None and any(options) else None
        self._obs, info = self.venv.reset(seed=seed, options=opts)
        self.t = info["t"].copy()
        if self.trails is not None:
            self.trails = [[(float(s[0]), float(s[1]))] for s in info["state"]]
        return self._obs, [{"t": float(info["t"][i]), "state": info["state"][i].copy()}
                           for i in range(self.num_envs)]

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, Mapping[str, np.ndarray]]:
        a = np.asarray(actions, dtype=np.float32).reshape(self.num_envs, -1)
        if self._to_torque is not None:
            a = self._to_torque(a)
        self._obs, reward, terminated, truncated, info = self.venv.step(a)
        self.t = info["t"]
        if self.trails is not None:
            for i, s in enumerate(info["state"]):
                self.trails[i].append((float(s[0]), float(s[1])))
        return reward, terminated, truncated, info

    def final_observation(self) -> np.ndarray:
        return self._obs

    def restart(self, mask: np.ndarray) -> list[dict[str, Any]]:
        # the native env would reset these rows on its next step; SB3 wants their new episode now
        self._obs, rinfo = self.venv.reset(options={"reset_mask": mask})
        self.t = rinfo["t"].copy()
        out = []
        for i in np.flatnonzero(mask):
            out.append({"t": 0.0, "state": rinfo["state"][i].copy()})
            if self.trails is not None:
                self.trails[i] = [(float(rinfo["state"][i, 0]), float(rinfo["state"][i, 1]))]
        return out

    def observation(self) -> np.ndarray:
        return self._obs


class AgentSide(Protocol):
    """The agent's half of the decimation (see :class:`AgentStepper`): all arrays are batched over N rows.

    Attributes:
        period: Plant steps per agent step (``frame_skip``), >= 1.
        action_dim: Size k of an action; actions arrive clipped to [-1, 1], float64 (N, k).
        obs_dim: Size D of the agent observation.
    """

    period: int
    action_dim: int
    obs_dim: int

    def reset(self, n: int) -> None:
        """Start N fresh episodes (every row's memory cleared)."""

    def reset_rows(self, mask: np.ndarray) -> None:
        """Start fresh episodes in the rows flagged (the others keep their memory)."""

    def observe(self, obs: np.ndarray) -> np.ndarray:
        """The agent observation (N, D) float32 at a decision on plant observations (N, 19)."""

    def final_observation(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`observe` of an episode's last state, changing no memory."""

    def decide(self, action: np.ndarray) -> None:
        """Take the rows' new actions (N, k), held until the next decision."""

    def command(self, obs: np.ndarray, j: int) -> np.ndarray:
        """Wheel torques (N, 4) float64 [N·m] for the ``j``-th plant step of the hold (``obs``: the plant's
        observations before it; at j = 0 those :meth:`observe` saw)."""

    def on_plant_step(self, batch: RobotBatch, alive: np.ndarray) -> None:
        """After each plant step (``alive``: the rows that took it)."""

    def reward(self, total: np.ndarray, count: np.ndarray, terminated: np.ndarray) -> np.ndarray:
        """The agent's reward (N,) float64: ``total`` the plant rewards summed over the ``count`` plant
        steps each row took, ``terminated`` the rows that diverged."""

    def info(self) -> dict[str, np.ndarray]:
        """Per-row extras of the last agent step for a single env's ``info`` (exact for one robot)."""


class AgentStepper:
    """N robots at the agent's rate: the plant at its own, the agent every ``side.period`` plant steps.

    One agent step holds the action over ``period`` plant steps (fewer where the episode ends inside
    it: that row stops there, the batch steps only active rows), as Gymnasium's MuJoCo envs do with
    ``frame_skip``. Rows seeded with ``seeds[i]`` draw from ``np_random(seeds[i])``; later episodes of a
    row continue its generator (Gymnasium's autoreset).

    Args:
        batch: The robots (its ``n`` is N).
        side: The agent's half (:class:`AgentSide`).
        preset, overrides: The scenario of every episode (as the env's ``preset`` and ScenarioConfig fields).
    """

    def __init__(self, batch: RobotBatch, side: AgentSide, *, preset: Any = "ideal",
                 overrides: Mapping[str, Any] | None = None) -> None:
        self.batch = batch
        self.side = side
        self.num_envs = batch.n
        self._preset = preset
        self._overrides = dict(overrides or {})
        self.scenario, _ = episode_config(preset, self._overrides, None)
        self.observation_space = side_observation_space(side)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(side.action_dim,), dtype=np.float32)
        self.step_period = batch.dt * side.period
        self.target = self
        self.rngs: list[np.random.Generator] | None = None

    def _restart_rows(self, idx: np.ndarray) -> None:
        cfg, init = episode_config(self._preset, self._overrides, None)
        self.batch.reset_rows(idx, cfg, self.rngs, init)

    def reset(self, seeds: Sequence[int | None], options: Sequence[Mapping[str, Any]] | None = None
              ) -> tuple[np.ndarray, list[dict[str, Any]]]:
        n = self.num_envs
        if options is not None and any(options):
            checked = [episode_config(self._preset, self._overrides, dict(o)) for o in options]  # all, first
        else:
            checked = None
        if self.rngs is None:
            self.rngs = [seeding.np_random(None if s is None else int(s))[0] for s in seeds]
        else:
            for i, s in enumerate(seeds):  # a row given no seed keeps its stream (Gymnasium's vector envs)
                if s is not None:
                    self.rngs[i] = seeding.np_random(int(s))[0]
        if checked is None:
            self._restart_rows(np.arange(n))
        else:
            for i, (cfg, init) in enumerate(checked):
                self.batch.reset_rows(np.array([i]), cfg, self.rngs, init)
        self.start()
        return self.observation(), [{} for _ in range(n)]

    def start(self, rows: np.ndarray | None = None) -> None:
        """The batch's rows (all, or those flagged) hold new episodes: clear the agent side's memory."""
        if rows is None:
            self.side.reset(self.num_envs)
        else:
            self.side.reset_rows(rows)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, Mapping[str, np.ndarray]]:
        side, b, n = self.side, self.batch, self.num_envs
        a = np.asarray(actions, dtype=np.float64).reshape(n, side.action_dim)
        if not np.all(np.isfinite(a)):
            raise ValueError("actions must be finite")
        a = np.clip(a, -1.0, 1.0)
        side.decide(a)
        alive = np.ones(n, dtype=bool)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        total = np.zeros(n)
        count = np.zeros(n)
        for j in range(side.period):
            cmd = side.command(b.obs, j)
            b.step(cmd, alive)
            r = b.terms.sum(axis=1)
            total[alive] += r[alive]
            side.on_plant_step(b, alive)
            count[alive] += 1
            div = b.diverged & alive
            end = (b.k >= b.n_steps) & alive
            terminated |= div
            truncated |= end & ~div
            alive &= ~(div | end)
            if not alive.any():
                break
        reward = side.reward(total, count, terminated)
        return reward, terminated, truncated, {"substeps": count.astype(np.int64), "r_plant": total}

    def final_observation(self) -> np.ndarray:
        return self.side.final_observation(self.batch.obs)

    def restart(self, mask: np.ndarray) -> list[dict[str, Any]]:
        idx = np.flatnonzero(mask)
        self._restart_rows(idx)
        self.start(mask)
        return [{} for _ in idx]

    def observation(self) -> np.ndarray:
        return self.side.observe(self.batch.obs)

    # -- views --------------------------------------------------------------------------------------
    @property
    def error(self) -> np.ndarray:
        """The true tracking error (N, 3) [m, m, rad] of the rows' latest plant step (a view; read-only use)."""
        return self.batch.err

    @property
    def reward_weights(self) -> dict[str, float]:
        """The plant reward's weights in use."""
        return dict(self.batch.reward_weights)


def side_observation_space(side: AgentSide) -> spaces.Box:
    """The agent observation's space of an agent side: scaled features clipped to ±OBS_CLIP."""
    from .features import OBS_CLIP

    return spaces.Box(-OBS_CLIP, OBS_CLIP, shape=(side.obs_dim,), dtype=np.float32)
