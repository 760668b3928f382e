"""MecanumTrackMuJoCo-v0: the MecanumTrack-v0 task on a MuJoCo plant with passive rollers."""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..jit import kernel
from ..optional import try_import
from ..core import score_external
from ..disturbances import dist_point
from ..dynamics import wheel_speeds
from ..env import check_env_arguments
from ..integrator import has_disturbance
from ..params import P, RobotParams
from ..scenarios import ScenarioConfig
from ..single import RENDER_MODES, SingleRobotEnv
from .model import MAX_TIMESTEP, MIN_TIMESTEP, MUJOCO_FIELDS, MuJoCoOptions, compile_model, model_index, set_params

with try_import("mujoco", extra="mujoco") as _mujoco:
    import mujoco

__all__ = ["RESETTLE_TIME", "SETTLE_TIME", "MecanumTrackMuJoCoEnv"]

#: Time the robot settles on its rollers once per compiled model, at rest with every wheel at angle 0 [s].
SETTLE_TIME = 0.2
#: Time it settles again at every reset, from that stored state with this episode's roller phases [s].
RESETTLE_TIME = 0.01
_IDX0 = np.zeros(1, dtype=np.int64)
_MODEL_CACHE_SIZE = 4


@kernel(cache=True, nogil=True)
def _drive(a: np.ndarray, limit: float, has_dist: bool, dist: np.ndarray, t: float, tau: np.ndarray,
           ctrl: np.ndarray) -> bool:
    """Clip the action ``a`` (4,) to ±``limit`` into ``tau[0]`` and set the motors' ``ctrl`` to τ + τ_d(t).

    Returns False (and changes nothing) if ``a`` is not finite.
    """
    for c in range(4):
        if not math.isfinite(a[c]):
            return False
    for c in range(4):
        tau[0, c] = min(max(a[c], -limit), limit)
    _motors(has_dist, dist, t, tau, ctrl)
    return True


@kernel(cache=True, nogil=True)
def _motors(has_dist: bool, dist: np.ndarray, t: float, tau: np.ndarray, ctrl: np.ndarray) -> None:
    """The motors' ``ctrl`` (4,) = τ (``tau[0]``) + τ_d of disturbance row 0 at time ``t`` [s] [N·m]."""
    if has_dist:
        d = dist_point(dist, 0, t)
        for c in range(4):
            ctrl[c] = tau[0, c] + d[c]
    else:
        for c in range(4):
            ctrl[c] = tau[0, c]


