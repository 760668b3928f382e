"""Fixed-step RK4 with the wheel torque held over the control period (zero-order hold).

The control period ``dt`` is split into ``substeps`` RK4 steps; the commanded torque is constant
over the whole period, as a digital controller holds it, while the disturbance τ_d(t) is evaluated
at every RK4 stage time: at the start of each RK4 step, at its end, and at its midpoint, where the
sinusoids are those of the end rotated back by half a step (:func:`~mecanum_env.disturbances.dist_pair_point`).
The RK4 step j of a period from t0 to t1 runs from t0 + j·h to t0 + (j + 1)·h, the last one to t1
itself: the environments pass t1 = (k + 1)·dt, the time they set at the end of the period, so
that the disturbance at the period's last stage is the one at the next period's first.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import kernel
from .disturbances import IMPULSE_TIME, N_DIST, STEP_TIME, dist_pair_point, dist_point
from .disturbances import none as _no_disturbance
from .dynamics import Coeffs, accel_cs, coeffs, params_array
from .params import RobotParams

__all__ = ["rk4_point", "rk4_substep", "rk4_step", "simulate", "has_disturbance", "stage_torques", "rotate",
           "rotate_taylor", "TAYLOR_MAX"]


@kernel(inline="always", cache=True, nogil=True)
def has_disturbance(d: np.ndarray, i: int) -> bool:
    """Whether the disturbance row ``d[i]`` is ever non-zero."""
    # branch-free, so that the reference-count updates of ``d`` around an inlined call cancel
    return ((d[i, 0] != 0.0) | (d[i, 1] != 0.0) | (d[i, 2] != 0.0) | (d[i, 3] != 0.0) | (d[i, 4] != 0.0)
            | (d[i, 5] != 0.0) | (d[i, 6] != 0.0) | (d[i, 7] != 0.0) | math.isfinite(d[i, STEP_TIME])
            | math.isfinite(d[i, IMPULSE_TIME]))


#: Largest |δ| for which :func:`rotate_taylor` is exact to double precision (see :func:`rotate`).
TAYLOR_MAX = 0.01


@kernel(cache=True, nogil=True)
def rotate_taylor(c0: float, s0: float, delta: float) -> tuple[float, float]:
    """(cos, sin) of φ0 + δ from those of φ0 by a Taylor series of cos δ, sin δ; for |δ| <= TAYLOR_MAX."""
    d2 = delta * delta
    cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 * (1.0 / 720.0)))
    sd = delta * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 * (1.0 / 5040.0))))
    return c0 * cd - s0 * sd, s0 * cd + c0 * sd


@kernel(cache=True, nogil=True)
def rotate(c0: float, s0: float, delta: float) -> tuple[float, float]:
    """(cos, sin) of φ0 + δ from those of φ0.

    For the small angle steps inside one RK4 step a Taylor series of cos δ, sin δ is exact to double
    precision (truncation < 3e-21 for |δ| <= 0.01) and saves the trigonometric calls.
    """
    if abs(delta) > TAYLOR_MAX:
        return math.cos(math.atan2(s0, c0) + delta), math.sin(math.atan2(s0, c0) + delta)
    return rotate_taylor(c0, s0, delta)


@kernel(cache=True, nogil=True)
def rk4_substep(x0: float, x1: float, x2: float, x3: float, x4: float, x5: float, c0: float, s0: float,
                ta: tuple[float, float, float, float], tb: tuple[float, float, float, float],
                tc: tuple[float, float, float, float], k: Coeffs, h: float, taylor_only: bool
                ) -> tuple[float, float, float, float, float, float, float, bool]:
    """One RK4 step of length ``h`` from (x0..x5), with c0, s0 = cos x2, sin x2.

    ``ta``, ``tb``, ``tc`` are the total wheel torques at the stage times t, t + h/2, t + h.
    Returns the new state, the heading increment and whether a stage angle step exceeded
    :data:`TAYLOR_MAX`. With ``taylor_only`` the stage headings always come from :func:`rotate_taylor`
    (branch-free, so that a loop over robots vectorises), and the result is only exact when the flag
    is False; otherwise they come from :func:`rotate` and the result always is.
    """
    hh = 0.5 * h
    h6 = h / 6.0
    a10, a11, a12 = accel_cs(c0, s0, x3, x4, x5, ta[0], ta[1], ta[2], ta[3], k)
    k13, k14, k15 = x3, x4, x5
    k23, k24, k25 = x3 + hh * a10, x4 + hh * a11, x5 + hh * a12
    d2, d3 = hh * k15, hh * k25
    if taylor_only:
        c, sn = rotate_taylor(c0, s0, d2)
    else:
        c, sn = rotate(c0, s0, d2)
    a20, a21, a22 = accel_cs(c, sn, k23, k24, k25, tb[0], tb[1], tb[2], tb[3], k)
    k33, k34, k35 = x3 + hh * a20, x4 + hh * a21, x5 + hh * a22
    if taylor_only:
        c, sn = rotate_taylor(c0, s0, d3)
    else:
        c, sn = rotate(c0, s0, d3)
    a30, a31, a32 = accel_cs(c, sn, k33, k34, k35, tb[0], tb[1], tb[2], tb[3], k)
    k43, k44, k45 = x3 + h * a30, x4 + h * a31, x5 + h * a32
    d4 = h * k35
    if taylor_only:
        c, sn = rotate_taylor(c0, s0, d4)
    else:
        c, sn = rotate(c0, s0, d4)
    a40, a41, a42 = accel_cs(c, sn, k43, k44, k45, tc[0], tc[1], tc[2], tc[3], k)
    dphi = h6 * (k15 + 2.0 * (k25 + k35) + k45)
    x0 += h6 * (k13 + 2.0 * (k23 + k33) + k43)
    x1 += h6 * (k14 + 2.0 * (k24 + k34) + k44)
    x2 += dphi
    x3 += h6 * (a10 + 2.0 * (a20 + a30) + a40)
    x4 += h6 * (a11 + 2.0 * (a21 + a31) + a41)
    x5 += h6 * (a12 + 2.0 * (a22 + a32) + a42)
    big = (abs(d2) > TAYLOR_MAX) | (abs(d3) > TAYLOR_MAX) | (abs(d4) > TAYLOR_MAX)
    return x0, x1, x2, x3, x4, x5, dphi, big


@kernel(inline="always", cache=True, nogil=True)
def stage_torques(tau: tuple[float, float, float, float], d: np.ndarray, i: int, t: float, te: float, h: float
                  ) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float],
                             tuple[float, float, float, float]]:
    """τ + τ_d (disturbance row ``d[i]``) at the stage times of one RK4 step of length ``h`` from
    ``t`` to ``te``: its start, its midpoint t + h/2 (the sinusoids rotated back from ``te``) and its end."""
    hh = 0.5 * h
    da = dist_point(d, i, t)
    dc, db = dist_pair_point(d, i, te, t + hh, hh)
    ta = (tau[0] + da[0], tau[1] + da[1], tau[2] + da[2], tau[3] + da[3])
    tb = (tau[0] + db[0], tau[1] + db[1], tau[2] + db[2], tau[3] + db[3])
    tc = (tau[0] + dc[0], tau[1] + dc[1], tau[2] + dc[2], tau[3] + dc[3])
    return ta, tb, tc


@kernel(cache=True, nogil=True)
def rk4_point(s: np.ndarray, i: int, tau: tuple[float, float, float, float], p: np.ndarray, d: np.ndarray,
              t0: float, t1: float, dt: float, substeps: int, dist: bool) -> None:
    """Advance robot ``i``'s state ``s[i]`` = (x, y, φ, ẋ, ẏ, φ̇) in place over ``dt`` [s].

    ``tau`` is its held torque, ``p[i]`` its packed parameters, ``d[i]`` its disturbance row (only
    read if ``dist``), ``t0`` and ``t1`` the times at the start and the end of the period [s]
    (t1 = t0 + dt up to rounding; the disturbance's last stage is at ``t1``).
    """
    h = dt / substeps
    k = coeffs(p, i)
    x0, x1, x2, x3, x4, x5 = s[i, 0], s[i, 1], s[i, 2], s[i, 3], s[i, 4], s[i, 5]
    ta, tb, tc = tau, tau, tau
    c0 = math.cos(x2)
    s0 = math.sin(x2)
    for j in range(substeps):
        if dist:
            ta, tb, tc = stage_torques(tau, d, i, t0 + j * h, t1 if j + 1 == substeps else t0 + (j + 1) * h, h)
        x0, x1, x2, x3, x4, x5, dphi, _ = rk4_substep(x0, x1, x2, x3, x4, x5, c0, s0, ta, tb, tc, k, h, False)
        if j + 1 < substeps:
            c0, s0 = rotate(c0, s0, dphi)
    s[i, 0], s[i, 1], s[i, 2], s[i, 3], s[i, 4], s[i, 5] = x0, x1, x2, x3, x4, x5


@kernel(cache=True, nogil=True)
def _rk4_rows(s, tau, p, d, t0, t1, dt, substeps):
    for i in range(s.shape[0]):
        rk4_point(s, i, (tau[i, 0], tau[i, 1], tau[i, 2], tau[i, 3]), p, d, t0[i], t1[i], dt, substeps,
                  has_disturbance(d, i))


def rk4_step(state: np.ndarray, tau: np.ndarray, params: RobotParams | np.ndarray, dt: float, *,
             substeps: int = 1, t: np.ndarray | float = 0.0, t_end: np.ndarray | float | None = None,
             disturbance: np.ndarray | None = None) -> np.ndarray:
    """One control period of the plant.

    Args:
        state: (x, y, φ, ẋ, ẏ, φ̇) [m, m, rad, m/s, m/s, rad/s], shape (..., 6).
        tau: Wheel torques held over the period [N·m], shape (..., 4). Not clipped here.
        params: A :class:`RobotParams` or packed parameters, shape (..., N_PARAMS).
        dt: Control period [s], > 0.
        substeps: RK4 steps per period, >= 1.
        t: Time at the start of the period [s], shape (...) (only matters with a disturbance).
        t_end: Time at the end of the period [s], shape (...); None: ``t + dt``. The disturbance's
            last stage is evaluated there; the environments pass (k + 1)·dt for t = k·dt.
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
    t_end = t + float(dt) if t_end is None else np.asarray(t_end, np.float64)
    lead = np.broadcast_shapes(state.shape[:-1], tau.shape[:-1], p.shape[:-1], d.shape[:-1], t.shape, t_end.shape)
    n = int(np.prod(lead)) if lead else 1

    def flat(a: np.ndarray, w: int) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(a, lead + (w,))).reshape(n, w)

    s = flat(state, 6).copy()
    _rk4_rows(s, flat(tau, 4), flat(p, p.shape[-1]), flat(d, N_DIST), np.ascontiguousarray(np.broadcast_to(t, lead)).reshape(n),
              np.ascontiguousarray(np.broadcast_to(t_end, lead)).reshape(n), float(dt), int(substeps))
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
        out.append(rk4_step(out[-1], tau[k], params, dt, substeps=substeps, t=k * dt, t_end=(k + 1) * dt,
                            disturbance=disturbance))
    return np.stack(out)
