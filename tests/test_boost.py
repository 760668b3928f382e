"""iPDSMC with the held reaching boost (baselines.boost) and the residual that sits on it (gate mode "boost")."""

import gymnasium as gym
import numpy as np
import pytest

import mecanum_env  # noqa: F401
from baselines import make_policy
from baselines.boost import BODY_WHEEL_MAP
from baselines.gains import PAPER_GAINS, load_tuned_gains
from baselines.rollout import rollout
from baselines.suites import SEED_BASE, TRAIN_OPTIONS

BOOST = {"boost_x": 1.5, "boost_y": 0.8, "boost_yaw": 0.3, "boost_gate": 0.02}


def _loop(policy, steps=600, n=4, preset="randomized", seed=3):
    env = gym.make_vec("MecanumTrack-v0", num_envs=n, vectorization_mode="vector_entry_point", preset=preset)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        act, _ = policy.predict(obs)
        out.append((act.copy(), {k: np.array(v, copy=True) for k, v in policy.controller.components.items()}))
        obs, *_ = env.step(act)
    env.close()
    return out


def test_zero_boost_is_ipdsmc_bit_for_bit():
    gains = PAPER_GAINS["ipdsmc"]
    a = _loop(make_policy("ipdsmc", **gains))
    b = _loop(make_policy("ipdsmc_boost", **gains, boost_x=0.0, boost_y=0.0, boost_yaw=0.0, boost_gate=0.05))
    for (ta, _), (tb, _) in zip(a, b):
        np.testing.assert_array_equal(ta, tb)


def test_boost_is_held_and_pushes_toward_the_sliding_surface():
    pol = make_policy("ipdsmc_boost", **BOOST)
    period = pol.controller.period
    assert period == 20  # 50 Hz at 1 kHz
    body = np.linalg.pinv(BODY_WHEEL_MAP)
    prev = None
    for k, (_, comp) in enumerate(_loop(pol, steps=200)):
        boost = (comp["tau"] - comp["tau_base"]) @ body.T  # body-frame boost (unsaturated rows)
        unsat = np.all(np.abs(comp["tau"]) < pol.controller.max_torque, axis=1)
        s = comp["s_held"][unsat]
        assert np.all(boost[unsat] * s >= -1e-12)  # the sign of s, or zero: toward the surface only
        mag = np.array([BOOST["boost_x"], BOOST["boost_y"], BOOST["boost_yaw"]])
        np.testing.assert_allclose(boost[unsat], mag * np.clip(s / BOOST["boost_gate"], -1, 1), atol=1e-12)
        if prev is not None and k % period != 0:
            np.testing.assert_array_equal(comp["s_held"], prev)
        prev = comp["s_held"]


def test_boost_gains_are_checked():
    with pytest.raises(ValueError, match="boost_x"):
        make_policy("ipdsmc_boost", **{**BOOST, "boost_x": -1.0})
    with pytest.raises(ValueError, match="boost_gate"):
        make_policy("ipdsmc_boost", **{**BOOST, "boost_gate": 0.0})
    with pytest.raises(ValueError, match="boost_hz"):
        make_policy("ipdsmc_boost", **BOOST, boost_hz=30.0)


def test_per_robot_boost_rows():
    rows = np.array([[1.0] * 3, [0.5] * 3, [0.0] * 3, [2.0] * 3])
    pol = make_policy("ipdsmc_boost", **{**BOOST, "boost_y": rows})
    np.testing.assert_array_equal(pol.controller.magnitude[:, 1], rows[:, 1])
    np.testing.assert_array_equal(pol.controller.magnitude[:, 0], BOOST["boost_x"])
    with pytest.raises(ValueError, match="batch"):
        pol.predict(np.zeros((3, 19)))


# -- the residual on the boosted base --------------------------------------------------------------

def _boost_config(**kw):
    from train.residual import AgentConfig

    gains = {**PAPER_GAINS["ipdsmc"], **BOOST}
    return AgentConfig(base="ipdsmc_boost", gate_mode="boost", base_gains=gains, **kw)


def test_agent_config_refuses_a_boost_gate_without_the_boosted_base():
    pytest.importorskip("stable_baselines3")
    from train.residual import AgentConfig

    with pytest.raises(ValueError, match="boost"):
        AgentConfig(gate_mode="boost")
    with pytest.raises(ValueError, match="boost"):
        AgentConfig(base="ipdsmc_boost", base_gains={**PAPER_GAINS["ipdsmc"], **BOOST})


