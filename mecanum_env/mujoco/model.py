"""The Mecanum robot as an MJCF model with passive rollers, generated from :class:`~mecanum_env.RobotParams`.

Each wheel is a hub on a hinge (the axle, along the body's x_b) carrying ``n_rollers`` passive rollers,
each on its own hinge and with a barrel-like ellipsoid (or a capsule) collision geom, its axis at
``roller_angle`` to the axle.
Wheel order, positions and roller hands follow docs/model.md §1 (wheel 1 rear-right, 2 rear-left,
3 front-left, 4 front-right; y_b forward): only the rollers' contacts with the floor move the robot.

What eq. 13 lumps into parameters is placed where a physics engine has it:

* mass m and yaw inertia I_z are those of the whole multibody (chassis + hubs + rollers; the chassis'
  yaw inertia is set so that the free joint's yaw entry of the mass matrix equals I_z);
* the wheel spin inertia I_w is the wheel joint's inertia (hub + its rollers about the axle);
* viscous friction D_θ is the wheel joint's ``damping`` (integrated implicitly by ``implicitfast``),
  Coulomb friction f_i·R its ``frictionloss`` (a dry-friction constraint: true stiction, no creep);
* the ground friction coefficient and the contact softness (MuJoCo's ``solref`` time constant and
  damping ratio) are options of :class:`MuJoCoOptions`, i.e. of the scenario.

Geometry the paper does not give is chosen so that the rolling radius averages to R exactly; the
envelope of the rollers is not quite a circle (a ripple of 0.04 mm peak to peak with ellipsoids,
0.6 mm with capsules: the roller bumps).
The masses and inertias of one episode are written into a compiled model in place
(:func:`set_params`), so domain randomisation needs no recompilation; the geometry (R, a, b, the
rollers) is compiled once per value.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..optional import try_import
from ..params import RobotParams
from ..validation import check_int, check_number

with try_import("mujoco", extra="mujoco") as _mujoco:
    import mujoco

__all__ = [
    "MAX_TIMESTEP",
    "MIN_TIMESTEP",
    "MUJOCO_FIELDS",
    "ROLLER_PHASES",
    "ROLLER_RADIUS",
    "ROLLER_SHAPES",
    "WHEEL_LAYOUT",
    "ModelIndex",
    "MuJoCoOptions",
    "RollerGeometry",
    "build_mjcf",
    "compile_model",
    "roller_geometry",
    "model_index",
    "set_params",
]

#: The physics steps [s] the model is built for (dt/substeps of the MuJoCo env).
MIN_TIMESTEP, MAX_TIMESTEP = 1e-5, 1e-2

#: Per wheel (docs/model.md §1): sign of x_b (±a), sign of y_b (±b), roller hand k_i.
WHEEL_LAYOUT: tuple[tuple[int, int, int], ...] = ((1, -1, 1), (-1, -1, -1), (-1, 1, 1), (1, 1, -1))

# Mass of one wheel assembly (hub + rollers) [kg] and the rollers' share of it; the paper gives
# neither (docs/model.md §6 takes I_w from a 2 kg disc).
_WHEEL_MASS = 2.0
_ROLLER_SHARE = 0.25
#: Roller shapes: a barrel-like ellipsoid (envelope within 0.04 mm of a circle) or a capsule (fast,
#: with a ripple of about 0.6 mm peak to peak: the roller bumps), see docs/mujoco.md.
ROLLER_SHAPES = ("ellipsoid", "capsule")
#: How the wheels' roller phases are set at a reset (:attr:`MuJoCoOptions.roller_phases`).
ROLLER_PHASES = ("random", "aligned")
#: Default collision roller radius at its middle / R per shape (:attr:`MuJoCoOptions.roller_radius`).
ROLLER_RADIUS = {"ellipsoid": 0.4, "capsule": 1.0 / 3.0}
_CAPSULE_HALF_LENGTH = 0.225  # half-length / roller-centre radius: the capsule's smallest ripple
_CHASSIS_HALF_HEIGHT = 0.04  # [m], for the roll and pitch inertia only
# a real roller's radius at its middle / R: 30 mm rollers on a 150 mm wheel (AndyMark's 8 in wheel has
# 1.25 in centre rollers, 0.16 of its diameter)
_REAL_ROLLER_RADIUS = 0.2


@dataclass(frozen=True)
class MuJoCoOptions:
    """What the MuJoCo plant has beyond :class:`~mecanum_env.RobotParams`.

    Attributes:
        n_rollers: Passive rollers per wheel (6 to 32).
        roller_shape: ``"ellipsoid"`` (barrel-like, the default) or ``"capsule"`` (see :data:`ROLLER_SHAPES`).
        roller_angle: Angle between a roller's axis and the wheel axle [rad] (π/4 for eq. 1's J).
        roller_radius: The collision rollers' radius at their middle over R (0.1 to 0.5; None: the
            shape's default of :data:`ROLLER_RADIUS`). The inertia is a real roller's whatever it is.
        ground_friction: Coulomb friction coefficient μ of the roller-floor contacts (> 0).
        contact_timeconst: MuJoCo ``solref`` time constant of the contacts [s] (>= 2 physics steps).
        contact_dampratio: ``solref`` damping ratio of the contacts (> 0).
        roller_damping: Viscous friction of each roller's bearing [N·m·s/rad] (>= 0), the friction
            eq. 13 lumps into the wheels.
        cone: MuJoCo's friction cone, ``"elliptic"`` (the default: the same traction in every
            direction of the contact plane) or ``"pyramidal"`` (its four sides bound |f_x| + |f_y|,
            so a roller's traction depends on the robot's heading, docs/mujoco.md).
        impratio: MuJoCo's friction-to-normal impedance ratio (>= 1).
        roller_phases: ``"random"`` (the default: each wheel's angle, hence which of its rollers
            touches the floor, drawn uniformly over one roller pitch at every reset, from the
            episode's seed) or ``"aligned"`` (every wheel at angle 0, all four in phase).
    """

    n_rollers: int = 10
    roller_shape: str = "ellipsoid"
    roller_angle: float = math.pi / 4
    ground_friction: float = 1.0
    contact_timeconst: float = 0.005
    contact_dampratio: float = 1.0
    roller_damping: float = 1e-4
    roller_radius: float | None = None
    cone: str = "elliptic"
    impratio: float = 1.0
    roller_phases: str = "random"

    def __post_init__(self) -> None:
        # numbers are numbers (None, strings, booleans and lists were TypeErrors or converted); names are strings
        object.__setattr__(self, "n_rollers", check_int("MuJoCoOptions.n_rollers", self.n_rollers, 6, 32))
        if not isinstance(self.roller_shape, str) or self.roller_shape not in ROLLER_SHAPES:
            raise ValueError(f"MuJoCoOptions.roller_shape must be one of {list(ROLLER_SHAPES)}, got {self.roller_shape!r}")
        if not isinstance(self.cone, str) or self.cone not in ("pyramidal", "elliptic"):
            raise ValueError(f"MuJoCoOptions.cone must be 'pyramidal' or 'elliptic', got {self.cone!r}")
        if not isinstance(self.roller_phases, str) or self.roller_phases not in ROLLER_PHASES:
            raise ValueError(f"MuJoCoOptions.roller_phases must be one of {list(ROLLER_PHASES)}, "
                             f"got {self.roller_phases!r}")
        checks = (("roller_angle", 0.1, math.pi / 2 - 0.1), ("ground_friction", 1e-3, 10.0),
                  ("contact_timeconst", 1e-4, 1.0), ("contact_dampratio", 1e-3, 10.0),
                  ("roller_damping", 0.0, 1.0), ("impratio", 1.0, 1000.0))
        if self.roller_radius is not None:
            checks += (("roller_radius", 0.1, 0.5),)
        for name, lo, hi in checks:
            object.__setattr__(self, name, check_number(f"MuJoCoOptions.{name}", getattr(self, name), lo, hi))

    def check_timestep(self, timestep: float) -> None:
        """Raise ValueError unless ``contact_timeconst`` spans at least two physics steps of ``timestep`` [s].

        MuJoCo would silently stiffen a shorter time constant to two steps.
        """
        if self.contact_timeconst < 2 * timestep * (1 - 1e-9):
            raise ValueError(f"MuJoCoOptions.contact_timeconst must be >= 2 physics steps "
                             f"({2 * timestep:g} s at dt/substeps = {timestep:g} s), got {self.contact_timeconst!r}")

    def geometry(self, wheel_radius: float) -> RollerGeometry:
        """The rollers of a wheel of radius ``wheel_radius`` [m] with these options (:func:`roller_geometry`)."""
        return roller_geometry(wheel_radius, self.n_rollers, self.roller_angle, self.roller_shape, self.roller_radius)

    @property
    def geometry_key(self) -> MuJoCoOptions:
        """These options with the per-reset ones at their defaults: equal keys compile to the same model."""
        return dataclasses.replace(self, roller_phases="random")

    def replace(self, **changes: Any) -> MuJoCoOptions:
        """A copy with some fields changed (validated again); unknown names raise ValueError."""
        unknown = set(changes) - set(MUJOCO_FIELDS)
        if unknown:
            raise ValueError(f"unknown MuJoCo option(s) {sorted(unknown)}; valid: {list(MUJOCO_FIELDS)}")
        return dataclasses.replace(self, **changes)


MUJOCO_FIELDS = tuple(f.name for f in dataclasses.fields(MuJoCoOptions))


@dataclass(frozen=True)
class RollerGeometry:
    """The rollers of one wheel.

    Attributes:
        shape: One of :data:`ROLLER_SHAPES`.
        centre: Distance of a roller's centre from the axle [m].
        radius: The roller's radius at its middle [m].
        half_length: The capsule's half segment length, or the ellipsoid's semi-axis along the roller [m].
    """

    shape: str
    centre: float
    radius: float
    half_length: float

    def envelope(self, n_rollers: int, roller_angle: float, wheel_angle: np.ndarray) -> np.ndarray:
        """Depth of the wheel's lowest point below its axle at the given wheel angles [m], shape of ``wheel_angle``.

        Its mean over a turn is the rolling radius; its ripple lifts the axle as the rollers hand over.
        """
        psi = np.asarray(wheel_angle, float)[..., None] + 2 * np.pi * np.arange(n_rollers) / n_rollers
        uz = math.sin(roller_angle) * np.sin(psi)  # vertical component of the roller axis at the bottom
        if self.shape == "capsule":
            ext = self.half_length * np.abs(uz) + self.radius
        else:  # support function of the ellipsoid (radius, radius, half_length) along the vertical
            ext = np.sqrt(self.radius**2 * (1 - uz**2) + self.half_length**2 * uz**2)
        return (self.centre * np.cos(psi) + ext).max(axis=-1)

    def ripple(self, n_rollers: int, roller_angle: float) -> float:
        """Peak-to-peak variation of the envelope over a turn [m]."""
        e = self.envelope(n_rollers, roller_angle, np.linspace(0, 2 * np.pi / n_rollers, 721))
        return float(e.max() - e.min())


@functools.lru_cache(maxsize=32)
def roller_geometry(radius: float, n_rollers: int, roller_angle: float, shape: str = "ellipsoid",
                    roller_radius: float | None = None) -> RollerGeometry:
    """Rollers of ``shape`` whose envelope is as round as the shape allows, with mean rolling radius ``radius`` [m].

    ``roller_radius`` is the rollers' radius at their middle over ``radius`` (None: the shape's default,
    :data:`ROLLER_RADIUS`).
    """
    rr = (ROLLER_RADIUS[shape] if roller_radius is None else roller_radius) * radius
    turn = np.linspace(0, 2 * np.pi / n_rollers, 721)[:-1]

    def make(rc: float, f: float) -> RollerGeometry:
        if shape == "capsule":
            return RollerGeometry(shape, rc, rr, _CAPSULE_HALF_LENGTH * rc)
        # the ellipsoid matching the barrel's curvature has the semi-axis sqrt(rr·rc)/sin α (f = 1)
        return RollerGeometry(shape, rc, rr, f * math.sqrt(rr * rc) / math.sin(roller_angle))

    rc = radius - rr
    f = 1.0
    for _ in range(3):  # the roundest ellipsoid, then the centre radius that makes the mean rolling radius R
        if shape == "ellipsoid":
            fs = np.linspace(0.9, 1.5, 121)
            f = float(fs[np.argmin([make(rc, x).ripple(n_rollers, roller_angle) for x in fs])])
        rc += radius - float(make(rc, f).envelope(n_rollers, roller_angle, turn).mean())
    return make(rc, f)


def _f(x: float) -> str:
    return f"{x:.9g}"


def build_mjcf(params: RobotParams, options: MuJoCoOptions, *, timestep: float = 1e-3) -> str:
    """The MJCF text of the robot on a floor (masses and inertias of ``params``; see :func:`set_params`).

    Bodies: ``chassis`` (free joint ``root``), ``wheel1``..``wheel4`` (hinges ``wheel1``.., actuators
    ``motor1``..), ``roller{i}_{j}``. A positive wheel angle rolls the hub forward (+y_b).
    """
    if not (math.isfinite(timestep) and MIN_TIMESTEP <= timestep <= MAX_TIMESTEP):
        raise ValueError(f"timestep must be in [{MIN_TIMESTEP:g}, {MAX_TIMESTEP:g}] s, got {timestep!r}")
    options.check_timestep(timestep)
    n, alpha = options.n_rollers, options.roller_angle
    geo = options.geometry(params.wheel_radius)
    a, b, r = params.half_width, params.half_length, params.wheel_radius
    width = 2 * geo.half_length * math.cos(alpha) + 2 * geo.radius  # axial extent of a wheel
    friction = f"{_f(options.ground_friction)} 0.005 0.0001"
    # on both geoms of every roller-floor pair: MuJoCo mixes the two geoms' solref (a roller left at the
    # default 0.02 s would make the pair's time constant 12.5 ms instead of contact_timeconst)
    solref = f"{_f(options.contact_timeconst)} {_f(options.contact_dampratio)}"
    size = (f"{_f(geo.radius)} {_f(geo.half_length)}" if geo.shape == "capsule"
            else f"{_f(geo.radius)} {_f(geo.radius)} {_f(geo.half_length)}")
    lines = [
        '<mujoco model="mecanum">',
        '  <compiler angle="radian" autolimits="true"/>',
        f'  <option timestep="{_f(timestep)}" integrator="implicitfast" cone="{options.cone}" '
        f'impratio="{_f(options.impratio)}"/>',
        '  <default><geom contype="0" conaffinity="0" condim="3"/></default>',
        '  <worldbody>',
        f'    <geom name="floor" type="plane" size="0 0 0.1" contype="0" conaffinity="1" '
        f'friction="{friction}" '
        f'solref="{solref}" rgba="0.9 0.9 0.9 1"/>',
        f'    <body name="chassis" pos="0 0 {_f(r)}">',
        '      <freejoint name="root"/>',
        '      <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>',
        f'      <geom type="box" size="{_f(0.8 * a)} {_f(0.8 * b)} {_f(_CHASSIS_HALF_HEIGHT)}" '
        'rgba="0.3 0.3 0.3 1"/>',
    ]
    for i, (sx, sy, k) in enumerate(WHEEL_LAYOUT, start=1):
        lines += [
            f'      <body name="wheel{i}" pos="{_f(sx * a)} {_f(sy * b)} 0">',
            # axis −x: a positive angle moves the hub forward (+y_b)
            f'        <joint name="wheel{i}" type="hinge" axis="-1 0 0" solimpfriction="0.999 0.9999 0.001"/>',
            '        <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>',
            f'        <geom type="cylinder" size="{_f(0.5 * geo.centre)} {_f(0.5 * width)}" '
            'zaxis="1 0 0" rgba="0.1 0.1 0.1 1"/>',
        ]
        for j in range(n):
            psi = 2 * math.pi * j / n
            pos = (0.0, geo.centre * math.sin(psi), -geo.centre * math.cos(psi))
            axis = (k * math.cos(alpha), math.sin(alpha) * math.cos(psi), math.sin(alpha) * math.sin(psi))
            lines += [
                f'        <body name="roller{i}_{j}" pos="{" ".join(_f(v) for v in pos)}" '
                f'zaxis="{" ".join(_f(v) for v in axis)}">',
                f'          <joint type="hinge" axis="0 0 1" damping="{_f(options.roller_damping)}"/>',
                '          <inertial pos="0 0 0" mass="1" diaginertia="1 1 1"/>',
                # MuJoCo takes the larger of two geoms' friction: the rollers carry the floor's
                f'          <geom type="{geo.shape}" size="{size}" contype="1" friction="{friction}" '
                f'solref="{solref}" rgba="0.8 0.5 0.1 1"/>',
                '        </body>',
            ]
        lines.append('      </body>')
    lines += ['    </body>', '  </worldbody>', '  <actuator>']
    lines += [f'    <motor name="motor{i}" joint="wheel{i}" gear="1"/>' for i in range(1, 5)]
    lines += ['  </actuator>', '</mujoco>']
    return "\n".join(lines) + "\n"


def compile_model(params: RobotParams, options: MuJoCoOptions, *, timestep: float = 1e-3) -> mujoco.MjModel:
    """Compile :func:`build_mjcf` and write ``params``' masses, inertias and friction into it."""
    _mujoco.check()
    model = mujoco.MjModel.from_xml_string(build_mjcf(params, options, timestep=timestep))
    set_params(model, params, options)
    return model


