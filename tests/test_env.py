"""Gymnasium contracts of MecanumTrack-v0: spaces, seeding, options, errors, vector env equivalence."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import mecanum_env
from mecanum_env import ENV_ID, OBS_DIM, RobotParams, unpack
from mecanum_env.env import MecanumTrackEnv

PRESETS = list(mecanum_env.PRESETS)


def _actions(n, seed=0, scale=3.0, batch=None):
    shape = (n, 4) if batch is None else (n, batch, 4)
    return np.random.default_rng(seed).uniform(-scale, scale, shape).astype(np.float32)


@pytest.mark.parametrize("preset", PRESETS)
def test_check_env_passes(preset):
    env = gym.make(ENV_ID, preset=preset, duration=0.5)
    check_env(env.unwrapped, skip_render_check=True)
    check_env(MecanumTrackEnv(preset=preset, render_mode="rgb_array", duration=0.2))


def test_spaces_and_obs_layout():
    env = gym.make(ENV_ID, max_torque=7.0)
    assert env.action_space.shape == (4,) and float(env.action_space.high[0]) == 7.0
    assert env.observation_space.shape == (OBS_DIM,) and env.observation_space.dtype == np.float32
    obs, info = env.reset(seed=3)
    o = unpack(obs)
    np.testing.assert_allclose(o.q, info["state"][:3], atol=1e-6)
    np.testing.assert_allclose(o.q_ref, [0.0, 0.6, 0.0], atol=1e-6)  # circle, eq. 58, at t = 0
    np.testing.assert_allclose(o.qd_ref, [0.12, 0.0, 0.12], atol=1e-6)
    obs, r, term, trunc, info = env.step(np.ones(4, np.float32))
    assert r == pytest.approx(info["r_tracking"] + info["r_effort"] + info["r_smoothness"])
    for key in ("t", "state", "qdd", "tau_applied", "tau_disturbance", "error"):
        assert key in info
    np.testing.assert_allclose(unpack(obs).tau_prev, 1.0)
    assert info["t"] == pytest.approx(1e-3)


@pytest.mark.parametrize("preset", PRESETS)
def test_same_seed_is_bit_identical(preset):
    acts = _actions(300)
    runs = []
    for _ in range(2):
        env = gym.make(ENV_ID, preset=preset)
        obs, _ = env.reset(seed=42)
        traj = [obs]
        for a in acts:
            obs, r, *_ = env.step(a)
            traj.append(obs)
            traj.append(np.float32(r))
        runs.append(np.concatenate([np.ravel(x) for x in traj]))
    assert np.array_equal(runs[0], runs[1])
    env = gym.make(ENV_ID, preset=preset)
    other = env.reset(seed=43)[0]
    if preset in ("randomized", "realistic"):
        assert not np.array_equal(other, runs[0][:OBS_DIM])


def test_episode_k_does_not_depend_on_history():
    env = gym.make(ENV_ID, preset="realistic", duration=0.05)
    env.reset(seed=1)
    for a in _actions(20):
        env.step(a)
    a = env.reset(seed=7)[0]
    b = gym.make(ENV_ID, preset="realistic", duration=0.05).reset(seed=7)[0]
    assert np.array_equal(a, b)


def _step_singles(singles, actions, pending):
    """Step each single env as sub-env i of a vector env that autoresets in Gymnasium's NEXT_STEP mode:
    where ``pending[i]`` (its episode ended last step) reset it instead (reward 0, neither terminated
    nor truncated, no step info). Updates ``pending``; returns (obs, reward, terminated, truncated,
    info or None) per env."""
    out = []
    for i, e in enumerate(singles):
        if pending[i]:
            out.append((e.reset()[0], 0.0, False, False, None))
            pending[i] = False
        else:
            o, r, te, tr, info = e.step(actions[i])
            pending[i] = te or tr
            out.append((o, r, te, tr, info))
    return out


@pytest.mark.parametrize("preset", ["ideal", "realistic"])
def test_vector_env_matches_single_envs(preset):
    n, steps = 5, 130
    kw = dict(preset=preset, duration=0.05)  # 50 steps: crosses two autoresets
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make(ENV_ID, **kw) for _ in range(n)]
    acts = _actions(steps, batch=n)
    vobs, _ = venv.reset(seed=100)
    sobs = [e.reset(seed=100 + i)[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(vobs, np.stack(sobs))
    pending = [False] * n
    for k in range(steps):
        vobs, vr, vterm, vtrunc, vinfo = venv.step(acts[k])
        for i, (o, r, te, tr, info) in enumerate(_step_singles(singles, acts[k], pending)):
            if info is not None:
                np.testing.assert_array_equal(vinfo["state"][i], info["state"])
            np.testing.assert_array_equal(vobs[i], o)
            assert vr[i] == r and vterm[i] == te and vtrunc[i] == tr


def test_vector_env_in_many_blocks_matches_single_envs():
    """Over several blocks of the compiled step, whose robots are regrouped by kind (reference,
    disturbance events) at every reset and which skip the terms none of their robots uses, and
    across autoresets (which also drop the cached disturbance torques), each sub-env is still
    exactly its single env."""
    from mecanum_env.vmath import BLOCK

    n, steps = 2 * BLOCK + 7, 45
    kw = dict(preset="realistic", duration=0.02, step_load_prob=0.5, event_time=(0.0, 0.01))
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make(ENV_ID, **kw) for _ in range(n)]
    acts = _actions(steps, seed=3, batch=n)
    vobs, _ = venv.reset(seed=7)
    kinds_before = venv.unwrapped.reference_names
    np.testing.assert_array_equal(vobs, np.stack([e.reset(seed=7 + i)[0] for i, e in enumerate(singles)]))
    pending = [False] * n
    for k in range(steps):
        vobs, vr, *_, vinfo = venv.step(acts[k])
        for i, (o, r, _, _, info) in enumerate(_step_singles(singles, acts[k], pending)):
            if info is not None:
                np.testing.assert_array_equal(vinfo["tau_disturbance"][i], info["tau_disturbance"])
            np.testing.assert_array_equal(vobs[i], o)
            assert vr[i] == r
    assert venv.unwrapped.reference_names != kinds_before  # the autoresets drew new kinds


def test_vector_env_block_constants_follow_every_reset():
    """The compiled step keeps each block's episode constants (coefficients, disturbance, reference,
    noise rows) from step to step. Episodes that end at different steps (so that the blocks of an
    autoreset step shift past the resetting robots and shift back) and a partial reset to another
    plant must still leave every sub-env exactly its single env: no block may use the constants of
    a robot's previous episode."""
    from mecanum_env.vmath import BLOCK

    n, steps = 2 * BLOCK + 7, 40
    kw = dict(preset="realistic", duration=5.0)
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make(ENV_ID, **kw) for _ in range(n)]
    acts = _actions(steps, seed=5, batch=n)
    # first episodes of 3-9 steps, by sub-env: the autoresets fall on different steps
    first = [{"duration": 1e-3 * (3 + i % 7)} for i in range(n)]
    vobs, _ = venv.reset(seed=11, options={"env_options": first})
    sobs = [e.reset(seed=11 + i, options=first[i])[0] for i, e in enumerate(singles)]
    np.testing.assert_array_equal(vobs, np.stack(sobs))
    pending = [False] * n
    heavy = {"params": {"mass": 60.0, "coulomb_friction": 4.0}}
    for k in range(steps):
        if k == 25:  # a partial reset to another plant, in the first and the last block
            mask = np.zeros(n, dtype=bool)
            mask[[2, BLOCK + 1, n - 1]] = True
            vobs, _ = venv.reset(options={"reset_mask": mask, **heavy})
            for i in np.flatnonzero(mask):
                o, _ = singles[i].reset(options=heavy)
                pending[i] = False
                np.testing.assert_array_equal(vobs[i], o)
        vobs, vr, *_ = venv.step(acts[k])
        for i, (o, r, *_) in enumerate(_step_singles(singles, acts[k], pending)):
            np.testing.assert_array_equal(vobs[i], o)
            assert vr[i] == r


