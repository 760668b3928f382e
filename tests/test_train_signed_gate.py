"""The signed gate: the residual as a held gain on the base's sliding variable (zero error => zero residual)."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines.suites import TRAIN_OPTIONS
from train.residual import WHEEL_MAP, AgentConfig, ResidualEnv
from train.vec_env import AgentVecEnv

OPTS = dict(TRAIN_OPTIONS, duration=0.2)
SIGNED = AgentConfig(gate=0.05, gate_mode="signed", budget_xy=1.0, budget_yaw=0.8)


class _Constant:
    """A stand-in agent with a fixed nonzero action for every observation (what the adapter calls)."""

    def __init__(self, action: np.ndarray) -> None:
        self.action = np.asarray(action, dtype=np.float32)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> tuple[np.ndarray, None]:
        return np.tile(self.action, (len(obs), 1)), None


def test_signed_gate_needs_a_gate_and_residual_mode():
    with pytest.raises(ValueError, match="gate_mode must be one of"):
        AgentConfig(gate=0.05, gate_mode="bogus")
    with pytest.raises(ValueError, match="needs residual mode and a gate > 0"):
        AgentConfig(gate_mode="signed")
    with pytest.raises(ValueError, match="needs residual mode and a gate > 0"):
        AgentConfig(mode="direct", gate=0.05, gate_mode="signed")
    assert AgentConfig.from_dict({k: v for k, v in SIGNED.to_dict().items()}) == SIGNED
    assert AgentConfig.from_dict({k: v for k, v in SIGNED.to_dict().items() if k != "gate_mode"}).gate_mode == "fade"


def test_signed_gate_residual_is_the_action_times_the_held_sliding_variable():
    """Over an agent step the residual is budget·a·clip(s/gate, −1, 1) of the decision's s, held (not recomputed)."""
    env = ResidualEnv(config=SIGNED, **OPTS)
    env.reset(seed=3)
    scale = np.array([SIGNED.budget_xy, SIGNED.budget_xy, SIGNED.budget_yaw])
    a = np.array([0.7, -0.4, 0.9])
    for _ in range(4):
        s0 = env.core.s[0].copy()
        assert np.any(np.abs(s0) > 0)
        _, _, _, _, info = env.step(a.astype(np.float32))
        gate = np.clip(s0 / SIGNED.gate, -1.0, 1.0)
        np.testing.assert_array_equal(info["gate"], gate)
        np.testing.assert_allclose(info["tau_residual"], (a.astype(np.float32) * scale * gate) @ WHEEL_MAP.T,
                                   rtol=1e-12, atol=1e-15)
        assert not np.allclose(env.core.s[0], s0)  # s moved during the hold; the gate did not


def test_signed_gate_at_zero_tracking_error_commands_the_base_bit_for_bit(on_reference_observations):
    """Raw observations with q = q_ref and q̇ = q̇_ref: whatever the action, the adapter's torques are iPDSMC's."""
    from baselines import make_policy
    from train.policy import AgentPolicy

    pol = AgentPolicy(_Constant([1.0, -1.0, 0.6]), SIGNED, label="signed")
    base = make_policy("ipdsmc")
    obs, exact = on_reference_observations(OPTS)
    for _ in range(SIGNED.period + 3):  # across a decision and its hold
        np.testing.assert_array_equal(pol.predict(exact)[0], base.predict(exact)[0])
    assert pol.residual_rms > 0.5  # the agent did act; the gate zeroed it
    pol.reset()
    base.reset()
    assert not np.array_equal(pol.predict(obs)[0], base.predict(obs)[0])  # off the reference it acts


def test_vec_env_rows_are_single_wrappers_with_the_signed_gate(vec_rows_match_single_wrappers):
    # past the 0.2 s episode end: the reset rows start from a fresh held s
    vec_rows_match_single_wrappers(SIGNED, OPTS)


