"""Bad input: every case is one ValueError naming the parameter, before any work, and changes nothing.

Table-driven: each case is what a user might pass to ``gym.make``, ``reset``, ``step``,
``RobotParams``, ``make_config``, the vector env or ``make_policy``, and the parameter the message
must name. For calls on an environment, a twin that never saw the bad call is stepped beside it:
after the rejection both must continue bit for bit alike (same observations, rewards, flags, and
the same draws at the next unseeded reset), and ``config`` must be the same object as before.
docs/reliability.md lists the rules; its case count is ``len(ALL_CASES)``.
"""

from __future__ import annotations

import math
import re

import gymnasium as gym
import numpy as np
import pytest

from baselines.allocation import Geometry
from baselines.policies import make_policy
from mecanum_env import ENV_ID, RobotParams, make_config, sample_scenario, unpack
from mecanum_env.batch import RobotBatch
from mecanum_env.env import MecanumTrackEnv
from mecanum_env import references as refs
from mecanum_env.references import REFERENCE_PARAMS, check_reference_kwargs
from mecanum_env.vector_env import MecanumTrackVectorEnv

NAN, INF = math.nan, math.inf
N_VEC = 3

# (id, keyword arguments of gym.make, parameter the message names)
MAKE = [
    ("mass-str", dict(params={"mass": "heavy"}), "mass"),
    ("substeps-str", dict(substeps="abc"), "substeps"),
    ("substeps-frac", dict(substeps=0.5), "substeps"),
    ("substeps-nan", dict(substeps=NAN), "substeps"),
    ("substeps-big", dict(substeps=10**6), "substeps"),
    ("duration-str", dict(duration="10"), "duration"),
    ("duration-neg", dict(duration=-1.0), "duration"),
    ("duration-inf", dict(duration=INF), "duration"),
    ("max_torque-str", dict(max_torque="20"), "max_torque"),
    ("max_torque-huge", dict(max_torque=1e300), "max_torque"),
    ("max_torque-zero", dict(max_torque=0.0), "max_torque"),
    ("noise_position-neg", dict(params=RobotParams(), noise_position=-1), "noise_position"),
    ("noise_position-str", dict(noise_position="a"), "noise_position"),
    ("noise_velocity-huge", dict(noise_velocity=1e300), "noise_velocity"),
    ("noise_heading-neg", dict(noise_heading=-1.0), "noise_heading"),
    ("noise_yaw_rate-nan", dict(noise_yaw_rate=NAN), "noise_yaw_rate"),
    ("reference-int", dict(reference=5), "reference"),
    ("reference-empty", dict(reference=()), "reference"),
    ("reference-unknown", dict(reference="spiral"), "reference"),
    ("reference-tuple-int", dict(reference=("circle", 3)), "reference"),
    ("coulomb-pair", dict(params={"coulomb_friction": [1, 2]}), "coulomb_friction"),
    ("half_width-huge", dict(params={"half_width": 1e308}), "half_width"),
    ("radius-nan", dict(reference_kwargs={"radius": NAN}), "radius"),
    ("omega-inf", dict(reference_kwargs={"omega": INF}), "omega"),
    ("radius-zero", dict(reference_kwargs={"radius": 0}), "radius"),
    ("radius-neg", dict(reference_kwargs={"radius": -1}), "radius"),
    ("radius-str", dict(reference_kwargs={"radius": "big"}), "radius"),
    ("ref-kwargs-unknown", dict(reference_kwargs={"radiu": 1}), "radiu"),
    ("ref-kwargs-drawn-kinds", dict(preset="randomized", reference_kwargs={"radius": 1}), "radius"),
    ("ref-kwargs-list", dict(reference_kwargs=[1]), "reference_kwargs"),
    ("components-frac", dict(reference="random", reference_kwargs={"components": 1.5}), "components"),
    ("components-big", dict(reference="random", reference_kwargs={"components": 9}), "components"),
    ("max_omega-low", dict(reference="random", reference_kwargs={"max_omega": 0.01}), "max_omega"),
    ("step-speed-huge", dict(reference="step", reference_kwargs={"speed": 1e300}), "speed"),
    ("size-inf", dict(reference="lemniscate", reference_kwargs={"size": INF}), "size"),
    ("preset-list", dict(preset=["ideal"]), "preset"),
    ("preset-int", dict(preset=5), "preset"),
    ("preset-unknown", dict(preset="fast"), "preset"),
    ("params-int", dict(params=5), "params"),
    ("params-key", dict(params={"mas": 1}), "mas"),
    ("weights-list", dict(reward_weights=[1]), "reward_weights"),
    ("weights-str", dict(reward_weights={"position": "a"}), "position"),
    ("weights-key", dict(reward_weights={"speed": 1.0}), "speed"),
    ("weights-huge", dict(reward_weights={"position": 1e300}), "position"),
    ("weights-neg", dict(reward_weights={"effort": -1.0}), "effort"),
    ("max_position_error-str", dict(max_position_error="1"), "max_position_error"),
    ("max_position_error-zero", dict(max_position_error=0.0), "max_position_error"),
    ("max_heading_error-neg", dict(max_heading_error=-1.0), "max_heading_error"),
    ("max_heading_error-nan", dict(max_heading_error=NAN), "max_heading_error"),
    ("mass_range-str", dict(mass_range="ab"), "mass_range"),
    ("mass_range-triple", dict(mass_range=(1, 2, 3)), "mass_range"),
    ("mass_range-huge", dict(mass_range=(1, 1000)), "mass_range"),
    ("mass_range-reversed", dict(mass_range=(2, 1)), "mass_range"),
    ("mass_range-scaled-out", dict(params={"mass": 9000.0}, mass_range=(1, 2)), "mass"),
    ("coulomb_range-scaled-out", dict(params={"coulomb_friction": 9000.0}, coulomb_range=(1, 2)),
     "coulomb_friction"),
    ("disturbance-list", dict(disturbance=["paper"]), "disturbance"),
    ("disturbance-unknown", dict(disturbance="wind"), "disturbance"),
    ("disturbance_omega-neg", dict(disturbance_omega=(-1, 2)), "disturbance_omega"),
    ("disturbance_amplitude-huge", dict(disturbance_amplitude=(0, 1e300)), "disturbance_amplitude"),
    ("dt-str", dict(dt="0.001"), "dt"),
    ("dt-zero", dict(dt=0.0), "dt"),
    ("dt-bool", dict(dt=True), "dt"),
    ("dt-long", dict(dt=1.0), "dt"),
    ("dt-tiny", dict(dt=1e-300), "dt"),  # overflowed (OverflowError)
    ("dt-1e-13", dict(dt=1e-13), "dt"),  # a long reset failed after re-seeding
    ("step_load_prob-str", dict(step_load_prob="x"), "step_load_prob"),
    ("step_load_prob-big", dict(step_load_prob=2.0), "step_load_prob"),
    ("impulse_duration-zero", dict(impulse_duration=0.0), "impulse_duration"),
    ("impulse_magnitude-huge", dict(impulse_magnitude=1e300), "impulse_magnitude"),
    ("event_time-huge", dict(event_time=(5, 1e9)), "event_time"),
    ("position_offset-huge", dict(position_offset=1e300), "position_offset"),
    ("heading_offset-big", dict(heading_offset=10.0), "heading_offset"),
    ("unknown-option", dict(foo=1), "foo"),
]

