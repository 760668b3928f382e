"""MecanumTrackMuJoCo-v0: the MecanumTrack-v0 task on a MuJoCo plant with passive rollers."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .._jit import kernel
from .._imports import try_import
from ..core import score_external
from ..disturbances import dist_point
from ..dynamics import wheel_speeds
from ..env import check_env_arguments
from ..integrator import has_disturbance
from ..params import P, RobotParams
from ..scenarios import ScenarioConfig
from ..single import RENDER_MODES, SingleRobotEnv
from .model import MUJOCO_FIELDS, MuJoCoOptions, compile_model, set_params

with try_import("mujoco", extra="mujoco") as _mujoco:
    import mujoco

__all__ = ["SETTLE_TIME", "MecanumTrackMuJoCoEnv"]

#: Time the robot settles on its rollers at every reset, before the episode starts [s].
SETTLE_TIME = 0.2
_IDX0 = np.zeros(1, dtype=np.int64)
_MODEL_CACHE_SIZE = 4


@kernel(cache=True, nogil=True)
def _disturbance(rows: np.ndarray, t: float, out: np.ndarray) -> None:
    """τ_d of the four wheels of disturbance row ``rows[0]`` at time ``t`` [s] into ``out`` [N·m]."""
    out[0], out[1], out[2], out[3] = dist_point(rows, 0, t)


class MecanumTrackMuJoCoEnv(SingleRobotEnv):
    """MecanumTrack-v0 with MuJoCo as the plant: 4 wheels with passive rollers in contact with a floor.

    Observation, action, reward, ``info``, presets, episode end and every argument are those of
    :class:`mecanum_env.env.MecanumTrackEnv` (see its docstring): the same seed draws the same
    scenario (true parameters, reference, τ_d, events, initial pose, noise stream), so that a policy
    can be run on both plants on paired episodes. What differs is the physics (docs/mujoco.md):

    - the plant is the multibody of :mod:`mecanum_env.mujoco.model` (chassis with free joint, hubs,
      ``n_rollers`` passive rollers per wheel), stepped by MuJoCo (``implicitfast``) at
      ``dt/substeps`` (1 ms by default), contacts and all; the wheel torque τ + τ_d(t) is applied by
      motors on the wheel joints, τ held over the period, τ_d taken at each physics step;
    - the state is the chassis' planar pose (x, y, φ; φ continuous, not wrapped) and velocity; the
      chassis also heaves, pitches and rolls, which the observation does not show;
    - ``info["qdd"]`` is the mean acceleration over the period, (q̇(t) − q̇(t − dt))/dt;
    - at every reset the robot first settles on its rollers for :data:`SETTLE_TIME` s (not part of
      the episode), then is placed at the initial pose; the initial velocity sets the chassis and the
      wheels (by eq. 1), the rollers start at rest.

    Extra argument: ``mujoco``, a :class:`~mecanum_env.mujoco.model.MuJoCoOptions` or a mapping of
    its fields (ground friction, contact softness, rollers, ...); ``reset(options={"mujoco": {...}})``
    overrides them for one episode.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 1000.0}

    def __init__(self, *, preset: str | ScenarioConfig = "ideal", dt: float = 1e-3, substeps: int | None = None,
                 max_torque: float = 20.0, reward_weights: Mapping[str, float] | None = None,
                 max_position_error: float = 1.0, max_heading_error: float = 1.5,
                 render_mode: str | None = None, mujoco: MuJoCoOptions | Mapping[str, Any] | None = None,
                 **overrides: Any) -> None:
        _mujoco.check()
        substeps = check_env_arguments(dt=dt, substeps=substeps, max_torque=max_torque, reward_weights=reward_weights,
                                       max_position_error=max_position_error, max_heading_error=max_heading_error)
        mujoco_options = _options(MuJoCoOptions(), mujoco)
        self._setup(preset=preset, overrides=overrides, dt=dt, substeps=substeps, max_torque=max_torque,
                    reward_weights=reward_weights, max_position_error=max_position_error,
                    max_heading_error=max_heading_error, render_mode=render_mode)
        self.mujoco_options = mujoco_options
        self._tau = np.zeros((1, 4))
        self._td = np.zeros(4)
        self._models: dict[tuple[Any, ...], Any] = {}
        self._model = None
        self._data = None
        self._episode_options = self.mujoco_options
        self._wheel_dofs = np.zeros(4, dtype=np.int64)
        self._has_dist = False

    # -- Gymnasium API ----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        # everything is checked before the generator is re-seeded or anything changes
        mj_opts = self.mujoco_options
        if isinstance(options, Mapping) and "mujoco" in options:
            mj_opts = _options(self.mujoco_options, options["mujoco"])
            options = {k: v for k, v in options.items() if k != "mujoco"}
        episode = self._episode(seed, options)
        self._episode_options = mj_opts
        return self._begin(*episode)

    def _on_reset(self) -> None:
        b = self._b
        self._load_plant(RobotParams.from_array(b.plant[0]), self._episode_options, b.state[0])
        self._has_dist = bool(has_disturbance(b.dist, 0))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self._action(action)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite wheel torques [N·m]; robot 0 got {a.tolist()}")
        b, model, data = self._b, self._model, self._data
        limit = min(float(b.plant[0, P.TMAX]), self.max_torque)
        tau = self._tau
        np.clip(a, -limit, limit, out=tau[0])
        qd_start = b.state[0, 3:].copy()
        h = self.dt / self.substeps
        t0 = float(b.t[0])
        for j in range(self.substeps):
            if self._has_dist:
                _disturbance(b.dist, t0 + j * h, self._td)
                data.ctrl[:] = tau[0] + self._td
            else:
                data.ctrl[:] = tau[0]
            mujoco.mj_step(model, data)
        b.k[0] += 1
        b.t[0] = b.k[0] * self.dt
        self._read_state(b.state[0])
        b.qdd[0] = (b.state[0, 3:] - qd_start) / self.dt
        if self._has_dist:
            _disturbance(b.dist, float(b.t[0]), b.tau_dist[0])
        else:
            b.tau_dist[0] = 0.0
        score_external(_IDX0, tau, b.state, b.t, b.k, b.ref, b.nstd, b.key, b.tau_prev, b.w, b.obs, b.terms,
                       b.err, b.diverged, b.reward)
        return self._outcome()

    # -- conveniences ----------------------------------------------------------------------------
    @property
    def model(self) -> Any:
        """The current episode's ``mujoco.MjModel`` (None before the first reset)."""
        return self._model

    @property
    def data(self) -> Any:
        """The current episode's ``mujoco.MjData`` (None before the first reset)."""
        return self._data

    @property
    def wheel_dofs(self) -> np.ndarray:
        """Indices of the four wheel joints in ``data.qvel`` (wheel order of eq. 1), a copy."""
        return self._wheel_dofs.copy()

    @property
    def episode_options(self) -> MuJoCoOptions:
        """The MuJoCo options of the current episode."""
        return self._episode_options

    # -- internals -------------------------------------------------------------------------------
    def _load_plant(self, params: RobotParams, opts: MuJoCoOptions, state0: np.ndarray) -> None:
        """Model of this episode's plant, settled on its rollers, placed at ``state0``."""
        key = (params.wheel_radius, params.half_width, params.half_length, opts)
        entry = self._models.get(key)
        if entry is None:
            if len(self._models) >= _MODEL_CACHE_SIZE:
                self._models.pop(next(iter(self._models)))
            model = compile_model(params, opts, timestep=self.dt / self.substeps)
            entry = (model, mujoco.MjData(model))
            self._models[key] = entry
        model, data = entry
        set_params(model, params, opts)
        self._model, self._data = model, data
        self._wheel_dofs = np.array([model.jnt_dofadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"wheel{i}")]
                                     for i in range(1, 5)])
        mujoco.mj_resetData(model, data)
        for _ in range(max(1, round(SETTLE_TIME / model.opt.timestep))):
            mujoco.mj_step(model, data)
        x, y, phi, xd, yd, phid = (float(v) for v in state0)
        q = data.qpos
        # the settled chassis, turned to φ about the vertical and moved to (x, y)
        turn = np.array([math.cos(phi / 2), 0.0, 0.0, math.sin(phi / 2)])
        quat = np.empty(4)
        mujoco.mju_mulQuat(quat, turn, q[3:7].copy())
        q[0], q[1] = x, y
        q[3:7] = quat
        data.qvel[:] = 0.0
        data.qvel[0], data.qvel[1] = xd, yd
        data.qvel[5] = phid
        data.qvel[self._wheel_dofs] = wheel_speeds(state0[:3], state0[3:], params)
        data.time = 0.0
        data.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(model, data)
        self._phi = phi

    def _read_state(self, out: np.ndarray) -> None:
        """The chassis' planar state into ``out`` (φ continued from the last step's)."""
        q, v = self._data.qpos, self._data.qvel
        w, qx, qy, qz = q[3], q[4], q[5], q[6]
        yaw = math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        d = (yaw - self._phi + math.pi) % (2.0 * math.pi) - math.pi
        self._phi += d
        out[0], out[1], out[2] = q[0], q[1], self._phi
        out[3], out[4] = v[0], v[1]
        # world yaw rate: the third row of the chassis' rotation applied to its body-frame angular velocity
        out[5] = (2.0 * (qx * qz - w * qy) * v[3] + 2.0 * (qy * qz + w * qx) * v[4]
                  + (1.0 - 2.0 * (qx * qx + qy * qy)) * v[5])


def _options(base: MuJoCoOptions, given: MuJoCoOptions | Mapping[str, Any] | None) -> MuJoCoOptions:
    if given is None:
        return base
    if isinstance(given, MuJoCoOptions):
        return given
    if not isinstance(given, Mapping):
        raise ValueError(f"mujoco must be a MuJoCoOptions or a mapping of {list(MUJOCO_FIELDS)}, "
                         f"got {type(given).__name__}")
    return base.replace(**dict(given))
