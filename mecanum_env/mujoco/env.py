"""MecanumTrackMuJoCo-v0: the MecanumTrack-v0 task on a MuJoCo plant with passive rollers."""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Any

import numba as nb
import numpy as np
from numba import types
from numba.extending import intrinsic

from ..jit import kernel
from ..optional import try_import
from ..core import score_external_work, workspace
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


# The step's arrays reach its kernels through one int64 table of (address, rows, columns), one row per
# array in the order of _SLOTS: numba's dispatcher types and unboxes every argument at each call, and
# for the 24 arrays of a step that cost more than everything else the environment adds to mj_step
# (docs/mujoco.md §4). The table is written from the arrays themselves at a reset that brings another
# plant (the batch's and the env's own arrays stay the same for its lifetime), and the environment
# holds the arrays for as long as the table is used.
_SLOTS = (("qpos", np.float64), ("qvel", np.float64), ("ctrl", np.float64), ("phi", np.float64),
          ("tau", np.float64), ("dist", np.float64), ("state", np.float64), ("t", np.float64),
          ("k", np.int64), ("qdd", np.float64), ("tau_dist", np.float64), ("ref", np.float64),
          ("nstd", np.float64), ("key", np.uint64), ("tau_prev", np.float64), ("w", np.float64),
          ("obs", np.float32), ("terms", np.float64), ("err", np.float64), ("diverged", np.bool_),
          ("reward", np.float64), ("work_float", np.float64), ("work_int", np.int64), ("work_key", np.uint64))
(_QPOS, _QVEL, _CTRL, _PHI, _TAU, _DIST, _STATE, _T, _K, _QDD, _TAU_DIST, _REF, _NSTD, _KEY, _TAU_PREV, _W,
 _OBS, _TERMS, _ERR, _DIVERGED, _REWARD, _WORK_FLOAT, _WORK_INT, _WORK_KEY) = range(len(_SLOTS))


def _step_table(arrays: tuple[np.ndarray, ...]) -> np.ndarray:
    """The table (len(_SLOTS), 3) int64 of ``arrays`` (one per slot of _SLOTS, C-contiguous, of its
    dtype, 1-d or 2-d): each array's address, rows and columns (a 1-d array is one row)."""
    if len(arrays) != len(_SLOTS):
        raise ValueError(f"arrays must hold the {len(_SLOTS)} arrays of {[n for n, _ in _SLOTS]}, got {len(arrays)}")
    table = np.empty((len(_SLOTS), 3), dtype=np.int64)
    for i, ((name, dtype), a) in enumerate(zip(_SLOTS, arrays)):
        if not (isinstance(a, np.ndarray) and a.dtype == dtype and a.ndim in (1, 2) and a.flags.c_contiguous
                and a.flags.writeable):
            raise ValueError(f"{name} must be a writeable C-contiguous 1-d or 2-d {np.dtype(dtype)} array, got "
                             f"{type(a).__name__} {getattr(a, 'dtype', '')} {getattr(a, 'shape', '')}")
        rows, cols = (1, a.shape[0]) if a.ndim == 1 else a.shape
        table[i] = a.ctypes.data, rows, cols
    return table


@intrinsic
def _pointer(typingctx: Any, address: Any, dtype: Any) -> Any:
    """The ``dtype`` pointer at the integer ``address``."""
    if not (isinstance(address, types.Integer) and isinstance(dtype, types.NumberClass)):
        return None
    sig = types.CPointer(dtype.dtype)(address, dtype)

    def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
        return builder.inttoptr(args[0], context.get_value_type(sig.return_type))

    return sig, codegen


@kernel(inline="always", cache=True, nogil=True)
def _rows(table: np.ndarray, slot: int, dtype: Any) -> np.ndarray:
    """The 2-d array of ``slot`` of the step table (rows, columns)."""
    return nb.carray(_pointer(table[slot, 0], dtype), (table[slot, 1], table[slot, 2]))


