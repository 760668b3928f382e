"""MecanumTrackMuJoCo-v0: the MJCF model, the environment's contract, and its agreement with eq. 13.

The tests that need MuJoCo are skipped where the ``mujoco`` extra is not installed.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import mecanum_env
from mecanum_env import RobotParams
from mecanum_env.batch import RobotBatch
from mecanum_env.core import score_external
from mecanum_env.mujoco import ENV_ID, available

needs_mujoco = pytest.mark.skipif(not available(), reason="needs the mujoco extra")


def test_score_external_repeats_batch_step_bit_for_bit():
    """The bookkeeping an external physics uses is batch_step's own, given batch_step's state."""
    cfg = mecanum_env.make_config("realistic")
    n = 5
    b = RobotBatch(n, dt=1e-3, substeps=1, action_bound=20.0, reward_weights=None, max_position_error=1.0,
                   max_heading_error=1.5)
    b.reset_rows(np.arange(n), cfg, [np.random.default_rng(s) for s in range(n)])
    rng = np.random.default_rng(1)
    for _ in range(20):
        tau_prev = b.tau_prev.copy()
        act = rng.uniform(-3, 3, size=(n, 4))  # inside the 5 N·m limit: the applied torque is the action
        b.step(act, b.active)
        obs, terms, reward, err, div = b.obs.copy(), b.terms.copy(), b.reward.copy(), b.err.copy(), b.diverged.copy()
        b.tau_prev[:] = tau_prev
        b.obs[:] = 0.0
        b.terms[:] = 0.0
        score_external(np.arange(n), act, b.state, b.t, b.k, b.ref, b.nstd, b.key, b.tau_prev, b.w, b.obs,
                       b.terms, b.err, b.diverged, b.reward)
        np.testing.assert_array_equal(b.obs, obs)
        np.testing.assert_array_equal(b.terms, terms)
        np.testing.assert_array_equal(b.reward, reward)
        np.testing.assert_array_equal(b.err, err)
        np.testing.assert_array_equal(b.diverged, div)
        np.testing.assert_array_equal(b.tau_prev, act)


@pytest.fixture(scope="module")
def mj():
    return pytest.importorskip("mujoco")


@needs_mujoco
@pytest.mark.parametrize("params", [RobotParams(), RobotParams(mass=48.0, yaw_inertia=4.9, wheel_inertia=0.004,
                                                               viscous_friction=0.35,
                                                               coulomb_friction=(6.0, 12.0, 9.0, 14.0))])
def test_model_carries_the_params(mj, params):
    """Total mass, yaw inertia, wheel spin inertia and wheel friction are those of RobotParams."""
    from mecanum_env.mujoco.model import MuJoCoOptions, compile_model

    model = compile_model(params, MuJoCoOptions())
    data = mj.MjData(model)
    mj.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mj.mj_fullM(model, data, full)
    assert full[0, 0] == pytest.approx(params.mass, rel=1e-12)
    assert full[5, 5] == pytest.approx(params.yaw_inertia, rel=1e-9)
    for i in range(1, 5):
        dof = model.jnt_dofadr[mj.mj_name2id(model, mj.mjtObj.mjOBJ_JOINT, f"wheel{i}")]
        assert full[dof, dof] == pytest.approx(params.wheel_inertia, rel=1e-9)
        assert model.dof_damping[dof] == params.viscous_friction
        assert model.dof_frictionloss[dof] == pytest.approx(params.coulomb_friction[i - 1] * params.wheel_radius)
    assert model.opt.timestep == 1e-3
    assert model.opt.integrator == mj.mjtIntegrator.mjINT_IMPLICITFAST


@needs_mujoco
def test_rollers_roll_at_the_wheel_radius():
    from mecanum_env.mujoco.model import roller_geometry

    turn = np.linspace(0, 2 * np.pi, 3601)
    ell = roller_geometry(0.075, 10, np.pi / 4, "ellipsoid")
    cap = roller_geometry(0.075, 10, np.pi / 4, "capsule")
    for geo in (ell, cap):
        assert geo.envelope(10, np.pi / 4, turn).mean() == pytest.approx(0.075, abs=2e-6)
    assert ell.ripple(10, np.pi / 4) < 5e-5
    assert cap.ripple(10, np.pi / 4) > 5e-4


@needs_mujoco
def test_registered_with_the_same_spaces():
    env = gym.make(ENV_ID)
    ref = gym.make("MecanumTrack-v0")
    assert env.observation_space == ref.observation_space
    assert env.action_space == ref.action_space
    env.close()
    ref.close()


@needs_mujoco
def test_check_env_gymnasium_and_sb3():
    from gymnasium.utils.env_checker import check_env

    from mecanum_env.mujoco.env import MecanumTrackMuJoCoEnv

    check_env(MecanumTrackMuJoCoEnv(preset="realistic", duration=0.05), skip_render_check=False)
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3.check_env(MecanumTrackMuJoCoEnv(preset="realistic", duration=0.05), warn=True)


def _run(env, seed, steps, options=None):
    obs0, info0 = env.reset(seed=seed, options=options)
    rng = np.random.default_rng(7)
    out = [obs0]
    infos = [info0]
    for _ in range(steps):
        obs, _, te, tr, info = env.step(rng.uniform(-3, 3, 4).astype(np.float32))
        out.append(obs)
        infos.append(info)
        if te or tr:
            break
    return np.array(out), infos


@needs_mujoco
def test_same_seed_same_episode_and_paired_with_eq13():
    """Same seed: bit-identical episodes (after another episode too); the scenario is eq. 13's."""
    env = gym.make(ENV_ID, preset="realistic")
    a, ia = _run(env, 3, 200)
    inertia = env.unwrapped.model.body_inertia.copy()
    _run(env, 4, 50)
    b, ib = _run(env, 3, 200)
    np.testing.assert_array_equal(a, b)
    # the model written for seed 3 does not depend on what the env ran before (I_z's share included)
    np.testing.assert_array_equal(env.unwrapped.model.body_inertia, inertia)
    assert [sorted(i) for i in ia] == [sorted(i) for i in ib]
    ref = gym.make("MecanumTrack-v0", preset="realistic")
    c, ic = _run(ref, 3, 200)
    # the same scenario: reset observation (initial pose, reference, noise sample 0) and true plant
    np.testing.assert_array_equal(a[0], c[0])
    assert ia[0]["params"] == ic[0]["params"]
    assert ia[0]["reference"] == ic[0]["reference"]
    assert sorted(ia[1]) == sorted(ic[1]) and sorted(ia[0]) == sorted(ic[0])
    # the reference part of the observation is the same function of time
    np.testing.assert_array_equal(a[:, 6:15], c[:, 6:15])
    env.close()
    ref.close()


