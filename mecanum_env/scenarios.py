"""Scenarios: reference, true plant parameters, disturbance, sensor noise and actuator limit.

A :class:`ScenarioConfig` says what is randomised and within which ranges; :func:`sample_scenario`
draws one episode's realisation from a ``numpy.random.Generator``. Every component draws from its
own child generator (spawned from the episode's generator in a fixed order), so changing how one
component is configured (say, the noise level) leaves the other components' draws unchanged: the
one-factor sweeps and the paired comparisons rely on that.

Presets (:data:`PRESETS`) are named overrides of the defaults; anything a preset sets can be
overridden again by keyword. Ranges are documented on the fields and in docs/model.md; the valid
bounds of every field are :data:`RANGE_BOUNDS`, :data:`SCALAR_BOUNDS` and (for the plant)
:data:`~mecanum_env.params.PARAM_BOUNDS`, checked when a config is made (docs/reliability.md).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import disturbances as dist
from . import references as refs
from .params import PARAM_BOUNDS, RobotParams, pack_params
from .validation import check_number, check_pair, interval, show

__all__ = ["ScenarioConfig", "Scenario", "PRESETS", "make_config", "sample_scenario", "DISTURBANCES", "NOISE"]

DISTURBANCES = ("none", "paper", "random")
Range = tuple[float, float]

#: The plant field that each scale range multiplies.
_SCALED = (("mass", "mass_range"), ("yaw_inertia", "yaw_inertia_range"), ("wheel_inertia", "wheel_inertia_range"),
           ("viscous_friction", "viscous_range"), ("coulomb_friction", "coulomb_range"))
#: Valid bounds (low, high, low excluded, unit) of the range fields: both ends of a (low, high) pair
#: must lie in them. Scale factors also keep the scaled plant inside :data:`~mecanum_env.params.PARAM_BOUNDS`.
RANGE_BOUNDS: dict[str, tuple[float, float, bool, str]] = {
    "mass_range": (0.0, 100.0, True, ""),
    "yaw_inertia_range": (0.0, 100.0, True, ""),
    "wheel_inertia_range": (0.0, 100.0, True, ""),
    "viscous_range": (0.0, 100.0, True, ""),
    "coulomb_range": (0.0, 100.0, True, ""),
    "disturbance_amplitude": (0.0, 1e3, False, "N·m"),
    "disturbance_omega": (0.0, 1e4, False, "rad/s"),
    "event_time": (0.0, 1e6, False, "s"),
}
#: Valid ranges of the scalar fields: physically meaningful, and small enough that no observation,
#: noise sample or reward can overflow (``max_torque`` may also be None).
SCALAR_BOUNDS: dict[str, tuple[float, float, bool, str]] = {
    "step_load_prob": (0.0, 1.0, False, ""),
    "step_load_magnitude": (0.0, 1e3, False, "N·m"),
    "impulse_prob": (0.0, 1.0, False, ""),
    "impulse_magnitude": (0.0, 1e3, False, "N·m"),
    "impulse_duration": (0.0, 1e6, True, "s"),
    "position_offset": (0.0, 10.0, False, "m"),
    "heading_offset": (0.0, math.pi, False, "rad"),
    "noise_position": (0.0, 1.0, False, "m"),
    "noise_heading": (0.0, math.pi, False, "rad"),
    "noise_velocity": (0.0, 10.0, False, "m/s"),
    "noise_yaw_rate": (0.0, 10.0, False, "rad/s"),
    # the actuator limit of the drawn plant: RobotParams' own range
    "max_torque": (PARAM_BOUNDS["max_torque"][0], PARAM_BOUNDS["max_torque"][1], False, "N·m"),
    "duration": (0.0, 1e6, True, "s"),
}


@dataclass(frozen=True)
class ScenarioConfig:
    """What one episode looks like, and what is randomised.

    Scale ranges multiply the nominal value in ``params`` and are drawn uniformly; ``(1, 1)`` turns a
    factor off. All lengths in m, angles in rad, torques in N·m, times in s.

    Attributes:
        reference: A reference name (see :data:`mecanum_env.references.REFERENCES`), or a tuple of
            names to draw one from uniformly per episode.
        reference_kwargs: Keyword arguments of the reference builder (e.g. ``radius``), checked
            against :data:`mecanum_env.references.REFERENCE_PARAMS`; when ``reference`` is a tuple,
            every key must be a parameter of every reference in it (any of them may be drawn).
        params: Nominal physical parameters (Table 3 by default).
        mass_range: Scale range of the mass m.
        yaw_inertia_range: Scale range of I_z.
        wheel_inertia_range: Scale range of I_w.
        viscous_range: Scale range of D_θ.
        coulomb_range: Scale range of each wheel's Coulomb friction f_i (drawn per wheel).
        disturbance: ``"none"``, ``"paper"`` (eq. 59) or ``"random"`` (per-wheel sinusoid with
            amplitude in ``disturbance_amplitude``, angular frequency in ``disturbance_omega``,
            uniform phase).
        disturbance_amplitude: Range of the random sinusoid's amplitude [N·m].
        disturbance_omega: Range of its angular frequency [rad/s].
        step_load_prob: Probability of a step load on the wheels in an episode.
        step_load_magnitude: Its per-wheel magnitude is uniform in ±this [N·m].
        impulse_prob: Probability of a rectangular torque impulse in an episode.
        impulse_magnitude: Its per-wheel magnitude is uniform in ±this [N·m].
        impulse_duration: Its duration [s].
        event_time: Range of the start time of the step load and the impulse [s].
        position_offset: Initial x and y offsets from the reference, uniform in ±this [m].
        heading_offset: Initial heading offset, uniform in ±this [rad].
        noise_position: Std. dev. of the white noise on measured x and y [m].
        noise_heading: Std. dev. on measured φ [rad].
        noise_velocity: Std. dev. on measured ẋ and ẏ [m/s].
        noise_yaw_rate: Std. dev. on measured φ̇ [rad/s].
        max_torque: Actuator limit [N·m]; ``None`` keeps ``params.max_torque``.
        duration: Episode length [s] (truncation).
    """

    reference: str | tuple[str, ...] = "circle"
    reference_kwargs: Mapping[str, float] = field(default_factory=dict)
    params: RobotParams = field(default_factory=RobotParams)
    mass_range: Range = (1.0, 1.0)
    yaw_inertia_range: Range = (1.0, 1.0)
    wheel_inertia_range: Range = (1.0, 1.0)
    viscous_range: Range = (1.0, 1.0)
    coulomb_range: Range = (1.0, 1.0)
    disturbance: str = "none"
    disturbance_amplitude: Range = (0.0, 1.0)
    disturbance_omega: Range = (0.5, 5.0)
    step_load_prob: float = 0.0
    step_load_magnitude: float = 0.5
    impulse_prob: float = 0.0
    impulse_magnitude: float = 3.0
    impulse_duration: float = 0.05
    event_time: Range = (2.0, 20.0)
    position_offset: float = 0.0
    heading_offset: float = 0.0
    noise_position: float = 0.0
    noise_heading: float = 0.0
    noise_velocity: float = 0.0
    noise_yaw_rate: float = 0.0
    max_torque: float | None = None
    duration: float = 30.0

    def __post_init__(self) -> None:
        ref = self.reference
        if isinstance(ref, str):
            names: tuple = (ref,)
        elif isinstance(ref, (tuple, list)) and ref and all(isinstance(n, str) for n in ref):
            names = tuple(ref)
        else:
            raise ValueError(f"reference must be a reference name or a non-empty tuple of names from "
                             f"{list(refs.REFERENCES)}, got {show(ref)}")
        for n in names:
            if n not in refs.REFERENCES:
                raise ValueError(f"unknown reference {n!r}; valid: {list(refs.REFERENCES)}")
        object.__setattr__(self, "reference", names[0] if len(names) == 1 else names)
        object.__setattr__(self, "reference_kwargs", refs.check_reference_kwargs(names, self.reference_kwargs))
        if not isinstance(self.params, RobotParams):
            if isinstance(self.params, Mapping):
                object.__setattr__(self, "params", RobotParams().replace(**self.params))
            else:
                raise ValueError(  # noqa: TRY004
                    f"params must be a RobotParams or a mapping of its fields, got {show(self.params)}")
        for name, (lo, hi, lo_open, unit) in RANGE_BOUNDS.items():
            object.__setattr__(self, name, check_pair(name, getattr(self, name), lo, hi, low_open=lo_open, unit=unit))
        if not isinstance(self.disturbance, str) or self.disturbance not in DISTURBANCES:
            raise ValueError(f"disturbance must be one of {list(DISTURBANCES)}, got {show(self.disturbance)}")
        for name, (lo, hi, lo_open, unit) in SCALAR_BOUNDS.items():
            if name == "max_torque" and self.max_torque is None:
                continue
            object.__setattr__(self, name, check_number(name, getattr(self, name), lo, hi, low_open=lo_open,
                                                        unit=unit))
        # the scaled plant at both ends of each range must be a valid RobotParams, so no draw can fail
        nom = self.params
        for field_name, range_name in _SCALED:
            lo, hi, unit = PARAM_BOUNDS[field_name]
            values = getattr(nom, field_name)
            for v in (values if isinstance(values, tuple) else (values,)):
                for end, scale in zip(("low", "high"), getattr(self, range_name)):
                    if not lo <= v * scale <= hi:
                        raise ValueError(f"{range_name} takes params.{field_name} ({v:g}) to {v * scale:g} {unit} "
                                         f"at its {end} end; RobotParams.{field_name} must be in "
                                         f"{interval(lo, hi)} {unit}")

    def replace(self, **changes: Any) -> ScenarioConfig:
        """A copy with some fields changed; unknown names raise ValueError."""
        unknown = set(changes) - set(FIELDS)
        if unknown:
            raise ValueError(f"unknown scenario option(s) {sorted(unknown)}; valid: {sorted(FIELDS)}")
        return dataclasses.replace(self, **changes)


FIELDS = tuple(f.name for f in dataclasses.fields(ScenarioConfig))

_RANDOMISED: dict[str, Any] = dict(
    reference=("circle", "figure_eight", "lemniscate", "random"),
    mass_range=(0.8, 1.25), yaw_inertia_range=(0.8, 1.25), wheel_inertia_range=(0.7, 1.3),
    viscous_range=(0.5, 2.0), coulomb_range=(0.5, 1.5),
    disturbance="random", disturbance_amplitude=(0.0, 1.0), disturbance_omega=(0.5, 5.0),
    step_load_prob=0.5, impulse_prob=0.5, position_offset=0.05, heading_offset=0.05,
)

#: Sensor noise of the "realistic" preset (std. dev.: m, rad, m/s, rad/s); the benchmark's noisy
#: suites use it too.
NOISE: dict[str, float] = {"noise_position": 1e-3, "noise_heading": 2e-3, "noise_velocity": 5e-3,
                           "noise_yaw_rate": 1e-2}

#: Named overrides of :class:`ScenarioConfig`'s defaults.
PRESETS: dict[str, dict[str, Any]] = {
    # the paper's scenario 1: constant nominal parameters, no disturbance
    "ideal": {},
    # the paper's scenario 2: eq. (59) on the wheels
    "disturbed": dict(disturbance="paper"),
    # randomised plant, disturbance and loads, without noise or a low torque limit
    "randomized": dict(_RANDOMISED),
    # randomised plus sensor noise and a 5 N·m actuator limit
    "realistic": dict(_RANDOMISED, **NOISE, max_torque=5.0),
}


def make_config(preset: str | ScenarioConfig = "ideal", **overrides: Any) -> ScenarioConfig:
    """A :class:`ScenarioConfig` from a preset name (or a config) and keyword overrides."""
    if isinstance(preset, ScenarioConfig):
        return preset.replace(**overrides) if overrides else preset
    if not isinstance(preset, str) or preset not in PRESETS:
        raise ValueError(f"unknown preset {show(preset)}; valid: {list(PRESETS)} or a ScenarioConfig")
    unknown = set(overrides) - set(FIELDS)
    if unknown:
        raise ValueError(f"unknown scenario option(s) {sorted(unknown)}; valid: {sorted(FIELDS)}")
    return ScenarioConfig(**{**PRESETS[preset], **overrides})


@dataclass(frozen=True)
class Scenario:
    """One episode's realisation, as the packed rows the kernels take.

    Attributes:
        plant: True parameters, packed (N_PARAMS,).
        reference: Packed reference row (N_REF,).
        reference_name: Which reference was drawn.
        disturbance: Packed disturbance row (N_DIST,).
        noise_std: Std. dev. of the noise on (x, y, φ, ẋ, ẏ, φ̇), shape (6,).
        noise_key: Key of the counter-based noise stream.
        state0: Initial (x, y, φ, ẋ, ẏ, φ̇), shape (6,).
        duration: Episode length [s].
    """

    plant: np.ndarray
    reference: np.ndarray
    reference_name: str
    disturbance: np.ndarray
    noise_std: np.ndarray
    noise_key: np.uint64
    state0: np.ndarray
    duration: float

    @property
    def params(self) -> RobotParams:
        """The true parameters as a :class:`RobotParams`."""
        return RobotParams.from_array(self.plant)


def sample_scenario(cfg: ScenarioConfig, rng: np.random.Generator) -> Scenario:
    """Draw one episode's realisation of ``cfg`` from ``rng``."""
    # One child generator per component, from six seeds drawn here. A component that draws nothing
    # under this config (a single fixed reference, no random disturbance, no events) gets no
    # generator: its draws would be discarded, and each generator is its own stream, so skipping
    # them changes no other draw. Nothing else is checked again: the config's checks make every
    # draw valid (a reset is called once per episode and robot, so this is kept lean).
    seeds = rng.integers(0, 2**63 - 1, size=6)
    # reference
    names = (cfg.reference,) if isinstance(cfg.reference, str) else cfg.reference
    g_ref = np.random.default_rng(seeds[0]) if len(names) > 1 or "random" in names else None
    name = names[int(g_ref.integers(len(names)))] if g_ref is not None else names[0]
    ref_row = refs.build_reference(name, g_ref, cfg.reference_kwargs)
    # plant
    u = np.random.default_rng(seeds[1]).uniform(size=8)

    def scale(r: Range, x: float) -> float:
        return min(r[1], r[0] + (r[1] - r[0]) * x)  # min: rounding must not leave the validated range

    nom = cfg.params
    coul = np.array(nom.coulomb_friction) * np.array([scale(cfg.coulomb_range, x) for x in u[4:8]])
    plant = pack_params(nom.mass * scale(cfg.mass_range, u[0]), nom.yaw_inertia * scale(cfg.yaw_inertia_range, u[1]),
                        nom.wheel_inertia * scale(cfg.wheel_inertia_range, u[2]), nom.wheel_radius, nom.half_width,
                        nom.half_length, nom.viscous_friction * scale(cfg.viscous_range, u[3]), coul,
                        nom.coulomb_speed, nom.max_torque if cfg.max_torque is None else cfg.max_torque)
    # disturbance
    d = _PAPER.copy() if cfg.disturbance == "paper" else dist.none()
    if cfg.disturbance == "random":
        g_dist = np.random.default_rng(seeds[2])
        amp = g_dist.uniform(*cfg.disturbance_amplitude, size=4)
        om = g_dist.uniform(*cfg.disturbance_omega, size=4)
        ph = g_dist.uniform(0.0, 2 * math.pi, size=4)
        dist.set_sinusoids(d, amp, om, ph, 0)
    if cfg.step_load_prob > 0 or cfg.impulse_prob > 0:
        g_event = np.random.default_rng(seeds[3])
        ev = g_event.uniform(size=4)
        step_mag = g_event.uniform(-cfg.step_load_magnitude, cfg.step_load_magnitude, size=4)
        imp_mag = g_event.uniform(-cfg.impulse_magnitude, cfg.impulse_magnitude, size=4)
        if ev[0] < cfg.step_load_prob:
            dist.set_step_load(d, step_mag, float(scale(cfg.event_time, ev[1])))
        if ev[2] < cfg.impulse_prob:
            dist.set_impulse(d, imp_mag, float(scale(cfg.event_time, ev[3])), cfg.impulse_duration)
    # initial state: at rest on the reference, plus an offset
    off = np.random.default_rng(seeds[4]).uniform(-1.0, 1.0, size=3) * np.array(
        [cfg.position_offset, cfg.position_offset, cfg.heading_offset])
    state0 = np.zeros(6)
    state0[:3] = refs.evaluate(ref_row, 0.0)[0] + off
    nstd = np.array([cfg.noise_position, cfg.noise_position, cfg.noise_heading,
                     cfg.noise_velocity, cfg.noise_velocity, cfg.noise_yaw_rate], float)
    key = np.uint64(np.random.default_rng(seeds[5]).integers(0, 2**63 - 1))
    return Scenario(plant=plant, reference=ref_row, reference_name=name, disturbance=d,
                    noise_std=nstd, noise_key=key, state0=state0, duration=float(cfg.duration))


#: The eq. (59) disturbance row, copied by every "paper" draw.
_PAPER = dist.paper()