# (id, zero-argument call, parameter)
CALLS = [
    ("render_mode-list", lambda: MecanumTrackEnv(render_mode=["x"]), "render_mode"),
    ("render_mode-array", lambda: MecanumTrackEnv(render_mode=np.array(["a", "b"])), "render_mode"),
    ("render_mode-ansi", lambda: MecanumTrackEnv(render_mode="ansi"), "render_mode"),
    ("params-coulomb-pair", lambda: RobotParams(coulomb_friction=[1, 2]), "coulomb_friction"),
    ("params-coulomb-str", lambda: RobotParams(coulomb_friction="abc"), "coulomb_friction"),
    ("params-coulomb-2d", lambda: RobotParams(coulomb_friction=[[1, 2], [3, 4]]), "coulomb_friction"),
    ("params-coulomb-neg", lambda: RobotParams(coulomb_friction=(1, 1, -1, 1)), "coulomb_friction"),
    ("params-half_width-huge", lambda: RobotParams(half_width=1e308), "half_width"),
    ("params-mass-bigint", lambda: RobotParams(mass=10**400), "mass"),
    ("params-mass-bool", lambda: RobotParams(mass=True), "mass"),
    ("params-mass-complex", lambda: RobotParams(mass=40 + 1j), "mass"),
    ("params-mass-array", lambda: RobotParams(mass=np.array([40.0, 41.0])), "mass"),
    ("params-wheel_radius-zero", lambda: RobotParams(wheel_radius=0.0), "wheel_radius"),
    ("params-max_torque-neg", lambda: RobotParams(max_torque=-1.0), "max_torque"),
    ("params-replace-unknown", lambda: RobotParams().replace(foo=1), "foo"),
    ("make_config-int", lambda: make_config(5), "preset"),
    ("make_config-noise", lambda: make_config("ideal", noise_velocity=1e300), "noise_velocity"),
    ("make_config-max_torque-huge", lambda: make_config("ideal", max_torque=1e300), "max_torque"),
    ("make_config-max_torque-str", lambda: make_config("ideal", max_torque="5"), "max_torque"),
    # below RobotParams' range: the draw packs the plant unchecked, so the config must refuse it
    ("make_config-max_torque-tiny", lambda: make_config("ideal", max_torque=5e-4), "max_torque"),
    ("make_config-unknown", lambda: make_config("ideal", colour=1), "colour"),
    ("config-replace-unknown", lambda: make_config("ideal").replace(colour=1), "colour"),
    ("config-replace-kwargs", lambda: make_config("ideal").replace(reference=("circle", "step"),
                                                                   reference_kwargs={"radius": 1.0}), "radius"),
    ("builder-circle-nan", lambda: refs.circle(radius=NAN), "radius"),
    ("builder-step-inf", lambda: refs.step(switch_time=-INF), "switch_time"),
    ("builder-random-components", lambda: refs.random_smooth(np.random.default_rng(0), components=0), "components"),
    ("make_reference-unknown", lambda: refs.make_reference("circle", radiu=1.0), "radiu"),
    ("make_reference-name", lambda: refs.make_reference(["circle"]), "reference"),
    ("unpack-complex", lambda: unpack(np.zeros(19, complex)), "observation"),
    ("unpack-str", lambda: unpack(["a"] * 19), "observation"),
    ("unpack-shape", lambda: unpack(np.zeros(18)), "observation"),
    ("vec-num_envs-None", lambda: MecanumTrackVectorEnv(None), "num_envs"),
    ("vec-num_envs-zero", lambda: MecanumTrackVectorEnv(0), "num_envs"),
    ("vec-num_envs-frac", lambda: MecanumTrackVectorEnv(1.5), "num_envs"),
    ("vec-num_envs-bool", lambda: MecanumTrackVectorEnv(True), "num_envs"),
    ("vec-num_envs-str", lambda: MecanumTrackVectorEnv("3"), "num_envs"),
    ("vec-num_envs-huge", lambda: MecanumTrackVectorEnv(2**40), "num_envs"),
    ("vec-max_torque-huge", lambda: MecanumTrackVectorEnv(2, max_torque=1e300), "max_torque"),
    ("vec-substeps-str", lambda: MecanumTrackVectorEnv(2, substeps="x"), "substeps"),
    ("vec-render", lambda: MecanumTrackVectorEnv(2, render_mode="rgb_array"), "render_mode"),
    ("vec-radius", lambda: MecanumTrackVectorEnv(2, preset="randomized", reference_kwargs={"radius": 1}),
     "radius"),
    ("vec-weights", lambda: MecanumTrackVectorEnv(2, reward_weights={"position": NAN}), "position"),
    ("policy-list", lambda: make_policy(["ipd"]), "controller"),
    ("policy-None", lambda: make_policy(None), "controller"),
    ("policy-unknown", lambda: make_policy("pid"), "controller"),
    ("policy-dt-str", lambda: make_policy("ipd", dt="x"), "dt"),
    ("policy-dt-bool", lambda: make_policy("ipd", dt=True), "dt"),
    ("policy-dt-zero", lambda: make_policy("ipdsmc", dt=0.0), "dt"),
    ("policy-gain-str", lambda: make_policy("ipd", kp="9"), "kp"),  # was converted to 9.0
    ("policy-gain-bytes", lambda: make_policy("ipd", kp=b"9"), "kp"),
    ("policy-max_torque-neg", lambda: make_policy("ipd", max_torque=-1.0), "max_torque"),
    ("policy-max_torque-nan", lambda: make_policy("smc", max_torque=NAN), "max_torque"),
    ("policy-geometry-int", lambda: make_policy("ipd", geometry=5), "geometry"),
    ("policy-geometry-smc", lambda: make_policy("smc", geometry=Geometry()), "geometry"),
    ("policy-observer", lambda: make_policy("ipd", observer="bad"), "observer"),
    ("policy-kp-str", lambda: make_policy("ipd", kp="x"), "kp"),
    ("policy-kp-shape", lambda: make_policy("ipd", kp=[1.0, 2.0]), "kp"),
    ("policy-gamma-nan", lambda: make_policy("ipdsmc", gamma=NAN), "gamma"),
    ("policy-model-str", lambda: make_policy("smc", model="x"), "model"),
    ("policy-unknown-gain", lambda: make_policy("ipd", foo=1.0), "foo"),
    ("policy-omega0-neg", lambda: make_policy("ipd", omega0=-5.0), "omega0"),
    ("policy-omega0-huge", lambda: make_policy("ipdsmc", omega0=1e300), "omega0"),
    ("policy-kp-bigint", lambda: make_policy("ipd", kp=10**400), "kp"),
    ("policy-kp-bool", lambda: make_policy("computed_torque", kp=True), "kp"),
    ("policy-lam-complex", lambda: make_policy("ipdsmc", lam=3 + 1j), "lam"),
    ("policy-k-row-huge", lambda: make_policy("smc", k=[1.0, 1e300, 1.0]), "k"),
    ("policy-max_torque-huge", lambda: make_policy("ipd", max_torque=1e300), "max_torque"),
]

