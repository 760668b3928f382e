"""The batched training env: N robots of one :class:`~mecanum_env.stepper.AgentStepper` behind SB3's ``VecEnv``.

Every row is exactly :class:`train.envs.AgentEnv` (same stepper, same compiled step, same per-row
random generator, same :class:`~train.core.AgentCore`), but one controller call and one compiled step
serve all N robots, which makes the 1 kHz inner loop about N times cheaper than N single envs. A row
whose episode ends inside an agent step stops there (the batch steps only active rows) and is reset
at the end of the agent step, so every episode starts on an agent decision, as in the single env.
SB3's conventions are :class:`mecanum_env.sb3.StepperVecEnv`'s.

Seeds: ``seed(s)`` (SB3 calls it with the model's seed) gives row i the generator
``np_random(SEED_BASE["train"] + 1000·s + i)``; later episodes of a row continue its generator
(like Gymnasium's autoreset).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from mecanum_env.batch import RobotBatch, episode_config
from mecanum_env.env import default_substeps
from mecanum_env.sb3 import StepperVecEnv
from mecanum_env.stepper import AgentStepper

from .config import AgentConfig
from .core import AgentCore, CoreSide

__all__ = ["AgentVecEnv", "row_seeds"]


def row_seeds(seed: int, n: int) -> list[int]:
    """The generator seed of each of ``n`` training rows for model seed ``seed``."""
    from baselines.suites import SEED_BASE

    if not 0 <= int(seed) < 100:
        raise ValueError(f"seed must be in [0, 100) (training seeds stay below the train_eval base), got {seed}")
    if not 1 <= n <= 1000:
        raise ValueError(f"n_envs must be in [1, 1000], got {n}")
    return [SEED_BASE["train"] + 1000 * int(seed) + i for i in range(n)]


class AgentVecEnv(StepperVecEnv):
    """N training robots (SB3 ``VecEnv``) with the agent interface of :class:`train.envs.AgentEnv`.

    Args:
        num_envs: Number of robots.
        config: The agent configuration.
        env_options: Scenario of every episode: ``preset`` plus any ScenarioConfig field (e.g.
            :data:`baselines.suites.TRAIN_OPTIONS` and ``duration``). The episode length must be a
            whole number of agent periods.
        seed: Seed of the rows (see the module docstring); SB3's ``seed()`` overrides it.
        reward_weights: The env's reward weights (as ``gym.make("MecanumTrack-v0", reward_weights=...)``).
        max_position_error, max_heading_error: Divergence bounds (the env's defaults).

    Attributes:
        config: The agent configuration; ``core``: its :class:`AgentCore`; ``scenario``: the episodes' config.
        env_time: Wall time spent in :meth:`step_wait` and :meth:`reset` [s] (the env's share).
        agent_steps: Transitions produced (summed over rows).
    """

    def __init__(self, num_envs: int, config: AgentConfig, env_options: Mapping[str, Any], *, seed: int = 0,
                 reward_weights: Mapping[str, float] | None = None, max_position_error: float = 1.0,
                 max_heading_error: float = 1.5) -> None:
        opts = dict(env_options)
        preset = opts.pop("preset", "ideal")
        scenario, _ = episode_config(preset, opts, None)
        n_steps = round(scenario.duration / config.dt)
        if n_steps % config.period:
            raise ValueError(f"the episode ({scenario.duration} s = {n_steps} steps) must be a whole number of "
                             f"agent periods ({config.period} steps)")
        self.config = config
        self.core = AgentCore(config)
        batch = RobotBatch(num_envs, dt=config.dt, substeps=default_substeps(config.dt),
                           action_bound=config.max_torque, reward_weights=reward_weights,
                           max_position_error=max_position_error, max_heading_error=max_heading_error)
        self.agent_stepper = AgentStepper(batch, CoreSide(self.core), preset=preset, overrides=opts)
        self.agent_stepper.target = self  # get_attr and env_method read this env's attributes (config, core, ...)
        self.scenario = self.agent_stepper.scenario
        super().__init__(self.agent_stepper)
        # SB3 calls seed(None) when the model has no seed: draw one from a generator of this env, not
        # from the global np.random
        self._seed_rng = np.random.default_rng(int(seed))
        self.seed(seed)
        self.env_time = 0.0
        self.agent_steps = 0

    @property
    def error(self) -> np.ndarray:
        """The true tracking error (N, 3) [m, m, rad] of the rows' latest control step (a view; read-only use)."""
        return self.agent_stepper.error

    @property
    def reward_weights(self) -> dict[str, float]:
        """The env reward's weights in use (the defaults updated with ``reward_weights``)."""
        return self.agent_stepper.reward_weights

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:
            seed = int(self._seed_rng.integers(0, 100))
        self._seeds = row_seeds(seed, self.num_envs)
        return list(self._seeds)

    def reset(self) -> np.ndarray:
        t0 = time.perf_counter()
        obs = super().reset()
        self.env_time += time.perf_counter() - t0
        return obs

    def step_wait(self) -> VecEnvStepReturn:
        t0 = time.perf_counter()
        out = super().step_wait()
        self.agent_steps += self.num_envs
        self.env_time += time.perf_counter() - t0
        return out