@needs_mujoco
def test_reward_and_info_follow_the_eq13_env_definitions():
    env = gym.make(ENV_ID, preset="realistic", duration=0.1)
    env.reset(seed=1)
    limit = 5.0
    prev = np.zeros(4)
    for k in range(100):
        act = np.array([9.0, -9.0, 2.0, -1.0], np.float32)
        obs, r, te, tr, info = env.step(act)
        np.testing.assert_allclose(info["tau_applied"], np.clip(act, -limit, limit))
        assert r == pytest.approx(info["r_tracking"] + info["r_effort"] + info["r_smoothness"], abs=1e-15)
        u = info["tau_applied"] / 20.0
        assert info["r_effort"] == pytest.approx(-0.01 * np.mean(u**2), rel=1e-12)
        assert info["r_smoothness"] == pytest.approx(-np.mean(((info["tau_applied"] - prev) / 20.0) ** 2), rel=1e-12)
        e = info["error"]
        assert info["r_tracking"] == pytest.approx(-(100 * (e[0] ** 2 + e[1] ** 2) + 10 * e[2] ** 2), rel=1e-12)
        np.testing.assert_array_equal(obs[15:], info["tau_applied"].astype(np.float32))
        prev = info["tau_applied"]
    assert tr and not te and info["t"] == pytest.approx(0.1)
    env.close()


def _body_velocity(states: np.ndarray) -> np.ndarray:
    """(v_x_b, v_y_b, φ̇) of world-frame states (T, 6)."""
    c, s = np.cos(states[:, 2]), np.sin(states[:, 2])
    return np.stack([c * states[:, 3] + s * states[:, 4], -s * states[:, 3] + c * states[:, 4], states[:, 5]], 1)


