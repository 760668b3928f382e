"""Model-free controllers on the ultra-local model q̈ = F + α u: iPD (eq. 21) and iPDSMC (eq. 47).

Both estimate the lumped term F with a :class:`~baselines.observer.LESO` fed the control that was
actually applied (recovered from the observation's applied wheel torques, i.e. after every
saturation), and turn their three-axis control u into wheel torques with the kinematic allocation
τ = ζ(φ) u of :mod:`baselines.allocation`, configured by a :class:`~baselines.allocation.Geometry`.

Model-free means that nothing here knows the plant's dynamics or parameters: this module imports
only numpy, numba (a compiler), :mod:`mecanum_env.observation` (the observation layout),
:mod:`mecanum_env.kinematics` (angle wrapping) and the two model-free modules above
(``tests/test_import_boundary.py`` enforces it). The laws are the compiled batch kernels of
:mod:`baselines.control_laws` (re-exported here); the classes run a sample as one compiled call of
:func:`ipd_step` or :func:`ipdsmc_step` (tests/test_controllers.py checks the torques bit for bit
against the laws one after the other). The model-based controllers live in :mod:`baselines.model_based`.

Conventions: e = q_ref − q (heading wrapped to [−π, π)), ė = q̇_ref − q̇, both from the measured
pose and velocity; every array has a leading batch axis N (one row per robot).
"""

from __future__ import annotations

import math

import numpy as np

from mecanum_env.kinematics import wrap_angle
from mecanum_env.observation import OBS_DIM, unpack

from .allocation import Geometry
from .control_laws import double_power, ipd_law, ipd_step, ipdsmc_law, ipdsmc_step, tracking_error, wrap_heading
from .observer import LESO, gain_rows, kernel_array

__all__ = ["IPD", "IPDSMC", "Controller", "UltraLocalController", "check_gain", "check_hold", "check_timing",
           "double_power",
           "ipd_law", "ipd_step", "ipdsmc_law", "ipdsmc_step", "tracking_error", "wrap_heading"]