def test_vector_env_spaces_and_seeding():
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    assert venv.observation_space.shape == (3, OBS_DIM)
    assert venv.action_space.shape == (3, 4)
    with pytest.raises(ValueError, match="actions"):
        venv.reset(seed=0)
        venv.step(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2])


@pytest.mark.parametrize("dt", [1e-3, 2.5e-3])
def test_the_disturbance_of_a_period_ends_at_its_grid_time(dt):
    """Each period ends at t = k·dt, and τ_d there (info "tau_disturbance") is the disturbance at
    exactly that time: the last RK4 stage is at the grid time, whatever t + dt rounds to."""
    from mecanum_env import disturbances as dist

    env = gym.make(ENV_ID, preset="randomized", dt=dt, duration=1.0)
    env.reset(seed=4)
    row = env.unwrapped._b.dist[0].copy()
    rng = np.random.default_rng(0)
    for k in range(1, 200):
        *_, info = env.step(rng.uniform(-2, 2, 4))
        assert info["t"] == k * dt
        np.testing.assert_array_equal(info["tau_disturbance"], dist.evaluate(row, k * dt))


def test_reset_options_set_the_episode():
    env = gym.make(ENV_ID)
    obs, info = env.reset(seed=0, options={"reference": "step", "initial_state": [0.1, 0.0, 0.0]})
    assert info["reference"] == "step"
    np.testing.assert_allclose(info["state"], [0.1, 0, 0, 0, 0, 0])
    obs, info = env.reset(seed=0, options={"params": {"mass": 80.0}, "disturbance": "paper"})
    assert info["params"].mass == 80.0 and info["reference"] == "circle"
    obs, r, *_ , info = env.step(np.zeros(4))
    assert np.any(info["tau_disturbance"] != 0)
    obs, info = env.reset(seed=0, options={"preset": "realistic"})
    assert info["params"] != RobotParams()
    obs, info = env.reset(seed=0)  # options last for one episode only
    assert info["params"] == RobotParams() and info["reference"] == "circle"