# (id, keyword arguments of reset on a single env, parameter)
RESET = [
    ("duration-neg-seeded", dict(seed=99, options={"duration": -1}), "duration"),
    ("initial_state-huge", dict(options={"initial_state": [1e308, 0, 0]}), "initial_state"),
    ("initial_state-nan", dict(options={"initial_state": [NAN, 0, 0]}), "initial_state"),
    ("initial_state-short", dict(options={"initial_state": [0, 1]}), "initial_state"),
    ("initial_state-str", dict(options={"initial_state": "abc"}), "initial_state"),
    ("initial_state-complex", dict(options={"initial_state": [1j, 0, 0]}), "initial_state"),
    ("initial_state-fast", dict(options={"initial_state": [0, 0, 0, 1e3, 0, 0]}), "initial_state"),
    ("initial_state-ragged", dict(options={"initial_state": [0, [1, 2], 0]}), "initial_state"),
    ("options-int", dict(options=5), "options"),
    ("seed-neg", dict(seed=-1), "seed"),
    ("seed-str", dict(seed="a"), "seed"),
    ("seed-frac", dict(seed=1.5), "seed"),
    ("seed-bool", dict(seed=True), "seed"),
    ("option-unknown", dict(seed=3, options={"colour": 1}), "colour"),
    ("preset-unknown", dict(options={"preset": "nope"}), "preset"),
    ("preset-list", dict(options={"preset": ["ideal"]}), "preset"),
    ("params-mass-huge", dict(options={"params": {"mass": 1e300}}), "mass"),
    ("params-mass-str", dict(options={"params": {"mass": "heavy"}}), "mass"),
    ("params-key", dict(options={"params": {"mas": 1.0}}), "mas"),
    ("radius-drawn-kinds", dict(seed=4, options={"reference_kwargs": {"radius": 1}}), "radius"),
    ("radius-nan", dict(options={"reference": "circle", "reference_kwargs": {"radius": NAN}}), "radius"),
    ("noise_velocity-huge", dict(options={"noise_velocity": 1e300}), "noise_velocity"),
    ("mass_range-reversed", dict(options={"mass_range": (0.5, 0.1)}), "mass_range"),
    # a set's order is its hashes' ({0.9, 1.1} iterates as 0.9, 1.1 and passed as a pair), not the user's
    ("mass_range-set", dict(options={"mass_range": {0.9, 1.1}}), "mass_range"),
    ("duration-str", dict(options={"duration": "1"}), "duration"),
]

