"""MecanumTrackAgent-v0, the steppers and the one SB3 VecEnv over them.

The agent-rate id is the plant held for ``frame_skip`` steps (checked against MecanumTrack-v0 stepped
by hand), its batched VecEnv is ``make_vec_env`` of the id bit for bit, ``unit_actions`` is
``RescaleAction(-1, 1)`` bit for bit, and the VecEnv follows SB3's conventions for both steppers.
"""

from __future__ import annotations

import importlib.util

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check
from gymnasium.wrappers import RescaleAction

from mecanum_env import AGENT_ENV_ID, ENV_ID, make_config
from mecanum_env.agent_env import DIVERGENCE_COST, REWARD_SCALE, agent_stepper
from mecanum_env.features import feature_names

needs_sb3 = pytest.mark.skipif(importlib.util.find_spec("stable_baselines3") is None,
                               reason="needs the rl extra (stable-baselines3)")


def test_agent_id_spaces_and_defaults():
    env = gym.make(AGENT_ENV_ID)
    u = env.unwrapped
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
    assert env.observation_space.shape == (len(feature_names(4)),) == (18,)
    assert u.frame_skip == 20 and u.dt == 1e-3 and u.max_torque == 5.0
    assert env.spec.max_episode_steps == u.max_episode_steps == 1000  # 20 s at 50 Hz
    assert env.metadata["render_fps"] == pytest.approx(50.0)
    gym_check(env.unwrapped, skip_render_check=True)
    with pytest.raises(ValueError, match="frame_skip"):
        gym.make(AGENT_ENV_ID, frame_skip=0)
    with pytest.raises(ValueError, match="action"):
        env.reset(seed=0)
        env.step(np.array([np.nan, 0, 0, 0]))


def test_agent_id_episodes_are_the_training_distribution():
    from baselines.suites import TRAIN_OPTIONS

    cfg = gym.make(AGENT_ENV_ID).unwrapped.config
    assert cfg == make_config(TRAIN_OPTIONS["preset"], reference=TRAIN_OPTIONS["reference"], duration=20.0)


def test_agent_step_is_the_plant_held_for_frame_skip_steps():
    """One agent step = frame_skip plant steps of MecanumTrack-v0 under RescaleAction's torque."""
    kw = dict(preset="realistic", reference=("circle", "random"), duration=0.3)
    agent = gym.make(AGENT_ENV_ID, frame_skip=7, max_torque=5.0, **kw)
    plant = RescaleAction(gym.make(ENV_ID, max_torque=5.0, **kw), -1.0, 1.0)
    agent.reset(seed=3)
    plant.reset(seed=3)
    rng = np.random.default_rng(1)
    done, steps = False, 0
    while not done:
        a = rng.uniform(-1, 1, 4).astype(np.float32)
        _, r, term, trunc, info = agent.step(a)
        rs = []
        for _ in range(info["substeps"]):
            _, rp, tp, trp, pinfo = plant.step(a)
            rs.append(rp)
        np.testing.assert_array_equal(agent.unwrapped.state, plant.unwrapped.state)
        np.testing.assert_array_equal(info["tau_applied"], pinfo["tau_applied"])
        assert r == pytest.approx(-REWARD_SCALE * np.sqrt(-np.mean(rs)), rel=1e-12)
        done = term or trunc
        assert (term, trunc) == (tp, trp)
        steps += 1
    assert steps == agent.spec.max_episode_steps == 43  # ceil(300 / 7): the last step holds 6 plant steps
    assert info["substeps"] == 6


def test_divergence_costs_the_steps_left():
    env = gym.make(AGENT_ENV_ID, preset="ideal", reference="circle", duration=4.0, max_position_error=0.05)
    env.reset(seed=0)
    n, term = 0, False
    while not term:
        _, r, term, trunc, info = env.step(np.zeros(4, np.float32))
        n += 1
        assert not trunc
    left = env.unwrapped.max_episode_steps - n
    assert left > 0
    assert r == pytest.approx(-REWARD_SCALE * np.sqrt(-info["r_env"]) + DIVERGENCE_COST * left)