@pytest.mark.parametrize("options,match", [
    ({"colour": 1}, "unknown reset option"),
    ({"preset": "nope"}, "unknown preset"),
    ({"reference": "spiral"}, "unknown reference"),
    ({"params": {"mass": -3.0}}, "mass"),
    ({"mass_range": (0.5, 0.1)}, "mass_range"),
    ({"noise_velocity": -1.0}, "noise_velocity"),
    ({"initial_state": [0.0, 1.0]}, "initial_state"),
    ({"initial_state": [np.nan, 0.0, 0.0]}, "initial_state"),
    ({"step_load_prob": 2.0}, "step_load_prob"),
])
def test_bad_options_raise_value_error(options, match):
    env = gym.make(ENV_ID)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize("kwargs,match", [
    ({"dt": -1e-3}, "dt"), ({"dt": 1.0}, "dt"), ({"substeps": 0}, "substeps"), ({"max_torque": 0.0}, "max_torque"),
    ({"preset": "fast"}, "preset"), ({"reward_weights": {"speed": 1.0}}, "reward weight"),
    ({"render_mode": "ansi"}, "render_mode"), ({"params": RobotParams(mass=40.0), "duration": -1.0}, "duration"),
    ({"foo": 1}, "unknown scenario option"),
])
def test_bad_constructor_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ENV_ID, **kwargs)


def test_bad_actions_raise_and_leave_state_untouched():
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    env.step(np.ones(4))
    before = env.unwrapped.state
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([1.0, np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.ones(3))
    np.testing.assert_array_equal(env.unwrapped.state, before)
    obs, *_ = env.step(np.ones(4))
    assert np.all(np.isfinite(obs))
    with pytest.raises(gym.error.ResetNeeded):
        MecanumTrackEnv().step(np.zeros(4))


def test_actuator_limit_clips_and_is_reported():
    env = gym.make(ENV_ID, preset="realistic")
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([20.0, -20.0, 3.0, -30.0]))
    np.testing.assert_allclose(info["tau_applied"], [5.0, -5.0, 3.0, -5.0])


def test_truncation_and_divergence():
    env = gym.make(ENV_ID, duration=0.01)
    env.reset(seed=0)
    flags = [env.step(np.zeros(4))[3] for _ in range(10)]
    assert flags == [False] * 9 + [True]
    env = gym.make(ENV_ID, max_position_error=0.05)
    env.reset(seed=0)
    for k in range(3000):
        _, _, term, trunc, info = env.step(np.full(4, 20.0))
        if term:
            break
    assert term and not trunc and math.hypot(*info["error"][:2]) > 0.05


