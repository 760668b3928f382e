"""Model-based comparison controllers: the classical SMC and computed torque.

Both invert a dynamic model given to them explicitly (a :class:`~mecanum_env.RobotParams`) with
:func:`mecanum_env.dynamics.inverse_rows` (compiled; :func:`~mecanum_env.dynamics.inverse_dynamics` is its array
form): the least-norm wheel torques that make the *model*
accelerate as commanded, each wheel cancelling the model's own viscous and Coulomb friction.

* :class:`ClassicalSMC` is what the paper's comparison calls "classical SMC" in the usual sense of
  the term: an SMC designed on the nominal model (Table 3). Its equivalent control is the nominal
  inverse dynamics of q̈_ref + λ ė, its switching control a constant-rate reaching law k·sign(s)
  on the same surface s = ė + λ e as the iPDSMC. On the nominal plant it slides exactly; what the
  model does not contain (the disturbance, parameter errors) is rejected only if it stays below k
  in acceleration units.
* :class:`ComputedTorque` is the model-based upper reference: it knows the true plant (one model per
  robot if needed) and applies inverse dynamics of q̈_ref + Kd ė + Kp e.

Conventions as in :mod:`baselines.controllers`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mecanum_env.jit import kernel
from mecanum_env.dynamics import inverse_rows
from mecanum_env.observation import OBS_SLICES, unpack
from mecanum_env.params import N_PARAMS, RobotParams

from .control_laws import tracking_error
from .controllers import Controller, check_gain
from .observer import gain_rows, kernel_array

__all__ = ["ClassicalSMC", "ComputedTorque", "ModelInverse", "smc_law"]

_QDDR = OBS_SLICES["qdd_ref"].start


@kernel(cache=True)
def smc_law(obs: np.ndarray, lam: np.ndarray, k: np.ndarray, boundary_layer: np.ndarray, u_eq: np.ndarray,
            u_sw: np.ndarray, u: np.ndarray, s: np.ndarray) -> None:
    """The classical SMC's commanded acceleration for every row: u = q̈_ref + λ ė + k·sat(s/Φ).

    Args:
        obs: Observations (N, 19) float64.
        lam, k, boundary_layer: Gains, (1, 3) or (N, 3); Φ = 0 gives sign(s).
        u_eq, u_sw, u, s: Outputs (N, 3): q̈_ref + λ ė, k·sat(s/Φ), their sum, s = ė + λ e.
    """
    for i in range(obs.shape[0]):
        gl, gk, gb = (i if lam.shape[0] > 1 else 0), (i if k.shape[0] > 1 else 0), (i if boundary_layer.shape[0] > 1 else 0)
        for j in range(3):
            e, ed = tracking_error(obs, i, j)
            sv = ed + lam[gl, j] * e
            pb = boundary_layer[gb, j]
            if pb > 0.0:
                sat = min(max(sv / pb, -1.0), 1.0)
            else:
                sat = 1.0 if sv > 0.0 else (-1.0 if sv < 0.0 else 0.0)
            ue = obs[i, _QDDR + j] + lam[gl, j] * ed
            us = k[gk, j] * sat
            s[i, j], u_eq[i, j], u_sw[i, j], u[i, j] = sv, ue, us, ue + us


class ModelInverse:
    """Inverse dynamics of one model for every robot, or of one model per robot.

    Args:
        model: A :class:`RobotParams`, a sequence of them (one per robot), or packed parameter rows of
            shape (N, N_PARAMS) (as :attr:`mecanum_env.vector_env.MecanumTrackVectorEnv.true_params`
            or ``RobotParams.to_array`` give them).
    """

    def __init__(self, model: RobotParams | Sequence[RobotParams] | np.ndarray) -> None:
        if isinstance(model, RobotParams):
            self.models: list[RobotParams] = [model]
            self.rows: int | None = None
            self._packed = model.to_array()[None]
            self._group = np.zeros(0, np.int64)
            return
        if isinstance(model, np.ndarray):
            arr = np.asarray(model, dtype=np.float64)
            if arr.ndim == 1:
                arr = arr[None]
            if arr.ndim != 2 or arr.shape[1] != N_PARAMS:
                raise ValueError(f"model must be a RobotParams, a sequence of them or an (N, {N_PARAMS}) array, "
                                 f"got shape {arr.shape}")
            models = [RobotParams.from_array(row) for row in arr]
        else:
            models = list(model)
            if not models or not all(isinstance(m, RobotParams) for m in models):
                raise ValueError("model must be a RobotParams, a non-empty sequence of RobotParams or an "
                                 f"(N, {N_PARAMS}) array")
        keys = [m.to_array().tobytes() for m in models]
        uniq = list(dict.fromkeys(keys))
        self.models = [models[keys.index(k)] for k in uniq]
        self._packed = np.stack([m.to_array() for m in self.models])
        self._group = np.array([uniq.index(k) for k in keys], np.int64)
        self.rows = len(models)

    def __call__(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
        """Wheel torques (N, 4) [N·m] that make the model(s) accelerate at ``qdd`` (N, 3)."""
        # C-contiguous, writable float64: the kernel's one compiled signature
        q, qd, qdd = (np.require(a, np.float64, "CW") for a in (q, qd, qdd))
        n = q.shape[0]
        if self.rows is not None and n != self.rows:
            raise ValueError(f"the model is given for {self.rows} robots, got {n} states")
        group = self._group if self.rows is not None else np.zeros(n, np.int64)
        tau = np.empty((n, 4))
        inverse_rows(q, qd, qdd, self._packed, group, tau)
        return tau


class _ModelBased(Controller):
    def __init__(self, *, model: RobotParams | Sequence[RobotParams] | np.ndarray, dt: float,
                 max_torque: float) -> None:
        super().__init__(dt=dt, max_torque=max_torque)
        self.inverse = ModelInverse(model)

    def per_robot_rows(self) -> int | None:
        rows = {g.shape[0] for g in self.gains.values() if isinstance(g, np.ndarray) and g.ndim == 2}
        if self.inverse.rows is not None:
            rows.add(self.inverse.rows)
        if len(rows) > 1:
            raise ValueError(f"per-robot gains and models disagree on the number of robots: {sorted(rows)}")
        return rows.pop() if rows else None


class ClassicalSMC(_ModelBased):
    """Sliding-mode control on the nominal model (the paper's "classical SMC").

    s = ė + λ e; commanded acceleration q̈_c = q̈_ref + λ ė + k·sat(s/Φ) (sign(s) for Φ = 0);
    τ = inverse dynamics of the model at q̈_c. If the model is exact, ṡ = −k·sat(s/Φ): the same
    surface as the iPDSMC, with a constant-rate reaching law. An unmodelled acceleration d (e.g.
    a wheel-torque disturbance) gives ṡ = d − k·sat(s/Φ): sliding holds while |d| < k.

    Args:
        model: The model the law is designed on (default: the nominal Table 3 robot).
        lam: Surface slope λ [1/s] > 0 (as the iPDSMC: 3).
        k: Switching gain [m/s², m/s², rad/s²] > 0 (default 0.8, the iPDSMC's k1 = k2).
        boundary_layer: Φ >= 0; 0 is the discontinuous classical law (the default), Φ > 0 replaces
            sign(s) by the saturation s/Φ inside |s| < Φ.
        dt: Sample time [s]. max_torque: Output limit per wheel [N·m].

    Components: ``u_eq`` (q̈_ref + λ ė), ``u_switch`` (k·sat(s/Φ)), ``u`` = q̈_c, ``s`` (N, 3), ``tau``.
    """

    name = "smc"

    def __init__(self, *, model: RobotParams | Sequence[RobotParams] | np.ndarray | None = None,
                 lam: object = 3.0, k: object = 0.8, boundary_layer: object = 0.0, dt: float = 1e-3,
                 max_torque: float = 20.0) -> None:
        self.lam = check_gain("lam", lam)
        self.k = check_gain("k", k)
        self.boundary_layer = check_gain("boundary_layer", boundary_layer, low_open=False)
        super().__init__(model=RobotParams() if model is None else model, dt=dt, max_torque=max_torque)
        self._kgains = tuple(gain_rows(g, 3) for g in (self.lam, self.k, self.boundary_layer))

    @property
    def gains(self) -> dict[str, object]:
        return {"lam": self.lam, "k": self.k, "boundary_layer": self.boundary_layer}

    def kernel_gains(self) -> tuple[np.ndarray, ...]:
        """(lam, k, boundary_layer) as :func:`smc_law` takes them: float64 (1, 3) or (N, 3)."""
        return self._kgains

    def _control(self, obs: np.ndarray) -> np.ndarray:
        o = kernel_array(obs)
        u_eq, u_sw, u, s = (np.empty((o.shape[0], 3)) for _ in range(4))
        smc_law(o, *self._kgains, u_eq, u_sw, u, s)
        self.components = {"u_eq": u_eq, "u_switch": u_sw, "u": u, "s": s}
        return self.inverse(o[:, OBS_SLICES["q"]], o[:, OBS_SLICES["qd"]], u)


class ComputedTorque(_ModelBased):
    """Computed torque with PD on the error: τ = inverse dynamics of q̈_ref + Kd ė + Kp e.

    With the true model, the error obeys ë + Kd ė + Kp e = 0 up to the torque hold over a period:
    the behaviour an iPD with the same Kp, Kd approaches as its observer becomes perfect.

    Args:
        model: The true plant: a :class:`RobotParams`, a sequence of them or packed rows (N, N_PARAMS),
            one per robot (e.g. the vector env's ``true_params`` after reset). Default: Table 3.
        kp: Position gain [1/s²] > 0 (default 9). kd: Velocity gain [1/s] > 0 (default 6).
        dt: Sample time [s]. max_torque: Output limit per wheel [N·m].

    Components: ``u`` = commanded q̈ (N, 3), ``tau`` (N, 4).
    """

    name = "computed_torque"

    def __init__(self, *, model: RobotParams | Sequence[RobotParams] | np.ndarray | None = None,
                 kp: object = 9.0, kd: object = 6.0, dt: float = 1e-3, max_torque: float = 20.0) -> None:
        self.kp = check_gain("kp", kp)
        self.kd = check_gain("kd", kd)
        super().__init__(model=RobotParams() if model is None else model, dt=dt, max_torque=max_torque)

    @property
    def gains(self) -> dict[str, object]:
        return {"kp": self.kp, "kd": self.kd}

    def _control(self, obs: np.ndarray) -> np.ndarray:
        o = unpack(obs)
        e, ed = self.errors(obs)
        u = o.qdd_ref + self.kd * ed + self.kp * e
        self.components = {"u": u}
        return self.inverse(o.q, o.qd, u)
