"""Stable-Baselines3's ``VecEnv`` over the native batch: N robots, one compiled call per step.

:class:`MecanumTrackSB3VecEnv` gives SB3 (PPO, SAC, ``VecNormalize``, ``VecMonitor``,
``VecVideoRecorder``, ``evaluate_policy``) the native :class:`~mecanum_env.vector_env.MecanumTrackVectorEnv`
instead of N Python envs behind ``make_vec_env``::

    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor
    from mecanum_env.sb3 import MecanumTrackSB3VecEnv

    venv = VecMonitor(MecanumTrackSB3VecEnv(16, preset="randomized", duration=5.0, unit_actions=True))
    PPO("MlpPolicy", venv, seed=0).learn(100_000)

Row ``i`` is exactly ``gym.make("MecanumTrack-v0", **env_kwargs)`` reset with seed ``s + i`` after
``seed(s)`` (SB3's convention, as ``DummyVecEnv`` seeds its envs), so its episodes are bit-identical
to those of ``make_vec_env`` with the same seed. SB3's autoreset: the step that ends an episode
returns the next episode's first observation, with ``terminal_observation`` and
``TimeLimit.truncated`` in that row's info.

Requires the ``rl`` extra (``pip install 'mecanum-track[rl]'``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from ._imports import try_import
from .render import render_frame
from .vector_env import MecanumTrackVectorEnv

with try_import("stable-baselines3", extra="rl") as _sb3:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

__all__ = ["INFO_KEYS", "MecanumTrackSB3VecEnv"]

#: Per-step infos the native env reports, which :class:`MecanumTrackSB3VecEnv` can copy into SB3's.
INFO_KEYS: tuple[str, ...] = ("t", "state", "qdd", "tau_applied", "tau_disturbance", "error", "r_tracking",
                              "r_effort", "r_smoothness")

_Base: type = VecEnv if _sb3.is_successful() else object


class MecanumTrackSB3VecEnv(_Base):  # type: ignore[misc,valid-type]
    """N MecanumTrack-v0 robots as one SB3 ``VecEnv`` (see the module docstring).

    Args:
        num_envs: Number of robots, >= 1.
        unit_actions: Take actions in [-1, 1] and scale them to [-max_torque, max_torque] N·m (what
            ``gymnasium.wrappers.RescaleAction(env, -1, 1)`` does to a single env); otherwise the action
            space is the env's torque box.
        info_keys: Per-step infos to copy from the native env into each row's info dict (a subset of
            :data:`INFO_KEYS`; each key costs about N dict insertions per step). Episode ends always
            carry ``terminal_observation``; every step carries ``TimeLimit.truncated`` (as in SB3's own VecEnvs).
        render_mode: ``None`` or ``"rgb_array"``: :meth:`render` tiles every robot's top-down frame
            (about 3 ms per robot and frame); the trails are recorded only in this mode.
            ``metadata["render_fps"]`` is ``1/dt``, so SB3's ``VecVideoRecorder`` clips play in real time.
        **env_kwargs: As for ``gym.make("MecanumTrack-v0", ...)``: ``preset``, ``dt``, ``max_torque``,
            ``reward_weights``, any :class:`~mecanum_env.scenarios.ScenarioConfig` field (``duration``, ...).

    Raises:
        ImportError: Stable-Baselines3 is not installed (names the extra).
        ValueError: A bad argument (one line naming it).
    """

    def __init__(self, num_envs: int, *, unit_actions: bool = False, info_keys: Sequence[str] = (),
                 render_mode: str | None = None, **env_kwargs: Any) -> None:
        _sb3.check()
        unknown = sorted(set(info_keys) - set(INFO_KEYS))
        if unknown:
            raise ValueError(f"info_keys must be a subset of {list(INFO_KEYS)}, got unknown {unknown}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self._venv = MecanumTrackVectorEnv(num_envs, **env_kwargs)
        self._render = render_mode
        self._unit = bool(unit_actions)
        self._info_keys = tuple(info_keys)
        self._env_kwargs = dict(env_kwargs)
        v = self._venv
        bound = v.max_torque
        act = (spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32) if self._unit else v.single_action_space)
        super().__init__(v.num_envs, v.single_observation_space, act)
        self.metadata["render_fps"] = 1.0 / v.dt  # one frame per control period, as the single env
        self._scale = bound
        self._actions: np.ndarray | None = None
        self._started = False
        self._t = np.zeros(self.num_envs)
        self._trails: list[list[tuple[float, float]]] = [[] for _ in range(self.num_envs)]

    # -- the native env and its settings ----------------------------------------------------------
    @property
    def vector_env(self) -> MecanumTrackVectorEnv:
        """The native vector env underneath (Gymnasium API; stepping it directly desynchronises this one)."""
        return self._venv

    @property
    def render_mode(self) -> str | None:
        """``None`` or ``"rgb_array"``."""
        return self._render

    @render_mode.setter
    def render_mode(self, value: str | None) -> None:
        # VecEnv.__init__ assigns the mode it read through get_attr, which is this one
        if value != self._render:
            raise ValueError(f"render_mode is fixed at construction ({self._render!r})")

    # -- SB3 VecEnv API ---------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        seeds = self._seeds
        if all(s is None for s in seeds):
            seed = None
        elif any(s is None for s in seeds):
            raise ValueError("seed() must give every robot a seed (or none)")
        else:
            seed = [int(s) for s in seeds]
        options: dict[str, Any] | None = None
        if any(self._options):
            options = {"env_options": [dict(o) for o in self._options]}
        obs, info = self._venv.reset(seed=seed, options=options)
        self._reset_seeds()
        self._reset_options()
        self._t = info["t"].copy()
        self.reset_infos = [{"t": float(info["t"][i]), "state": info["state"][i].copy()}
                            for i in range(self.num_envs)]
        if self._render is not None:
            self._trails = [[(float(s[0]), float(s[1]))] for s in info["state"]]
        self._started = True
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(self._actions, dtype=np.float32).reshape(self.num_envs, -1)
        if self._unit:
            a = np.clip(a, -1.0, 1.0) * np.float32(self._scale)
        obs, reward, terminated, truncated, info = self._venv.step(a)
        dones = terminated | truncated
        # SB3's own VecEnvs flag every step's info (False unless a time limit ended the episode)
        limit = (truncated & ~terminated).tolist()
        infos: list[dict[str, Any]] = [{"TimeLimit.truncated": lim} for lim in limit]
        for key in self._info_keys:
            vals = info[key]
            rows = vals.tolist() if vals.ndim == 1 else list(vals)
            for i in range(self.num_envs):
                infos[i][key] = rows[i]
        self._t = info["t"]
        if self._render is not None:
            for i, s in enumerate(info["state"]):
                self._trails[i].append((float(s[0]), float(s[1])))
        if dones.any():
            idx = np.flatnonzero(dones)
            for i in idx:
                infos[i]["terminal_observation"] = obs[i].copy()
            # the native env would reset these rows on the next step; SB3 wants their new episode now
            obs, rinfo = self._venv.reset(options={"reset_mask": dones})
            self._t = rinfo["t"].copy()
            for i in idx:
                self.reset_infos[i] = {"t": 0.0, "state": rinfo["state"][i].copy()}
                if self._render is not None:
                    self._trails[i] = [(float(rinfo["state"][i, 0]), float(rinfo["state"][i, 1]))]
        return obs, reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self._venv.close()

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds of the next reset: robot ``i`` gets ``seed + i`` (SB3's convention)."""
        return super().seed(seed)

    def _rows(self, value: Any, indices: VecEnvIndices) -> list[Any]:
        idx = list(self._get_indices(indices))
        n = self.num_envs
        if isinstance(value, (list, tuple, np.ndarray)) and len(value) == n:
            return [value[i] for i in idx]
        return [value for _ in idx]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """An attribute of each robot: its own entry where the native env has one per robot (e.g.
        ``true_params``, ``reference_names``, ``states``), else the shared value (``dt``, ``config``, ...)."""
        if attr_name == "render_mode":
            return self._rows(self._render, indices)
        if attr_name in ("unwrapped", "vector_env"):
            return self._rows(self._venv, indices)
        return self._rows(getattr(self._venv, attr_name), indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the native env; the robots share it, so ``indices`` must cover all."""
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError("indices must cover every robot: the robots share the native env's attributes")
        setattr(self._venv, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of the native env once (it acts on every robot); its result is split per robot
        as in :meth:`get_attr`."""
        if method_name == "render":
            return self._rows(list(self.get_images()), indices)
        result = getattr(self._venv, method_name)(*method_args, **method_kwargs)
        return self._rows(result, indices)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """No Gymnasium wrapper sits between SB3 and the robots (use SB3's ``VecMonitor``, not ``Monitor``)."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """Each robot's top-down frame (``render_mode="rgb_array"``), else ``None`` per robot."""
        if self._render is None:
            return [None for _ in range(self.num_envs)]
        v = self._venv
        states, refs, params = v.states, v.reference_rows, v.true_params
        return [render_frame(states[i], refs[i], float(self._t[i]), self._trails[i], params[i])
                for i in range(self.num_envs)]

    def __repr__(self) -> str:
        kw = ", ".join(f"{k}={val!r}" for k, val in self._env_kwargs.items())
        return f"MecanumTrackSB3VecEnv(num_envs={self.num_envs}{', ' + kw if kw else ''})"

