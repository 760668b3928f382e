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

from ._imports import try_import
from .render import render_frame
from .stepper import PlantStepper, Stepper
from .vector_env import MecanumTrackVectorEnv

with try_import("stable-baselines3", extra="rl") as _sb3:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

__all__ = ["INFO_KEYS", "MecanumTrackSB3VecEnv", "StepperVecEnv", "agent_vec_env"]

#: Per-step infos the native env reports, which :class:`MecanumTrackSB3VecEnv` can copy into SB3's.
INFO_KEYS: tuple[str, ...] = ("t", "state", "qdd", "tau_applied", "tau_disturbance", "error", "r_tracking",
                              "r_effort", "r_smoothness")

_Base: type = VecEnv if _sb3.is_successful() else object


class StepperVecEnv(_Base):  # type: ignore[misc,valid-type]
    """Any :class:`~mecanum_env.stepper.Stepper` as an SB3 ``VecEnv``, with SB3's conventions.

    What ``DummyVecEnv`` does with N envs, this does with the stepper's N rows: ``seed(s)`` seeds row
    i with ``s + i`` at the next reset, ``set_options`` gives the rows their options there; the step
    that ends an episode returns the next episode's first observation, with ``terminal_observation``
    in that row's info; every step's info carries ``TimeLimit.truncated`` (True where a time limit,
    not a divergence, ended the episode); ``get_attr``, ``set_attr`` and ``env_method`` answer one
    entry per index. The rows share one object (the stepper's ``target``): an attribute set or a
    method called acts on every row, so ``set_attr`` needs ``indices`` to cover every row, and
    ``env_method`` calls the method once and hands each index its row of the result (its own entry
    where the result has one per row).

    Args:
        stepper: The rows.
        info_keys: Per-row info arrays of :meth:`Stepper.step` to copy into each row's info dict.
    """

    render_mode: str | None = None

    def __init__(self, stepper: Stepper, *, info_keys: Sequence[str] = ()) -> None:
        _sb3.check()
        self.stepper = stepper
        self._info_keys = tuple(info_keys)
        self._actions: np.ndarray | None = None
        self._started = False
        super().__init__(stepper.num_envs, stepper.observation_space, stepper.action_space)
        self.metadata["render_fps"] = 1.0 / stepper.step_period  # one frame per step: real-time clips

    # -- SB3 VecEnv API ---------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        options = [dict(o) for o in self._options] if any(self._options) else None
        obs, self.reset_infos = self.stepper.reset(list(self._seeds), options)
        self._reset_seeds()
        self._reset_options()
        self._started = True
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if not self._started:
            raise RuntimeError("call reset() before step()")
        st, n = self.stepper, self.num_envs
        reward, terminated, truncated, info = st.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{"TimeLimit.truncated": lim} for lim in (truncated & ~terminated).tolist()]
        for key in self._info_keys:
            vals = info[key]
            rows = vals.tolist() if vals.ndim == 1 else list(vals)
            for i in range(n):
                infos[i][key] = rows[i]
        if dones.any():
            final = st.final_observation()
            idx = np.flatnonzero(dones)
            for i in idx:
                infos[i]["terminal_observation"] = final[i].copy()
            for i, rinfo in zip(idx, st.restart(dones)):
                self.reset_infos[i] = rinfo
        return st.observation(), np.asarray(reward, dtype=np.float32), dones, infos

    def close(self) -> None:
        close = getattr(self.stepper.target, "close", None)
        if close is not None and self.stepper.target is not self:
            close()

    def _rows(self, value: Any, indices: VecEnvIndices) -> list[Any]:
        idx = list(self._get_indices(indices))
        if isinstance(value, (list, tuple, np.ndarray)) and len(value) == self.num_envs:
            return [value[i] for i in idx]
        return [value for _ in idx]

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """An attribute of each row: its own entry where the shared object has one per row (e.g.
        ``true_params``, ``reference_names``, ``states``), else the shared value (``dt``, ``config``, ...)."""
        if attr_name == "render_mode":
            return self._rows(self.render_mode, indices)
        if attr_name in ("unwrapped", "vector_env"):
            return self._rows(self.stepper.target, indices)
        return self._rows(getattr(self.stepper.target, attr_name), indices)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Set an attribute of the shared object; the rows share it, so ``indices`` must cover all."""
        if sorted(self._get_indices(indices)) != list(range(self.num_envs)):
            raise ValueError("indices must cover every row: the rows share one object's attributes")
        setattr(self.stepper.target, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of the shared object once (it acts on every row); its result split per index
        as in :meth:`get_attr`."""
        if method_name == "render":
            return self._rows(list(self.get_images()), indices)
        result = getattr(self.stepper.target, method_name)(*method_args, **method_kwargs)
        return self._rows(result, indices)

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        """No Gymnasium wrapper sits between SB3 and the rows (use SB3's ``VecMonitor``, not ``Monitor``)."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """No frames (None per row); :class:`MecanumTrackSB3VecEnv` renders its robots."""
        return [None for _ in range(self.num_envs)]


class MecanumTrackSB3VecEnv(StepperVecEnv):
    """N MecanumTrack-v0 robots as one SB3 ``VecEnv`` (see the module docstring).

    Args:
        num_envs: Number of robots, >= 1.
        unit_actions: Take actions in [-1, 1] and turn them into torques on [-max_torque, max_torque] N·m
            exactly as ``gymnasium.wrappers.RescaleAction(env, -1, 1)`` does to a single env (bit for bit:
            :func:`~mecanum_env.stepper.unit_torques`); otherwise the action space is the env's torque box.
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
        self._render = render_mode
        self._env_kwargs = dict(env_kwargs)
        self._plant = PlantStepper(num_envs, unit_actions=unit_actions, trails=render_mode is not None,
                                   **env_kwargs)
        super().__init__(self._plant, info_keys=info_keys)

    # -- the native env and its settings ----------------------------------------------------------
    @property
    def vector_env(self) -> MecanumTrackVectorEnv:
        """The native vector env underneath (Gymnasium API; stepping it directly desynchronises this one)."""
        return self._plant.venv

    @property
    def render_mode(self) -> str | None:
        """``None`` or ``"rgb_array"``."""
        return self._render

    @render_mode.setter
    def render_mode(self, value: str | None) -> None:
        # VecEnv.__init__ assigns the mode it read through get_attr, which is this one
        if value != self._render:
            raise ValueError(f"render_mode is fixed at construction ({self._render!r})")

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seeds of the next reset: robot ``i`` gets ``seed + i`` (SB3's convention)."""
        return super().seed(seed)

    def get_images(self) -> Sequence[np.ndarray | None]:
        """Each robot's top-down frame (``render_mode="rgb_array"``), else ``None`` per robot."""
        p = self._plant
        if self._render is None or p.trails is None:
            return [None for _ in range(self.num_envs)]
        v = p.venv
        states, refs, params = v.states, v.reference_rows, v.true_params
        return [render_frame(states[i], refs[i], float(p.t[i]), p.trails[i], params[i])
                for i in range(self.num_envs)]

    def __repr__(self) -> str:
        kw = ", ".join(f"{k}={val!r}" for k, val in self._env_kwargs.items())
        return f"MecanumTrackSB3VecEnv(num_envs={self.num_envs}{', ' + kw if kw else ''})"


def agent_vec_env(num_envs: int, **env_kwargs: Any) -> StepperVecEnv:
    """N ``MecanumTrackAgent-v0`` robots as one SB3 ``VecEnv``: row i is ``make_vec_env``'s env i, bit for bit.

    The agent-rate id batched (:func:`mecanum_env.agent_env.agent_stepper`): one compiled step per plant
    step for all N robots, instead of N Python envs behind ``DummyVecEnv``. ``env_kwargs`` as for
    ``gym.make("MecanumTrackAgent-v0", ...)``.
    """
    from .agent_env import agent_stepper

    _sb3.check()
    return StepperVecEnv(agent_stepper(num_envs, **env_kwargs), info_keys=())