@pytest.mark.parametrize("floor", [0.0, 1.0])
def test_untrained_residual_commands_the_fixed_row_bit_for_bit(floor):
    """A zero-initialised PPO on the boosted base, behind the benchmark adapter, gives the torques of the
    boosted controller alone, bit for bit, with episode resets inside the batch (with or without the
    floor at the fixed boost)."""
    pytest.importorskip("stable_baselines3")
    from train.algos import make_model
    from train.policy import AgentPolicy
    from train.vec_env import AgentVecEnv

    cfg = _boost_config(boost_floor=floor)
    venv = AgentVecEnv(2, cfg, dict(TRAIN_OPTIONS, duration=1.0), seed=0)
    model = make_model("ppo", venv, seed=0, residual=True, net_arch=(16, 16), init_std=0.4,
                       overrides={"n_steps": 32, "batch_size": 32})
    seeds = [SEED_BASE["train_eval"] + i for i in range(3)]
    kw = dict(seeds=seeds, options=TRAIN_OPTIONS, duration=0.6, record=("state", "tau"))
    a = rollout(AgentPolicy(model, cfg, label="untrained"), **kw)
    b = rollout(make_policy("ipdsmc_boost", **cfg.base_gains), **kw)
    for key in ("state", "tau"):
        np.testing.assert_array_equal(a[key], b[key])


def test_boost_residual_scales_the_fixed_boost_by_one_plus_a():
    pytest.importorskip("stable_baselines3")
    from train.residual import AgentCore

    cfg = _boost_config()
    core = AgentCore(cfg)
    env = gym.make_vec("MecanumTrack-v0", num_envs=3, vectorization_mode="vector_entry_point", preset="randomized")
    obs, _ = env.reset(seed=1)
    core.reset(3)
    a = np.array([[0.5, -1.0, 0.2], [-0.3, 0.0, 1.0], [1.0, 1.0, -1.0]])
    for _ in range(45):
        tau_base = core.base(obs)
        core.decide()
        comp = core.controller.components
        fixed = (core.controller.magnitude * comp["gate"]) @ BODY_WHEEL_MAP.T
        np.testing.assert_allclose(core.residual_torque(a), (a * core.controller.magnitude * comp["gate"]) @ BODY_WHEEL_MAP.T)
        np.testing.assert_allclose(comp["tau"] - comp["tau_base"], fixed, atol=1e-12)
        obs, *_ = env.step(core.command(tau_base, a))
    env.close()


@pytest.mark.parametrize("boost_range", [1.0, 3.0])
def test_boost_floor_bounds_the_total_factor(boost_range):
    """The total factor on the fixed boost is max(floor, 1 + range·a): at floor 1 an action a <= 0 is the
    fixed row exactly and a > 0 adds what it adds without the floor; at floor 0.5 the factor never drops
    below one half."""
    pytest.importorskip("stable_baselines3")
    from train.residual import AgentCore

    env = gym.make_vec("MecanumTrack-v0", num_envs=3, vectorization_mode="vector_entry_point", preset="randomized")
    obs, _ = env.reset(seed=2)
    cores = {f: AgentCore(_boost_config(boost_range=boost_range, boost_floor=f)) for f in (0.0, 0.5, 1.0)}
    a = np.array([[0.5, -1.0, 0.2], [-0.3, 0.0, 1.0], [1.0, -0.05, -1.0]])
    for core in cores.values():
        core.reset(3)
    for _ in range(30):
        taus = {f: core.base(obs) for f, core in cores.items()}
        comp = cores[1.0].controller.components
        unit = cores[1.0].controller.magnitude * comp["gate"]
        for f, core in cores.items():
            expected = (np.maximum(1.0 + boost_range * a, f) - 1.0) * unit
            np.testing.assert_allclose(core.residual_torque(a), expected @ BODY_WHEEL_MAP.T, atol=1e-12)
        np.testing.assert_array_equal(cores[1.0].residual_torque(np.minimum(a, 0.0)), np.zeros((3, 4)))
        obs, *_ = env.step(cores[1.0].command(taus[1.0], a))
    env.close()