@kernel(cache=True, nogil=True, error_model="numpy")
def _finish(qpos: np.ndarray, qvel: np.ndarray, phi: np.ndarray, dt: float, has_dist: bool, dist: np.ndarray,
            tau: np.ndarray, state: np.ndarray, t: np.ndarray, k: np.ndarray, qdd: np.ndarray, tau_dist: np.ndarray,
            ref: np.ndarray, nstd: np.ndarray, key: np.ndarray, tau_prev: np.ndarray, w: np.ndarray,
            obs: np.ndarray, terms: np.ndarray, err: np.ndarray, diverged: np.ndarray, reward: np.ndarray) -> None:
    """The end of a period: robot 0's planar state from MuJoCo's ``qpos``/``qvel``, its mean acceleration,
    τ_d at the new time and :func:`~mecanum_env.core.score_external`'s bookkeeping.

    ``phi`` (1,) holds the continuous heading [rad], carried from step to step.
    """
    k[0] += 1
    t[0] = k[0] * dt
    s = state[0]
    v0, v1, v2 = s[3], s[4], s[5]
    w_, qx, qy, qz = qpos[3], qpos[4], qpos[5], qpos[6]
    yaw = math.atan2(2.0 * (w_ * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    phi[0] += (yaw - phi[0] + math.pi) % (2.0 * math.pi) - math.pi
    s[0], s[1], s[2] = qpos[0], qpos[1], phi[0]
    s[3], s[4] = qvel[0], qvel[1]
    # world yaw rate: the third row of the chassis' rotation applied to its body-frame angular velocity
    s[5] = (2.0 * (qx * qz - w_ * qy) * qvel[3] + 2.0 * (qy * qz + w_ * qx) * qvel[4]
            + (1.0 - 2.0 * (qx * qx + qy * qy)) * qvel[5])
    qdd[0, 0] = (s[3] - v0) / dt
    qdd[0, 1] = (s[4] - v1) / dt
    qdd[0, 2] = (s[5] - v2) / dt
    if has_dist:
        d = dist_point(dist, 0, t[0])
        for c in range(4):
            tau_dist[0, c] = d[c]
    else:
        for c in range(4):
            tau_dist[0, c] = 0.0
    score_external(_IDX0, tau, state, t, k, ref, nstd, key, tau_prev, w, obs, terms, err, diverged, reward)


class _Plant:
    """One compiled model with its data, index arrays, the settled state it resets from and the params
    last written into it."""

    def __init__(self, params: RobotParams, opts: MuJoCoOptions, timestep: float) -> None:
        self.model = compile_model(params, opts, timestep=timestep)
        self.data = mujoco.MjData(self.model)
        self.index = model_index(self.model, opts.n_rollers)
        self.params = params.to_array()
        geo = opts.geometry(params.wheel_radius)
        self._envelope = functools.partial(geo.envelope, opts.n_rollers, opts.roller_angle)
        self._envelope0 = float(np.mean(self._envelope(np.zeros(4))))
        # the views MuJoCo's arrays give stay valid with the data: fetched once, not per step
        self.qpos, self.qvel, self.ctrl = self.data.qpos, self.data.qvel, self.data.ctrl
        self.settled = self._settle(SETTLE_TIME, self.model.qpos0.copy())

    def set_params(self, row: np.ndarray, opts: MuJoCoOptions) -> RobotParams:
        """Write the plant's parameter row (``RobotBatch.plant[i]``) into the model unless it is there already."""
        params = RobotParams.from_array(row)
        if not np.array_equal(row, self.params):
            self.params = np.full_like(row, np.nan)  # a write that raises leaves a model to rewrite
            set_params(self.model, params, opts, index=self.index, scratch=self.data)
            self.params = row.copy()
        return params

    def _settle(self, duration: float, qpos: np.ndarray) -> np.ndarray:
        """Let the robot settle at rest from ``qpos`` for ``duration`` s; the settled ``qpos``."""
        model, data = self.model, self.data
        mujoco.mj_resetData(model, data)
        data.qpos[:] = qpos
        for _ in range(max(1, round(duration / model.opt.timestep))):
            mujoco.mj_step(model, data)
        return data.qpos.copy()

    def start(self, phases: np.ndarray) -> None:
        """Settle the robot with the wheels at the angles ``phases`` (4,) [rad]: from the stored settled
        state, raised by the change of the rolling envelope, for :data:`RESETTLE_TIME`."""
        q = self.settled.copy()
        idx = self.index
        q[idx.wheel_qpos] = phases
        q[idx.roller_qpos] = 0.0
        q[2] += float(np.mean(self._envelope(phases))) - self._envelope0
        self._settle(RESETTLE_TIME, q)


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
    - at every reset the wheels are turned to their roller phases (``MuJoCoOptions.roller_phases``:
      drawn from the seed by default), the robot settles on its rollers (not part of the episode:
      :data:`SETTLE_TIME` s once per compiled model, then :data:`RESETTLE_TIME` s from that state),
      then is placed at the initial pose; the initial velocity sets the chassis and the wheels (by
      eq. 1), the rollers start at rest.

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
        if not MIN_TIMESTEP <= self.timestep <= MAX_TIMESTEP:  # else every reset failed, naming no argument
            raise ValueError(f"dt/substeps (MuJoCo's physics step) must be in [{MIN_TIMESTEP:g}, {MAX_TIMESTEP:g}] s, "
                             f"got dt={self.dt!r} / substeps={self.substeps} = {self.timestep:g} s")
        mujoco_options.check_timestep(self.timestep)
        self.mujoco_options = mujoco_options
        self._tau = np.zeros((1, 4))
        self._phi = np.zeros(1)
        self._plants: dict[tuple[Any, ...], _Plant] = {}
        self._plant: _Plant | None = None
        self._episode_options = self.mujoco_options
        self._has_dist = False
        self._limit = max_torque
        self._phases = np.zeros(4)

    @property
    def timestep(self) -> float:
        """MuJoCo's physics step, dt/substeps [s]."""
        return self.dt / self.substeps

    # -- Gymnasium API ----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        # everything is checked before the generator is re-seeded or anything changes
        mj_opts = self.mujoco_options
        if isinstance(options, Mapping) and "mujoco" in options:
            mj_opts = _options(self.mujoco_options, options["mujoco"])
            mj_opts.check_timestep(self.timestep)
            options = {k: v for k, v in options.items() if k != "mujoco"}
        episode = self._episode(seed, options)
        self._episode_options = mj_opts
        return self._begin(*episode)

    def _on_reset(self) -> None:
        b = self._b
        opts = self._episode_options
        if opts.roller_phases == "random":
            # from a jumped copy of the episode's generator: deterministic per seed, and the generator
            # itself goes on as on MecanumTrack-v0 (unseeded resets draw the same scenarios on both)
            bits = self.np_random.bit_generator
            rng = np.random.Generator(bits.jumped()) if hasattr(bits, "jumped") else self.np_random
            phases = rng.uniform(0.0, 2.0 * math.pi / opts.n_rollers, 4)
        else:
            phases = np.zeros(4)
        self._phases = phases
        self._load_plant(b.plant[0], opts, b.state[0], phases)
        self._has_dist = bool(has_disturbance(b.dist, 0))
        self._limit = min(b.plant.item(0, P.TMAX), self.max_torque)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self._action(action)
        b, plant = self._b, self._plant
        t0 = b.t.item(0)
        if not _drive(a, self._limit, self._has_dist, b.dist, t0, self._tau, plant.ctrl):
            raise ValueError(f"action must be finite wheel torques [N·m]; robot 0 got {a.tolist()}")
        model, data = plant.model, plant.data
        mujoco.mj_step(model, data)
        if self.substeps > 1:
            h = self.dt / self.substeps
            for j in range(1, self.substeps):
                _motors(self._has_dist, b.dist, t0 + j * h, self._tau, plant.ctrl)
                mujoco.mj_step(model, data)
        _finish(plant.qpos, plant.qvel, self._phi, self.dt, self._has_dist, b.dist, self._tau, b.state, b.t, b.k,
                b.qdd, b.tau_dist, b.ref, b.nstd, b.key, b.tau_prev, b.w, b.obs, b.terms, b.err, b.diverged,
                b.reward)
        return self._outcome()

    # -- conveniences ----------------------------------------------------------------------------
    @property
    def model(self) -> Any:
        """The current episode's ``mujoco.MjModel`` (None before the first reset)."""
        return None if self._plant is None else self._plant.model

    @property
    def data(self) -> Any:
        """The current episode's ``mujoco.MjData`` (None before the first reset)."""
        return None if self._plant is None else self._plant.data

    @property
    def wheel_dofs(self) -> np.ndarray:
        """Indices of the four wheel joints in ``data.qvel`` (wheel order of eq. 1), a copy."""
        return np.zeros(4, dtype=np.int64) if self._plant is None else self._plant.index.wheel_dofs.copy()

    @property
    def initial_phases(self) -> np.ndarray:
        """The wheels' angles the current episode started from (its roller phases) [rad], (4,), a copy."""
        return self._phases.copy()

    @property
    def episode_options(self) -> MuJoCoOptions:
        """The MuJoCo options of the current episode."""
        return self._episode_options

    # -- internals -------------------------------------------------------------------------------
    def _load_plant(self, row: np.ndarray, opts: MuJoCoOptions, state0: np.ndarray, phases: np.ndarray) -> None:
        """Model of the plant of parameter row ``row``, settled on its rollers with the wheels at ``phases``,
        placed at ``state0``."""
        key = (float(row[P.R]), float(row[P.A]), float(row[P.B]), opts.geometry_key)
        plant = self._plants.get(key)
        if plant is None:
            if len(self._plants) >= _MODEL_CACHE_SIZE:
                self._plants.pop(next(iter(self._plants)))
            plant = self._plants[key] = _Plant(RobotParams.from_array(row), opts, self.timestep)
        params = plant.set_params(row, opts)
        self._plant = plant
        plant.start(phases)
        model, data = plant.model, plant.data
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
        data.qvel[plant.index.wheel_dofs] = wheel_speeds(state0[:3], state0[3:], params)
        data.time = 0.0
        data.qacc_warmstart[:] = 0.0
        mujoco.mj_forward(model, data)
        self._phi[0] = phi


def _options(base: MuJoCoOptions, given: MuJoCoOptions | Mapping[str, Any] | None) -> MuJoCoOptions:
    if given is None:
        return base
    if isinstance(given, MuJoCoOptions):
        return given
    if not isinstance(given, Mapping):
        raise ValueError(f"mujoco must be a MuJoCoOptions or a mapping of {list(MUJOCO_FIELDS)}, "
                         f"got {type(given).__name__}")
    return base.replace(**dict(given))