def test_noise_is_on_measurements_only():
    env = gym.make(ENV_ID, noise_velocity=0.01, noise_position=0.0)
    obs, info = env.reset(seed=5)
    diffs = []
    for _ in range(2000):
        obs, *_, info = env.step(np.zeros(4))
        diffs.append(unpack(obs).qd - info["state"][3:])
    diffs = np.array(diffs)
    np.testing.assert_allclose(unpack(obs).q, info["state"][:3], atol=1e-6)
    assert np.std(diffs[:, 0]) == pytest.approx(0.01, rel=0.1)
    assert np.std(diffs[:, 2]) == 0.0 and abs(np.mean(diffs[:, 0])) < 0.002


def test_render_rgb_array():
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(50):
        env.step(np.ones(4))
    frame = env.render()
    assert frame.shape == (400, 400, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) >= 4  # background, path, body, heading at least


def test_vector_env_options_per_sub_env():
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    per = [{"reference": "step"}, {"preset": "realistic"}, {"initial_state": [1.0, 2.0, 0.0]}]
    obs, _ = venv.reset(seed=9, options={"env_options": per})
    assert venv.unwrapped.reference_names[0] == "step"
    single = gym.make(ENV_ID)
    for i, o in enumerate(per):
        np.testing.assert_array_equal(obs[i], single.reset(seed=9 + i, options=o)[0])
    with pytest.raises(ValueError, match="env_options"):
        venv.reset(options={"env_options": per[:2]})
    obs, _ = venv.reset(seed=0, options={"reset_mask": np.array([False, True, False]), "reference": "step"})
    assert venv.unwrapped.reference_names == ["step", "step", "circle"]


def test_a_masked_seeded_reset_seeds_only_the_rows_it_resets():
    """Gymnasium's vector envs: ``reset(seed=..., options={"reset_mask": m})`` seeds and resets the rows
    of m; the others keep their generators, so their next unseeded reset draws what it would have drawn."""
    def make():
        v = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", preset="randomized")
        v.reset(seed=5)
        return v

    a, b = make(), make()
    mask = np.array([False, True, False])
    a.reset(seed=100, options={"reset_mask": mask})
    obs_a, _ = a.reset()
    obs_b, _ = b.reset()
    np.testing.assert_array_equal(obs_a[[0, 2]], obs_b[[0, 2]])  # rows 0 and 2 kept their streams
    assert not np.array_equal(obs_a[1], obs_b[1])  # row 1 was re-seeded (seed 100 + 1)
    c = make()
    c.reset(seed=100)
    np.testing.assert_array_equal(c.reset()[0][1], obs_a[1])  # and drew what a full seed-100 reset gives it
    obs0, _ = make().reset(seed=np.array(4))  # a 0-d array is one seed
    np.testing.assert_array_equal(obs0, make().reset(seed=4)[0])


def test_action_bound_also_clips():
    env = gym.make(ENV_ID, max_torque=10.0)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([15.0, -12.0, 3.0, 0.0]))
    np.testing.assert_allclose(info["tau_applied"], [10.0, -10.0, 3.0, 0.0])


