"""Scenarios: reference, true plant parameters, disturbance, sensor noise and actuator limit.

A :class:`ScenarioConfig` says what is randomised and within which ranges; :func:`sample_scenario`
draws one episode's realisation from a ``numpy.random.Generator``. Every component draws from its
own child generator (spawned from the episode's generator in a fixed order), so changing how one
component is configured (say, the noise level) leaves the other components' draws unchanged: the
one-factor sweeps and the paired comparisons rely on that.

Presets (:data:`PRESETS`) are named overrides of the defaults; anything a preset sets can be
overridden again by keyword. Ranges are documented on the fields and in docs/model.md.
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
from .params import RobotParams

__all__ = ["ScenarioConfig", "Scenario", "PRESETS", "make_config", "sample_scenario", "DISTURBANCES", "NOISE"]

DISTURBANCES = ("none", "paper", "random")
Range = tuple[float, float]


@dataclass(frozen=True)
class ScenarioConfig:
    """What one episode looks like, and what is randomised.

    Scale ranges multiply the nominal value in ``params`` and are drawn uniformly; ``(1, 1)`` turns a
    factor off. All lengths in m, angles in rad, torques in N·m, times in s.

    Attributes:
        reference: A reference name (see :data:`mecanum_env.references.REFERENCES`), or a tuple of
            names to draw one from uniformly per episode.
        reference_kwargs: Keyword arguments of the reference builder (e.g. ``radius``).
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
        names = (self.reference,) if isinstance(self.reference, str) else tuple(self.reference)
        if not names:
            raise ValueError("reference must name at least one reference")
        for n in names:
            if n not in refs.REFERENCES:
                raise ValueError(f"unknown reference {n!r}; valid: {list(refs.REFERENCES)}")
        object.__setattr__(self, "reference", names[0] if len(names) == 1 else names)
        if not isinstance(self.params, RobotParams):
            if isinstance(self.params, Mapping):
                object.__setattr__(self, "params", RobotParams(**self.params))
            else:
                raise ValueError(f"params must be a RobotParams or a mapping, got {type(self.params).__name__}")
        for name in ("mass_range", "yaw_inertia_range", "wheel_inertia_range", "viscous_range", "coulomb_range"):
            lo, hi = _range(self, name)
            if not (0.0 < lo <= hi):
                raise ValueError(f"{name} must satisfy 0 < low <= high, got {(lo, hi)}")
        for name in ("disturbance_amplitude", "disturbance_omega", "event_time"):
            lo, hi = _range(self, name)
            if not (0.0 <= lo <= hi):
                raise ValueError(f"{name} must satisfy 0 <= low <= high, got {(lo, hi)}")
        if self.disturbance not in DISTURBANCES:
            raise ValueError(f"unknown disturbance {self.disturbance!r}; valid: {list(DISTURBANCES)}")
        for name in ("step_load_prob", "impulse_prob"):
            v = float(getattr(self, name))
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {v}")
        for name in ("step_load_magnitude", "impulse_magnitude", "position_offset", "heading_offset",
                     "noise_position", "noise_heading", "noise_velocity", "noise_yaw_rate"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {v}")
        if not (math.isfinite(self.impulse_duration) and self.impulse_duration > 0):
            raise ValueError(f"impulse_duration must be > 0 s, got {self.impulse_duration}")
        if self.max_torque is not None and not (self.max_torque > 0):
            raise ValueError(f"max_torque must be > 0 N·m or None, got {self.max_torque}")
        if not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration must be a finite number > 0 s, got {self.duration}")

    def replace(self, **changes: Any) -> ScenarioConfig:
        """A copy with some fields changed; unknown names raise ValueError."""
        unknown = set(changes) - set(FIELDS)
        if unknown:
            raise ValueError(f"unknown scenario option(s) {sorted(unknown)}; valid: {sorted(FIELDS)}")
        return dataclasses.replace(self, **changes)


def _range(cfg: ScenarioConfig, name: str) -> Range:
    v = getattr(cfg, name)
    try:
        lo, hi = (float(x) for x in v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a pair (low, high), got {v!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return lo, hi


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
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; valid: {list(PRESETS)}")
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
    g_ref, g_par, g_dist, g_event, g_init, g_noise = (np.random.default_rng(s) for s in
                                                      rng.integers(0, 2**63 - 1, size=6))
    # reference
    names = (cfg.reference,) if isinstance(cfg.reference, str) else cfg.reference
    name = names[int(g_ref.integers(len(names)))]
    ref_row = refs.make_reference(name, g_ref, **dict(cfg.reference_kwargs))
    # plant
    u = g_par.uniform(size=8)

    def scale(r: Range, x: float) -> float:
        return r[0] + (r[1] - r[0]) * x

    nom = cfg.params
    coul = np.array(nom.coulomb_friction) * np.array([scale(cfg.coulomb_range, x) for x in u[4:8]])
    true = nom.replace(
        mass=nom.mass * scale(cfg.mass_range, u[0]),
        yaw_inertia=nom.yaw_inertia * scale(cfg.yaw_inertia_range, u[1]),
        wheel_inertia=nom.wheel_inertia * scale(cfg.wheel_inertia_range, u[2]),
        viscous_friction=nom.viscous_friction * scale(cfg.viscous_range, u[3]),
        coulomb_friction=tuple(coul),
        max_torque=nom.max_torque if cfg.max_torque is None else cfg.max_torque,
    )
    # disturbance
    amp = g_dist.uniform(*cfg.disturbance_amplitude, size=4)
    om = g_dist.uniform(*cfg.disturbance_omega, size=4)
    ph = g_dist.uniform(0.0, 2 * math.pi, size=4)
    if cfg.disturbance == "paper":
        d = dist.paper()
    elif cfg.disturbance == "random":
        d = dist.sinusoidal(amp, om, ph)
    else:
        d = dist.none()
    ev = g_event.uniform(size=4)
    step_mag = g_event.uniform(-cfg.step_load_magnitude, cfg.step_load_magnitude, size=4)
    imp_mag = g_event.uniform(-cfg.impulse_magnitude, cfg.impulse_magnitude, size=4)
    if ev[0] < cfg.step_load_prob:
        d = dist.step_load(step_mag, start=scale(cfg.event_time, ev[1]), base=d)
    if ev[2] < cfg.impulse_prob:
        d = dist.impulse(imp_mag, start=scale(cfg.event_time, ev[3]), duration=cfg.impulse_duration, base=d)
    # initial state: at rest on the reference, plus an offset
    off = g_init.uniform(-1.0, 1.0, size=3) * np.array([cfg.position_offset, cfg.position_offset,
                                                         cfg.heading_offset])
    q0 = refs.evaluate(ref_row, 0.0)[0] + off
    state0 = np.concatenate([q0, np.zeros(3)])
    nstd = np.array([cfg.noise_position, cfg.noise_position, cfg.noise_heading,
                     cfg.noise_velocity, cfg.noise_velocity, cfg.noise_yaw_rate], float)
    key = np.uint64(g_noise.integers(0, 2**63 - 1))
    return Scenario(plant=true.to_array(), reference=ref_row, reference_name=name, disturbance=d,
                    noise_std=nstd, noise_key=key, state0=state0, duration=float(cfg.duration))
