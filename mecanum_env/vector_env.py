"""Native batched MecanumTrack-v0: N robots advanced by one compiled call per step."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .batch import RobotBatch, episode_config
from .env import check_env_arguments
from .observation import OBS_DIM
from .params import RobotParams
from .scenarios import ScenarioConfig
from .validation import check_int, check_mapping, check_seed, is_ordered, real_array, show

__all__ = ["MecanumTrackVectorEnv", "MAX_NUM_ENVS"]

#: Most robots one vector env holds (over 1 GB of arrays at this size).
MAX_NUM_ENVS = 2**20


class MecanumTrackVectorEnv(VectorEnv):
    """N independent MecanumTrack-v0 robots in one set of arrays.

    Sub-environment ``i`` is exactly :class:`~mecanum_env.env.MecanumTrackEnv` seeded with
    ``seed + i`` (or ``seed[i]``): it has its own random generator, and the physics, noise and reward
    are the same compiled code, so its trajectory is bit-identical to a single environment's.

    Autoreset follows Gymnasium's ``NEXT_STEP`` mode: the step after an episode ends resets that
    sub-environment (reward 0, not terminated or truncated) and ignores its action.
    ``reset(options=...)`` applies the same options to every sub-environment, plus two keys of its
    own: Gymnasium's ``reset_mask`` (N bools) resets only some, and ``env_options`` (a list of N
    option dicts, merged over the common ones) gives each sub-environment its own episode (preset,
    reference, parameters, ...). Like a single env's options, they last one episode: autoresets use
    the constructor's settings. ``info`` holds batched arrays with ``_key`` masks. A reset is atomic:
    every row's options are checked before any generator is seeded or any row restarts, so a
    rejected reset (``ValueError`` naming the option, and ``env_options[i]`` for a row's own) changes nothing.
    Every array that ``step`` and ``reset`` return is the caller's: the environment never writes into it again.

    Args:
        num_envs: Number of robots, >= 1.
        **kwargs: As for :class:`~mecanum_env.env.MecanumTrackEnv` (``render_mode`` is not supported).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, *, preset: str | ScenarioConfig = "ideal", dt: float = 1e-3,
                 substeps: int | None = None, max_torque: float = 20.0,
                 reward_weights: Mapping[str, float] | None = None, max_position_error: float = 1.0,
                 max_heading_error: float = 1.5, render_mode: str | None = None, **overrides: Any) -> None:
        num_envs = check_int("num_envs", num_envs, 1, MAX_NUM_ENVS)
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (the vector env does not render; use a single "
                             f"MecanumTrackEnv), got {show(render_mode)}")
        substeps = check_env_arguments(dt=dt, substeps=substeps, max_torque=max_torque, reward_weights=reward_weights,
                                       max_position_error=max_position_error, max_heading_error=max_heading_error)
        overrides.pop("max_episode_steps", None)
        self.num_envs = int(num_envs)
        self._preset = preset
        self._overrides = dict(overrides)
        self.config, _ = episode_config(preset, self._overrides, None)
        self._base_config = self.config  # the episode without reset options (checked once, here)
        self.dt = float(dt)
        self.substeps = substeps
        self.max_torque = float(max_torque)
        self.single_action_space = spaces.Box(-self.max_torque, self.max_torque, shape=(4,), dtype=np.float32)
        self.single_observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._b = RobotBatch(self.num_envs, dt=self.dt, substeps=substeps, action_bound=self.max_torque,
                             reward_weights=reward_weights, max_position_error=max_position_error,
                             max_heading_error=max_heading_error)
        self._rngs: list[np.random.Generator] | None = None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._started = False

    def _check_seeds(self, seed: int | Sequence[int] | None) -> list[int] | None:
        """The seed of each sub-env (None: keep the generators), checked; nothing is changed."""
        if seed is None:
            return None
        if isinstance(seed, np.ndarray) and seed.ndim == 0:  # np.array(4): one seed, like 4
            seed = seed[()]
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, (bool, np.bool_)):
            check_seed("seed", seed)
            return [int(seed) + i for i in range(self.num_envs)]
        if not is_ordered(seed) or len(seed) != self.num_envs:
            raise ValueError(f"seed must be None, an integer >= 0 or {self.num_envs} integers >= 0, got {show(seed)}")
        return [check_seed(f"seed[{i}]", s) for i, s in enumerate(seed)]

    def _seed(self, seeds: list[int] | None, rows: np.ndarray) -> None:
        """Seed the generators of ``rows`` (Gymnasium's vector envs: a row that is not reset keeps its stream)."""
        if self._rngs is None:
            self._rngs = [seeding.np_random()[0] for _ in range(self.num_envs)]
        if seeds is None:
            return
        for i in rows:
            self._rngs[i] = seeding.np_random(seeds[i])[0]
        if 0 in rows:
            self._np_random, self._np_random_seed = self._rngs[0], seeds[0]

    def reset(self, *, seed: int | Sequence[int] | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        # Atomic: every row's config is checked first (the checks make its draw infallible), and only
        # then are the generators seeded and the rows reset; a rejected reset changes nothing.
        seeds = self._check_seeds(seed)
        options = check_mapping("options", options, "a dict of reset options")
        mask = options.pop("reset_mask", None)
        per_env = options.pop("env_options", None)
        if mask is None:
            idx = np.arange(self.num_envs)
        else:
            m = np.asarray(mask)
            if m.shape != (self.num_envs,) or m.dtype.kind not in "biu" or not np.all((m == 0) | (m == 1)):
                raise ValueError(f"reset_mask must be {self.num_envs} booleans, got {show(mask)}")
            idx = np.flatnonzero(m)
        if per_env is None:
            # options is a dict here; without any, the constructor's config (checked there) is the episode's
            if options:
                cfg, init = episode_config(self._preset, self._overrides, options)
            else:
                cfg, init = self._base_config, None
            rows = None
        else:
            if not is_ordered(per_env):
                raise ValueError(f"env_options must be a list of {self.num_envs} option dicts, got {show(per_env)}")
            per_env = list(per_env)
            if len(per_env) != self.num_envs:
                raise ValueError(f"env_options must hold {self.num_envs} option dicts (one per sub-env), "
                                 f"got {len(per_env)}")
            rows, chosen = [], set(idx.tolist())
            for i in range(self.num_envs):  # every row's options are checked, also those the mask leaves
                row = check_mapping(f"env_options[{i}]", per_env[i], "a dict of reset options")
                try:
                    checked = episode_config(self._preset, self._overrides, {**options, **row})
                except ValueError as err:
                    raise ValueError(f"env_options[{i}]: {err}") from None
                if i in chosen:
                    rows.append(checked)
        self._b.renew_outputs(keep=True)  # the arrays the last step returned stay as they were
        self._seed(seeds, idx)
        if rows is None:
            self._b.reset_rows(idx, cfg, self._rngs, init)
            self.config = cfg
        else:
            for i, (cfg_i, init_i) in zip(idx, rows):
                self._b.reset_rows(np.array([i]), cfg_i, self._rngs, init_i)
        self._autoreset[idx] = False
        self._started = True
        return self._b.obs.copy(), {"t": self._b.t.copy(), "state": self._b.state.copy()}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = real_array("actions", actions, "real wheel torques [N·m]")  # no silent conversion
        if a.shape != (self.num_envs, 4):
            raise ValueError(f"actions must have shape ({self.num_envs}, 4) (wheel torques [N·m]), got {a.shape}")
        b = self._b
        # the kernel is compiled for one action type only, the single env's (float32 → float64 is exact)
        np.copyto(b.action, a, casting="unsafe")
        resetting = self._autoreset
        # What does not depend on the step is made before it: numpy calls right after the kernel run
        # slower (it has pushed their code and data out of the caches).
        stepped = ~resetting  # the robots stepped (the kernel's active mask) and the info's mask
        everyone = np.ones(self.num_envs, dtype=bool)
        any_reset = bool(resetting.any())
        # Every row is written below (stepped by the kernel or reset), so the per-step outputs go into
        # new arrays that are handed to the caller as they are: nothing returned is ever written again.
        previous = b.renew_outputs(keep=False)
        try:
            b.step(b.action, stepped)
        except ValueError:
            b.restore_outputs(previous)
            raise
        if any_reset:
            # a reset row gets reward 0, is neither terminated nor truncated (k = 0 < n_steps)
            cfg, init = episode_config(self._preset, self._overrides, None)
            b.reset_rows(np.flatnonzero(resetting), cfg, self._rngs, init)
        terminated = b.diverged
        truncated = b.k >= b.n_steps
        self._autoreset = terminated | truncated
        terms = b.terms
        # one literal, every key with its "_" mask (this runs every step)
        info = {"t": b.t.copy(), "state": b.state.copy(), "qdd": b.qdd, "tau_applied": b.tau_prev.copy(),
                "tau_disturbance": b.tau_dist, "error": b.err, "r_tracking": terms[:, 0], "r_effort": terms[:, 1],
                "r_smoothness": terms[:, 2], "_t": everyone, "_state": everyone, "_qdd": stepped,
                "_tau_applied": everyone, "_tau_disturbance": stepped, "_error": stepped, "_r_tracking": stepped,
                "_r_effort": stepped, "_r_smoothness": stepped}
        return b.obs, b.reward, terminated, truncated, info

    # -- read-only views of the batch (copies) -----------------------------------------------------
    @property
    def episode_steps(self) -> np.ndarray:
        """Length of each robot's current episode in control steps (N,), a copy."""
        return self._b.n_steps.copy()

    @property
    def plant_rows(self) -> np.ndarray:
        """Packed true parameters of each robot's current episode (N, N_PARAMS), a copy."""
        return self._b.plant.copy()

    # -- conveniences ----------------------------------------------------------------------------
    @property
    def true_params(self) -> list[RobotParams]:
        """The true parameters of each robot's current episode."""
        return [RobotParams.from_array(row) for row in self._b.plant]

    @property
    def states(self) -> np.ndarray:
        """True states (N, 6), a copy."""
        return self._b.state.copy()

    @property
    def reference_rows(self) -> np.ndarray:
        """Packed references (N, N_REF), a copy."""
        return self._b.ref.copy()

    @property
    def reference_names(self) -> list[str]:
        """Name of each robot's current reference."""
        return list(self._b.ref_names)

