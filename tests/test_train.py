"""The residual-RL wrapper, the batched training env, the benchmark adapter and mecanum-train."""

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import mecanum_env  # noqa: F401
from baselines import make_policy
from baselines.allocation import Geometry, allocate, unallocate
from baselines.rollout import rollout
from baselines.suites import SEED_BASE, TRAIN_OPTIONS
from train.policy import AgentPolicy, load_policy
from train.residual import WHEEL_MAP, AgentConfig, AgentCore, PlainRLEnv, ResidualEnv, observation_names
from train.vec_env import AgentVecEnv

OPTS = dict(TRAIN_OPTIONS, duration=1.0)
MODELS = Path(__file__).resolve().parent.parent / "train" / "models"


class ConstModel:
    """A stand-in for an SB3 model: a constant action for every agent observation."""

    def __init__(self, action):
        self.action = np.asarray(action, dtype=np.float32)
        self.calls = 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        return np.tile(self.action, (obs.shape[0], 1)), None


def _tiny_settings(tmp_path, **kw):
    from train.cli import TrainSettings

    base = dict(steps=320, n_envs=2, duration=1.0, eval_freq=0, eval_episodes=1, eval_duration=0.2,
                checkpoint_freq=0, out=tmp_path, log_dir=None, tensorboard=False, progress_bar=False,
                net_arch=(16, 16), hyperparams={"learning_starts": 100, "batch_size": 32, "buffer_size": 2000},
                actor_delay=10, name="tiny", base_gains="paper")
    base.update(kw)
    return TrainSettings(**base)


# -- the wrapper ------------------------------------------------------------------------------------

@pytest.mark.filterwarnings("ignore:.*is different from the unwrapped version")
@pytest.mark.parametrize("factory", [ResidualEnv, PlainRLEnv])
def test_check_env(factory):
    from gymnasium.utils.env_checker import check_env as gym_check
    from stable_baselines3.common.env_checker import check_env as sb3_check

    env = factory(**OPTS)
    sb3_check(env, warn=True)
    gym_check(env, skip_render_check=True)
    assert env.observation_space.shape == (len(observation_names(env.agent_config.mode)),)
    assert env.action_space.shape == ((3,) if factory is ResidualEnv else (4,))


def test_zero_residual_is_ipdsmc_bit_for_bit():
    env = ResidualEnv(**OPTS)
    ref = gym.make("MecanumTrack-v0", **OPTS)
    pol = make_policy("ipdsmc")
    env.reset(seed=123)
    o_ref, _ = ref.reset(seed=123)
    done = False
    n = 0
    while not done:
        _, _, term, trunc, info = env.step(np.zeros(3, dtype=np.float32))
        for _ in range(info["substeps"]):
            a, _ = pol.predict(o_ref)
            o_ref, _, _, _, i2 = ref.step(a)
        np.testing.assert_array_equal(env.unwrapped._b.obs[0], o_ref)
        np.testing.assert_array_equal(info["state"], i2["state"])
        np.testing.assert_array_equal(info["tau_applied"], i2["tau_applied"])
        np.testing.assert_array_equal(info["tau_base"].astype(np.float32), info["tau_command"])
        done = term or trunc
        n += 1
    assert n == 50 and trunc and not term  # 1 s at 50 Hz


def test_info_reports_base_residual_and_applied():
    env = ResidualEnv(**OPTS)
    env.reset(seed=1)
    a = np.array([1.0, -0.5, 0.25], dtype=np.float32)
    _, r, _, _, info = env.step(a)
    for key in ("tau_base", "residual", "tau_residual", "tau_command", "tau_applied", "r_env", "substeps", "state"):
        assert key in info
    cfg = env.agent_config
    np.testing.assert_allclose(info["residual"], a)
    np.testing.assert_allclose(info["tau_residual"], WHEEL_MAP @ (a * [cfg.budget_xy, cfg.budget_xy, cfg.budget_yaw]))
    np.testing.assert_allclose(info["tau_command"], np.clip(info["tau_base"] + info["tau_residual"], -20, 20),
                               rtol=1e-6, atol=1e-6)
    limit = env.unwrapped.true_params.max_torque
    np.testing.assert_allclose(info["tau_applied"], np.clip(info["tau_command"], -limit, limit), atol=1e-6)
    assert info["substeps"] == 20 and np.isfinite(r)


