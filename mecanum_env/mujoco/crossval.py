"""Cross-validation of the two plants: the same wheel torques on eq. 13 (MecanumTrack-v0) and on MuJoCo.

:func:`open_loop` drives both environments with one torque profile from the same initial state and
returns both trajectories; :func:`agreement` reduces them to the numbers docs/mujoco.md reports.
:data:`PROFILES` are the torque profiles used there: a slow, mixed motion in the no-slip regime, and
the cases where the plants part (slip at high torque, stiction below breakaway, roller friction).
The plots and the table are made by ``python benchmarks/mujoco_crossval.py``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from .. import ENV_ID
from . import ENV_ID as MUJOCO_ENV_ID

__all__ = ["NO_SLIP", "NO_SLIP_BOUNDS", "PROFILES", "SETTINGS", "Trajectories", "agreement", "open_loop"]

#: MuJoCo options of the no-slip regime: dry rubber on concrete (μ = 1).
NO_SLIP: dict[str, float] = {"ground_friction": 1.0}

#: The documented MuJoCo settings (docs/mujoco.md §2): the defaults, and the roller counts and contact
#: time constants of the convergence study around them.
SETTINGS: dict[str, dict[str, Any]] = {
    "default": {},
    "20 rollers": {"n_rollers": 20},
    "32 rollers": {"n_rollers": 32},
    "stiff contact (2 ms)": {"contact_timeconst": 0.002},
    "soft contact (10 ms)": {"contact_timeconst": 0.01},
}

#: What the *mixed* profile keeps to on every one of :data:`SETTINGS` (seed 0): largest position
#: deviation over the eq. 13 path, largest heading deviation [rad], range of the speed ratio.
NO_SLIP_BOUNDS: dict[str, Any] = {"position_dev_per_path": 0.05, "max_heading_dev": 0.02,
                                  "speed_ratio": (0.94, 1.0)}

# body-frame torque patterns of eq. 1 (docs/model.md §1): forward, strafe right, turn left
_FWD = np.array([1.0, 1.0, 1.0, 1.0])
_STRAFE = np.array([1.0, -1.0, 1.0, -1.0])
_TURN = np.array([1.0, -1.0, -1.0, 1.0])


def _mixed(t: np.ndarray) -> np.ndarray:
    """Slow forward drive with a sideways sway and a yaw oscillation: up to 0.15 m/s and 0.25 rad/s."""
    return (1.0 * _FWD + 0.25 * np.sin(0.6 * t)[..., None] * _STRAFE
            + 0.2 * np.sin(0.35 * t + 1.0)[..., None] * _TURN)


def _slip(t: np.ndarray) -> np.ndarray:
    """10 N·m forward on every wheel."""
    return 10.0 * _FWD + 0.0 * t[..., None]


#: Torque profiles τ(t) [N·m], (T,) → (T, 4), with the MuJoCo options, duration and (optional) initial
#: (x, y, φ) each is run with.
PROFILES: dict[str, dict[str, Any]] = {
    # the no-slip regime: μ = 1, slow motion (<= 0.15 m/s), all four wheels turning
    "mixed": {"torque": _mixed, "mujoco": NO_SLIP, "duration": 10.0},
    # the same with μ = 2
    "mixed-mu2": {"torque": _mixed, "mujoco": {"ground_friction": 2.0}, "duration": 10.0},
    # 10 N·m forward on μ = 0.5: eq. 13 knows no traction limit (11 m/s²), the rollers slip at μg/√2
    "slip": {"torque": _slip, "mujoco": {"ground_friction": 0.5},
             "duration": 1.0},
    # the same at heading 45°, and both on the pyramidal cone, whose traction depends on the heading
    "slip-45": {"torque": _slip, "mujoco": {"ground_friction": 0.5}, "duration": 1.0,
                "initial_state": (0.0, 0.0, math.pi / 4)},
    "slip-pyramidal": {"torque": _slip, "mujoco": {"ground_friction": 0.5, "cone": "pyramidal"}, "duration": 1.0},
    "slip-pyramidal-45": {"torque": _slip, "mujoco": {"ground_friction": 0.5, "cone": "pyramidal"},
                          "duration": 1.0, "initial_state": (0.0, 0.0, math.pi / 4)},
    # 0.5 N·m forward, 2/3 of the Coulomb breakaway: eq. 13's smooth friction creeps, MuJoCo's sticks
    "stiction": {"torque": lambda t: 0.5 * _FWD + 0.0 * t[..., None], "mujoco": NO_SLIP, "duration": 3.0},
    # 1.5 N·m forward and strafing on the defaults: the references of the next two
    "forward": {"torque": lambda t: 1.5 * _FWD + 0.0 * t[..., None], "mujoco": NO_SLIP, "duration": 3.0},
    "strafe": {"torque": lambda t: 1.5 * _STRAFE + 0.0 * t[..., None], "mujoco": NO_SLIP, "duration": 3.0},
    # strafing at 1.5 N·m with roller bearings of 0.002 N·m·s/rad, friction that eq. 13 has no place for
    "roller-friction": {"torque": lambda t: 1.5 * _STRAFE + 0.0 * t[..., None],
                        "mujoco": {**NO_SLIP, "roller_damping": 0.002}, "duration": 3.0},
    # forward on capsule rollers: the rolling radius ripples at the roller-passing frequency
    "capsule-bumps": {"torque": lambda t: 1.5 * _FWD + 0.0 * t[..., None],
                      "mujoco": {**NO_SLIP, "roller_shape": "capsule"}, "duration": 3.0},
}


@dataclass
class Trajectories:
    """One torque profile on both plants.

    Attributes:
        t: Sample times [s], (T,): sample k is after control step k + 1.
        torque: Applied wheel torques [N·m], (T, 4).
        eq13: States (x, y, φ, ẋ, ẏ, φ̇) of MecanumTrack-v0, (T, 6).
        mujoco: States of MecanumTrackMuJoCo-v0, (T, 6).
        heave: The MuJoCo chassis' height above the floor [m], (T,).
        wheel_speed: The MuJoCo wheels' speeds [rad/s], (T, 4).
    """

    t: np.ndarray
    torque: np.ndarray
    eq13: np.ndarray
    mujoco: np.ndarray
    heave: np.ndarray
    wheel_speed: np.ndarray


def open_loop(torque: Callable[[np.ndarray], np.ndarray], *, duration: float,
              mujoco: Mapping[str, Any] | None = None, params: Mapping[str, Any] | None = None,
              initial_state: np.ndarray | None = None, dt: float = 1e-3, substeps: int | None = None,
              seed: int = 0) -> Trajectories:
    """Drive both plants with ``torque(t)`` held over each control period, from the same state.

    Args:
        torque: τ(t) [N·m], vectorised over t: (T,) → (T, 4); sampled at the start of each period.
        duration: Length [s] (> 0).
        mujoco: :class:`~mecanum_env.mujoco.model.MuJoCoOptions` fields.
        params: :class:`~mecanum_env.RobotParams` fields (nominal Table 3 otherwise).
        initial_state: (x, y, φ) or (x, y, φ, ẋ, ẏ, φ̇); at rest at the origin by default.
        dt: Control period [s].
        substeps: MuJoCo physics steps per control period (None: the env's default, 1 ms steps).
        seed: The episodes' seed (MuJoCo's roller phases are drawn from it).
    """
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a finite number > 0 s, got {duration!r}")
    n = max(1, round(duration / dt))
    tau = np.asarray(torque(np.arange(n) * dt), dtype=np.float64)
    if tau.shape != (n, 4) or not np.all(np.isfinite(tau)):
        raise ValueError(f"torque(t) must return finite values of shape (T, 4), got {tau.shape}")
    opts: dict[str, Any] = {"initial_state": np.zeros(6) if initial_state is None else initial_state}
    if params:
        opts["params"] = dict(params)
    out = {}
    for env_id in (ENV_ID, MUJOCO_ENV_ID):
        extra = {"mujoco": dict(mujoco or {})} if env_id == MUJOCO_ENV_ID else {}
        steps = {"substeps": substeps} if env_id == MUJOCO_ENV_ID and substeps is not None else {}
        env = gym.make(env_id, preset="ideal", dt=dt, duration=n * dt, max_torque=max(20.0, float(np.abs(tau).max())),
                       max_position_error=1e6, max_heading_error=1e6, **steps)
        try:
            env.reset(seed=seed, options={**opts, **extra})
            base = env.unwrapped
            states, heave, wheels = np.empty((n, 6)), np.empty(n), np.empty((n, 4))
            for k in range(n):
                _, _, term, _, info = env.step(tau[k].astype(np.float32))
                states[k] = info["state"]
                if env_id == MUJOCO_ENV_ID:
                    heave[k] = base.data.qpos[2]
                    wheels[k] = base.data.qvel[base.wheel_dofs]
                if term:
                    states[k + 1:] = np.nan
                    break
            out[env_id] = (states, heave, wheels)
        finally:
            env.close()
    return Trajectories(t=(np.arange(n) + 1) * dt, torque=tau, eq13=out[ENV_ID][0], mujoco=out[MUJOCO_ENV_ID][0],
                        heave=out[MUJOCO_ENV_ID][1], wheel_speed=out[MUJOCO_ENV_ID][2])


def agreement(tr: Trajectories) -> dict[str, float]:
    """How far MuJoCo's trajectory is from eq. 13's.

    Returns:
        ``max_position_dev`` [m] and ``max_heading_dev`` [rad] over the run, ``path_length`` [m] of the
        eq. 13 path, ``position_dev_per_path`` (the first over the second), ``speed_ratio`` (MuJoCo's
        mean planar speed over eq. 13's), ``velocity_rms_dev`` [m/s] and ``yaw_rate_rms_dev`` [rad/s].
    """
    a, b = tr.eq13, tr.mujoco
    pos = np.hypot(b[:, 0] - a[:, 0], b[:, 1] - a[:, 1])
    dt = float(tr.t[1] - tr.t[0]) if tr.t.size > 1 else float(tr.t[0])
    speed_a, speed_b = np.hypot(a[:, 3], a[:, 4]), np.hypot(b[:, 3], b[:, 4])
    path = float(np.sum(speed_a) * dt)
    return {
        "max_position_dev": float(np.max(pos)),
        "max_heading_dev": float(np.max(np.abs(b[:, 2] - a[:, 2]))),
        "path_length": path,
        "position_dev_per_path": float(np.max(pos) / path) if path > 0 else math.nan,
        "speed_ratio": float(np.mean(speed_b) / np.mean(speed_a)) if np.mean(speed_a) > 0 else math.nan,
        "velocity_rms_dev": float(np.sqrt(np.mean((b[:, 3] - a[:, 3]) ** 2 + (b[:, 4] - a[:, 4]) ** 2))),
        "yaw_rate_rms_dev": float(np.sqrt(np.mean((b[:, 5] - a[:, 5]) ** 2))),
    }
