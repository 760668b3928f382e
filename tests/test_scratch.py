"""PPO from scratch on MecanumTrackAgent-v0: the 1 kHz adapter is the id, the curve's rows share episodes,
the hyperparameters are read as plain values, and the single-file PPO trains on the id."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines import make_policy  # noqa: E402
from baselines.rollout import rollout  # noqa: E402
from mecanum_env import AGENT_ENV_ID, ENV_ID  # noqa: E402
from mecanum_env.agent_env import DEFAULT_AGENT_REFERENCES  # noqa: E402
from train.agent_rate import AgentRatePolicy  # noqa: E402
from train.scratch import evaluate, load_hyperparams  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
EPISODE = {"preset": "realistic", "reference": DEFAULT_AGENT_REFERENCES, "duration": 0.4}


def _ppo_policy():
    from stable_baselines3 import PPO

    from mecanum_env.sb3 import agent_vec_env

    return PPO("MlpPolicy", agent_vec_env(1, **EPISODE), seed=0, device="cpu").policy  # untrained, not zero


def test_adapter_at_1khz_is_the_agent_rate_env_bit_for_bit():
    policy = _ppo_policy()
    env = gym.make(AGENT_ENV_ID, **EPISODE)
    o, _ = env.reset(seed=11)
    states, done = [], False
    while not done:
        a, _ = policy.predict(o, deterministic=True)
        o, _, term, trunc, _ = env.step(a)
        states.append(env.unwrapped.state)
        done = term or trunc
    data = rollout(AgentRatePolicy(policy, label="ppo"), seeds=[11], env_kwargs={"max_torque": 5.0},
                   options=EPISODE, record=("state",), dtype=np.float64)
    held = data["state"][19::20, 0]  # the plant state at the end of every agent step
    np.testing.assert_array_equal(held, np.array(states))


def test_controllers_run_on_the_ids_episodes():
    """evaluate's controller rows are the controller on MecanumTrack-v0's same episodes, same bound."""
    seeds = [400_000, 400_001]
    m = evaluate(None, seeds=seeds, controller="ipdsmc", **EPISODE)
    data = rollout(make_policy("ipdsmc", max_torque=5.0), seeds=seeds, env_kwargs={"max_torque": 5.0},
                   options=EPISODE, record=("error",), dtype=np.float64)
    e = data["error"]
    np.testing.assert_allclose(m["rmse_pos"], np.sqrt(np.mean(e[..., 0] ** 2 + e[..., 1] ** 2, axis=0)), rtol=1e-12)
    zero = evaluate(None, seeds=seeds, controller="zero", **EPISODE)
    assert np.all(zero["rmse_pos"] > m["rmse_pos"]) and np.all(zero["return"] < m["return"])


def test_hyperparams_are_plain_values(tmp_path):
    hp = load_hyperparams()
    assert hp["n_envs"] >= 1 and hp["normalize"] == {"norm_obs": False, "norm_reward": True}
    assert hp["ppo"]["policy_kwargs"]["net_arch"] == {"pi": [64, 64], "vf": [64, 64]}
    bad = tmp_path / "ppo.yml"
    bad.write_text(f"{AGENT_ENV_ID}:\n  n_envs: 2\n  n_timesteps: 10\n  policy: MlpPolicy\n"
                   "  policy_kwargs: \"dict(net_arch=[8])\"\n")
    with pytest.raises(ValueError, match="no code is evaluated"):
        load_hyperparams(bad)
    bad.write_text(f"{AGENT_ENV_ID}:\n  n_envs: 2\n  n_timesteps: 10\n  policy: MlpPolicy\n  normalize: true\n")
    with pytest.raises(ValueError, match="norm_obs"):
        load_hyperparams(bad)
    with pytest.raises(ValueError, match="no entry"):
        load_hyperparams(bad, env_id=ENV_ID)


@pytest.mark.slow
def test_cleanrl_style_ppo_trains_on_the_id():
    out = subprocess.run([sys.executable, "examples/ppo_continuous_action.py", "--num-envs", "2", "--num-steps", "64",
                          "--total-timesteps", "256", "--update-epochs", "1"], cwd=ROOT, check=True,
                         capture_output=True, text=True, timeout=300,
                         env={"PYTHONPATH": str(ROOT), "NUMBA_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"})
    assert out.stdout.count("step ") == 2


@pytest.mark.slow
def test_rl_zoo3_trains_enjoys_and_records_the_id_with_no_env_kwargs(tmp_path):
    pytest.importorskip("rl_zoo3")
    pytest.importorskip("moviepy")
    common = ["--algo", "ppo", "--env", AGENT_ENV_ID]
    subprocess.run([sys.executable, "-m", "rl_zoo3.train", *common, "--gym-packages", "mecanum_env", "-conf",
                    "hyperparams/ppo.yml", "--hyperparams", "n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:1",
                    "-n", "256", "--eval-freq", "-1", "--seed", "0", "--log-folder", str(tmp_path)],
                   cwd=ROOT, check=True, capture_output=True, text=True, timeout=600)
    subprocess.run([sys.executable, "-m", "rl_zoo3.enjoy", *common, "--gym-packages", "mecanum_env", "-f",
                    str(tmp_path), "-n", "60", "--no-render"], cwd=ROOT, check=True, capture_output=True, timeout=600)
    subprocess.run([sys.executable, "examples/zoo.py", "record_video", *common, "-f", str(tmp_path), "-n", "20",
                    "-o", str(tmp_path / "videos")], cwd=ROOT, check=True, capture_output=True, timeout=600)
    assert list((tmp_path / "videos").glob("*.mp4"))