def test_residual_acts_on_the_body_frame_axes():
    g = Geometry()
    rng = np.random.default_rng(0)
    for _ in range(5):
        b = rng.normal(size=3)
        phi = rng.uniform(-np.pi, np.pi)
        c, s = np.cos(phi), np.sin(phi)
        u = np.array([c * b[0] - s * b[1], s * b[0] + c * b[1], b[2] / g.lever])  # R(φ) b, b_φ/(a+b)
        np.testing.assert_allclose(WHEEL_MAP @ b, allocate(u, phi, g), atol=1e-12)


def test_observer_sees_the_total_applied_control():
    """The next observation's tau_prev (what iPDSMC's LESO is fed) is base + residual after saturation."""
    from baselines.observer import LESO

    env = ResidualEnv(config=AgentConfig(agent_hz=1000.0), **OPTS)  # one plant step per agent step
    env.reset(seed=2)
    ctrl = env.core.controller
    leso = LESO(omega0=ctrl.omega0, alpha=ctrl.alpha, dt=ctrl.dt)  # an observer fed the applied torque
    o = env.unwrapped._b.obs.copy()
    leso.update(o[:, 3:6].astype(np.float64), np.zeros((1, 3)))
    phi_prev = o[:, 2].astype(np.float64)
    a = np.array([1.0, 1.0, 1.0], dtype=np.float32)
    for _ in range(5):
        _, _, _, _, info = env.step(a)
        cmd = info["tau_command"].astype(np.float32)
        o = env.unwrapped._b.obs.copy()
        np.testing.assert_array_equal(o[0, 15:19], np.clip(cmd, -5.0, 5.0))  # applied = total, clipped
        f = leso.update(o[:, 3:6].astype(np.float64),
                        unallocate(o[:, 15:19].astype(np.float64), phi_prev, ctrl.geometry)).copy()
        np.testing.assert_allclose(ctrl.components["F_hat"], f, rtol=1e-12, atol=1e-12)
        phi_prev = o[:, 2].astype(np.float64)
    assert not np.allclose(cmd, info["tau_base"].astype(np.float32), atol=1e-3)  # the residual is really there


def test_agent_observation_is_order_one_on_an_ipdsmc_episode():
    env = ResidualEnv(**dict(TRAIN_OPTIONS, duration=4.0))
    o, _ = env.reset(seed=3)
    obs = [o]
    done = False
    while not done:
        o, _, term, trunc, _ = env.step(np.zeros(3))
        obs.append(o)
        done = term or trunc
    obs = np.array(obs)
    assert np.all(np.abs(obs) <= 10)
    assert np.max(np.abs(obs[:, :-3]).mean(axis=0)) < 3.0  # no feature far above O(1)


def test_base_gains_sources(tmp_path):
    from baselines import PAPER_GAINS
    from train.residual import base_gains

    assert base_gains("paper") == (PAPER_GAINS["ipdsmc"], "paper")
    f = tmp_path / "tuned.json"
    f.write_text(json.dumps({"controllers": {"ipdsmc": {"gains": {**PAPER_GAINS["ipdsmc"], "lam": 5.0}}}}))
    gains, source = base_gains(str(f))
    assert gains["lam"] == 5.0 and source.startswith("tuned")
    with pytest.raises(ValueError, match="missing.json"):
        base_gains(str(tmp_path / "missing.json"))


def test_config_validates():
    with pytest.raises(ValueError, match="integer"):
        AgentConfig(agent_hz=30.0)
    with pytest.raises(ValueError, match="mode"):
        AgentConfig(mode="both")
    cfg = AgentConfig(agent_hz=100.0, budget_xy=0.3)
    assert cfg.period == 10 and AgentConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ValueError, match="agent periods"):
        AgentVecEnv(2, AgentConfig(), dict(OPTS, duration=1.01))


# -- batched training env ---------------------------------------------------------------------------

