"""The scenario draw: :func:`sample_scenario` against the same draw built from the public, checked
builders (RobotParams, the reference and disturbance builders), bit for bit.

``sample_scenario`` skips the checks (the config made every draw valid) and the generators of
components that draw nothing; this pins down that neither changes a single bit of any episode.
"""

import math

import numpy as np
import pytest

from mecanum_env import PRESETS, RobotParams, make_config, sample_scenario
from mecanum_env import disturbances as dist
from mecanum_env import references as refs
from mecanum_env.params import pack_params


def _checked_draw(cfg, rng):
    """The episode of ``cfg`` drawn with the checked public builders, every child generator made."""
    g_ref, g_par, g_dist, g_event, g_init, g_noise = (np.random.default_rng(s) for s in
                                                      rng.integers(0, 2**63 - 1, size=6))
    names = (cfg.reference,) if isinstance(cfg.reference, str) else cfg.reference
    name = names[int(g_ref.integers(len(names)))]
    ref_row = refs.make_reference(name, g_ref, **dict(cfg.reference_kwargs))
    u = g_par.uniform(size=8)

    def scale(r, x):
        return min(r[1], r[0] + (r[1] - r[0]) * x)

    nom = cfg.params
    true = nom.replace(
        mass=nom.mass * scale(cfg.mass_range, u[0]),
        yaw_inertia=nom.yaw_inertia * scale(cfg.yaw_inertia_range, u[1]),
        wheel_inertia=nom.wheel_inertia * scale(cfg.wheel_inertia_range, u[2]),
        viscous_friction=nom.viscous_friction * scale(cfg.viscous_range, u[3]),
        coulomb_friction=tuple(np.array(nom.coulomb_friction) * np.array([scale(cfg.coulomb_range, x) for x in u[4:8]])),
        max_torque=nom.max_torque if cfg.max_torque is None else cfg.max_torque)
    amp = g_dist.uniform(*cfg.disturbance_amplitude, size=4)
    om = g_dist.uniform(*cfg.disturbance_omega, size=4)
    ph = g_dist.uniform(0.0, 2 * math.pi, size=4)
    d = {"paper": dist.paper, "random": lambda: dist.sinusoidal(amp, om, ph), "none": dist.none}[cfg.disturbance]()
    ev = g_event.uniform(size=4)
    step_mag = g_event.uniform(-cfg.step_load_magnitude, cfg.step_load_magnitude, size=4)
    imp_mag = g_event.uniform(-cfg.impulse_magnitude, cfg.impulse_magnitude, size=4)
    if ev[0] < cfg.step_load_prob:
        d = dist.step_load(step_mag, start=scale(cfg.event_time, ev[1]), base=d)
    if ev[2] < cfg.impulse_prob:
        d = dist.impulse(imp_mag, start=scale(cfg.event_time, ev[3]), duration=cfg.impulse_duration, base=d)
    off = g_init.uniform(-1.0, 1.0, size=3) * np.array([cfg.position_offset, cfg.position_offset, cfg.heading_offset])
    state0 = np.concatenate([refs.evaluate(ref_row[None], np.zeros(1))[0, 0] + off, np.zeros(3)])
    key = np.uint64(g_noise.integers(0, 2**63 - 1))
    return true.to_array(), ref_row, name, d, state0, key


CONFIGS = [make_config(p) for p in PRESETS] + [
    make_config("realistic", reference="step"),
    make_config("ideal", reference=("circle", "random"), reference_kwargs={"heading_amplitude": 0.3}),
    make_config("randomized", reference="random", reference_kwargs={"components": 2, "amplitude": 0.3}),
    make_config("ideal", step_load_prob=1.0, impulse_prob=1.0, max_torque=3.0, event_time=(0.5, 2.0)),
    make_config("ideal", disturbance="random", mass_range=(0.5, 2.0), coulomb_range=(0.1, 3.0)),
    make_config("disturbed", reference="lemniscate", position_offset=0.0, heading_offset=0.0),
]


@pytest.mark.parametrize("cfg", CONFIGS, ids=[f"cfg{i}" for i in range(len(CONFIGS))])
def test_sample_scenario_equals_the_checked_builders(cfg):
    rng_a, rng_b = np.random.default_rng(7), np.random.default_rng(7)
    for _ in range(40):
        sc = sample_scenario(cfg, rng_a)
        plant, ref_row, name, d, state0, key = _checked_draw(cfg, rng_b)
        assert sc.reference_name == name and sc.noise_key == key and type(sc.noise_key) is np.uint64
        for got, want in ((sc.plant, plant), (sc.reference, ref_row), (sc.disturbance, d), (sc.state0, state0)):
            assert got.dtype == np.float64 and got.tobytes() == want.tobytes()
    assert rng_a.integers(2**62) == rng_b.integers(2**62)  # the episode generators stay in step


def test_pack_params_is_to_array():
    rng = np.random.default_rng(0)
    for _ in range(50):
        p = RobotParams(mass=rng.uniform(1, 100), yaw_inertia=rng.uniform(0.1, 10), wheel_inertia=rng.uniform(0, 0.1),
                        wheel_radius=rng.uniform(0.01, 0.5), half_width=rng.uniform(0.05, 1), half_length=rng.uniform(0.05, 1),
                        viscous_friction=rng.uniform(0, 2), coulomb_friction=tuple(rng.uniform(0, 20, 4)),
                        coulomb_speed=rng.uniform(0.01, 1), max_torque=rng.uniform(1, 50))
        row = pack_params(p.mass, p.yaw_inertia, p.wheel_inertia, p.wheel_radius, p.half_width, p.half_length,
                          p.viscous_friction, p.coulomb_friction, p.coulomb_speed, p.max_torque)
        assert row.tobytes() == p.to_array().tobytes()
        assert RobotParams.from_array(row) == p
        assert 1.0 / row[15] == pytest.approx(p.effective_mass) and 1.0 / row[16] == pytest.approx(p.effective_yaw_inertia)


def test_build_reference_takes_checked_kwargs_only_from_make_reference():
    kw = refs.check_reference_kwargs("circle", {"radius": 2, "omega": 0.5})
    assert refs.build_reference("circle", None, kw).tobytes() == refs.circle(radius=2, omega=0.5).tobytes()
    with pytest.raises(ValueError, match="radius"):
        refs.make_reference("circle", radius=-1.0)
    with pytest.raises(ValueError, match="needs an rng"):
        refs.make_reference("random")
