"""Rigid-body dynamics of the four-Mecanum-wheel robot (the paper's eq. 13, re-derived).

Pure functions: no RNG, no I/O, no gymnasium. ``q = (x, y, φ)`` is the pose in the inertial frame
[m, m, rad], ``qd`` its time derivative, ``tau`` the four wheel torques [N·m] in the wheel order of
eq. (1): wheel 1 rear-right, 2 rear-left, 3 front-left, 4 front-right, with the body's y axis
pointing forward (see docs/model.md for the frame, the derivation and every deviation from the paper).

The equation of motion (docs/model.md, eq. M6) is::

    M_q q̈ + (I_w/R²) ζᵀ ζ̇ q̇ = (1/R) ζᵀ (τ + τ_d − D_θ θ̇ − F₀(θ̇)),   θ̇ = ζ(φ) q̇ / R,

with ζ(φ) = J R(φ)ᵀ and the constant M_q = diag(m + 4I_w/R², m + 4I_w/R², I_z + 4I_w(a+b)²/R²).

The one implementation of that equation is the compiled point function :func:`accel_cs`; the
integrator, the environments and the array function :func:`accel` all call it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .jit import kernel
from .kinematics import wheel_jacobian, wrap_angle
from .params import N_PARAMS, P, RobotParams

__all__ = [
    "accel", "accel_point", "accel_cs", "coeffs", "Coeffs", "N_COEFFS", "wheel_speeds",
    "body_velocity_from_wheels", "kinetic_energy",
    "jacobian", "jacobian_pinv", "wheel_jacobian", "wrap_angle",
    "zeta", "zeta_pinv", "zeta_dot", "wheel_mass_matrix", "params_array",
    "inverse_dynamics", "inverse_rows",
]

_JIT = dict(cache=True, nogil=True, fastmath=False)
_D, _TMAX = P.D, P.TMAX
_MASS, _IZ, _R = P.MASS, P.IZ, P.R
_EPS, _INV_R, _KW, _INV_ME, _INV_IZE, _LEV, _FR1 = P.EPS, P.INV_R, P.KW, P.INV_ME, P.INV_IZE, P.LEV, P.FR1


class Coeffs(NamedTuple):
    """The constants of :func:`accel_cs` for one robot, unpacked from a packed parameter row.

    Separate scalars rather than a row, so that a loop over robots can keep them in structure-of-arrays
    form and be vectorised across robots.
    """

    inv_r: float  # 1/R [1/m]
    lev: float  # a + b [m]
    dv: float  # D_θ [N·m·s/rad]
    eps2: float  # ε² [rad²/s²]
    fr1: float  # f_i·R [N·m], wheels 1-4
    fr2: float
    fr3: float
    fr4: float
    kw: float  # 4 I_w/R² [kg]
    inv_me: float  # 1/(m + 4 I_w/R²) [1/kg]
    inv_ize: float  # 1/(I_z + 4 I_w (a+b)²/R²) [1/(kg·m²)]


N_COEFFS = len(Coeffs._fields)


@kernel(inline="always", **_JIT)
def coeffs(p: np.ndarray, i: int) -> Coeffs:
    """The :class:`Coeffs` of the packed parameter row ``p[i]`` (rows and index: no per-robot view)."""
    return Coeffs(p[i, _INV_R], p[i, _LEV], p[i, _D], p[i, _EPS] * p[i, _EPS], p[i, _FR1], p[i, _FR1 + 1],
                  p[i, _FR1 + 2], p[i, _FR1 + 3], p[i, _KW], p[i, _INV_ME], p[i, _INV_IZE])


@kernel(**_JIT)
def accel_cs(c: float, s: float, xd: float, yd: float, phid: float,
             t1: float, t2: float, t3: float, t4: float, k: Coeffs) -> tuple[float, float, float]:
    """q̈ of one robot given c = cos φ, s = sin φ (q̈ does not depend on x, y).

    ``t1..t4`` are the total wheel torques τ + τ_d [N·m]; ``k`` the robot's :class:`Coeffs`
    (``coeffs(p, i)`` of a packed parameter row ``p[i]``).
    """
    inv_r = k.inv_r
    lev = k.lev
    dv = k.dv
    eps2 = k.eps2
    # body-frame velocity: v_b = R(φ)ᵀ q̇
    vx = c * xd + s * yd
    vy = -s * xd + c * yd
    lw = lev * phid
    # wheel speeds, eq. (1): θ̇ = J v_b / R
    w1 = (vx + vy + lw) * inv_r
    w2 = (-vx + vy - lw) * inv_r
    w3 = (vx + vy - lw) * inv_r
    w4 = (-vx + vy + lw) * inv_r
    # net wheel torque after viscous and (regularised) Coulomb friction; f_i acts at the rim
    n1 = t1 - (dv + k.fr1 / math.sqrt(w1 * w1 + eps2)) * w1
    n2 = t2 - (dv + k.fr2 / math.sqrt(w2 * w2 + eps2)) * w2
    n3 = t3 - (dv + k.fr3 / math.sqrt(w3 * w3 + eps2)) * w3
    n4 = t4 - (dv + k.fr4 / math.sqrt(w4 * w4 + eps2)) * w4
    # generalised force in the body frame: Jᵀ n / R
    fbx = (n1 - n2 + n3 - n4) * inv_r
    fby = (n1 + n2 + n3 + n4) * inv_r
    mz = lev * (n1 - n2 - n3 + n4) * inv_r
    kw = k.kw
    # rotate to the inertial frame and remove the wheels' gyroscopic term (I_w/R²) ζᵀ ζ̇ q̇
    fx = c * fbx - s * fby - kw * phid * yd
    fy = s * fbx + c * fby + kw * phid * xd
    return fx * k.inv_me, fy * k.inv_me, mz * k.inv_ize


@kernel(inline="always", **_JIT)
def accel_point(x: float, y: float, phi: float, xd: float, yd: float, phid: float,
                t1: float, t2: float, t3: float, t4: float, p: np.ndarray, i: int) -> tuple[float, float, float]:
    """q̈ of one robot. ``t1..t4`` are the total wheel torques τ + τ_d [N·m]; ``p[i]`` a packed parameter row."""
    return accel_cs(math.cos(phi), math.sin(phi), xd, yd, phid, t1, t2, t3, t4, coeffs(p, i))


@kernel(**_JIT)
def _accel_rows(q: np.ndarray, qd: np.ndarray, tau: np.ndarray, p: np.ndarray, out: np.ndarray) -> None:
    for i in range(q.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = accel_point(
            q[i, 0], q[i, 1], q[i, 2], qd[i, 0], qd[i, 1], qd[i, 2],
            tau[i, 0], tau[i, 1], tau[i, 2], tau[i, 3], p, i)


def params_array(params: RobotParams | np.ndarray) -> np.ndarray:
    """Packed parameter array(s) of shape (..., N_PARAMS) from a :class:`RobotParams` or an array."""
    if isinstance(params, RobotParams):
        return params.to_array()
    arr = np.asarray(params, dtype=np.float64)
    if arr.shape[-1:] != (N_PARAMS,):
        raise ValueError(f"params must be a RobotParams or an array of shape (..., {N_PARAMS}), got {arr.shape}")
    return arr


def _as_batch(name: str, a: np.ndarray, width: int) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != width:
        raise ValueError(f"{name} must have shape (..., {width}), got {arr.shape}")
    return arr


def accel(q: np.ndarray, qd: np.ndarray, tau: np.ndarray, params: RobotParams | np.ndarray, *,
          tau_d: np.ndarray | None = None) -> np.ndarray:
    """Generalised acceleration q̈ of the robot (eq. 13, corrected; docs/model.md eq. M6).

    Args:
        q: Pose (x [m], y [m], φ [rad]) in the inertial frame, shape (..., 3).
        qd: Its time derivative [m/s, m/s, rad/s], shape (..., 3).
        tau: Motor torques of wheels 1-4 [N·m], shape (..., 4). Not clipped here.
        params: A :class:`RobotParams` or packed parameters of shape (..., N_PARAMS).
        tau_d: Optional disturbance torque added to ``tau`` [N·m], shape (..., 4) (eq. 12's τ_d).

    Returns:
        q̈ [m/s², m/s², rad/s²] with the broadcast leading shape of the inputs, shape (..., 3).
    """
    q = _as_batch("q", q, 3)
    qd = _as_batch("qd", qd, 3)
    tau = _as_batch("tau", tau, 4)
    if tau_d is not None:
        tau = tau + _as_batch("tau_d", tau_d, 4)
    p = params_array(params)
    lead = np.broadcast_shapes(q.shape[:-1], qd.shape[:-1], tau.shape[:-1], p.shape[:-1])
    n = int(np.prod(lead)) if lead else 1
    args = [np.ascontiguousarray(np.broadcast_to(a, lead + (a.shape[-1],))).reshape(n, a.shape[-1])
            for a in (q, qd, tau, p)]
    out = np.empty((n, 3))
    _accel_rows(*args, out)
    return out.reshape(lead + (3,))


# -- kinematics and the paper's matrices (numpy, for analysis, tests and documentation) ---------------

def jacobian(params: RobotParams) -> np.ndarray:
    """J of eq. (2), shape (4, 3): θ̇ = J v_b / R with v_b the body-frame velocity."""
    return wheel_jacobian(params.lever)


def jacobian_pinv(params: RobotParams) -> np.ndarray:
    """J⁺ of eq. (3), shape (3, 4)."""
    lev = params.lever
    return 0.25 * np.array([[1.0, -1.0, 1.0, -1.0], [1.0, 1.0, 1.0, 1.0],
                            [1 / lev, -1 / lev, -1 / lev, 1 / lev]])


def _rot(phi: np.ndarray) -> np.ndarray:
    """R(φ), shape (..., 3, 3): the rotation by φ [rad] about the vertical (filled in place: stacking
    0-d arrays costs most of a single env's initial wheel speeds)."""
    c, s = np.cos(phi), np.sin(phi)
    out = np.zeros(np.shape(c) + (3, 3), dtype=np.result_type(c))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    return out


def zeta(phi: np.ndarray | float, params: RobotParams) -> np.ndarray:
    """ζ(φ) = J R(φ)ᵀ (eq. 16), shape (..., 4, 3): θ̇ = ζ(φ) q̇ / R."""
    return jacobian(params) @ np.swapaxes(_rot(np.asarray(phi, float)), -1, -2)


def zeta_pinv(phi: np.ndarray | float, params: RobotParams) -> np.ndarray:
    """ζ⁺(φ) = R(φ) J⁺ (eq. 15, corrected), shape (..., 3, 4)."""
    return _rot(np.asarray(phi, float)) @ jacobian_pinv(params)


def zeta_dot(phi: np.ndarray | float, phid: np.ndarray | float, params: RobotParams) -> np.ndarray:
    """ζ̇ = φ̇ ∂ζ/∂φ (eq. 17, corrected: it has four rows), shape (..., 4, 3)."""
    phi = np.asarray(phi, float)
    c, s = np.cos(phi), np.sin(phi)
    z = np.zeros_like(c)
    drt = np.stack([np.stack([-s, c, z], -1), np.stack([-c, -s, z], -1), np.stack([z, z, z], -1)], -2)
    return np.asarray(phid, float)[..., None, None] * (jacobian(params) @ drt)


def wheel_mass_matrix(params: RobotParams) -> np.ndarray:
    """Wheel-space inertia M of eq. (10) for the wheel numbering of eq. (1), shape (4, 4).

    The paper prints columns 3 and 4 of rows 1-2 (and rows 3-4) swapped; this is the matrix for which
    ½ θ̇ᵀ M θ̇ equals the kinetic energy (docs/model.md).
    """
    r, lev = params.wheel_radius, params.lever
    a = params.mass * r**2 / 8.0
    b = params.yaw_inertia * r**2 / (16.0 * lev**2)
    c = a + b + params.wheel_inertia
    d = a - b
    return np.array([[c, -b, d, b], [-b, c, b, d], [d, b, c, -b], [b, d, -b, c]])


def wheel_speeds(q: np.ndarray, qd: np.ndarray, params: RobotParams) -> np.ndarray:
    """θ̇ = ζ(φ) q̇ / R [rad/s], shape (..., 4)."""
    q = _as_batch("q", q, 3)
    qd = _as_batch("qd", qd, 3)
    return np.einsum("...ij,...j->...i", zeta(q[..., 2], params), qd) / params.wheel_radius


def body_velocity_from_wheels(phi: np.ndarray | float, thetad: np.ndarray, params: RobotParams) -> np.ndarray:
    """q̇ = R ζ⁺(φ) θ̇ (eqs. 4-5), shape (..., 3)."""
    thetad = _as_batch("thetad", thetad, 4)
    return params.wheel_radius * np.einsum("...ij,...j->...i", zeta_pinv(phi, params), thetad)


def kinetic_energy(q: np.ndarray, qd: np.ndarray, params: RobotParams) -> np.ndarray:
    """T = ½ m (ẋ² + ẏ²) + ½ I_z φ̇² + ½ I_w Σ θ̇ᵢ² [J], shape (...)."""
    qd = _as_batch("qd", qd, 3)
    th = wheel_speeds(q, qd, params)
    return 0.5 * (params.mass * (qd[..., 0] ** 2 + qd[..., 1] ** 2) + params.yaw_inertia * qd[..., 2] ** 2
                  + params.wheel_inertia * np.sum(th**2, axis=-1))


@kernel(**_JIT)
def inverse_rows(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, p: np.ndarray, group: np.ndarray,
                 out: np.ndarray) -> None:
    """:func:`inverse_dynamics` of every row, compiled: the one implementation of the inverse.

    Args:
        q, qd, qdd: Pose, velocity and desired acceleration, (N, 3) float64.
        p: Packed parameter rows of the models (G, N_PARAMS).
        group: Row of ``p`` that models robot i, (N,) int64.
        out: Wheel torques [N·m], (N, 4), written.
    """
    for i in range(q.shape[0]):
        g = group[i]
        c, s = math.cos(q[i, 2]), math.sin(q[i, 2])
        xd, yd, phid = qd[i, 0], qd[i, 1], qd[i, 2]
        r, lev, kw = p[g, _R], p[g, _LEV], p[g, _KW]
        # generalised force M_q q̈ + (I_w/R²) ζᵀ ζ̇ q̇, then ζ (ζᵀζ)⁻¹ of it in the body frame
        me = p[g, _MASS] + kw
        ize = p[g, _IZ] + kw * lev * lev
        gx = 0.25 * (me * qdd[i, 0] + kw * phid * yd)
        gy = 0.25 * (me * qdd[i, 1] - kw * phid * xd)
        gz = 0.25 * ize * qdd[i, 2] / (lev * lev)
        bx = c * gx + s * gy
        by = -s * gx + c * gy
        lz = lev * gz
        # body-frame velocity and wheel speeds, as in accel_cs
        vx = c * xd + s * yd
        vy = -s * xd + c * yd
        lw = lev * phid
        inv_r = p[g, _INV_R]
        eps2 = p[g, _EPS] * p[g, _EPS]
        dv = p[g, _D]
        for w in range(4):
            sx = 1.0 if w % 2 == 0 else -1.0
            sl = 1.0 if (w == 0 or w == 3) else -1.0
            th = (sx * vx + vy + sl * lw) * inv_r
            fric = (dv + p[g, _FR1 + w] / math.sqrt(th * th + eps2)) * th
            out[i, w] = r * (sx * bx + by + sl * lz) + fric


def inverse_dynamics(q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, params: RobotParams | np.ndarray) -> np.ndarray:
    """The least-norm wheel torques that produce ``qdd`` (the inverse of :func:`accel` with τ_d = 0).

    τ = R ζ (ζᵀζ)⁻¹ (M_q q̈ + (I_w/R²) ζᵀ ζ̇ q̇) + D_θ θ̇ + F₀(θ̇): each wheel cancels its own friction
    and the rest is the minimum-norm solution of (1/R) ζᵀ τ = generalised force. For model-based
    controllers (they take the model explicitly); model-free controllers never call it. Computed by
    :func:`inverse_rows`.

    Args:
        q, qd: Pose and velocity, shape (..., 3).
        qdd: Desired acceleration, shape (..., 3).
        params: The model to invert: a :class:`RobotParams` or packed parameters, shape (..., N_PARAMS).

    Returns:
        Wheel torques [N·m], shape (..., 4).
    """
    q = _as_batch("q", q, 3)
    qd = _as_batch("qd", qd, 3)
    qdd = _as_batch("qdd", qdd, 3)
    p = params_array(params)
    lead = np.broadcast_shapes(q.shape[:-1], qd.shape[:-1], qdd.shape[:-1], p.shape[:-1])
    n = int(np.prod(lead)) if lead else 1

    def flat(a: np.ndarray, w: int) -> np.ndarray:  # a writable copy: one compiled signature
        return np.array(np.broadcast_to(a, lead + (w,)), dtype=np.float64, order="C").reshape(n, w)

    if p.ndim == 1:
        rows, group = p[None], np.zeros(n, np.int64)
    else:
        rows, group = flat(p, N_PARAMS), np.arange(n, dtype=np.int64)
    out = np.empty((n, 4))
    inverse_rows(flat(q, 3), flat(qd, 3), flat(qdd, 3), rows, group, out)
    return out.reshape(lead + (4,))
