"""iPDSMC with a held reaching boost: the fixed structure of the residual RL, as a controller of its own.

The residual agent of :mod:`train` acts on iPDSMC through a gain on the base's sliding variable
(docs/rl.md): each body axis gets an extra saturated-linear reaching term

    b_i = boost_i · clip(s_i / boost_gate, −1, 1)        [N·m per wheel]

with s = ė + λe (iPDSMC's sliding variable, eq. 40) rotated into the body frame at the measured
heading, *sampled every* ``boost_hz`` *and held* in between (feeding the sensor noise of ė through a
gain at every control step would chatter). The wheel command is ``clip(clip(τ_iPDSMC) + J b)``, J the
body-frame allocation :data:`BODY_WHEEL_MAP`; the LESO is fed the applied torque through the next
observation, so F̂ never absorbs the boost. b has the sign of s on every axis: it can only push
toward the sliding surface. With ``boost = 0`` this is iPDSMC bit for bit.

This is the "no learning" row of the residual: the constant action of the agent's action space, with
its magnitude per axis and its gate width as gains that ``mecanum-tune --controller ipdsmc_boost``
tunes with the same cost and held-out selection as every other controller. A learned residual
(``train``, gate mode ``"boost"``) scales these same terms by (1 + a), a ∈ [−1, 1], so an untrained
(zero) action commands this controller bit for bit.

Model-free: it imports what :mod:`baselines.controllers` does (tests/test_import_boundary.py).
"""

from __future__ import annotations

import math

import numpy as np

from mecanum_env.kinematics import wheel_jacobian

from .allocation import Geometry
from .controllers import IPDSMC, check_gain, check_hold

__all__ = ["BODY_WHEEL_MAP", "BOOST_GAINS", "BoostedIPDSMC", "body_frame", "held_gate"]

#: Wheel torques of a body-frame three-axis correction (lateral, forward, lever·yaw) [N·m each]:
#: τ = ζ(φ) u with u = R(φ) (b_x, b_y) and u_φ = b_φ/(a+b) is J b, independent of φ (the yaw column
#: carries the lever, so this is the wheel Jacobian at a unit lever; wheel order of eq. 1).
BODY_WHEEL_MAP: np.ndarray = wheel_jacobian(1.0)
#: The gains this controller adds to iPDSMC's.
BOOST_GAINS: tuple[str, ...] = ("boost_x", "boost_y", "boost_yaw", "boost_gate")


def body_frame(obs: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(φ)ᵀ v on the xy axes, the third axis as is: (N, 3) for observations (N, 19) and v (N, 3).

    φ is the measured heading (observation column 2)."""
    phi = np.asarray(obs, dtype=np.float64)[:, 2]
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * v[:, 0] + s * v[:, 1], -s * v[:, 0] + c * v[:, 1], v[:, 2]], axis=-1)


def held_gate(s_held: np.ndarray, gate: np.ndarray | float) -> np.ndarray:
    """clip(s_held / gate, −1, 1): the per-axis gate (N, 3) of a held body-frame sliding variable."""
    return np.clip(s_held / gate, -1.0, 1.0)


class BoostedIPDSMC(IPDSMC):
    """iPDSMC plus the held reaching boost of the module docstring.

    Args:
        boost_x, boost_y: Magnitude of the lateral and forward boost [N·m per wheel] >= 0.
        boost_yaw: Magnitude of the yaw boost (lever·u_φ) [N·m per wheel] >= 0.
        boost_gate: Width of the gate [m/s on x, y; rad/s on φ] > 0.
            Each boost gain is a number or one value per robot: an (N, 3) array as every gain of
            :func:`baselines.make_policy`, of which boost_x reads column 0, boost_y column 1,
            boost_yaw column 2 and boost_gate all three (per axis).
        boost_hz: How often the sliding variable is sampled and held [Hz]; 1/(boost_hz·dt) must be
            an integer (the residual agent's decision rate).
        lam, k1, k2, gamma, beta, omega0, alpha, dt, max_torque, geometry, observer: As for
            :class:`~baselines.controllers.IPDSMC`.

    Components: iPDSMC's, plus ``s_held`` (the held body-frame sliding variable, (N, 3)), ``gate``
    (its per-axis gate in [−1, 1]) and ``tau_base`` (iPDSMC's clipped torques before the boost).
    """

    name = "ipdsmc_boost"

    def __init__(self, *, boost_x: object, boost_y: object, boost_yaw: object, boost_gate: object,
                 boost_hz: float = 50.0, dt: float = 1e-3, max_torque: float = 20.0,
                 geometry: Geometry | None = None, observer: str = "exact", **ipdsmc: object) -> None:
        super().__init__(dt=dt, max_torque=max_torque, geometry=geometry, observer=observer, **ipdsmc)
        self.boost_x = check_gain("boost_x", boost_x, low_open=False)
        self.boost_y = check_gain("boost_y", boost_y, low_open=False)
        self.boost_yaw = check_gain("boost_yaw", boost_yaw, low_open=False)
        self.boost_gate = check_gain("boost_gate", boost_gate)
        if (isinstance(boost_hz, bool) or not isinstance(boost_hz, (int, float, np.integer, np.floating))
                or not (math.isfinite(boost_hz) and boost_hz > 0)):
            raise ValueError(f"boost_hz must be a number in (0, 1/dt] Hz, got {boost_hz!r}")
        self.boost_hz = float(boost_hz)
        self.period = check_hold("boost_hz", self.boost_hz, self.dt, per="held sample")
        cols = np.broadcast_arrays(self._column(self.boost_x, 0), self._column(self.boost_y, 1),
                                   self._column(self.boost_yaw, 2))
        self._magnitude = np.stack(cols, axis=-1)
        self._gate = np.atleast_2d(self.boost_gate)
        self._phase = np.zeros(0, dtype=np.int64)
        self._held = np.zeros((0, 3))

    @staticmethod
    def _column(g: np.ndarray, i: int) -> np.ndarray:
        return g[..., i] if g.ndim == 2 else np.array([g[i]])

    @property
    def magnitude(self) -> np.ndarray:
        """(boost_x, boost_y, boost_yaw) per robot, (1, 3) or (N, 3) [N·m]."""
        return self._magnitude

    @property
    def gate_width(self) -> np.ndarray:
        """boost_gate per axis, (1, 3) or (N, 3) [m/s, m/s, rad/s]."""
        return self._gate

    def _gain_arrays(self) -> list[tuple[str, np.ndarray]]:
        return [*super()._gain_arrays(), ("boost_x", self.boost_x), ("boost_y", self.boost_y),
                ("boost_yaw", self.boost_yaw), ("boost_gate", self.boost_gate)]

    def _allocate(self, n: int) -> None:
        super()._allocate(n)
        self._phase = np.zeros(n, dtype=np.int64)
        self._held = np.zeros((n, 3))

    def _reset_rows(self, mask: np.ndarray) -> None:
        super()._reset_rows(mask)
        self._phase[mask] = 0
        self._held[mask] = 0.0

    def _control(self, obs: np.ndarray) -> np.ndarray:
        tau = super()._control(obs)
        np.clip(tau, -self.max_torque, self.max_torque, out=tau)
        tau_base = tau.copy()
        due = self._phase % self.period == 0
        if due.any():
            self._held[due] = body_frame(obs, self.components["s"])[due]
        self._phase += 1
        gate = held_gate(self._held, self._gate)
        tau += (self._magnitude * gate) @ BODY_WHEEL_MAP.T
        self.components.update(s_held=self._held.copy(), gate=gate, tau_base=tau_base)
        return tau
