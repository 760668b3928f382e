"""Kinematic torque allocation from a three-axis control to the four wheels.

The ultra-local model q̈ = F + α u of the model-free controllers has a three-dimensional input u
(one per axis x, y, φ of the inertial frame); the robot takes four wheel torques. The allocation

    τ = ζ(φ) u,   ζ(φ) = J R(φ)ᵀ   (eqs. 2, 6, 16),

needs only the geometry (the lever a + b), which is given to a controller as its own
configuration (:class:`Geometry`), never read from the plant. Its left inverse
u = ζ⁺(φ) τ = R(φ) J⁺ τ recovers the control that a set of applied wheel torques amounts to; the
observers are fed that, after saturation.

Wheel order of eq. (1): 1 rear-right, 2 rear-left, 3 front-left, 4 front-right (docs/model.md §1); the body's y axis
points forward.

This module holds no physics of the plant: model-free controllers import it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mecanum_env.jit import kernel
from mecanum_env.kinematics import wheel_jacobian

__all__ = ["Geometry", "allocate", "allocate_rows", "implied_alpha", "unallocate", "unallocate_rows"]


@dataclass(frozen=True)
class Geometry:
    """Geometry of the robot as the controller is told it (the controller's configuration).

    Attributes:
        half_width: Half track width a [m] (Table 3: 0.3).
        half_length: Half wheelbase b [m] (Table 3: 0.3).
        wheel_radius: Wheel radius R [m] (Table 3: 0.075). The allocation itself does not use it;
            :func:`implied_alpha` does.
    """

    half_width: float = 0.3
    half_length: float = 0.3
    wheel_radius: float = 0.075

    def __post_init__(self) -> None:
        for name in ("half_width", "half_length", "wheel_radius"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"Geometry.{name} must be a finite number > 0 m, got {v!r}")
            object.__setattr__(self, name, float(v))

    @property
    def lever(self) -> float:
        """a + b [m]: the rotation lever of every wheel."""
        return self.half_width + self.half_length

    def zeta(self, phi: np.ndarray | float) -> np.ndarray:
        """ζ(φ) = J R(φ)ᵀ, shape (..., 4, 3)."""
        phi = np.asarray(phi, dtype=np.float64)
        c, s = np.cos(phi), np.sin(phi)
        zero, one = np.zeros_like(c), np.ones_like(c)
        rot_t = np.stack([np.stack([c, s, zero], -1), np.stack([-s, c, zero], -1),
                          np.stack([zero, zero, one], -1)], -2)  # R(φ)ᵀ
        return wheel_jacobian(self.lever) @ rot_t


# The compiled kernels below are the one implementation of τ = ζ(φ) u and u = ζ⁺(φ) τ: the
# controllers call them every sample, and allocate/unallocate wrap them for any leading shape.
# They write J R(φ)ᵀ of mecanum_env.kinematics.wheel_jacobian out (a test checks they equal it).

@kernel(cache=True)
def allocate_rows(u: np.ndarray, phi: np.ndarray, lever: float, out: np.ndarray) -> None:
    """τ = ζ(φ) u row by row: u (N, 3), φ (N,) [rad], lever a + b [m] → out (N, 4) [N·m]."""
    for i in range(u.shape[0]):
        c, s = math.cos(phi[i]), math.sin(phi[i])
        bx = c * u[i, 0] + s * u[i, 1]  # R(φ)ᵀ u: the body-frame components
        by = -s * u[i, 0] + c * u[i, 1]
        lw = lever * u[i, 2]
        out[i, 0] = bx + by + lw
        out[i, 1] = -bx + by - lw
        out[i, 2] = bx + by - lw
        out[i, 3] = -bx + by + lw


@kernel(cache=True)
def unallocate_rows(tau: np.ndarray, phi: np.ndarray, lever: float, out: np.ndarray) -> None:
    """u = ζ⁺(φ) τ row by row: τ (N, 4) [N·m], φ (N,) [rad], lever [m] → out (N, 3)."""
    for i in range(tau.shape[0]):
        t1, t2, t3, t4 = tau[i, 0], tau[i, 1], tau[i, 2], tau[i, 3]
        bx = 0.25 * (t1 - t2 + t3 - t4)
        by = 0.25 * (t1 + t2 + t3 + t4)
        up = 0.25 * (t1 - t2 - t3 + t4) / lever
        c, s = math.cos(phi[i]), math.sin(phi[i])
        out[i, 0] = c * bx - s * by
        out[i, 1] = s * bx + c * by
        out[i, 2] = up


def _rows(a: np.ndarray, phi: np.ndarray, width: int) -> tuple[tuple[int, ...], np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    lead = np.broadcast_shapes(a.shape[:-1], phi.shape)
    n = int(np.prod(lead)) if lead else 1
    # C-contiguous, writeable float64 copies: every call has the kernels' one signature
    a2 = np.array(np.broadcast_to(a, lead + (width,)), dtype=np.float64, order="C").reshape(n, width)
    p1 = np.array(np.broadcast_to(phi, lead), dtype=np.float64, order="C").reshape(n)
    return lead, a2, p1


def allocate(u: np.ndarray, phi: np.ndarray, geometry: Geometry) -> np.ndarray:
    """Wheel torques τ = ζ(φ) u.

    Args:
        u: Three-axis control (x, y, φ) in the inertial frame, shape (..., 3) [N·m, N·m, N]
            (u_φ times the lever a + b is a torque).
        phi: Heading φ [rad] at which the torques are applied, shape (...).
        geometry: The controller's geometry.

    Returns:
        Wheel torques [N·m], shape (..., 4). Not clipped.
    """
    lead, u2, p1 = _rows(u, phi, 3)
    out = np.empty((u2.shape[0], 4))
    allocate_rows(u2, p1, geometry.lever, out)
    return out.reshape(lead + (4,))


def unallocate(tau: np.ndarray, phi: np.ndarray, geometry: Geometry) -> np.ndarray:
    """The three-axis control u = ζ⁺(φ) τ that wheel torques amount to (left inverse of :func:`allocate`).

    Args:
        tau: Wheel torques [N·m], shape (..., 4).
        phi: Heading φ [rad] at which they were applied, shape (...).
        geometry: The controller's geometry.

    Returns:
        u, shape (..., 3). ``unallocate(allocate(u, φ), φ) == u`` for every u; for torques that are
        not in the range of ζ(φ) (e.g. after per-wheel clipping) it is the least-squares u.
    """
    lead, t2, p1 = _rows(tau, phi, 4)
    out = np.empty((t2.shape[0], 3))
    unallocate_rows(t2, p1, geometry.lever, out)
    return out.reshape(lead + (3,))


def implied_alpha(geometry: Geometry, *, mass: float, yaw_inertia: float, wheel_inertia: float) -> np.ndarray:
    """The α of q̈ = F + α u that the allocation τ = ζ(φ) u gives a robot with these inertias.

    With ζᵀζ = diag(4, 4, 4(a+b)²) for every φ, the equation of motion
    M_q q̈ + … = (1/R) ζᵀ τ + … gives α = diag(4/(R m'), 4/(R m'), 4(a+b)²/(R I_z')), with
    m' = m + 4 I_w/R² and I_z' = I_z + 4 I_w (a+b)²/R². The numbers are inputs: this is analysis,
    not something a model-free controller calls.

    Args:
        geometry: Lever and wheel radius.
        mass: Robot mass m [kg].
        yaw_inertia: Yaw inertia I_z [kg·m²].
        wheel_inertia: Spin inertia I_w of one wheel [kg·m²].

    Returns:
        α for (x, y, φ), shape (3,) [1/(kg·m)]: q̈ [m/s², m/s², rad/s²] per unit of u.
    """
    r, lev = geometry.wheel_radius, geometry.lever
    m_eff = mass + 4.0 * wheel_inertia / r**2
    iz_eff = yaw_inertia + 4.0 * wheel_inertia * lev**2 / r**2
    return np.array([4.0 / (r * m_eff), 4.0 / (r * m_eff), 4.0 * lev**2 / (r * iz_eff)])
