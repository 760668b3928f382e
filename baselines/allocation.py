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

__all__ = ["Geometry", "allocate", "implied_alpha", "unallocate"]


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
        lev = np.full_like(c, self.lever)
        # rows: wheel i; columns: inertial x, y, φ (J R(φ)ᵀ written out)
        rows = [np.stack([c - s, s + c, lev], -1), np.stack([-c - s, -s + c, -lev], -1),
                np.stack([c - s, s + c, -lev], -1), np.stack([-c - s, -s + c, lev], -1)]
        return np.stack(rows, -2)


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
    c, s = np.cos(phi), np.sin(phi)
    ux, uy, up = u[..., 0], u[..., 1], u[..., 2]
    bx = c * ux + s * uy  # R(φ)ᵀ u: the body-frame components
    by = -s * ux + c * uy
    lw = geometry.lever * up
    return np.stack([bx + by + lw, -bx + by - lw, bx + by - lw, -bx + by + lw], axis=-1)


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
    t1, t2, t3, t4 = tau[..., 0], tau[..., 1], tau[..., 2], tau[..., 3]
    bx = 0.25 * (t1 - t2 + t3 - t4)
    by = 0.25 * (t1 + t2 + t3 + t4)
    up = 0.25 * (t1 - t2 - t3 + t4) / geometry.lever
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * bx - s * by, s * bx + c * by, up], axis=-1)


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
