"""Kinematics that need only the geometry: the wheel matrix J and angle wrapping.

This module imports only numpy and holds no physics of the plant, so model-free controllers may
import it (``tests/test_import_boundary.py``); :mod:`mecanum_env.dynamics` re-exports both functions.
"""

from __future__ import annotations

import numpy as np

__all__ = ["wheel_jacobian", "wrap_angle"]


def wheel_jacobian(lever: float) -> np.ndarray:
    """J of eq. (2) for the lever a + b [m], shape (4, 3): θ̇ = J v_b / R, v_b the body-frame velocity.

    The one home of the wheel matrix: rows are wheels 1-4 (rear-right, rear-left, front-left,
    front-right; eq. 1), columns the body axes (sideways x, forward y, yaw). Model-free code that
    knows only the geometry calls this; model-based code calls :func:`mecanum_env.dynamics.jacobian`.
    """
    return np.array([[1.0, 1.0, lever], [-1.0, 1.0, -lever], [1.0, 1.0, -lever], [-1.0, 1.0, lever]])


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-π, π) (the one home of angle wrapping outside compiled kernels).

    Args:
        a: Angles [rad], any shape. NaN and ±inf give NaN.

    Returns:
        The wrapped angles [rad], same shape (a 0-d array for a scalar).
    """
    arr = np.asarray(a, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        w = np.mod(arr + np.pi, 2.0 * np.pi) - np.pi
    # Rounding in the mod can land exactly on +π for inputs just below -π.
    return np.where(w >= np.pi, w - 2.0 * np.pi, w)
