"""The batched training env: N robots in one :class:`mecanum_env.batch.RobotBatch` behind SB3's ``VecEnv``.

Every row is exactly :class:`train.residual.AgentEnv` around ``MecanumTrack-v0`` (same compiled
step, same per-row random generator, same :class:`~train.residual.AgentCore`), but one controller
call and one compiled step serve all N robots, which makes the 1 kHz inner loop about N times
cheaper than N single envs. A row whose episode ends inside an agent step stops there (the batch
steps only active rows) and is reset at the end of the agent step, so every episode starts on an
agent decision, as in the single env.

Seeds: ``seed(s)`` (SB3 calls it with the model's seed) gives row i the generator
``np_random(SEED_BASE["train"] + 1000·s + i)``; later episodes of a row continue its generator
(like Gymnasium's autoreset).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from mecanum_env.batch import RobotBatch, episode_config
from mecanum_env.env import default_substeps

from .residual import OBS_CLIP, AgentConfig, AgentCore, _finite_rows, log_tracking

__all__ = ["AgentVecEnv", "row_seeds"]


def row_seeds(seed: int, n: int) -> list[int]:
    """The generator seed of each of ``n`` training rows for model seed ``seed``."""
    from baselines.suites import SEED_BASE

    if not 0 <= int(seed) < 100:
        raise ValueError(f"seed must be in [0, 100) (training seeds stay below the train_eval base), got {seed}")
    if not 1 <= n <= 1000:
        raise ValueError(f"n_envs must be in [1, 1000], got {n}")
    return [SEED_BASE["train"] + 1000 * int(seed) + i for i in range(n)]


class AgentVecEnv(VecEnv):
    """N training robots (SB3 ``VecEnv``) with the agent interface of :class:`train.residual.AgentEnv`.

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
        env_time: Wall time spent in :meth:`step_wait` and :meth:`reset` [s] (the env's share).
        agent_steps: Transitions produced (summed over rows).
    """

    render_mode = None

    def __init__(self, num_envs: int, config: AgentConfig, env_options: Mapping[str, Any], *, seed: int = 0,
                 reward_weights: Mapping[str, float] | None = None, max_position_error: float = 1.0,
                 max_heading_error: float = 1.5) -> None:
        opts = dict(env_options)
        self._preset = opts.pop("preset", "ideal")
        self._overrides = opts
        self.scenario, _ = episode_config(self._preset, self._overrides, None)
        n_steps = round(self.scenario.duration / config.dt)
        if n_steps % config.period:
            raise ValueError(f"the episode ({self.scenario.duration} s = {n_steps} steps) must be a whole number of "
                             f"agent periods ({config.period} steps)")
        self.config = config
        self.core = AgentCore(config)
        self._b = RobotBatch(num_envs, dt=config.dt, substeps=default_substeps(config.dt),
                             action_bound=config.max_torque, reward_weights=reward_weights,
                             max_position_error=max_position_error, max_heading_error=max_heading_error)
        obs_space = spaces.Box(-OBS_CLIP, OBS_CLIP, shape=(config.obs_dim,), dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, shape=(config.action_dim,), dtype=np.float32)
        super().__init__(num_envs, obs_space, act_space)
        self._rngs: list[np.random.Generator] | None = None
        # SB3 calls seed(None) when the model has no seed: draw one from a generator of this env, not
        # from the global np.random
        self._seed_rng = np.random.default_rng(int(seed))
        self.seed(seed)
        self._actions: np.ndarray | None = None
        self._tau_base = np.zeros((num_envs, 4))
        self._started = False
        self.env_time = 0.0
        self.agent_steps = 0

    @property
    def error(self) -> np.ndarray:
        """The true tracking error (N, 3) [m, m, rad] of the rows' latest control step (a view; read-only use)."""
        return self._b.err

    @property
    def reward_weights(self) -> dict[str, float]:
        """The env reward's weights in use (the defaults updated with ``reward_weights``)."""
        return dict(self._b.reward_weights)

    # -- SB3 VecEnv API ---------------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        if seed is None:
            seed = int(self._seed_rng.integers(0, 100))
        self._seeds = row_seeds(seed, self.num_envs)
        return list(self._seeds)

    def _reset_rows(self, idx: np.ndarray) -> None:
        cfg, init = episode_config(self._preset, self._overrides, None)
        self._b.reset_rows(idx, cfg, self._rngs, init)

    def reset(self) -> np.ndarray:
        t0 = time.perf_counter()
        if self._rngs is None or any(s is not None for s in self._seeds):
            self._rngs = [seeding.np_random(int(s))[0] for s in self._seeds]
        self._reset_seeds()
        n = self.num_envs
        self._reset_rows(np.arange(n))
        self.core.reset(n)
        obs = self._b.obs
        self._tau_base = self.core.base(obs)
        self._started = True
        self.reset_infos = [{} for _ in range(n)]
        out = self.core.observe(obs, self._tau_base)
        self.env_time += time.perf_counter() - t0
        return out

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        t0 = time.perf_counter()
        cfg, core, b, n = self.config, self.core, self._b, self.num_envs
        a = np.asarray(self._actions, dtype=np.float64).reshape(n, cfg.action_dim)
        if not np.all(np.isfinite(a)):
            raise ValueError("actions must be finite")
        a = np.clip(a, -1.0, 1.0)
        core.decide()
        alive = np.ones(n, dtype=bool)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        total = np.zeros(n)
        logsum = np.zeros(n)
        count = np.zeros(n)
        tau_base = self._tau_base
        for j in range(cfg.period):
            if j > 0:
                tau_base = core.base(_finite_rows(b.obs))
            cmd = core.command(tau_base, a).astype(np.float64)
            b.step(cmd, alive)
            r = b.terms.sum(axis=1)
            total[alive] += r[alive]
            if cfg.log_weight:
                logsum[alive] += log_tracking(b.err[alive])
            count[alive] += 1
            div = b.diverged & alive
            end = (b.k >= b.n_steps) & alive
            terminated |= div
            truncated |= end & ~div
            alive &= ~(div | end)
            if not alive.any():
                break
        ended = terminated | truncated
        core.last_action = a.copy()
        rewards = core.reward(total / np.maximum(count, 1), a, terminated,
                              logsum / np.maximum(count, 1)).astype(np.float32)
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        if ended.any():
            obs_end = b.obs.copy()
            tb_end, f_end = core.probe_base(_finite_rows(obs_end))
            term_obs = core.observe(obs_end, tb_end, f_end)
            idx = np.flatnonzero(ended)
            for i in idx:
                infos[i]["terminal_observation"] = term_obs[i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i])
            self._reset_rows(idx)
            core.reset_rows(ended)
        self._tau_base = core.base(b.obs)
        obs = core.observe(b.obs, self._tau_base)
        self.agent_steps += n
        self.env_time += time.perf_counter() - t0
        return obs, rewards, ended, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs) -> list[Any]:
        return [getattr(self, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
