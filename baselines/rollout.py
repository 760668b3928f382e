"""Closed-loop rollouts of any policy with SB3's ``predict`` on the native vector env.

One call runs one episode per seed, all seeds as one batch of the vector env, and records what the
metrics and plots need. Every policy evaluated on the same ``(env_kwargs, options, seeds)`` sees the
same realisation of each scenario (parameters, disturbance, noise stream, reference): comparisons
between policies are paired.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

import mecanum_env  # noqa: F401  (registers MecanumTrack-v0)
from mecanum_env import ENV_ID

__all__ = ["Rollout", "rollout", "PredictPolicy", "RECORDABLE"]

#: What :func:`rollout` can record per step, and the width of each.
RECORDABLE: dict[str, int] = {"state": 6, "error": 3, "tau": 4, "qdd": 3, "tau_disturbance": 4, "q_ref": 3,
                              "obs": 19, "reward": 0}


class PredictPolicy(Protocol):
    """Anything with Stable-Baselines3's ``predict`` signature.

    A policy may also define ``bind_env(vector_env)``; :func:`rollout` calls it after the reset, so
    that a model-based reference (computed torque) can read each episode's true parameters.
    """

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]: ...


@dataclass
class Rollout:
    """Recorded closed-loop episodes, one per seed (time axis first).

    Attributes:
        dt: Control period [s].
        seeds: The seed of each episode, shape (N,).
        t: Sample times [s], shape (T,): sample k is taken after control step k, at (k + 1)·dt.
        length: Valid samples of each episode, shape (N,) (< T where it diverged).
        diverged: Whether each episode ended by divergence, shape (N,).
        data: Recorded arrays, ``name -> (T, N, width)`` (``reward``: (T, N)); samples past
            ``length`` are NaN.
        components: The controller's ``components`` per step, ``name -> (T, N, ...)`` (if recorded).
        reference_names: Reference of each episode.
        params: True plant parameters of each episode (packed rows, (N, N_PARAMS)).
        initial_state: True initial state of each episode, shape (N, 6).
    """

    dt: float
    seeds: np.ndarray
    t: np.ndarray
    length: np.ndarray
    diverged: np.ndarray
    data: dict[str, np.ndarray]
    components: dict[str, np.ndarray] = field(default_factory=dict)
    reference_names: list[str] = field(default_factory=list)
    params: np.ndarray | None = None
    initial_state: np.ndarray | None = None

    @property
    def valid(self) -> np.ndarray:
        """Mask of valid samples, shape (T, N)."""
        return np.arange(self.t.shape[0])[:, None] < self.length[None, :]

    def __getitem__(self, name: str) -> np.ndarray:
        if name in self.data:
            return self.data[name]
        if name in self.components:
            return self.components[name]
        raise KeyError(f"{name!r} was not recorded; recorded: {sorted(self.data) + sorted(self.components)}")


def _controller_components(policy: Any) -> Mapping[str, np.ndarray] | None:
    ctrl = getattr(policy, "controller", None)
    comps = getattr(ctrl, "components", None)
    return comps if isinstance(comps, Mapping) else None


class _Recorder:
    """The per-step arrays of one rollout: what :func:`rollout` keeps of each step, NaN past an episode's end."""

    def __init__(self, record: Sequence[str], record_components: bool | Sequence[str], steps: int, n: int,
                 dtype: type) -> None:
        self._steps, self._dtype, self._which = steps, dtype, record_components
        self.data: dict[str, np.ndarray] = {}
        for key in record:  # written step by step; what no step writes is set to NaN in trimmed()
            width = RECORDABLE[key]
            self.data[key] = np.empty((steps, n) if width == 0 else (steps, n, width), dtype=dtype)
        self.components: dict[str, np.ndarray] = {}

    def store(self, k: int, rows: slice | np.ndarray, obs: np.ndarray, reward: np.ndarray,
              info: Mapping[str, Any], policy: Any) -> None:
        """Keep step ``k`` of the robots ``rows`` (the env's outputs after it, and the controller's components)."""
        for key, arr in self.data.items():
            if key == "reward":
                src = reward
            elif key == "obs":
                src = obs
            elif key == "tau":
                src = info["tau_applied"]
            elif key == "q_ref":
                src = obs[:, 6:9]
            else:
                src = info[key]
            arr[k, rows] = src[rows]
        if not self._which:
            return
        cs = _controller_components(policy) or {}
        for name in (cs.keys() if self._which is True else self._which):
            if name not in cs:
                continue
            v = np.asarray(cs[name])
            if name not in self.components:
                self.components[name] = np.empty((self._steps,) + v.shape, dtype=self._dtype)
                self.components[name][:k] = np.nan  # a component that appears late
            self.components[name][k, rows] = v[rows]
        for name, arr in self.components.items():
            if name not in cs:  # one that a step does not give
                arr[k] = np.nan

    def trimmed(self, steps: int, length: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """The recordings of the first ``steps`` steps, NaN past each episode's ``length``: (data, components)."""
        data = {key: arr[:steps] for key, arr in self.data.items()}
        comps = {key: arr[:steps] for key, arr in self.components.items()}
        for i in np.flatnonzero(length < steps):
            for arr in (*data.values(), *comps.values()):
                arr[length[i]:, i] = np.nan
        return data, comps


def rollout(policy: PredictPolicy, *, seeds: Sequence[int], env_kwargs: Mapping[str, Any] | None = None,
            options: Mapping[str, Any] | None = None, env_options: Sequence[Mapping[str, Any]] | None = None,
            duration: float | None = None,
            record: Sequence[str] = ("state", "error", "tau", "qdd", "tau_disturbance", "q_ref"),
            record_components: bool | Sequence[str] = True, dtype: type = np.float32,
            deterministic: bool = True, progress: Callable[[int], None] | None = None) -> Rollout:
    """Run one episode per seed of ``policy`` on MecanumTrack-v0's vector env.

    Args:
        policy: Has ``predict(obs, state, episode_start, deterministic)`` (a scripted controller
            policy, an SB3 model, ...). Called once per control step on the whole batch (N, 19).
        seeds: One seed per episode; episode i is exactly ``gym.make(...).reset(seed=seeds[i])``.
        env_kwargs: Keyword arguments of the env (``preset``, ``dt``, scenario overrides, ...).
        options: ``reset(options=...)`` for every episode.
        env_options: Per-episode options (one dict per seed), merged over ``options``: one batch can
            mix presets, references and parameters.
        duration: Episode length [s]; overrides ``env_kwargs``' ``duration``.
        record: Which per-step arrays to keep (keys of :data:`RECORDABLE`).
        record_components: Record the controller's ``components`` (all, or the names given).
        dtype: Storage dtype of the recordings.
        deterministic: Passed to ``predict``.
        progress: Called with the number of steps done, every 1000 steps.

    Returns:
        A :class:`Rollout`.
    """
    seeds = np.asarray(list(seeds), dtype=np.int64)
    if seeds.ndim != 1 or seeds.size == 0:
        raise ValueError(f"seeds must be a non-empty sequence of ints, got shape {seeds.shape}")
    unknown = set(record) - set(RECORDABLE)
    if unknown:
        raise ValueError(f"unknown record key(s) {sorted(unknown)}; valid: {sorted(RECORDABLE)}")
    kwargs = dict(env_kwargs or {})
    if duration is not None:
        kwargs["duration"] = float(duration)
    n = int(seeds.size)
    env = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)
    try:
        opts = dict(options or {})
        if env_options is not None:
            if len(env_options) != n:
                raise ValueError(f"env_options must hold one dict per seed ({n}), got {len(env_options)}")
            opts["env_options"] = list(env_options)
        obs, _ = env.reset(seed=[int(s) for s in seeds], options=opts or None)
        base = env.unwrapped if hasattr(env, "unwrapped") else env
        bind = getattr(policy, "bind_env", None)
        if callable(bind):  # model-based references read the true plant of each episode
            bind(base)
        steps = int(base.episode_steps.max())
        dt = float(base.dt)
        initial_state = base.states
        params = base.plant_rows
        ref_names = base.reference_names
        rec = _Recorder(record, record_components, steps, n, dtype)
        length = np.full(n, steps, dtype=np.int64)
        diverged = np.zeros(n, dtype=bool)
        alive = np.ones(n, dtype=bool)
        episode_start = np.ones(n, dtype=bool)
        state = None
        for k in range(steps):
            action, state = policy.predict(obs, state=state, episode_start=episode_start,
                                           deterministic=deterministic)
            episode_start[:] = False
            obs, reward, term, trunc, info = env.step(action)
            rec.store(k, slice(None) if alive.all() else alive, obs, reward, info, policy)  # plain copies while all run
            ended = alive & (term | trunc)
            if ended.any():
                length[ended] = k + 1
                diverged[ended & term] = True
                alive &= ~ended
            if progress is not None and (k + 1) % 1000 == 0:
                progress(k + 1)
            if not alive.any():
                steps = k + 1
                break
        t = (np.arange(steps) + 1) * dt
        data, comps = rec.trimmed(steps, length)
    finally:
        env.close()
    return Rollout(dt=dt, seeds=seeds, t=t, length=length, diverged=diverged, data=data, components=comps,
                   reference_names=ref_names, params=params, initial_state=initial_state)