@kernel(inline="always", cache=True, nogil=True)
def _row(table: np.ndarray, slot: int, dtype: Any) -> np.ndarray:
    """The 1-d array of ``slot`` of the step table (columns)."""
    return nb.carray(_pointer(table[slot, 0], dtype), table[slot, 2])


# The step's kernels keep the GIL: they run for about a microsecond, less than releasing and taking
# it back costs (mj_step, which runs for tens of microseconds, releases it).
@kernel(cache=True)
def _drive(a: np.ndarray, limit: float, has_dist: bool, table: np.ndarray) -> bool:
    """Clip the action ``a`` (4,) to ±``limit`` into ``tau[0]`` and set the motors' ``ctrl`` to τ + τ_d(t)
    (arrays of the step ``table``, t its time).

    Returns False (and changes nothing) if ``a`` is not finite.
    """
    for c in range(4):
        if not math.isfinite(a[c]):
            return False
    tau = _rows(table, _TAU, np.float64)
    for c in range(4):
        tau[0, c] = min(max(a[c], -limit), limit)
    _set_motors(has_dist, _rows(table, _DIST, np.float64), _row(table, _T, np.float64)[0], tau,
                _row(table, _CTRL, np.float64))
    return True


@kernel(cache=True)
def _motors(has_dist: bool, t: float, table: np.ndarray) -> None:
    """The motors' ``ctrl`` = τ + τ_d at time ``t`` [s] (arrays of the step ``table``)."""
    _set_motors(has_dist, _rows(table, _DIST, np.float64), t, _rows(table, _TAU, np.float64),
                _row(table, _CTRL, np.float64))


@kernel(inline="always", cache=True, nogil=True)
def _set_motors(has_dist: bool, dist: np.ndarray, t: float, tau: np.ndarray, ctrl: np.ndarray) -> None:
    """The motors' ``ctrl`` (4,) = τ (``tau[0]``) + τ_d of disturbance row 0 at time ``t`` [s] [N·m]."""
    if has_dist:
        d = dist_point(dist, 0, t)
        for c in range(4):
            ctrl[c] = tau[0, c] + d[c]
    else:
        for c in range(4):
            ctrl[c] = tau[0, c]


@kernel(cache=True, error_model="numpy")
def _finish(dt: float, has_dist: bool, table: np.ndarray) -> None:
    """The end of a period: robot 0's planar state from MuJoCo's ``qpos``/``qvel``, its mean acceleration,
    τ_d at the new time and :func:`~mecanum_env.core.score_external_work`'s bookkeeping (arrays of the
    step ``table``).

    ``phi`` (1,) holds the continuous heading [rad], carried from step to step.
    """
    f8 = np.float64
    qpos, qvel, phi = _row(table, _QPOS, f8), _row(table, _QVEL, f8), _row(table, _PHI, f8)
    state, t, k = _rows(table, _STATE, f8), _row(table, _T, f8), _row(table, _K, np.int64)
    qdd, tau_dist = _rows(table, _QDD, f8), _rows(table, _TAU_DIST, f8)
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
        d = dist_point(_rows(table, _DIST, f8), 0, t[0])
        for c in range(4):
            tau_dist[0, c] = d[c]
    else:
        for c in range(4):
            tau_dist[0, c] = 0.0
    score_external_work(_IDX0, _rows(table, _TAU, f8), state, t, k, _rows(table, _REF, f8),
                        _rows(table, _NSTD, f8), _row(table, _KEY, np.uint64), _rows(table, _TAU_PREV, f8),
                        _row(table, _W, f8), _rows(table, _OBS, np.float32), _rows(table, _TERMS, f8),
                        _rows(table, _ERR, f8), _row(table, _DIVERGED, np.bool_), _row(table, _REWARD, f8),
                        _row(table, _WORK_FLOAT, f8), _row(table, _WORK_INT, np.int64),
                        _row(table, _WORK_KEY, np.uint64))