@needs_mujoco
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_wheel_patterns_move_along_eq1_axes(seed):
    """Forward, strafe and turn torque patterns move the robot along +y_b, +x_b and +φ (docs/model.md §1),
    with random roller phases: the cross-talk that the in-phase wheels cancel by symmetry stays small
    (measured: mean off-axis speed <= 0.2 % of the on-axis one, instantaneous <= 1.5 %) but is there."""
    from mecanum_env.mujoco.crossval import open_loop

    for pattern, axis in (([1, 1, 1, 1], 1), ([1, -1, 1, -1], 0), ([1, -1, -1, 1], 2)):
        tr = open_loop(lambda t, p=pattern: 1.5 * np.tile(p, (t.size, 1)), duration=1.0, seed=seed)
        vb = _body_velocity(tr.mujoco)[500:]
        on = vb[:, axis].mean()
        assert on > 0.05
        off = vb[:, [c for c in range(3) if c != axis]]
        assert np.all(np.abs(off.mean(axis=0)) < 0.005 * on)
        assert np.abs(off).max() < 0.03 * on
        if axis != 2:  # the phases break the four wheels' symmetry
            assert np.abs(off).max() > 1e-4 * on


@needs_mujoco
def test_roller_phases_are_drawn_per_wheel_from_the_seed():
    """Random phases: per wheel, within one roller pitch, the same for the same seed, others for another seed
    or an unseeded reset; the generator itself goes on as MecanumTrack-v0's (same scenarios unseeded)."""
    from mecanum_env.mujoco.env import MecanumTrackMuJoCoEnv

    env = MecanumTrackMuJoCoEnv(preset="randomized")
    ref = gym.make("MecanumTrack-v0", preset="randomized")

    def phases(**kw):
        obs, info = env.reset(**kw)
        return env.initial_phases, obs, info

    a, oa, _ = phases(seed=4)
    assert np.all((a >= 0) & (a < 2 * np.pi / 10)) and np.unique(a).size == 4
    b, _, _ = phases(seed=4)
    np.testing.assert_array_equal(a, b)
    c, _, _ = phases(seed=5)
    assert not np.allclose(a, c)
    phases(seed=4)
    ref.reset(seed=4)
    for _ in range(3):  # unseeded: new phases each time, the scenarios still those of the eq. 13 env
        d, od, info = phases()
        ro, rinfo = ref.reset()
        assert not np.allclose(d, a)
        np.testing.assert_array_equal(od, ro)
        assert info["params"] == rinfo["params"]
    aligned = MecanumTrackMuJoCoEnv(mujoco={"roller_phases": "aligned"})
    aligned.reset(seed=4)
    np.testing.assert_array_equal(aligned.initial_phases, np.zeros(4))


@needs_mujoco
@pytest.mark.parametrize("mujoco_options", [{}, {"contact_timeconst": 0.008, "contact_dampratio": 0.7,
                                                 "ground_friction": 0.6, "n_rollers": 16}])
def test_every_roller_floor_contact_has_the_documented_contact(mujoco_options):
    """Each contact MuJoCo makes is roller-floor, with the options' solref and μ (not a mix with MuJoCo's defaults)."""
    from mecanum_env.mujoco.env import MecanumTrackMuJoCoEnv
    from mecanum_env.mujoco.model import MuJoCoOptions

    opts = MuJoCoOptions(**mujoco_options)
    env = MecanumTrackMuJoCoEnv(mujoco=mujoco_options)
    env.reset(seed=2)
    model, data = env.model, env.data
    floor = model.geom("floor").id
    seen = 0
    for _ in range(300):
        env.step(np.array([1.5, -1.0, 1.5, -1.0], np.float32))
        con = data.contact
        n = data.ncon
        assert n >= 4
        assert np.all((con.geom[:n] == floor).sum(axis=1) == 1)
        rollers = con.geom[:n].max(axis=1)
        assert all(model.body(model.geom_bodyid[g]).name.startswith("roller") for g in rollers)
        np.testing.assert_array_equal(con.solref[:n], np.tile([opts.contact_timeconst, opts.contact_dampratio], (n, 1)))
        np.testing.assert_array_equal(con.friction[:n, 0], opts.ground_friction)
        seen += n
    assert seen > 1200