def test_boost_floor_outside_zero_to_one_is_refused_by_name():
    pytest.importorskip("stable_baselines3")
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="boost_floor"):
            _boost_config(boost_floor=bad)


def test_a_sidecar_without_boost_floor_reads_as_floor_zero():
    """Models saved before the floor existed keep their behaviour: the missing field is floor 0."""
    pytest.importorskip("stable_baselines3")
    from train.residual import AgentConfig

    d = _boost_config(boost_range=3.0).to_dict()
    d.pop("boost_floor")
    assert AgentConfig.from_dict(d).boost_floor == 0.0


def test_shipped_tuned_constant_sits_on_the_shipped_tuned_base():
    """The shipped boost was tuned on the shipped tuned iPDSMC (the study's fixed base)."""
    tuned = load_tuned_gains()
    if "ipdsmc_boost" not in tuned:
        pytest.skip("no tuned boost in the shipped file")
    base = {k: v for k, v in tuned["ipdsmc_boost"].items() if k in PAPER_GAINS["ipdsmc"]}
    assert base == tuned["ipdsmc"]


# -- the figures of the one-objective comparison ----------------------------------------------------

def test_plane_front_is_rerun_on_the_rows_episodes(tmp_path):
    pytest.importorskip("matplotlib")
    from baselines.benchmark import default_policies, evaluate_policy_on
    from baselines.benchmark.plane import front_rows, plot_plane, suite_means
    from baselines.suites import suite_specs

    pareto = {"trials": [{"trial": i, "param_lam": lam, "param_omega0": 60.0} for i, lam in enumerate((2.0, 3.0, 5.0))]}
    front = front_rows(pareto, suites=["noisy"], n_seeds=2, duration=0.3, points=2)
    assert sorted({r["policy"] for r in front}) == ["front trial 0", "front trial 2"]  # the two ends
    entry = [e for e in default_policies(tuned_file=None) if e.label == "iPDSMC (paper)"][0]
    rows = evaluate_policy_on(entry, suite_specs(["noisy"]), n_seeds=2, duration=0.3, keep_traces=False)[0]
    assert [(r["scenario"], r["seed"]) for r in rows] == [(r["scenario"], r["seed"]) for r in front[:2]]
    # the paper's gains at lam = 3: the same episodes give the same point
    same = front_rows({"trials": [{"trial": 9, "param_lam": 3.0}]}, suites=["noisy"], n_seeds=2, duration=0.3)
    assert suite_means(same, "noisy")["front trial 9"] == suite_means(rows, "noisy")["iPDSMC (paper)"]
    assert plot_plane(rows, front, tmp_path / "p.png", suites=["noisy"]).stat().st_size > 1000


def test_inspect_records_every_decision(tmp_path):
    pytest.importorskip("stable_baselines3")
    pytest.importorskip("matplotlib")
    from train.inspect import decisions, plot_decisions

    from train.policy import read_model_config

    for model in sorted((__import__("pathlib").Path(__file__).resolve().parent.parent / "train" / "models").glob("*.zip")):
        meta = read_model_config(model)
        if meta["agent"].get("mode", "residual") != "residual":
            continue
        hz = float(meta["agent"]["agent_hz"])
        d = decisions(model, n_episodes=2, duration=0.2)
        n = round(0.2 * hz)  # decisions per episode of 0.2 s
        assert d["action"].shape == (2 * n, 3) and np.all(np.abs(d["action"]) <= 1), model.name
        assert np.all(d["mass"] > 0) and np.all(d["s"] >= 0) and d["t"].max() == pytest.approx((n - 1) / hz)
        if meta["agent"].get("gate_mode") == "boost":
            # the factor shown is what the action does: max(floor, 1 + range·a), 1 at a = 0
            agent = meta["agent"]
            expected = np.maximum(agent.get("boost_floor", 0.0), 1.0 + agent["boost_range"] * d["action"])
            np.testing.assert_allclose(d["factor"], expected, atol=1e-12)
        else:
            assert "factor" not in d
    path, table = plot_decisions(d, tmp_path / "a.png", title="t")
    assert path.stat().st_size > 1000 and table.startswith("| quantity |")
    assert ("mean factor lateral" in table) == ("factor" in d)