# (id, action for a single env's step, parameter)
STEP = [
    ("complex", np.array([1j, 0, 0, 0]), "action"),
    ("str", ["a", 0, 0, 0], "action"),
    ("None", None, "action"),
    ("bool", [True] * 4, "action"),
    ("nan", np.array([1.0, NAN, 0, 0]), "action"),
    ("inf", np.array([INF, 0, 0, 0]), "action"),
    ("short", np.ones(3), "action"),
    ("batch", np.ones((2, 4)), "action"),
    ("ragged", [[1.0], [2.0, 3.0]], "action"),  # numpy's own message named no parameter
]

# (id, keyword arguments of reset on the vector env, parameter)
VRESET = [
    ("env_options-row-duration", dict(options={"env_options": [{}, {"duration": -1}, {}]}), "duration"),
    ("radius-drawn-kinds", dict(seed=3, options={"reference_kwargs": {"radius": 1}}), "radius"),
    ("row-radius-drawn-kinds", dict(seed=3, options={"env_options": [{}, {}, {"reference_kwargs": {"radius": 1}}]}),
     "radius"),
    ("seed-frac", dict(seed=1.5), "seed"),
    ("seed-short", dict(seed=[1, 2]), "seed"),
    ("seed-row-neg", dict(seed=[1, -1, 2]), "seed"),
    ("seed-str", dict(seed="abc"), "seed"),
    ("seed-set", dict(seed={1, 2, 3}), "seed"),  # one seed per row: the rows' order is the user's, not a set's
    ("seed-dict-keys", dict(seed=dict.fromkeys([1, 2, 3]).keys()), "seed"),
    ("reset_mask-values", dict(options={"reset_mask": [1, 2, 0]}), "reset_mask"),
    ("reset_mask-short", dict(options={"reset_mask": [True, False]}), "reset_mask"),
    ("env_options-str", dict(options={"env_options": "abc"}), "env_options"),
    ("env_options-0d-array", dict(options={"env_options": np.array(None)}), "env_options"),  # was a TypeError
    ("env_options-row-int", dict(options={"env_options": [{}, 5, {}]}), "env_options"),
    ("env_options-short", dict(options={"env_options": [{}, {}]}), "env_options"),
    ("env_options-row-init", dict(options={"env_options": [{}, {}, {"initial_state": [1e308, 0, 0]}]}),
     "initial_state"),
    ("env_options-masked-out-row", dict(options={"reset_mask": [True, False, True],
                                                 "env_options": [{}, {"duration": -1}, {}]}), "env_options[1]"),
    ("options-int", dict(options=5), "options"),
    ("option-unknown", dict(seed=0, options={"colour": 1}), "colour"),
    ("seeded-row-reference", dict(seed=[7, 8, 9], options={"env_options": [{}, {}, {"reference": "spiral"}]}),
     "reference"),
]

