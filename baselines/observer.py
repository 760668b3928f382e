"""Linear extended state observer (LESO) of eqs. 25-36, discretised for a fixed sample time.

Per axis, the ultra-local model q̈ = F + α u is written as x1 = q̇, x2 = F (eq. 25):
ẋ1 = x2 + α u, ẋ2 = f (eq. 28). The continuous LESO (eq. 29) has the error polynomial
p² + β1 p + β2 with β1 = 2ω0, β2 = ω0² (eq. 34), a double pole at −ω0.

Discretisation (``method="exact"``, the default): the controller holds u over each period h, and
x1 is measured at the sampling instants, so the model part is discretised exactly (zero-order hold:
x1⁺ = x1 + h (x2 + α u), x2⁺ = x2) and the observer is run as a *current* estimator — predict over
the last period with the control that was actually applied, then correct with the newest
measurement:

    x̄1 = x̂1 + h (F̂ + α u_prev),   F̄ = F̂,
    x̂1 = x̄1 + l1 (y − x̄1),        F̂ = F̄ + l2 (y − x̄1),

with l1 = 1 − z², l2 = (1 − z)²/h and z = exp(−ω0 h). The estimation error then obeys
ẽ_k = (I − L C) Φ ẽ_{k−1} (+ the change of F over the period), whose characteristic polynomial is
exactly (ζ − z)²: the continuous double pole −ω0 mapped by ζ = exp(s h). Because 0 < z < 1 for
every ω0 h > 0, the discrete observer is stable at any bandwidth and any sample time, and for
ω0 h → 0 the gains tend to h β1 and h β2 of eq. 34 (Miklosovic, Radke & Gao, 2006, "Discrete
implementation and generalization of the extended state observer").

``method="euler"`` is the textbook forward-Euler discretisation of eq. 29 (one step behind: it
corrects with the previous measurement). Its error poles are the double root 1 − ω0 h, so it is
stable only for ω0 h < 2 and rings for ω0 h > 1; it is kept for comparisons of sample time.

Constant F is estimated without steady-state error by both; a slowly varying F lags by about
2/ω0 (eq. 35), within the bound of eq. 36 (:func:`estimation_error_bound`).

This module holds no physics of the plant: model-free controllers import it.
"""

from __future__ import annotations

import math

import numpy as np

from mecanum_env.jit import kernel

__all__ = ["LESO", "METHODS", "estimation_error_bound", "gain_rows", "kernel_array", "leso_gains", "leso_step"]

METHODS = ("exact", "euler")


def leso_gains(omega0: np.ndarray | float, dt: float, method: str = "exact") -> tuple[np.ndarray, np.ndarray]:
    """Correction gains (l1, l2) of the discrete LESO.

    Args:
        omega0: Observer bandwidth ω0 [rad/s], any shape.
        dt: Sample time h [s].
        method: ``"exact"`` (poles at exp(−ω0 h)) or ``"euler"`` (h β1, h β2 of eq. 34).

    Returns:
        l1 (dimensionless) and l2 [1/s], each of the shape of ``omega0``.
    """
    w = np.asarray(omega0, dtype=np.float64)
    if method == "exact":
        z = np.exp(-w * dt)
        return 1.0 - z * z, (1.0 - z) ** 2 / dt
    if method == "euler":
        return 2.0 * w * dt, w * w * dt
    raise ValueError(f"method must be one of {METHODS}, got {method!r}")


def estimation_error_bound(omega0: float, eps1: float, eps2: float) -> tuple[float, float]:
    """Steady-state bounds of eq. 36 on the estimation errors of q̇ and of F.

    Args:
        omega0: Bandwidth ω0 [rad/s].
        eps1: Bound ε1 on |Ḟ| (eq. 26).
        eps2: Bound ε2 on |F̈| (eq. 27).

    Returns:
        (ε1/ω0², (2 ω0 ε1 + ε2)/ω0²): bounds on |q̇ − q̇̂| and |F − F̂|.
    """
    return eps1 / omega0**2, (2.0 * omega0 * eps1 + eps2) / omega0**2


