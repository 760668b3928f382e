"""Fixed-step RK4 with the wheel torque held over the control period (zero-order hold).

The control period ``dt`` is split into ``substeps`` RK4 steps; the commanded torque is constant
over the whole period, as a digital controller holds it, while the disturbance τ_d(t) is evaluated
at every RK4 stage time.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .disturbances import N_DIST, dist_point
from .disturbances import none as _no_disturbance
from .dynamics import accel_cs, params_array
from .params import RobotParams

__all__ = ["rk4_point", "rk4_step", "simulate", "accel_total"]


@nb.njit(inline="always", cache=True, nogil=True)
def has_disturbance(d: np.ndarray) -> bool:
    """Whether the disturbance row ``d`` is ever non-zero."""
    for j in range(8):
        if d[j] != 0.0:
            return True
    return math.isfinite(d[24]) or math.isfinite(d[29])


@nb.njit(inline="always", cache=True, nogil=True)
def _rotate(c0: float, s0: float, delta: float) -> tuple[float, float]:
    """(cos, sin) of φ0 + δ from those of φ0.

    For the small angle steps inside one RK4 step a Taylor series of cos δ, sin δ is exact to double
    precision (truncation < 3e-21 for |δ| <= 0.01) and saves the trigonometric calls.
    """
    if abs(delta) > 0.01:
        return math.cos(math.atan2(s0, c0) + delta), math.sin(math.atan2(s0, c0) + delta)
    d2 = delta * delta
    cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)))
    sd = delta * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
    return c0 * cd - s0 * sd, s0 * cd + c0 * sd


@nb.njit(inline="always", cache=True, nogil=True)
def accel_total(s: np.ndarray, tau: np.ndarray, d: np.ndarray, t: float, p: np.ndarray,
                has_dist: bool) -> tuple[float, float, float]:
    """q̈ of one robot in state ``s`` under held torque ``tau`` plus the disturbance row ``d`` at ``t``."""
    if not has_dist:
        return accel_cs(math.cos(s[2]), math.sin(s[2]), s[3], s[4], s[5], tau[0], tau[1], tau[2], tau[3], p)
    return accel_cs(math.cos(s[2]), math.sin(s[2]), s[3], s[4], s[5],
                    tau[0] + dist_point(d, t, 0), tau[1] + dist_point(d, t, 1),
                    tau[2] + dist_point(d, t, 2), tau[3] + dist_point(d, t, 3), p)


@nb.njit(inline="always", cache=True, nogil=True)
def rk4_point(s: np.ndarray, tau: np.ndarray, p: np.ndarray, d: np.ndarray, t0: float, dt: float,
              substeps: int, dist: bool) -> None:
    """Advance one robot's state ``s`` = (x, y, φ, ẋ, ẏ, φ̇) in place over ``dt`` [s]."""
    h = dt / substeps
    hh = 0.5 * h
    h6 = h / 6.0
    x0, x1, x2, x3, x4, x5 = s[0], s[1], s[2], s[3], s[4], s[5]
    # torques at the stage times t, t + h/2, t + h (τ held, τ_d evaluated)
    ta0, ta1, ta2, ta3 = tau[0], tau[1], tau[2], tau[3]
    tb0, tb1, tb2, tb3 = ta0, ta1, ta2, ta3
    tc0, tc1, tc2, tc3 = ta0, ta1, ta2, ta3
    c0 = math.cos(x2)
    s0 = math.sin(x2)
    for k in range(substeps):
        t = t0 + k * h
        if dist:
            ta0, ta1 = tau[0] + dist_point(d, t, 0), tau[1] + dist_point(d, t, 1)
            ta2, ta3 = tau[2] + dist_point(d, t, 2), tau[3] + dist_point(d, t, 3)
            tb0, tb1 = tau[0] + dist_point(d, t + hh, 0), tau[1] + dist_point(d, t + hh, 1)
            tb2, tb3 = tau[2] + dist_point(d, t + hh, 2), tau[3] + dist_point(d, t + hh, 3)
            tc0, tc1 = tau[0] + dist_point(d, t + h, 0), tau[1] + dist_point(d, t + h, 1)
            tc2, tc3 = tau[2] + dist_point(d, t + h, 2), tau[3] + dist_point(d, t + h, 3)
        a10, a11, a12 = accel_cs(c0, s0, x3, x4, x5, ta0, ta1, ta2, ta3, p)
        k13, k14, k15 = x3, x4, x5
        k23, k24, k25 = x3 + hh * a10, x4 + hh * a11, x5 + hh * a12
        c, sn = _rotate(c0, s0, hh * k15)
        a20, a21, a22 = accel_cs(c, sn, k23, k24, k25, tb0, tb1, tb2, tb3, p)
        k33, k34, k35 = x3 + hh * a20, x4 + hh * a21, x5 + hh * a22
        c, sn = _rotate(c0, s0, hh * k25)
        a30, a31, a32 = accel_cs(c, sn, k33, k34, k35, tb0, tb1, tb2, tb3, p)
        k43, k44, k45 = x3 + h * a30, x4 + h * a31, x5 + h * a32
        c, sn = _rotate(c0, s0, h * k35)
        a40, a41, a42 = accel_cs(c, sn, k43, k44, k45, tc0, tc1, tc2, tc3, p)
        dphi = h6 * (k15 + 2.0 * (k25 + k35) + k45)
        x0 += h6 * (k13 + 2.0 * (k23 + k33) + k43)
        x1 += h6 * (k14 + 2.0 * (k24 + k34) + k44)
        x2 += dphi
        x3 += h6 * (a10 + 2.0 * (a20 + a30) + a40)
        x4 += h6 * (a11 + 2.0 * (a21 + a31) + a41)
        x5 += h6 * (a12 + 2.0 * (a22 + a32) + a42)
        if k + 1 < substeps:
            c0, s0 = _rotate(c0, s0, dphi)
    s[0], s[1], s[2], s[3], s[4], s[5] = x0, x1, x2, x3, x4, x5