# (id, actions for the vector env's step, parameter)
VSTEP = [
    ("complex", np.zeros((N_VEC, 4), complex), "actions"),
    ("shape", np.zeros((N_VEC - 1, 4)), "actions"),
    ("nan-row", np.array([[0, 0, 0, 0], [0, NAN, 0, 0], [0, 0, 0, 0]]), "action"),
    ("str", np.full((N_VEC, 4), "a"), "actions"),
    ("ragged", [[0, 0, 0, 0], [0, 0, 0], [0, 0, 0, 0]], "actions"),
]

ALL_CASES = MAKE + CALLS + RESET + STEP + VRESET + VSTEP


def _check_message(err: pytest.ExceptionInfo, param: str) -> None:
    msg = str(err.value)
    assert "\n" not in msg, msg
    assert re.search(re.escape(param), msg), f"{param!r} not named in: {msg}"
    assert re.search(r"must|valid|unknown", msg), f"no rule or valid values in: {msg}"


def _ids(cases):
    return [c[0] for c in cases]


@pytest.mark.parametrize("case", MAKE, ids=_ids(MAKE))
def test_make_rejects(case):
    _, kwargs, param = case
    with pytest.raises(ValueError) as err:
        gym.make(ENV_ID, **kwargs)
    _check_message(err, param)