class _Plant:
    """One compiled model with its data, index arrays, the settled state it resets from and the params
    last written into it (``params``, their row; ``robot``, those params)."""

    def __init__(self, params: RobotParams, opts: MuJoCoOptions, timestep: float) -> None:
        self.model = compile_model(params, opts, timestep=timestep)
        self.data = mujoco.MjData(self.model)
        self.index = model_index(self.model, opts.n_rollers)
        self.params = params.to_array()
        self.robot = RobotParams.from_array(self.params)  # the params of that row, as set_params returns them
        geo = opts.geometry(params.wheel_radius)
        self._envelope = functools.partial(geo.envelope, opts.n_rollers, opts.roller_angle)
        self._envelope0 = float(np.mean(self._envelope(np.zeros(4))))
        self._views()
        self.settled = self._settle(SETTLE_TIME, self.model.qpos0.copy())

    def _views(self) -> None:
        # the views MuJoCo's arrays give stay valid with the data: fetched once, not per step
        self.qpos, self.qvel, self.ctrl = self.data.qpos, self.data.qvel, self.data.ctrl

    def __setstate__(self, state: dict[str, Any]) -> None:
        # a copy's views are of its own data (copied, they would be arrays of their own, unseen by MuJoCo)
        self.__dict__.update(state)
        self._views()

    def set_params(self, row: np.ndarray, opts: MuJoCoOptions) -> RobotParams:
        """Write the plant's parameter row (``RobotBatch.plant[i]``) into the model unless it is there already."""
        if np.array_equal(row, self.params):
            return self.robot
        params = RobotParams.from_array(row)
        self.params = np.full_like(row, np.nan)  # a write that raises leaves a model to rewrite
        set_params(self.model, params, opts, index=self.index, scratch=self.data)
        self.params, self.robot = row.copy(), params
        return params

    def _settle(self, duration: float, qpos: np.ndarray) -> np.ndarray:
        """Let the robot settle at rest from ``qpos`` for ``duration`` s; the settled ``qpos``."""
        model, data = self.model, self.data
        mujoco.mj_resetData(model, data)
        data.qpos[:] = qpos
        mujoco.mj_step(model, data, nstep=max(1, round(duration / model.opt.timestep)))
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
        self._work = workspace()[:3]  # score_external_work's scratch
        self._table_arrays: tuple[np.ndarray, ...] = ()
        self._table = np.zeros((len(_SLOTS), 3), dtype=np.int64)  # written by _bind_step at a reset
        self._bound: _Plant | None = None  # the plant whose arrays the table holds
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
        self._bind_step()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self._action(action)
        table, plant = self._table, self._plant
        if not _drive(a, self._limit, self._has_dist, table):
            raise ValueError(f"action must be finite wheel torques [N·m]; robot 0 got {a.tolist()}")
        model, data = plant.model, plant.data
        mujoco.mj_step(model, data)
        if self.substeps > 1:
            t0, h = self._b.t.item(0), self.dt / self.substeps  # the period's start: _finish advances t
            for j in range(1, self.substeps):
                _motors(self._has_dist, t0 + j * h, table)
                mujoco.mj_step(model, data)
        _finish(self.dt, self._has_dist, table)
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
    def _bind_step(self) -> None:
        """Write the step's table of the current plant's and batch's arrays, where the plant is another
        than the one it holds (the batch's arrays are the env's for its lifetime; a copy or an
        unpickled env has arrays of its own and writes its table anew)."""
        p, b = self._plant, self._b
        if p is self._bound:
            return
        # held here for as long as the table of their addresses is used
        self._table_arrays = (p.qpos, p.qvel, p.ctrl, self._phi, self._tau, b.dist, b.state, b.t, b.k, b.qdd,
                              b.tau_dist, b.ref, b.nstd, b.key, b.tau_prev, b.w, b.obs, b.terms, b.err, b.diverged,
                              b.reward, *self._work)
        self._table = _step_table(self._table_arrays)
        self._bound = p

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        if self._plant is not None:
            self._bound = None
            self._bind_step()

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