@needs_sb3
def test_agent_vec_env_is_make_vec_env_of_the_id():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    from mecanum_env.sb3 import agent_vec_env

    kw = {"preset": "realistic", "duration": 0.5}
    ours = agent_vec_env(3, **kw)
    ref = make_vec_env(AGENT_ENV_ID, n_envs=3, env_kwargs=kw, vec_env_cls=DummyVecEnv)
    assert ours.seed(5) == ref.seed(5)
    assert np.array_equal(ours.reset(), ref.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(60):
        a = rng.uniform(-1.2, 1.2, (3, 4)).astype(np.float32)
        o, r, d, info = ours.step(a)
        o2, r2, d2, info2 = ref.step(a)
        assert np.array_equal(o, o2) and np.array_equal(r, r2) and np.array_equal(d, d2)
        for i in range(3):
            assert info[i]["TimeLimit.truncated"] == info2[i]["TimeLimit.truncated"]
            if d[i]:
                ends += 1
                assert np.array_equal(info[i]["terminal_observation"], info2[i]["terminal_observation"])
    assert ends == 6


@needs_sb3
def test_unit_actions_are_rescale_action_bit_for_bit():
    """README's claim: MecanumTrackSB3VecEnv(unit_actions=True) is DummyVecEnv of RescaleAction(env, -1, 1)."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from mecanum_env.sb3 import MecanumTrackSB3VecEnv

    kw = {"preset": "realistic", "duration": 0.1}
    ours = MecanumTrackSB3VecEnv(2, unit_actions=True, **kw)
    ref = DummyVecEnv([lambda: RescaleAction(gym.make(ENV_ID, **kw), -1.0, 1.0) for _ in range(2)])
    ours.seed(2)
    ref.seed(2)
    assert np.array_equal(ours.reset(), ref.reset())
    rng = np.random.default_rng(0)
    for _ in range(250):  # past two episode ends, actions also beyond ±1
        a = rng.uniform(-1.3, 1.3, (2, 4)).astype(np.float32)
        o, r, d, _ = ours.step(a)
        o2, r2, d2, _ = ref.step(a)
        assert np.array_equal(o, o2) and np.array_equal(r, r2) and np.array_equal(d, d2)


class _Counting:
    """A method on the rows' shared object that counts its calls (a real method, nothing patched)."""

    calls = 0

    def touch(self) -> list[int]:
        self.calls += 1
        return list(range(self.num_envs))


def _vec_envs():
    from mecanum_env.sb3 import StepperVecEnv
    from train.config import AgentConfig
    from train.vec_env import AgentVecEnv

    class CountingAgentVecEnv(_Counting, AgentVecEnv):
        pass

    class CountingStepperVecEnv(_Counting, StepperVecEnv):
        pass

    agent = CountingAgentVecEnv(3, AgentConfig(), {"duration": 0.1}, seed=1)
    plain = CountingStepperVecEnv(agent_stepper(3, duration=0.1))
    plain.stepper.target = plain  # the shared object is the VecEnv itself, as in AgentVecEnv
    return agent, plain


@needs_sb3
def test_vec_env_follows_sb3_conventions():
    """The three drifts of the two former VecEnvs: TimeLimit.truncated on every step, env_method once with
    one entry per index, set_attr honouring indices."""
    for venv in _vec_envs():
        venv.reset()
        ends = 0
        for _ in range(12):  # 0.1 s episodes at 50 Hz: two ends per row
            _, _, dones, infos = venv.step(np.zeros((3, venv.action_space.shape[0]), np.float32))
            for d, info in zip(dones, infos):
                assert "TimeLimit.truncated" in info  # as DummyVecEnv: every step, False unless a time limit
                assert info["TimeLimit.truncated"] == bool(d)
                ends += bool(d)
        assert ends == 6
        assert venv.env_method("touch", indices=[0, 2]) == [0, 2]
        assert venv.calls == 1  # once for the shared rows, not once per index
        assert venv.env_method("touch") == [0, 1, 2] and venv.calls == 2
        with pytest.raises(ValueError, match="indices must cover"):
            venv.set_attr("flag", 1, indices=[1])
        assert not hasattr(venv, "flag")
        venv.set_attr("flag", 2, indices=[0, 1, 2])
        assert venv.get_attr("flag", indices=[2]) == [2]