@pytest.mark.parametrize("case", CALLS, ids=_ids(CALLS))
def test_constructors_and_make_policy_reject(case):
    _, call, param = case
    with pytest.raises(ValueError) as err:
        call()
    _check_message(err, param)


# -- rejected calls on live environments: the env goes on exactly like its untouched twin ----------
_ACTS = np.random.default_rng(0).uniform(-3, 3, (8, N_VEC, 4))


def _same_single(a: MecanumTrackEnv, b: MecanumTrackEnv) -> None:
    for act in _ACTS[2:5, 0]:
        ra, rb = a.step(act), b.step(act)
        assert np.array_equal(ra[0], rb[0]) and ra[1:4] == rb[1:4]
        assert np.array_equal(ra[4]["state"], rb[4]["state"])
    oa, ia = a.reset()  # unseeded: the next draws of the generator must be the same
    ob, ib = b.reset()
    assert np.array_equal(oa, ob) and ia["params"] == ib["params"] and ia["reference"] == ib["reference"]
    assert np.array_equal(a.step(_ACTS[5, 0])[0], b.step(_ACTS[5, 0])[0])


@pytest.fixture(scope="module")
def twins():
    return [MecanumTrackEnv(preset="realistic", duration=1.0) for _ in range(2)]


def _start(*envs):
    for e in envs:
        e.reset(seed=11)
        for act in _ACTS[:2, 0]:
            e.step(act)


@pytest.mark.parametrize("case", RESET, ids=_ids(RESET))
def test_rejected_reset_changes_nothing(case, twins):
    _, kwargs, param = case
    a, b = twins
    _start(a, b)
    cfg, rng = a.config, a.np_random.bit_generator.state
    with pytest.raises(ValueError) as err:
        a.reset(**kwargs)
    _check_message(err, param)
    assert a.config is cfg and a.np_random.bit_generator.state == rng
    _same_single(a, b)