def test_vec_env_rows_are_single_wrappers():
    cfg = AgentConfig()
    opts = dict(TRAIN_OPTIONS, duration=0.2)  # 10 agent steps: episodes end and restart within the test
    venv = AgentVecEnv(3, cfg, opts, seed=4)
    vo = venv.reset()
    singles = [ResidualEnv(config=cfg, **opts) for _ in range(3)]
    so = [s.reset(seed=SEED_BASE["train"] + 4000 + i)[0] for i, s in enumerate(singles)]
    np.testing.assert_array_equal(vo, np.array(so))
    rng = np.random.default_rng(0)
    ended = 0
    for _ in range(25):
        a = rng.uniform(-1, 1, (3, 3)).astype(np.float32)
        vo, vr, vd, vi = venv.step(a)
        for i, s in enumerate(singles):
            o, r, term, trunc, _ = s.step(a[i])
            assert vd[i] == (term or trunc)
            assert vr[i] == pytest.approx(r, rel=1e-6)
            if term or trunc:
                ended += 1
                np.testing.assert_array_equal(vi[i]["terminal_observation"], o)
                assert vi[i]["TimeLimit.truncated"] == (trunc and not term)
                o, _ = s.reset()
            np.testing.assert_array_equal(vo[i], o)
    assert ended >= 6


# -- the benchmark adapter --------------------------------------------------------------------------

def test_adapter_with_zero_residual_is_ipdsmc_on_the_vector_env():
    seeds = [SEED_BASE["train_eval"] + i for i in range(3)]
    kw = dict(seeds=seeds, options=TRAIN_OPTIONS, duration=0.5, record=("state", "tau"), record_components=("F_hat",))
    pol = AgentPolicy(ConstModel(np.zeros(3)), AgentConfig(), label="zero")
    a = rollout(pol, **kw)
    b = rollout(make_policy("ipdsmc"), **kw)
    for key in ("state", "tau"):
        np.testing.assert_array_equal(a[key], b[key])
    np.testing.assert_array_equal(a["F_hat"], b["F_hat"])
    assert pol.model.calls == 25  # 0.5 s at 50 Hz


def test_adapter_and_wrapper_take_the_same_actions(tmp_path):
    from train.cli import train

    _, _, path = train(_tiny_settings(tmp_path))
    policy = load_policy(path)
    model = policy.model  # the loaded float64 actor drives the wrapper too: the same actions, bit for bit
    cfg = policy.config
    seed = SEED_BASE["train_eval"] + 7
    env = ResidualEnv(config=cfg, **OPTS)
    o, _ = env.reset(seed=seed)
    wrapper_tau = []
    done = False
    while not done:
        act, _ = model.predict(o, deterministic=True)
        o, _, term, trunc, info = env.step(act)
        wrapper_tau.append(info["tau_command"])
        done = term or trunc
    data = rollout(policy, seeds=[seed], options=OPTS, duration=1.0, record=("tau",))
    adapter_tau = data["tau"][cfg.period - 1 :: cfg.period, 0]  # the last control step of each agent step
    np.testing.assert_array_equal(np.array(wrapper_tau, dtype=np.float32), adapter_tau)
    assert policy.residual_rms > 0


# -- training ---------------------------------------------------------------------------------------

def test_short_training_saves_loads_predicts(tmp_path):
    from train.cli import train

    _, _, path = train(_tiny_settings(tmp_path, eval_freq=200))
    assert path.is_file() and (tmp_path / "tiny.json").is_file()
    saved = json.loads((tmp_path / "tiny.json").read_text())
    assert saved["format"] == "mecanum-train/1" and saved["training"]["steps"] >= 320
    assert saved["cost"]["steps_per_s"] > 0 and 0 < saved["cost"]["env_share"] < 1
    assert len(saved["eval"]["history"]) >= 2 and "rmse_pos_mm" in saved["eval"]["history"][0]
    assert saved["network"] == {"activation": "relu", "net_arch": [16, 16], "zero_features": None}
    pol = load_policy(path)
    assert pol.label == "iPDSMC + residual SAC"
    obs, _ = gym.make_vec("MecanumTrack-v0", num_envs=4, vectorization_mode="vector_entry_point",
                          **OPTS).reset(seed=0)
    tau, _ = pol.predict(obs, episode_start=np.ones(4, dtype=bool))
    assert tau.shape == (4, 4) and tau.dtype == np.float32 and np.all(np.isfinite(tau))


def test_zero_init_starts_at_zero_residual():
    from train.algos import make_model

    venv = AgentVecEnv(2, AgentConfig(), OPTS, seed=0)
    for algo in ("sac", "td3", "ppo"):
        model = make_model(algo, venv, seed=0, residual=True, net_arch=(16, 16),
                           overrides={"buffer_size": 1000} if algo != "ppo" else {"n_steps": 64, "batch_size": 64})
        act, _ = model.predict(venv.reset(), deterministic=True)
        np.testing.assert_array_equal(act, 0.0)