@needs_mujoco
def test_traction_does_not_depend_on_heading():
    """10 N·m per wheel on μ = 0.5 slips: the robot accelerates at μg/√2 (a roller pushes along its axis, at
    45° to the motion) whatever its heading, on the default elliptic cone. The pyramidal cone's four sides
    make it depend on the heading (about 2.5 m/s² at 0°, 3.4 at 45°; results/mujoco/crossval.md's slip rows)."""
    from mecanum_env.mujoco.crossval import PROFILES, open_loop

    def acceleration(heading: float, **mujoco) -> float:
        tr = open_loop(PROFILES["slip"]["torque"], duration=0.5, initial_state=np.array([0.0, 0.0, heading]),
                       mujoco={**PROFILES["slip"]["mujoco"], **mujoco})
        t, v = tr.t[100:], np.hypot(tr.mujoco[100:, 3], tr.mujoco[100:, 4])
        return float(np.polyfit(t, v, 1)[0])

    a0, a45 = acceleration(0.0), acceleration(np.pi / 4)
    assert a45 == pytest.approx(a0, rel=0.02)
    assert a0 == pytest.approx(0.5 * 9.81 / np.sqrt(2), rel=0.03)
    p0, p45 = acceleration(0.0, cone="pyramidal"), acceleration(np.pi / 4, cone="pyramidal")
    assert p45 > 1.2 * p0


def _settings():
    from mecanum_env.mujoco.crossval import SETTINGS

    return [pytest.param(label, marks=() if label == "default" else pytest.mark.slow) for label in SETTINGS]


@needs_mujoco
@pytest.mark.parametrize("setting", _settings() if available() else ["default"])
def test_follows_eq13_in_the_no_slip_regime(setting):
    """The documented bounds (docs/mujoco.md §2, NO_SLIP_BOUNDS) on every documented setting: slow mixed
    motion, μ = 1, 10 s, 1.15 m of path. What each setting gives is results/mujoco/crossval.md's."""
    from mecanum_env.mujoco.crossval import NO_SLIP_BOUNDS, PROFILES, SETTINGS, agreement, open_loop

    pr = PROFILES["mixed"]
    ag = agreement(open_loop(pr["torque"], duration=pr["duration"], mujoco={**pr["mujoco"], **SETTINGS[setting]}))
    assert ag["path_length"] == pytest.approx(1.15, abs=0.01)
    assert ag["position_dev_per_path"] < NO_SLIP_BOUNDS["position_dev_per_path"]
    assert ag["max_heading_dev"] < NO_SLIP_BOUNDS["max_heading_dev"]
    low, high = NO_SLIP_BOUNDS["speed_ratio"]
    assert low < ag["speed_ratio"] < high


@needs_mujoco
def test_slip_at_high_torque_and_stiction_below_breakaway():
    from mecanum_env.mujoco.crossval import PROFILES, open_loop

    slip = open_loop(PROFILES["slip"]["torque"], duration=0.1, mujoco=PROFILES["slip"]["mujoco"])
    acc13 = slip.eq13[-1, 4] / 0.1
    acc_mj = slip.mujoco[-1, 4] / 0.1
    assert acc13 > 9.0  # 4 (τ − f R)/(R m') = 11.2 m/s² at rest: eq. 13 has no traction limit
    assert 1.0 < acc_mj < 0.4 * acc13  # MuJoCo's rollers slip (μg/√2, test_traction_does_not_depend_on_heading)
    st = open_loop(PROFILES["stiction"]["torque"], duration=1.0, mujoco=PROFILES["stiction"]["mujoco"])
    assert st.eq13[-1, 1] > 1e-3  # eq. 13's smooth Coulomb term creeps
    assert abs(st.mujoco[-1, 1]) < 2e-4  # MuJoCo's friction loss holds