@pytest.mark.parametrize("preset", ["ideal", "realistic"])
def test_fast_spin_takes_the_exact_path_bit_identically(preset):
    """Robots spinning beyond the vectorised integration's range (|φ̇| > 20 rad/s) are stepped by the
    exact kernel: the same bits in a mixed batch, alone, and as the integrator's rk4_step."""
    from mecanum_env.integrator import rk4_step

    n, steps = 70, 5  # two blocks of robots
    spin = {3, 40, 69}
    per = [{"initial_state": [0.0, 0.6, 0.0, 0.0, 0.0, 30.0]} if i in spin else {} for i in range(n)]
    kw = {"preset": preset, "duration": 1.0}
    venv = gym.make_vec(ENV_ID, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    acts = _actions(steps, batch=n)
    vobs, _ = venv.reset(seed=5, options={"env_options": per})
    states = [venv.unwrapped.states]
    vo = [vobs]
    for k in range(steps):
        vobs, *_ = venv.step(acts[k])
        vo.append(vobs)
        states.append(venv.unwrapped.states)
    for i in sorted(spin) + [0, 41]:
        env = gym.make(ENV_ID, **kw)
        o, _ = env.reset(seed=5 + i, options=per[i])
        np.testing.assert_array_equal(o, vo[0][i])
        base = env.unwrapped
        for k in range(steps):
            s0, t0, row = base.state, k * 1e-3, base._b.dist[0].copy()
            tau = np.clip(acts[k, i].astype(np.float64), -base.true_params.max_torque, base.true_params.max_torque)
            o, *_ = env.step(acts[k, i])
            np.testing.assert_array_equal(o, vo[k + 1][i])
            np.testing.assert_array_equal(base.state, states[k + 1][i])
            if i in spin:  # the exact path is the integrator's own step
                ref = rk4_step(s0, tau, base.true_params, 1e-3, t=t0, t_end=(k + 1) * 1e-3, disturbance=row)
                np.testing.assert_array_equal(base.state, ref)


def test_vector_step_outputs_are_never_written_again():
    """The arrays step() returns belong to the caller: later steps and resets leave them as they were."""
    venv = gym.make_vec(ENV_ID, num_envs=4, vectorization_mode="vector_entry_point", preset="realistic",
                        duration=0.003)
    venv.reset(seed=0)
    out = venv.step(_actions(1, batch=4)[0])
    kept = [np.copy(x) for x in out[:4]] + [{k: np.copy(v) for k, v in out[4].items()}]
    for a in _actions(4, seed=1, batch=4):  # crosses an autoreset
        venv.step(a)
    venv.reset(options={"reset_mask": np.array([True, False, True, False])})
    for x, y in zip(out[:4], kept[:4]):
        np.testing.assert_array_equal(x, y)
    for key, v in kept[4].items():
        np.testing.assert_array_equal(out[4][key], v)


def test_single_and_vector_env_share_one_compiled_step():
    """One signature of the compiled step serves both envs, whatever the action dtype (a second one
    would cost a second compilation on a cold cache)."""
    from mecanum_env.core import batch_step

    before = set(batch_step.signatures)
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    env.step(np.zeros(4, np.float32))
    env.step(np.zeros(4, np.float64))
    venv = gym.make_vec(ENV_ID, num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    venv.step(np.zeros((3, 4), np.float32))
    venv.step(np.zeros((3, 4), np.float64))
    venv.step(np.zeros((3, 8), np.float32)[:, ::2])  # a strided view
    assert len(set(batch_step.signatures) - before) <= 1


def test_the_observed_reference_is_references_evaluate_bit_for_bit() -> None:
    """The reference in the observation (evaluated by the step's kernel) and
    :func:`mecanum_env.references.evaluate` (a kernel of its own, compiled light) are one arithmetic:
    the same float32 values, for every kind of reference, at every step."""
    from mecanum_env import references as refs

    venv = gym.make_vec("MecanumTrack-v0", num_envs=12, vectorization_mode="vector_entry_point", preset="randomized")
    obs, info = venv.reset(seed=4)
    assert len(set(venv.unwrapped.reference_names)) == 4  # circle, figure-eight, lemniscate, random
    rng = np.random.default_rng(0)
    for _ in range(30):
        rows, t = venv.unwrapped.reference_rows.copy(), info["t"].copy()
        want = refs.evaluate(rows, t).reshape(12, 9).astype(np.float32)
        np.testing.assert_array_equal(obs[:, 6:15], want)
        obs, _, _, _, info = venv.step(rng.uniform(-2, 2, (12, 4)).astype(np.float32))



@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copy_of_the_env_steps_on_its_own_arrays(how, copy_steps_like_original) -> None:
    """A deep copy or an unpickled env returns its own episode's observation and ``info`` (the step's
    result is read through views of the batch's rows, which a copy makes anew), unchanged by the
    original stepping on and being dropped."""
    def make() -> MecanumTrackEnv:
        env = MecanumTrackEnv(preset="realistic")
        env.reset(seed=2)
        return env

    copy_steps_like_original(make, np.array([1.0, -0.5, 0.75, 0.25]), how)