def test_reaching_gate_only_pushes_toward_the_sliding_surface():
    """gate_mode "reaching": a < 0 acts as 0, and each body axis' residual has the sign of the held s_i (or is 0)."""
    cfg = AgentConfig(gate=0.05, gate_mode="reaching", budget_xy=1.0, budget_yaw=0.3)
    env = ResidualEnv(config=cfg, **OPTS)
    env.reset(seed=5)
    rng = np.random.default_rng(1)
    body = np.linalg.pinv(WHEEL_MAP)  # wheel torques -> body-frame correction (J has full column rank)
    for _ in range(8):
        s0 = env.core.s[0].copy()
        a = rng.uniform(-1, 1, 3).astype(np.float32)
        _, _, _, _, info = env.step(a)
        b = body @ info["tau_residual"]
        np.testing.assert_allclose(b, np.maximum(a, 0) * [1.0, 1.0, 0.3] * np.clip(s0 / cfg.gate, -1, 1), atol=1e-12)
        assert np.all(b * s0 >= 0)
    env.reset(seed=5)
    _, _, _, _, info = env.step(-np.ones(3, dtype=np.float32))
    np.testing.assert_array_equal(info["tau_residual"], 0.0)
    np.testing.assert_array_equal(info["tau_command"], info["tau_base"].astype(np.float32))


def test_constant_ablation_model_acts_the_constant_and_is_refused_for_bad_input(tmp_path):
    from train.cli import main
    from train.constant import constant_model
    from train.policy import load_policy

    tiny = ["--algo", "ppo", "--base-gains", "paper", "--gate", "0.05", "--gate-mode", "reaching", "--steps", "64",
            "--n-envs", "2", "--n-steps", "32", "--batch-size", "32", "--n-epochs", "1", "--duration", "1",
            "--net-arch", "8", "--eval-episodes", "0", "--checkpoint-freq", "0", "--no-progress", "--no-tensorboard",
            "--name", "tiny", "--out", str(tmp_path), "--log-dir", str(tmp_path / "logs")]
    assert main(tiny) == 0
    path = constant_model(tmp_path / "tiny.zip", [1.0, 0.5, -0.25], name="const", out=tmp_path)
    pol = load_policy(path)
    assert pol.label == "iPDSMC + constant gain" and pol.config.gate_mode == "reaching"
    obs = np.random.default_rng(0).normal(size=(5, pol.config.obs_dim)).astype(np.float32)
    np.testing.assert_array_equal(pol.model.predict(obs, deterministic=True)[0], np.tile([1.0, 0.5, -0.25], (5, 1)))
    with pytest.raises(ValueError, match="action must be 3 numbers in"):
        constant_model(tmp_path / "tiny.zip", [2.0, 0.0, 0.0], name="bad", out=tmp_path)
    assert not (tmp_path / "bad.zip").exists()


def test_diagnose_splits_the_base_error_by_window():
    from train.diagnose import error_by_window
    from train.residual import base_gains

    r = error_by_window("paper", gain=0.0, n=2, duration=4.0, seed=3)
    assert [w[:2] for w in r["windows"]] == [(0, 1), (1, 3), (3, 10)]
    assert sum(w[3] for w in r["windows"]) == pytest.approx(1.0)
    # k = 0 is the base: the same rows with no gate and a zero action give the same errors
    venv = AgentVecEnv(2, AgentConfig(base_gains=base_gains("paper")[0]), dict(TRAIN_OPTIONS, duration=4.0), seed=3)
    venv.reset()
    sq = []
    for _ in range(200):
        sq.append(np.sum(venv.error[:, :2] ** 2, axis=1))
        venv.step(np.zeros((2, 3)))
    assert r["rmse_mm"] == pytest.approx(1e3 * np.sqrt(np.mean(sq)), rel=1e-12)
    with pytest.raises(ValueError, match="n must be >= 1"):
        error_by_window("paper", n=0)