@pytest.mark.parametrize("case", STEP, ids=_ids(STEP))
def test_rejected_step_changes_nothing(case, twins):
    _, action, param = case
    a, b = twins
    _start(a, b)
    with pytest.raises(ValueError) as err:
        a.step(action)
    _check_message(err, param)
    _same_single(a, b)


@pytest.fixture(scope="module")
def vec_twins():
    return [MecanumTrackVectorEnv(N_VEC, preset="realistic", duration=1.0) for _ in range(2)]


def _vstart(*venvs):
    for v in venvs:
        v.reset(seed=5)
        for act in _ACTS[:2]:
            v.step(act)


def _same_vec(a: MecanumTrackVectorEnv, b: MecanumTrackVectorEnv) -> None:
    for act in _ACTS[2:5]:
        ra, rb = a.step(act), b.step(act)
        for x, y in zip(ra[:4], rb[:4]):
            assert np.array_equal(x, y)
        assert np.array_equal(ra[4]["state"], rb[4]["state"])
    assert np.array_equal(a.reset()[0], b.reset()[0])  # unseeded: same generators' next draws
    assert a.reference_names == b.reference_names and a.true_params == b.true_params
    assert np.array_equal(a.step(_ACTS[5])[0], b.step(_ACTS[5])[0])


@pytest.mark.parametrize("case", VRESET, ids=_ids(VRESET))
def test_rejected_vector_reset_changes_nothing(case, vec_twins):
    _, kwargs, param = case
    a, b = vec_twins
    _vstart(a, b)
    cfg, states = a.config, a.states
    with pytest.raises(ValueError) as err:
        a.reset(**kwargs)
    _check_message(err, param)
    assert a.config is cfg and np.array_equal(a.states, states)
    _same_vec(a, b)


@pytest.mark.parametrize("case", VSTEP, ids=_ids(VSTEP))
def test_rejected_vector_step_changes_nothing(case, vec_twins):
    _, actions, param = case
    a, b = vec_twins
    _vstart(a, b)
    with pytest.raises(ValueError) as err:
        a.step(actions)
    _check_message(err, param)
    _same_vec(a, b)


# -- the rules behind the table ----------------------------------------------------------------
def test_case_count_is_documented():
    """docs/reliability.md states the number of cases of this table."""
    from pathlib import Path

    text = (Path(__file__).parents[1] / "docs" / "reliability.md").read_text()
    assert f"{len(ALL_CASES)} bad inputs" in text
    for table, cases in (("MAKE", MAKE), ("CALLS", CALLS), ("RESET", RESET), ("STEP", STEP), ("VRESET", VRESET),
                         ("VSTEP", VSTEP)):
        assert re.search(rf"\| `{table}` *\| *{len(cases)} \|", text), table


def test_kwargs_shared_by_every_drawn_kind_work_for_every_draw():
    """On a preset that draws the reference kind, valid kwargs never fail, whatever is drawn."""
    env = MecanumTrackEnv(preset="randomized", duration=0.01, reference_kwargs={"heading_amplitude": 0.2})
    drawn = set()
    for seed in range(12):
        _, info = env.reset(seed=seed)
        drawn.add(info["reference"])
    assert len(drawn) >= 3
    names = ("circle", "figure_eight", "lemniscate", "random")
    common = set.intersection(*(set(REFERENCE_PARAMS[n]) for n in names))
    assert common == {"heading_amplitude"}
    assert check_reference_kwargs(names, {"heading_amplitude": 1}) == {"heading_amplitude": 1.0}


def test_single_reference_kwargs_reach_the_reference():
    env = MecanumTrackEnv(reference="circle", reference_kwargs={"radius": 1.5}, duration=0.01)
    obs, _ = env.reset(seed=0)
    assert obs[7] == pytest.approx(1.5)  # y_ref(0) = ρ, eq. 58