@dataclass(frozen=True)
class ModelIndex:
    """Where the parts of a model of :func:`build_mjcf` are, looked up once (index arrays, no names per reset).

    Attributes:
        chassis: Body id of the chassis.
        wheels: Body ids of the hubs, (4,), wheel order of eq. 1.
        rollers: Body ids of the rollers, (4, n_rollers).
        wheel_dofs: The wheel joints' indices in ``qvel``, (4,).
        wheel_qpos: The wheel joints' indices in ``qpos``, (4,).
        roller_qpos: The roller joints' indices in ``qpos``, (4 · n_rollers,).
    """

    chassis: int
    wheels: np.ndarray
    rollers: np.ndarray
    wheel_dofs: np.ndarray
    wheel_qpos: np.ndarray
    roller_qpos: np.ndarray


def model_index(model: mujoco.MjModel, n_rollers: int) -> ModelIndex:
    """The :class:`ModelIndex` of a model of :func:`build_mjcf` with ``n_rollers`` rollers per wheel."""
    _mujoco.check()

    def body(name: str) -> int:
        return int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name))

    joints = [int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"wheel{i}")) for i in range(1, 5)]
    rollers = np.array([[body(f"roller{i}_{j}") for j in range(n_rollers)] for i in range(1, 5)], dtype=np.int64)
    roller_qpos = model.jnt_qposadr[model.body_jntadr[rollers.ravel()]].astype(np.int64)
    for arr in (rollers, roller_qpos):
        arr.setflags(write=False)
    idx = ModelIndex(chassis=body("chassis"), wheels=np.array([body(f"wheel{i}") for i in range(1, 5)]),
                     rollers=rollers, wheel_dofs=model.jnt_dofadr[joints].astype(np.int64),
                     wheel_qpos=model.jnt_qposadr[joints].astype(np.int64), roller_qpos=roller_qpos)
    for arr in (idx.wheels, idx.wheel_dofs, idx.wheel_qpos):
        arr.setflags(write=False)
    return idx