@needs_mujoco
@pytest.mark.parametrize("profile", ["slip", "stiction", "mixed"])
def test_results_mujoco_crossval_reruns_to_the_committed_rows(profile):
    """results/mujoco/crossval.md is this code's: a profile's row, rerun, is the committed row verbatim."""
    from pathlib import Path

    from benchmarks.mujoco_crossval import profile_row
    from mecanum_env.mujoco.crossval import PROFILES

    committed = (Path(__file__).resolve().parents[1] / "results" / "mujoco" / "crossval.md").read_text("utf-8")
    pr = PROFILES[profile]
    row = profile_row(profile, pr["mujoco"], pr["duration"])
    assert row in committed.splitlines(), f"rerun `python benchmarks/mujoco_crossval.py --out results/mujoco`: {row}"


@needs_mujoco
def test_bad_mujoco_options_raise():
    with pytest.raises(ValueError, match="n_rollers"):
        gym.make(ENV_ID, mujoco={"n_rollers": 3})
    with pytest.raises(ValueError, match="unknown MuJoCo option"):
        gym.make(ENV_ID, mujoco={"rollers": 3})
    with pytest.raises(ValueError, match="roller_radius"):
        gym.make(ENV_ID, mujoco={"roller_radius": 0.9})
    with pytest.raises(ValueError, match="roller_phases"):
        gym.make(ENV_ID, mujoco={"roller_phases": "even"})
    # numbers are numbers: None, a list or 1j was a TypeError, "1" and True were converted
    for name, bad in (("ground_friction", None), ("ground_friction", "1"), ("ground_friction", True),
                      ("impratio", [1.0]), ("roller_damping", 1j), ("n_rollers", None), ("n_rollers", "10"),
                      ("roller_shape", ["capsule"])):
        with pytest.raises(ValueError, match=f"MuJoCoOptions.{name} must be"):
            gym.make(ENV_ID, mujoco={name: bad})
    # MuJoCo would silently stiffen a time constant shorter than two physics steps
    with pytest.raises(ValueError, match="contact_timeconst must be >= 2 physics steps"):
        gym.make(ENV_ID, dt=0.004, substeps=1)
    # a physics step the model is not built for: every reset failed, naming 'timestep', not dt or substeps
    for kw in ({"dt": 1e-6}, {"dt": 1e-3, "substeps": 1000}):
        with pytest.raises(ValueError, match=r"dt/substeps \(MuJoCo's physics step\) must be in \[1e-05, 0.01\] s"):
            gym.make(ENV_ID, **kw)
    with pytest.raises(ValueError, match="contact_timeconst must be >= 2 physics steps"):
        gym.make(ENV_ID).reset(seed=0, options={"mujoco": {"contact_timeconst": 0.0015}})
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match="ground_friction"):
        env.reset(seed=0, options={"mujoco": {"ground_friction": -1.0}})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0, 0, 0], np.float32))
    env.close()


@needs_mujoco
@pytest.mark.parametrize("kwargs, param", [
    ({"seed": 5, "options": {"mujoco": {"ground_friction": -1.0}}}, "ground_friction"),
    ({"options": {"mujoco": 3}}, "mujoco"),
    ({"options": {"mujoco": {"ground_friction": None}}}, "ground_friction"),  # was a TypeError
    ({"options": {"mass_range": (2.0, 1.0)}}, "mass_range"),
    ({"seed": -1}, "seed"),
    ({"seed": 1.5}, "seed"),
])
def test_rejected_reset_changes_nothing(kwargs, param):
    """A rejected reset (bad MuJoCo option, scenario option or seed) raises before the generator is re-seeded or
    the episode changes: the env goes on exactly like an untouched twin (the eq. 13 env's contract)."""
    from mecanum_env.mujoco.env import MecanumTrackMuJoCoEnv

    a, b = (MecanumTrackMuJoCoEnv(preset="realistic", duration=1.0) for _ in range(2))
    act = np.array([0.5, -0.2, 0.3, 0.1])
    for e in (a, b):
        e.reset(seed=3)
        e.step(act)
    rng = a.np_random.bit_generator.state
    with pytest.raises(ValueError, match=param):
        a.reset(**kwargs)
    assert a.np_random.bit_generator.state == rng
    for _ in range(3):
        ra, rb = a.step(act), b.step(act)
        assert np.array_equal(ra[0], rb[0]) and ra[1:4] == rb[1:4]
    oa, ia = a.reset()
    ob, ib = b.reset()
    assert np.array_equal(oa, ob) and ia["params"] == ib["params"]