def test_training_without_a_log_folder_writes_no_folder(tmp_path, monkeypatch):
    """Without TensorBoard, learn() makes no folder: SB3's default logger would make an empty
    SB3-<time> folder in the system temp folder at every call."""
    import tempfile

    from train.algos import make_model

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    venv = AgentVecEnv(2, AgentConfig(), OPTS, seed=0)
    model = make_model("ppo", venv, seed=0, residual=True, net_arch=(16, 16), overrides={"n_steps": 32, "batch_size": 32})
    model.learn(total_timesteps=64)
    assert list(tmp_path.iterdir()) == []


def test_seeded_runs_repeat(tmp_path):
    from train.cli import train

    m1, _, _ = train(_tiny_settings(tmp_path / "a"))
    m2, _, _ = train(_tiny_settings(tmp_path / "b"))
    m3, _, _ = train(_tiny_settings(tmp_path / "c", seed=1))
    p1, p2, p3 = (m.policy.state_dict() for m in (m1, m2, m3))
    for k in p1:
        np.testing.assert_array_equal(p1[k].numpy(), p2[k].numpy(), err_msg=k)
    assert any(not np.array_equal(p1[k].numpy(), p3[k].numpy()) for k in p1)


def test_direct_mode_and_cli(tmp_path):
    from train.cli import main

    rc = main(["--mode", "direct", "--steps", "200", "--n-envs", "2", "--duration", "1", "--learning-starts", "100",
               "--batch-size", "32", "--net-arch", "16", "16", "--eval-episodes", "1", "--eval-duration", "0.2",
               "--eval-freq", "0", "--checkpoint-freq", "0", "--out", str(tmp_path), "--log-dir", str(tmp_path / "runs"),
               "--no-progress", "--no-tensorboard"])
    assert rc == 0
    pol = load_policy(tmp_path / "sac_scratch.zip")
    assert pol.label == "SAC (from scratch)" and pol.config.mode == "direct"
    with pytest.raises(SystemExit):
        main(["--seed", "200"])


# -- the shipped models -----------------------------------------------------------------------------

def test_shipped_models_load_and_run_in_the_benchmark():
    from baselines.benchmark import evaluate_policy_on
    from baselines.suites import SUITES
    from train.policy import shipped_models, shipped_policies

    paths = shipped_models()
    assert paths, "train/models/ must ship a trained model"
    entries = shipped_policies()
    assert [e.info["model"] for e in entries] == [str(p) for p in paths]
    labels = set()
    for entry in entries:
        pol = entry.make(1e-3, {})
        assert pol.label == entry.label
        labels.add(pol.label)
        # every shipped model names the documented command that made it (docs/rl.md)
        assert pol.meta["training"]["command"].startswith(("mecanum-train", "python -m train.es"))
        rows, _ = evaluate_policy_on(entry, SUITES["randomized"], n_seeds=2, duration=0.3, keep_traces=False)
        assert len(rows) == 2 and all(np.isfinite(r["rmse_pos"]) for r in rows)
    assert {"iPDSMC + residual SAC", "iPDSMC + residual PPO", "iPDSMC (tuned) + residual PPO",
            "iPDSMC (tuned) + tuned constant + residual ES"} <= labels
    # the omega50 scenario runs the residual's base at ω0 = 50 rad/s, like the scripted iPDSMC row
    omega50 = [s for s in SUITES["paper"] if s.policy_overrides]
    residual = next(e for e in entries if e.info["gains"])
    plain = [s for s in SUITES["paper"] if s.name == "ideal-circle"]
    with_override, _ = evaluate_policy_on(residual, omega50[:1], n_seeds=1, duration=0.3, keep_traces=False)
    without, _ = evaluate_policy_on(residual, plain, n_seeds=1, duration=0.3, keep_traces=False)
    assert with_override[0]["rmse_pos"] != without[0]["rmse_pos"]


def test_core_probe_does_not_advance_the_controller():
    core = AgentCore(AgentConfig())
    venv = gym.make_vec("MecanumTrack-v0", num_envs=2, vectorization_mode="vector_entry_point", **OPTS)
    obs, _ = venv.reset(seed=0)
    core.reset(2)
    core.base(obs)
    tau1, f1 = core.probe_base(obs)
    tau2 = core.base(obs)
    np.testing.assert_array_equal(tau1, tau2)
    np.testing.assert_array_equal(f1, core.controller.components["F_hat"])