def check_gain(name: str, value: object, *, low: float = 0.0, high: float = math.inf, low_open: bool = True,
               high_open: bool = True) -> np.ndarray:
    """Validate a gain and return it as float64: shape (3,) or, per robot, (N, 3).

    Args:
        name: Parameter name (for the error message).
        value: A number, three per-axis values (x, y, φ), or an (N, 3) array (one row per robot).
        low, high: Valid range. ``low_open``/``high_open``: whether the bounds are excluded.

    Raises:
        ValueError: Not finite, out of range, or of another shape; the message names the range.
    """
    lo_b, hi_b = ("(" if low_open else "["), (")" if high_open else "]")
    rng = f"{lo_b}{low:g}, {high:g}{hi_b}" if high < math.inf else f"{lo_b}{low:g}, inf)"
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number in {rng}, got {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    elif not (arr.shape == (3,) or (arr.ndim == 2 and arr.shape[1] == 3 and arr.shape[0] >= 1)):
        raise ValueError(f"{name} must be a scalar, 3 values (x, y, φ) or an (N, 3) array, got shape {arr.shape}")
    ok = np.isfinite(arr) & (arr > low if low_open else arr >= low) & (arr < high if high_open else arr <= high)
    if not np.all(ok):
        raise ValueError(f"{name} must be finite and in {rng}, got {np.asarray(value).tolist()!r}")
    return arr


def check_timing(dt: object, max_torque: object) -> tuple[float, float]:
    """Validate a sample time [s] and a torque limit [N·m]."""
    if not (isinstance(dt, (int, float, np.floating)) and math.isfinite(dt) and 0 < dt <= 1.0):
        raise ValueError(f"dt must be a sample time in (0, 1] s, got {dt!r}")
    if not (isinstance(max_torque, (int, float, np.floating)) and math.isfinite(max_torque) and max_torque > 0):
        raise ValueError(f"max_torque must be a finite torque limit > 0 N·m, got {max_torque!r}")
    return float(dt), float(max_torque)


def check_hold(name: str, rate_hz: float, dt: float, *, per: str, high: float = 1e6) -> int:
    """Control periods per sample of a slower rate: 1/(rate_hz·dt), which must be an integer in [1, ``high``].

    Args:
        name: The rate's parameter name (for the message). rate_hz: The rate [Hz] > 0.
        dt: The control period [s]. per: What one such sample is (for the message, e.g. "decision").

    Raises:
        ValueError: The ratio is not a whole number of control periods in range; the message names ``name``.
    """
    ratio = 1.0 / (rate_hz * dt)
    if not 1 - 1e-9 <= ratio <= high or abs(ratio - round(ratio)) > 1e-6:
        raise ValueError(f"1/({name}·dt) must be an integer in [1, {high:g}] (control steps per {per}); got "
                         f"{name}={rate_hz}, dt={dt} -> {ratio:g}")
    return round(ratio)


class Controller:
    """A stateful, batched wheel-torque controller with a fixed sample time.

    Call it once per sample with the observation(s) of MecanumTrack-v0, (N, 19) or (19,); it returns
    the wheel torques (N, 4) or (4,) [N·m], clipped to ±``max_torque``. The batch size is fixed by
    the first call (or :meth:`reset` with ``batch_size``); rows are independent robots.

    Attributes:
        name: Short name of the law.
        dt: Sample time [s]; it must equal the environment's control period.
        max_torque: Output limit per wheel [N·m].
        components: The parts of the last control, name → array with a leading batch axis.
    """

    name = "controller"

    def __init__(self, *, dt: float, max_torque: float) -> None:
        self.dt, self.max_torque = check_timing(dt, max_torque)
        self._n: int | None = None
        self.components: dict[str, np.ndarray] = {}

    # -- batch bookkeeping ---------------------------------------------------------------------------
    @property
    def batch_size(self) -> int | None:
        """Number of robots (None until fixed)."""
        return self._n

    @property
    def gains(self) -> dict[str, object]:
        """The gains, by keyword name (as :func:`baselines.make_policy` takes them)."""
        return {}

    def per_robot_rows(self) -> int | None:
        """The batch size that per-robot gains or models imply, or None."""
        return None

    def reset(self, batch_size: int | None = None, *, rows: np.ndarray | None = None) -> None:
        """Forget the controller's memory.

        Args:
            batch_size: Fix the batch size (resetting every row). With neither argument everything is
                forgotten, including the batch size, which the next call fixes again.
            rows: Boolean mask (N,): reset only these rows (at the start of their new episode).
        """
        if rows is not None:
            mask = np.asarray(rows, dtype=bool)
            if self._n is None or mask.shape != (self._n,):
                raise ValueError(f"rows must be a boolean mask of shape ({self._n},), got shape {mask.shape}")
            self._reset_rows(mask)
            return
        if batch_size is None:
            self._n = None
            self.components = {}
            self._forget()
            return
        if int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
        fixed = self.per_robot_rows()
        if fixed is not None and fixed != batch_size:
            raise ValueError(f"per-robot gains or models are given for {fixed} robots; batch_size must be {fixed}, "
                             f"got {batch_size}")
        self._n = int(batch_size)
        self.components = {}
        self._allocate(self._n)

    def _forget(self) -> None:
        pass

    def _allocate(self, n: int) -> None:
        pass

    def _reset_rows(self, mask: np.ndarray) -> None:
        pass

    # -- control -------------------------------------------------------------------------------------
    def __call__(self, obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs)
        single = o.ndim == 1
        if single:
            o = o[None]
        if o.ndim != 2 or o.shape[1] != OBS_DIM:
            raise ValueError(f"obs must have shape ({OBS_DIM},) or (N, {OBS_DIM}), got {np.shape(obs)}")
        if self._n is None:
            self.reset(batch_size=o.shape[0])
        elif o.shape[0] != self._n:
            raise ValueError(f"the batch size is fixed at {self._n}, got {o.shape[0]} observations "
                             "(call reset(batch_size) to change it)")
        if not np.all(np.isfinite(o)):
            raise ValueError("obs must be finite")
        tau = self._control(o)
        np.clip(tau, -self.max_torque, self.max_torque, out=tau)
        self.components["tau"] = tau.copy()
        return tau[0] if single else tau

    def _control(self, obs: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    @staticmethod
    def errors(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Tracking errors e = q_ref − q (heading wrapped) and ė = q̇_ref − q̇, each (N, 3)."""
        o = unpack(obs)
        e = o.q_ref - o.q
        e[:, 2] = wrap_angle(e[:, 2])
        return e, o.qd_ref - o.qd

    def __repr__(self) -> str:
        g = ", ".join(f"{k}={np.asarray(v).tolist()!r}" for k, v in self.gains.items())
        return f"{type(self).__name__}({g}, dt={self.dt}, max_torque={self.max_torque})"


class UltraLocalController(Controller):
    """Common part of the model-free laws: LESO on all three axes, and the allocation.

    Each call: recover the control applied over the last period, u_prev = ζ⁺(φ_prev) τ_prev (φ_prev
    the heading the torques were allocated at), update the LESO with the measured q̇ and u_prev,
    compute u from the law, and allocate τ = ζ(φ) u.

    Args:
        omega0: LESO bandwidth ω0 [rad/s] > 0 (scalar, per axis (3,), or per robot (N, 3)).
        alpha: The ultra-local model's α > 0 (same shapes).
        dt: Sample time [s].
        max_torque: Output limit per wheel [N·m].
        geometry: The geometry the allocation uses (the controller's configuration).
        observer: LESO discretisation, ``"exact"`` or ``"euler"`` (see :mod:`baselines.observer`).
    """

    def __init__(self, *, omega0: object, alpha: object, dt: float, max_torque: float,
                 geometry: Geometry | None = None, observer: str = "exact") -> None:
        super().__init__(dt=dt, max_torque=max_torque)
        if geometry is None:
            geometry = Geometry()
        if not isinstance(geometry, Geometry):
            raise ValueError(  # noqa: TRY004
                f"geometry must be a baselines.Geometry, got {type(geometry).__name__}")
        self.geometry = geometry
        self.omega0 = check_gain("omega0", omega0)
        self.alpha = check_gain("alpha", alpha)
        self.observer = LESO(omega0=self.omega0, alpha=self.alpha, dt=self.dt, width=3, method=observer)
        self._phi_prev = np.zeros(0)
        self._scratch = (np.zeros((0, 4)), np.zeros((0, 3)))

    def _gain_arrays(self) -> list[tuple[str, np.ndarray]]:
        return [("omega0", self.omega0), ("alpha", self.alpha)]

    def per_robot_rows(self) -> int | None:
        rows = {g.shape[0] for _, g in self._gain_arrays() if g.ndim == 2}
        if len(rows) > 1:
            raise ValueError(f"per-robot gains disagree on the number of robots: {sorted(rows)}")
        return rows.pop() if rows else None

    def _forget(self) -> None:
        self.observer.reset()

    def _allocate(self, n: int) -> None:
        self.observer.reset(n)
        self._phi_prev = np.zeros(n)
        self._scratch = (np.empty((n, 4)), np.empty((n, 3)))

    def _reset_rows(self, mask: np.ndarray) -> None:
        self.observer.reset(rows=mask)

    def _control(self, obs: np.ndarray) -> np.ndarray:
        o = kernel_array(obs)
        n = o.shape[0]
        u_prev, f_hat, u = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        tau = np.empty((n, 4))
        front = (o, self._phi_prev, self.geometry.lever, *self.observer.kernel_state(n), *self._scratch)
        parts = self._step(front, (u_prev, f_hat, u), tau)
        self.components = {"F_hat": f_hat, **parts, "u": u}
        return tau

    def _step(self, front: tuple, outputs: tuple[np.ndarray, np.ndarray, np.ndarray],
              tau: np.ndarray) -> dict[str, np.ndarray]:
        """One sample by the law's compiled step (:func:`ipd_step`, :func:`ipdsmc_step`).

        ``front`` holds its arguments up to the law's gains (observation, φ_prev, lever, the LESO's
        state, scratch), ``outputs`` (u_prev, F̂, u) (N, 3); the torque goes into ``tau`` (N, 4). Returns the
        law's own components.
        """
        raise NotImplementedError


class IPD(UltraLocalController):
    """Intelligent PD (eq. 21): u = (Kp e + Kd ė + q̈_ref − F̂) / α.

    With a perfect observer the error obeys ë + Kd ė + Kp e = F̂ − F (eq. 22). The paper gives no
    Kp, Kd; :data:`baselines.PAPER_GAINS` uses Kp = λ², Kd = 2λ with the iPDSMC's λ = 3: then
    s = ė + λe obeys ṡ = −λ s + (F̂ − F), i.e. the iPD *is* the iPDSMC with a linear reaching law
    on the same sliding surface, and the two differ only in the reaching law.

    Args:
        kp: Position gain Kp [1/s²] > 0 (scalar, per axis (3,), or per robot (N, 3)).
        kd: Velocity gain Kd [1/s] > 0.
        omega0, alpha, dt, max_torque, geometry, observer: As for :class:`UltraLocalController`.

    Components: ``F_hat``, ``u_ipd`` (= ``u``), ``u_switch`` (zeros), ``u`` (N, 3), ``tau`` (N, 4).
    """

    name = "ipd"

    def __init__(self, *, kp: object, kd: object, omega0: object, alpha: object, dt: float = 1e-3,
                 max_torque: float = 20.0, geometry: Geometry | None = None, observer: str = "exact") -> None:
        self.kp = check_gain("kp", kp)
        self.kd = check_gain("kd", kd)
        super().__init__(omega0=omega0, alpha=alpha, dt=dt, max_torque=max_torque, geometry=geometry,
                         observer=observer)
        self._kgains = tuple(gain_rows(g, 3) for g in (self.kp, self.kd, self.alpha))

    def _gain_arrays(self) -> list[tuple[str, np.ndarray]]:
        return [("kp", self.kp), ("kd", self.kd), *super()._gain_arrays()]

    @property
    def gains(self) -> dict[str, object]:
        return dict(self._gain_arrays())

    def kernel_gains(self) -> tuple[np.ndarray, ...]:
        """(kp, kd, alpha) as :func:`ipd_law` takes them: float64 (1, 3) or (N, 3)."""
        return self._kgains

    def _step(self, front: tuple, outputs: tuple[np.ndarray, np.ndarray, np.ndarray],
              tau: np.ndarray) -> dict[str, np.ndarray]:
        ipd_step(*front, *self._kgains, *outputs, tau)
        u = outputs[2]
        return {"u_ipd": u.copy(), "u_switch": np.zeros_like(u)}


class IPDSMC(UltraLocalController):
    """Model-free sliding-mode control on the ultra-local model (eqs. 37-47).

    s = ė + λ e (eq. 40) and u = (q̈_ref + λ ė + k1 |s|^γ sign(s) + k2 |s|^β sign(s) − F̂) / α
    (eq. 47): the iPD's Kp and Kd cancel against the equivalent control (eq. 43), so they are not
    parameters. The sliding variable then obeys ṡ = (F̂ − F) − k1 |s|^γ sign(s) − k2 |s|^β sign(s)
    (eq. 45); k1 dominates for |s| > 1, k2 for |s| < 1.

    Args:
        lam: Sliding-surface slope λ [1/s] > 0 (Table 3: 3).
        k1: Gain of the high power, > 0 (Table 3: 0.8).
        k2: Gain of the low power, > 0 (Table 3: 0.8).
        gamma: High power γ > 1 (not given by the paper; :data:`baselines.PAPER_GAINS` uses 2).
        beta: Low power β in (0, 1) (Table 3: 0.6).
        omega0, alpha, dt, max_torque, geometry, observer: As for :class:`UltraLocalController`.

    Components: ``F_hat``; ``u_ipd`` = (q̈_ref + λ ė − F̂)/α (eq. 21 plus the equivalent control of
    eq. 43); ``u_switch`` = the reaching term of eq. 44; ``u`` = their sum; ``s`` (N, 3); ``tau``.
    """

    name = "ipdsmc"

    def __init__(self, *, lam: object, k1: object, k2: object, gamma: object, beta: object, omega0: object,
                 alpha: object, dt: float = 1e-3, max_torque: float = 20.0, geometry: Geometry | None = None,
                 observer: str = "exact") -> None:
        self.lam = check_gain("lam", lam)
        self.k1 = check_gain("k1", k1)
        self.k2 = check_gain("k2", k2)
        self.gamma = check_gain("gamma", gamma, low=1.0)
        self.beta = check_gain("beta", beta, low=0.0, high=1.0)
        super().__init__(omega0=omega0, alpha=alpha, dt=dt, max_torque=max_torque, geometry=geometry,
                         observer=observer)
        self._kgains = tuple(gain_rows(g, 3) for g in (self.lam, self.k1, self.k2, self.gamma, self.beta, self.alpha))

    def _gain_arrays(self) -> list[tuple[str, np.ndarray]]:
        return [("lam", self.lam), ("k1", self.k1), ("k2", self.k2), ("gamma", self.gamma), ("beta", self.beta),
                *super()._gain_arrays()]

    @property
    def gains(self) -> dict[str, object]:
        return dict(self._gain_arrays())

    def kernel_gains(self) -> tuple[np.ndarray, ...]:
        """(lam, k1, k2, gamma, beta, alpha) as :func:`ipdsmc_law` takes them: float64 (1, 3) or (N, 3)."""
        return self._kgains

    def _step(self, front: tuple, outputs: tuple[np.ndarray, np.ndarray, np.ndarray],
              tau: np.ndarray) -> dict[str, np.ndarray]:
        n = tau.shape[0]
        u_ipd, u_sw, s = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        ipdsmc_step(*front, *self._kgains, *outputs, u_ipd, u_sw, s, tau)
        return {"u_ipd": u_ipd, "u_switch": u_sw, "s": s}