def kernel_array(a: np.ndarray) -> np.ndarray:
    """``a`` as the kernels take every array: float64, C-contiguous and writeable (one compiled signature)."""
    if type(a) is np.ndarray and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable:
        return a
    return np.array(a, dtype=np.float64, order="C")


def gain_rows(g: np.ndarray | float, width: int) -> np.ndarray:
    """A gain as the kernels take it: float64 (1, width) shared by every row, or (N, width) per row."""
    a = np.asarray(g, dtype=np.float64)
    if a.ndim == 2:
        return kernel_array(a)
    return kernel_array(np.broadcast_to(a, (width,))).reshape(1, width)


@kernel(cache=True)
def leso_step(y: np.ndarray, u_prev: np.ndarray, x1: np.ndarray, f: np.ndarray, y_prev: np.ndarray,
              fresh: np.ndarray, l1: np.ndarray, l2: np.ndarray, alpha: np.ndarray, dt: float,
              exact: bool) -> None:
    """One sample of the discrete LESO for every row, in place (the one implementation of the update).

    Args:
        y: Measured x1 = q̇ at this sample, (N, W). u_prev: Control applied over the last period, (N, W).
        x1, f: The estimates x̂1 and F̂, (N, W), updated in place.
        y_prev: The previous measurement (N, W) (used by ``exact=False``), set to ``y``.
        fresh: (N,) rows that only initialise (x̂1 = y, F̂ = 0); cleared.
        l1, l2, alpha: Gains, (1, W) for all rows or (N, W) per row.
        dt: Sample time h [s]. exact: the current estimator (True) or forward Euler (False).
    """
    for i in range(y.shape[0]):
        g = i if l1.shape[0] > 1 else 0
        ga = i if alpha.shape[0] > 1 else 0
        for j in range(y.shape[1]):
            if fresh[i]:
                x1[i, j] = y[i, j]
                f[i, j] = 0.0
            elif exact:
                x1_bar = x1[i, j] + dt * (f[i, j] + alpha[ga, j] * u_prev[i, j])
                innov = y[i, j] - x1_bar
                x1[i, j] = x1_bar + l1[g, j] * innov
                f[i, j] = f[i, j] + l2[g, j] * innov
            else:
                innov = y_prev[i, j] - x1[i, j]
                x1[i, j] = x1[i, j] + dt * (f[i, j] + alpha[ga, j] * u_prev[i, j]) + l1[g, j] * innov
                f[i, j] = f[i, j] + l2[g, j] * innov
            y_prev[i, j] = y[i, j]
        fresh[i] = False