@nb.njit(cache=True, nogil=True)
def _rk4_rows(s, tau, p, d, t0, dt, substeps):
    for i in range(s.shape[0]):
        rk4_point(s[i], tau[i], p[i], d[i], t0[i], dt, substeps, has_disturbance(d[i]))


def rk4_step(state: np.ndarray, tau: np.ndarray, params: RobotParams | np.ndarray, dt: float, *,
             substeps: int = 1, t: np.ndarray | float = 0.0, disturbance: np.ndarray | None = None) -> np.ndarray:
    """One control period of the plant.

    Args:
        state: (x, y, φ, ẋ, ẏ, φ̇) [m, m, rad, m/s, m/s, rad/s], shape (..., 6).
        tau: Wheel torques held over the period [N·m], shape (..., 4). Not clipped here.
        params: A :class:`RobotParams` or packed parameters, shape (..., N_PARAMS).
        dt: Control period [s], > 0.
        substeps: RK4 steps per period, >= 1.
        t: Time at the start of the period [s], shape (...) (only matters with a disturbance).
        disturbance: Packed disturbance row(s), shape (..., N_DIST), or None.

    Returns:
        The state at the end of the period, shape (..., 6) (a new array).
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a finite number > 0 s, got {dt}")
    if int(substeps) != substeps or substeps < 1:
        raise ValueError(f"substeps must be an integer >= 1, got {substeps}")
    state = np.asarray(state, np.float64)
    tau = np.asarray(tau, np.float64)
    if state.shape[-1:] != (6,) or tau.shape[-1:] != (4,):
        raise ValueError(f"state must be (..., 6) and tau (..., 4), got {state.shape} and {tau.shape}")
    p = params_array(params)
    d = _no_disturbance() if disturbance is None else np.asarray(disturbance, np.float64)
    if d.shape[-1:] != (N_DIST,):
        raise ValueError(f"disturbance must have shape (..., {N_DIST}), got {d.shape}")
    t = np.asarray(t, np.float64)
    lead = np.broadcast_shapes(state.shape[:-1], tau.shape[:-1], p.shape[:-1], d.shape[:-1], t.shape)
    n = int(np.prod(lead)) if lead else 1

    def flat(a: np.ndarray, w: int) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(a, lead + (w,))).reshape(n, w)

    s = flat(state, 6).copy()
    _rk4_rows(s, flat(tau, 4), flat(p, p.shape[-1]), flat(d, N_DIST),
              np.ascontiguousarray(np.broadcast_to(t, lead)).reshape(n), float(dt), int(substeps))
    return s.reshape(lead + (6,))


def simulate(state0: np.ndarray, tau: np.ndarray, params: RobotParams | np.ndarray, dt: float, *,
             substeps: int = 1, disturbance: np.ndarray | None = None) -> np.ndarray:
    """Open-loop rollout under a torque sequence.

    Args:
        state0: Initial state, shape (..., 6).
        tau: Torque per period, shape (T, ..., 4).
        params, dt, substeps, disturbance: as for :func:`rk4_step`.

    Returns:
        States at t = 0, dt, ..., T·dt, shape (T + 1, ..., 6).
    """
    tau = np.asarray(tau, np.float64)
    out = [np.asarray(state0, np.float64)]
    for k in range(tau.shape[0]):
        out.append(rk4_step(out[-1], tau[k], params, dt, substeps=substeps, t=k * dt, disturbance=disturbance))
    return np.stack(out)
