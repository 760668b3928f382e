"""Physical parameters of the four-Mecanum-wheel robot.

The defaults are the paper's Table 3. Values the paper does not give (the wheel inertia,
the Coulomb-friction regularisation) are chosen and justified in ``docs/model.md``.

A :class:`RobotParams` is packed into a flat float64 vector (:meth:`RobotParams.to_array`) so that
the compiled kernels can take one row per robot of a batch; :data:`PARAM_FIELDS` gives the layout.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .validation import check_number, interval, show

__all__ = ["RobotParams", "PARAM_FIELDS", "PARAM_BOUNDS", "N_PARAMS", "P", "pack_params"]

#: Valid range (low, high, unit) of each field: physically meaningful for a wheeled mobile robot, and
#: narrow enough that the packed and derived values (1/R, (a+b)², ...) cannot overflow.
#: ``max_torque`` may also be ``inf`` (no actuator limit beyond the action space's bound).
PARAM_BOUNDS: dict[str, tuple[float, float, str]] = {
    "mass": (0.1, 1e4, "kg"),
    "yaw_inertia": (1e-3, 1e4, "kg·m²"),
    "wheel_inertia": (0.0, 10.0, "kg·m²"),
    "wheel_radius": (1e-3, 1.0, "m"),
    "half_width": (1e-3, 10.0, "m"),
    "half_length": (1e-3, 10.0, "m"),
    "viscous_friction": (0.0, 1e3, "N·m·s/rad"),
    "coulomb_friction": (0.0, 1e4, "N"),
    "coulomb_speed": (1e-6, 100.0, "rad/s"),
    "max_torque": (1e-3, 1e4, "N·m"),
}


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of the robot (SI units).

    Attributes:
        mass: Total mass m of the robot [kg] (Table 3: 40).
        yaw_inertia: Moment of inertia I_z of the whole robot about the vertical axis through its
            centre [kg·m²] (Table 3 prints "I = 6 (N·m)"; the unit is a typo).
        wheel_inertia: Spin inertia I_w of one wheel about its axle [kg·m²]. Not given by the paper;
            0.005625 is a 2 kg, 75 mm uniform disc (see docs/model.md).
        wheel_radius: Wheel radius R [m] (Table 3: 0.075).
        half_width: Half track width a [m] (Table 3: 0.3).
        half_length: Half wheelbase b [m] (Table 3: 0.3).
        viscous_friction: Viscous friction coefficient D_θ of each wheel [N·m·s/rad] (Table 3: 0.2).
        coulomb_friction: Coulomb friction force f_i of each wheel at its rim [N], four values,
            wheel order of eq. (1) (Table 3: 10 N each); the torque is f_i·R·sign(θ̇_i).
        coulomb_speed: Wheel speed [rad/s] below which sign(θ̇) is replaced by the smooth
            θ̇/sqrt(θ̇² + ε²) (see docs/model.md).
        max_torque: Actuator limit of each wheel [N·m]; commands are clipped to ±max_torque.

    Raises:
        ValueError: A field that is not a number in its range of :data:`PARAM_BOUNDS` (the message
            names the field and the range).
    """

    mass: float = 40.0
    yaw_inertia: float = 6.0
    wheel_inertia: float = 0.005625
    wheel_radius: float = 0.075
    half_width: float = 0.3
    half_length: float = 0.3
    viscous_friction: float = 0.2
    coulomb_friction: tuple[float, float, float, float] = field(default=(10.0, 10.0, 10.0, 10.0))
    coulomb_speed: float = 0.05
    max_torque: float = 20.0

    def __post_init__(self) -> None:
        lo, hi, unit = PARAM_BOUNDS["coulomb_friction"]
        cf = self.coulomb_friction
        try:
            values = cf if type(cf) is tuple else [cf] if np.ndim(cf) == 0 else list(cf)
            if len(values) not in (1, 4):
                raise ValueError
            cf = tuple(check_number("coulomb_friction", v, lo, hi) for v in values)
        except (TypeError, ValueError):
            raise ValueError(f"RobotParams.coulomb_friction must be one number or four, each in {interval(lo, hi)} "
                             f"{unit}, got {show(self.coulomb_friction)}") from None
        object.__setattr__(self, "coulomb_friction", cf * (4 // len(cf)))
        for name, (lo, hi, unit) in PARAM_BOUNDS.items():
            if name != "coulomb_friction":
                v = check_number(f"RobotParams.{name}", getattr(self, name), lo, hi, unit=unit,
                                 allow_inf=name == "max_torque")
                object.__setattr__(self, name, v)

    # -- derived quantities -------------------------------------------------------------------------
    @property
    def lever(self) -> float:
        """a + b [m], the rotation lever of every wheel in eq. (1)."""
        return self.half_width + self.half_length

    @property
    def effective_mass(self) -> float:
        """m + 4·I_w/R² [kg]: the translational inertia including the wheels' spin."""
        return _effective_mass(self.mass, self.wheel_inertia, self.wheel_radius)

    @property
    def effective_yaw_inertia(self) -> float:
        """I_z + 4·I_w·(a+b)²/R² [kg·m²]: the yaw inertia including the wheels' spin."""
        return _effective_yaw_inertia(self.yaw_inertia, self.wheel_inertia, self.lever, self.wheel_radius)

    def replace(self, **changes: Any) -> RobotParams:
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ValueError(f"unknown RobotParams field(s) {sorted(unknown)}; valid: {list(PARAM_FIELDS)}")
        return dataclasses.replace(self, **changes)

    def to_array(self) -> np.ndarray:
        """Pack into the float64 vector of length :data:`N_PARAMS` used by the kernels.

        Slots 0-12 are the fields; slots 13-21 are derived from them (1/R, 4I_w/R², inverse effective
        inertias, a+b, f_i·R) and are recomputed here, never read back by :meth:`from_array`.
        """
        return pack_params(self.mass, self.yaw_inertia, self.wheel_inertia, self.wheel_radius, self.half_width,
                           self.half_length, self.viscous_friction, self.coulomb_friction, self.coulomb_speed,
                           self.max_torque)

    @classmethod
    def from_array(cls, arr: np.ndarray) -> RobotParams:
        """Inverse of :meth:`to_array`."""
        a = np.asarray(arr, float)
        if a.shape not in ((N_PARAMS,), (P.TMAX + 1,)):
            raise ValueError(f"params array must have shape ({N_PARAMS},), got {a.shape}")
        v = a.tolist()  # Python floats: the checks' fast path (a reset builds one for its info)
        return cls(mass=v[P.MASS], yaw_inertia=v[P.IZ], wheel_inertia=v[P.IW], wheel_radius=v[P.R],
                   half_width=v[P.A], half_length=v[P.B], viscous_friction=v[P.D],
                   coulomb_friction=tuple(v[P.F1:P.F1 + 4]), coulomb_speed=v[P.EPS], max_torque=v[P.TMAX])


def _effective_mass(mass: float, wheel_inertia: float, wheel_radius: float) -> float:
    return mass + 4.0 * wheel_inertia / wheel_radius**2


def _effective_yaw_inertia(yaw_inertia: float, wheel_inertia: float, lever: float, wheel_radius: float) -> float:
    return yaw_inertia + 4.0 * wheel_inertia * lever**2 / wheel_radius**2


def pack_params(mass: float, yaw_inertia: float, wheel_inertia: float, wheel_radius: float, half_width: float,
                half_length: float, viscous_friction: float, coulomb_friction: tuple[float, float, float, float],
                coulomb_speed: float, max_torque: float) -> np.ndarray:
    """The packed vector of :meth:`RobotParams.to_array` of these field values, without checking them.

    For values already known to be valid: those of a :class:`RobotParams`, or a plant drawn from a
    :class:`~mecanum_env.scenarios.ScenarioConfig`, whose ranges were checked to keep every draw
    inside :data:`PARAM_BOUNDS` (a scenario's draw skips building and checking a RobotParams).
    """
    mass, yaw_inertia, wheel_inertia, r = float(mass), float(yaw_inertia), float(wheel_inertia), float(wheel_radius)
    lev = float(half_width) + float(half_length)
    out = np.empty(N_PARAMS)
    out[P.MASS] = mass
    out[P.IZ] = yaw_inertia
    out[P.IW] = wheel_inertia
    out[P.R] = r
    out[P.A] = half_width
    out[P.B] = half_length
    out[P.D] = viscous_friction
    out[P.F1:P.F1 + 4] = coulomb_friction
    out[P.EPS] = coulomb_speed
    out[P.TMAX] = max_torque
    # derived slots, so that the kernels multiply instead of divide
    out[P.INV_R] = 1.0 / r
    out[P.KW] = 4.0 * wheel_inertia / r**2
    out[P.INV_ME] = 1.0 / _effective_mass(mass, wheel_inertia, r)
    out[P.INV_IZE] = 1.0 / _effective_yaw_inertia(yaw_inertia, wheel_inertia, lev, r)
    out[P.LEV] = lev
    out[P.FR1:P.FR1 + 4] = out[P.F1:P.F1 + 4] * r
    return out


class P:
    """Indices into the packed parameter vector."""

    MASS = 0
    IZ = 1
    IW = 2
    R = 3
    A = 4
    B = 5
    D = 6
    F1 = 7  # 7..10: Coulomb friction of wheels 1..4
    EPS = 11
    TMAX = 12
    # derived from the above by RobotParams.to_array (never set them by hand)
    INV_R = 13
    KW = 14
    INV_ME = 15
    INV_IZE = 16
    LEV = 17
    FR1 = 18  # 18..21: f_i·R [N·m]


N_PARAMS = 22
PARAM_FIELDS = ("mass", "yaw_inertia", "wheel_inertia", "wheel_radius", "half_width", "half_length",
                "viscous_friction", "coulomb_friction", "coulomb_speed", "max_torque")