class LESO:
    """A batch of linear extended state observers, one per axis and robot (eq. 29, discretised).

    Call :meth:`update` once per sample with the newest measured velocity and the control that
    was applied over the period that just ended. The first call after a reset only initialises
    (x̂1 = y, F̂ = 0): there is no applied control to predict with yet.

    Args:
        omega0: Bandwidth ω0 [rad/s] > 0: a scalar, one per axis (width,), or one per robot and
            axis (N, width).
        alpha: The ultra-local model's α (≠ 0), same shapes as ``omega0``.
        dt: Sample time h [s] > 0.
        width: Number of axes (3: x, y, φ).
        method: ``"exact"`` or ``"euler"`` (see the module docstring); ``"euler"`` needs ω0 h < 2.
    """

    def __init__(self, *, omega0: np.ndarray | float, alpha: np.ndarray | float, dt: float, width: int = 3,
                 method: str = "exact") -> None:
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite sample time > 0 s, got {dt!r}")
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {method!r}")
        w = np.asarray(omega0, dtype=np.float64)
        a = np.asarray(alpha, dtype=np.float64)
        if not (np.all(np.isfinite(w)) and np.all(w > 0)):
            raise ValueError(f"omega0 must be finite and > 0 rad/s, got {w.tolist()}")
        if not (np.all(np.isfinite(a)) and np.all(a != 0)):
            raise ValueError(f"alpha must be finite and non-zero, got {a.tolist()}")
        if method == "euler" and np.any(w * dt >= 2.0):
            raise ValueError(f"method 'euler' is unstable for omega0·dt >= 2; got omega0 up to {w.max()} rad/s "
                             f"at dt = {dt} s (valid: omega0 < {2.0 / dt} rad/s, or method 'exact')")
        self.dt = float(dt)
        self.width = int(width)
        self.method = method
        self.omega0 = w
        self.alpha = a
        self.l1, self.l2 = leso_gains(w, self.dt, method)
        self._k_l1, self._k_l2, self._k_alpha = (gain_rows(g, self.width) for g in (self.l1, self.l2, a))
        self._n: int | None = None
        self._x1 = self._f = self._y_prev = np.zeros((0, self.width))
        self._fresh = np.zeros(0, dtype=bool)

    @property
    def batch_size(self) -> int | None:
        """Number of robots (None until the first update or ``reset(batch_size)``)."""
        return self._n

    @property
    def x1_hat(self) -> np.ndarray:
        """Estimated velocity q̇̂, shape (N, width)."""
        return self._x1

    @property
    def F_hat(self) -> np.ndarray:
        """Estimated lumped term F̂ (the observer's x̂2), shape (N, width)."""
        return self._f

    def reset(self, batch_size: int | None = None, *, rows: np.ndarray | None = None) -> None:
        """Forget the estimates.

        Args:
            batch_size: Fix the batch size to this (and reset all rows). With neither argument,
                everything is forgotten and the next :meth:`update` fixes the batch size again.
            rows: Boolean mask (N,) of the rows to reset; the others keep their estimates.
        """
        if rows is not None:
            mask = np.asarray(rows, dtype=bool)
            if self._n is None or mask.shape != (self._n,):
                raise ValueError(f"rows must be a boolean mask of shape ({self._n},), got shape {mask.shape}")
            self._fresh[mask] = True
            return
        if batch_size is None:
            self._n = None
            return
        if int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
        self._allocate(int(batch_size))

    def _allocate(self, n: int) -> None:
        for name, g in (("omega0", self.omega0), ("alpha", self.alpha)):
            if g.ndim == 2 and g.shape[0] != n:
                raise ValueError(f"{name} has one row per robot ({g.shape[0]}), but the batch has {n} robots")
        self._n = n
        self._x1 = np.zeros((n, self.width))
        self._f = np.zeros((n, self.width))
        self._y_prev = np.zeros((n, self.width))
        self._fresh = np.ones(n, dtype=bool)

    def kernel_state(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                            np.ndarray, float, bool]:
        """The arguments of :func:`leso_step` after ``(y, u_prev)``, for a compiled caller that updates
        this observer itself: (x̂1, F̂, y_prev, fresh, l1, l2, alpha, dt, exact).

        The arrays are the observer's state, updated in place by leso_step. Fixes the batch size at
        ``n`` if it is not fixed yet.

        Raises:
            ValueError: The batch size is fixed at another number than ``n``.
        """
        if self._n is None:
            self._allocate(int(n))
        if n != self._n:
            raise ValueError(f"the observer's batch size is {self._n}, got {n} rows")
        return (self._x1, self._f, self._y_prev, self._fresh, self._k_l1, self._k_l2, self._k_alpha, self.dt,
                self.method == "exact")

    def update(self, y: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """Advance one sample.

        Args:
            y: Measured velocity x1 = q̇ at this sample, shape (N, width).
            u_prev: The control applied over the period that just ended (after saturation),
                shape (N, width).

        Returns:
            F̂ after this sample, shape (N, width) (a view of the observer's state; copy to keep).
        """
        if self._n is None:
            self._allocate(y.shape[0])
        if y.shape != (self._n, self.width) or u_prev.shape != y.shape:
            raise ValueError(f"y and u_prev must have shape ({self._n}, {self.width}), got {y.shape} and "
                             f"{u_prev.shape}")
        leso_step(kernel_array(y), kernel_array(u_prev),
                  self._x1, self._f, self._y_prev, self._fresh, self._k_l1, self._k_l2, self._k_alpha, self.dt,
                  self.method == "exact")
        return self._f