def test_vector_per_row_reset_applies_only_after_every_row_is_checked():
    venv = MecanumTrackVectorEnv(N_VEC, duration=1.0)
    venv.reset(seed=1)
    before = venv.reference_rows
    with pytest.raises(ValueError, match=r"env_options\[2\].*radius"):
        venv.reset(seed=2, options={"env_options": [{"reference": "circle", "reference_kwargs": {"radius": 2.0}},
                                                    {}, {"reference_kwargs": {"radius": -1}}]})
    assert np.array_equal(venv.reference_rows, before)
    venv.reset(seed=2, options={"env_options": [{"reference": "circle", "reference_kwargs": {"radius": 2.0}},
                                                {}, {}]})
    assert venv.reference_rows[0, 14] == 2.0 and venv.reference_rows[1, 14] == 0.6


def test_state_beyond_float32_terminates():
    """An observation that cannot hold the state ends the episode, even with the error bounds off."""
    b = RobotBatch(1, dt=1e-3, substeps=1, action_bound=20.0, reward_weights=None,
                   max_position_error=INF, max_heading_error=INF)
    sc = sample_scenario(make_config("ideal"), np.random.default_rng(0))
    b.load(0, sc, np.array([0.0, 0.6, 1e39, 0.0, 0.0, 0.0]))
    b.step(np.zeros((1, 4)), np.ones(1, bool))
    assert not np.all(np.isfinite(b.obs[0])) and b.diverged[0]
    b.load(0, sc, np.array([0.0, 0.6, 1e3, 0.0, 0.0, 0.0]))
    b.step(np.zeros((1, 4)), np.ones(1, bool))
    assert np.all(np.isfinite(b.obs[0])) and not b.diverged[0]


def test_numpy_integer_seeds_are_seeds():
    a, b = MecanumTrackEnv(preset="realistic"), MecanumTrackEnv(preset="realistic")
    assert np.array_equal(a.reset(seed=np.int64(3))[0], b.reset(seed=3)[0])
    va, vb = MecanumTrackVectorEnv(2, preset="realistic"), MecanumTrackVectorEnv(2, preset="realistic")
    assert np.array_equal(va.reset(seed=np.array([4, 5]))[0], vb.reset(seed=4)[0])


def test_accepted_inputs_are_stored_converted():
    """What passes the checks is stored as the checked number (numpy scalars, ints, lists of floats)."""
    cfg = make_config("ideal", duration=np.float32(2.0), mass_range=[1, 2], reference=["circle", "step"],
                      noise_position=np.int64(0))
    assert cfg.duration == 2.0 and type(cfg.duration) is float
    assert cfg.mass_range == (1.0, 2.0) and cfg.reference == ("circle", "step")
    p = RobotParams(coulomb_friction=np.array([1, 2, 3, 4]), mass=np.float64(30))
    assert p.coulomb_friction == (1.0, 2.0, 3.0, 4.0) and type(p.mass) is float
    assert RobotParams(coulomb_friction=5).coulomb_friction == (5.0,) * 4
    assert RobotParams(max_torque=INF).max_torque == INF


def test_drawn_reference_does_not_decide_a_rejection():
    """radius=1 on the randomized preset fails for every seed, at construction and at reset, and
    radius=1 with reference="circle" passes for every seed."""
    with pytest.raises(ValueError, match="radius"):
        MecanumTrackVectorEnv(N_VEC, preset="randomized", reference_kwargs={"radius": 1})
    venv = MecanumTrackVectorEnv(N_VEC, preset="randomized", duration=0.01)
    venv.reset(seed=0)
    before = venv.states
    for seed in range(12):
        with pytest.raises(ValueError, match="radius"):
            venv.reset(seed=seed, options={"reference_kwargs": {"radius": 1}})
        assert np.array_equal(venv.states, before)
    for seed in range(12):
        venv.reset(seed=seed, options={"reference": "circle", "reference_kwargs": {"radius": 1}})
        assert venv.reference_names == ["circle"] * N_VEC and np.all(venv.reference_rows[:, 14] == 1.0)