@needs_mujoco
def test_render_rgb_array():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    env.step(np.ones(4, np.float32))
    img = env.render()
    assert img.shape == (400, 400, 3) and img.dtype == np.uint8 and img.std() > 0
    env.close()


@needs_mujoco
def test_run_sim2sim_pairs_the_episodes_and_resumes(tmp_path):
    from baselines.sim2sim import run_sim2sim, scripted_entries
    from baselines.suites import TRAIN_OPTIONS, ScenarioSpec

    entries = scripted_entries(tuned_file=None)[:1]
    spec = ScenarioSpec("realistic", "realistic", dict(TRAIN_OPTIONS), seed_offset=6000)
    kw = dict(n_seeds=2, duration=0.2, workers=1, out=tmp_path, cache=tmp_path / "jobs", specs=[spec],
              progress=False)
    rows = run_sim2sim(entries, **kw)
    assert [(r["physics"], r["seed"]) for r in rows] == [("eq13", 6000), ("eq13", 6001), ("mujoco", 6000),
                                                          ("mujoco", 6001)]
    assert [r["reference"] for r in rows[:2]] == [r["reference"] for r in rows[2:]]
    assert all(r["policy"] == "iPD (paper)" and not r["failed"] and r["rmse_pos"] > 0 for r in rows)
    assert (tmp_path / "sim2sim.md").is_file() and (tmp_path / "sim2sim.csv").is_file()
    jobs = sorted((tmp_path / "jobs").iterdir())
    assert len(jobs) == 2
    stamps = [p.stat().st_mtime_ns for p in jobs]
    again = run_sim2sim(entries, **kw)  # resumes: nothing is run again
    assert [p.stat().st_mtime_ns for p in sorted((tmp_path / "jobs").iterdir())] == stamps
    assert [r["rmse_pos"] for r in again] == [r["rmse_pos"] for r in rows]
    with pytest.raises(ValueError, match="n_seeds"):
        run_sim2sim(entries, n_seeds=0)
    with pytest.raises(ValueError, match="workers"):
        run_sim2sim(entries, workers=0)


@needs_mujoco
def test_sim2sim_workers_give_the_rows_of_one_process_and_name_a_failing_job():
    """The forked pool (baselines.pool.ForkPool) returns the rows of the in-process run, in report
    order; a job that raises in a worker is named by policy, physics and suite."""
    import json

    from baselines.registry import PolicyEntry
    from baselines.sim2sim import run_sim2sim, scripted_entries
    from baselines.suites import TRAIN_OPTIONS, ScenarioSpec

    entries = scripted_entries(tuned_file=None)[:2]
    spec = ScenarioSpec("realistic", "realistic", dict(TRAIN_OPTIONS), seed_offset=6000)
    kw = dict(n_seeds=1, duration=0.2, specs=[spec], progress=False)
    pooled, here = run_sim2sim(entries, workers=2, **kw), run_sim2sim(entries, workers=1, **kw)
    assert [json.dumps(r, sort_keys=True) for r in pooled] == [json.dumps(r, sort_keys=True) for r in here]

    def make(dt, overrides):
        raise ValueError("no such gains")

    with pytest.raises(RuntimeError, match=r"^policy 'broken' on (eq13|mujoco) .+ failed: ValueError: no such gains$"):
        run_sim2sim([PolicyEntry("broken", make, {}), *entries[:1]], workers=2, **kw)


@pytest.mark.parametrize("result", ["mujoco/crossval.md", "mujoco/convergence.md", "sim2sim.md",
                                    "mujoco/sim2sim-mu0.3/sim2sim.md", "mujoco/sim2sim-models/sim2sim.md"])
def test_docs_mujoco_tables_are_the_results(result):
    """Every table row of a committed MuJoCo result is in docs/mujoco.md verbatim (the docs quote the results)."""
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    doc = set((root / "docs" / "mujoco.md").read_text("utf-8").splitlines())
    rows = [line for line in (root / "results" / result).read_text("utf-8").splitlines() if line.startswith("| ")]
    assert rows
    missing = [row for row in rows if row not in doc]
    assert not missing, f"docs/mujoco.md lacks rows of results/{result}: {missing[:2]}"