def set_params(model: mujoco.MjModel, params: RobotParams, options: MuJoCoOptions, *,
               index: ModelIndex | None = None, scratch: mujoco.MjData | None = None) -> None:
    """Write the masses, inertias and wheel friction of ``params`` into a model of :func:`build_mjcf`.

    The geometry (R, a, b, rollers) must be the one the model was built with; ``index`` (its
    :func:`model_index`) saves the name look-ups, ``scratch`` (an ``MjData`` of the model, which is
    reset) an allocation. Raises ValueError if I_w is too small for the rollers' own
    share, or I_z for the wheels' share.
    """
    _mujoco.check()
    n, alpha = options.n_rollers, options.roller_angle
    idx = model_index(model, n) if index is None else index
    geo = options.geometry(params.wheel_radius)
    a, b = params.half_width, params.half_length
    m_roller = _WHEEL_MASS * _ROLLER_SHARE / n
    m_hub = _WHEEL_MASS * (1 - _ROLLER_SHARE)
    i_ax, i_perp = _roller_inertia(params.wheel_radius, m_roller, n, alpha)
    # a roller's inertia about the axle: its centre at geo.centre, its axis at alpha to the axle
    ca2 = math.cos(alpha) ** 2
    per_roller_axle = m_roller * geo.centre**2 + ca2 * i_ax + (1 - ca2) * i_perp
    hub_axle = params.wheel_inertia - n * per_roller_axle
    if hub_axle <= 1e-6:
        raise ValueError(f"RobotParams.wheel_inertia must exceed the rollers' share {n * per_roller_axle + 1e-6:.3g} "
                         f"kg·m² in the MuJoCo model, got {params.wheel_inertia!r}")
    m_chassis = params.mass - 4 * _WHEEL_MASS
    if m_chassis <= 0.1 * params.mass:
        raise ValueError(f"RobotParams.mass must exceed {4 * _WHEEL_MASS / 0.9:.3g} kg in the MuJoCo model, "
                         f"got {params.mass!r}")
    h = _CHASSIS_HALF_HEIGHT
    model.body_mass[idx.wheels] = m_hub
    model.body_inertia[idx.wheels] = (hub_axle, 0.5 * hub_axle, 0.5 * hub_axle)
    model.body_mass[idx.rollers.ravel()] = m_roller
    model.body_inertia[idx.rollers.ravel()] = (i_perp, i_perp, i_ax)
    model.dof_damping[idx.wheel_dofs] = params.viscous_friction
    model.dof_frictionloss[idx.wheel_dofs] = np.asarray(params.coulomb_friction, dtype=np.float64) * params.wheel_radius
    c = idx.chassis
    model.body_mass[c] = m_chassis
    model.body_inertia[c] = (m_chassis * ((2 * b) ** 2 + (2 * h) ** 2) / 12,
                             m_chassis * ((2 * a) ** 2 + (2 * h) ** 2) / 12, 1.0)
    # the chassis' yaw inertia: whatever makes the whole robot's yaw inertia I_z (the mass matrix is
    # linear in it, so one measurement at a unit value gives it exactly)
    if scratch is None:
        data = mujoco.MjData(model)
    else:  # at qpos0 like a new MjData: the mass matrix, and so I_z's share, depends on the state in its last bits
        data = scratch
        mujoco.mj_resetData(model, data)
    mujoco.mj_forward(model, data)
    yaw = _yaw_inertia(model, data)
    izz = 1.0 + params.yaw_inertia - yaw
    if izz <= 1e-3 * params.yaw_inertia:
        raise ValueError(f"RobotParams.yaw_inertia must exceed the wheels' share {yaw - 1.0:.3g} kg·m² in the "
                         f"MuJoCo model, got {params.yaw_inertia!r}")
    model.body_inertia[c, 2] = izz
    mujoco.mj_setConst(model, data)


def _roller_inertia(wheel_radius: float, mass: float, n_rollers: int, roller_angle: float) -> tuple[float, float]:
    """A roller's moments of inertia about its axis and across it [kg·m²]: those of a real Mecanum roller.

    A solid cylinder of radius :data:`_REAL_ROLLER_RADIUS` · R and of the length a roller must span so that
    its neighbours take over, 2 R tan(π/n)/sin α, whatever the collision shape: the ellipsoid that keeps
    the envelope round is fatter and longer than a real roller (docs/mujoco.md §1).
    """
    r = _REAL_ROLLER_RADIUS * wheel_radius
    length = 2 * wheel_radius * math.tan(math.pi / n_rollers) / math.sin(roller_angle)
    return 0.5 * mass * r**2, mass * (3 * r**2 + length**2) / 12


def _yaw_inertia(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """The free joint's yaw entry of the joint-space mass matrix [kg·m²] (all other joints held)."""
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    return float(full[5, 5])
