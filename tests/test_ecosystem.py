"""The ecosystem's tools on MecanumTrack-v0: TimeLimit-aware wrappers, real-time video, SB3 on the native batch."""

from __future__ import annotations

import importlib.util
import inspect
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import RecordVideo, TimeAwareObservation

import mecanum_env
from mecanum_env import AGENT_ENV_ID, ENV_ID, ScenarioConfig
from mecanum_env.agent_env import agent_episode_steps
from mecanum_env.env import DEFAULT_DT, MecanumTrackEnv, episode_steps

ROOT = Path(__file__).resolve().parents[1]


def _run_episode(env, action=None) -> tuple[int, bool, bool, np.ndarray]:
    env.reset(seed=0)
    a = np.zeros(4, np.float32) if action is None else action
    n, term, trunc = 0, False, False
    while not (term or trunc):
        obs, _, term, trunc, _ = env.step(a)
        n += 1
    return n, term, trunc, obs


# -- max_episode_steps --------------------------------------------------------------------------------
def test_registered_time_limit_is_the_default_episode():
    assert inspect.signature(MecanumTrackEnv).parameters["dt"].default == DEFAULT_DT
    steps = episode_steps(ScenarioConfig().duration, DEFAULT_DT)
    # no registered bound: the entry point sets the env's own, whatever duration and dt gym.make gets
    assert gym.spec(ENV_ID).max_episode_steps is None
    env = gym.make(ENV_ID)
    assert env.spec.max_episode_steps == env.unwrapped.max_episode_steps == steps == 30_000
    TimeAwareObservation(env)  # refused without a max_episode_steps


@pytest.mark.parametrize("env_id", [ENV_ID, AGENT_ENV_ID])
@pytest.mark.parametrize("duration", [5.0, 30.0, pytest.param(60.0, marks=pytest.mark.slow)])
def test_duration_decides_the_horizon(env_id, duration):
    """TimeLimit, spec.max_episode_steps and the env's own end agree for any duration (both ids)."""
    env = gym.make(env_id, duration=duration, max_position_error=np.inf, max_heading_error=np.inf)
    u = env.unwrapped
    steps = (episode_steps(duration, DEFAULT_DT) if env_id == ENV_ID
             else agent_episode_steps(duration, DEFAULT_DT, u.frame_skip))
    assert env.spec.max_episode_steps == u.max_episode_steps == steps
    limits = []
    w = env
    while isinstance(w, gym.Wrapper):
        if isinstance(w, gym.wrappers.TimeLimit):
            limits.append(w._max_episode_steps)
        w = w.env
    assert limits == [steps]
    env = TimeAwareObservation(env)
    assert env.max_timesteps == steps
    n, term, trunc, obs = _run_episode(env)
    assert (n, term, trunc) == (steps, False, True)
    assert u._b.k[0] == u._b.n_steps[0] == episode_steps(duration, DEFAULT_DT)  # the env's own end, not the wrapper's
    assert obs[-1] == steps


@pytest.mark.parametrize(("duration", "dt"), [(0.05, 1e-3), (0.3, 0.02)])
def test_custom_duration_and_dt_with_matching_time_limit(duration, dt):
    steps = episode_steps(duration, dt)
    env = gym.make(ENV_ID, duration=duration, dt=dt, max_episode_steps=steps)
    assert env.spec.max_episode_steps == env.unwrapped.max_episode_steps == steps
    env = TimeAwareObservation(env)
    n, term, trunc, obs = _run_episode(env)
    assert (n, term, trunc) == (steps, False, True)
    assert obs[-1] == steps  # the time feature counts up to the spec's limit exactly


def test_custom_duration_alone_still_truncates_at_its_own_length():
    env = gym.make(ENV_ID, duration=0.04)
    assert env.unwrapped.max_episode_steps == 40
    assert env.spec.max_episode_steps == 40
    assert _run_episode(env)[:3] == (40, False, True)


def test_max_episode_steps_kwarg_sets_the_episode_length():
    env = gym.make(ENV_ID, max_episode_steps=25)
    assert env.spec.max_episode_steps == 25
    assert _run_episode(env)[:3] == (25, False, True)


# -- video --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("dt", [1e-3, 0.02])
def test_render_fps_is_one_frame_per_control_period(dt):
    env = gym.make(ENV_ID, dt=dt, render_mode="rgb_array")
    assert env.metadata["render_fps"] == pytest.approx(1.0 / dt)


def test_record_video_plays_in_real_time(tmp_path):
    pytest.importorskip("moviepy")
    iio = pytest.importorskip("imageio.v2")
    env = gym.make(ENV_ID, dt=0.02, duration=0.4, render_mode="rgb_array", max_episode_steps=20)
    env = RecordVideo(env, str(tmp_path / "video"), episode_trigger=lambda e: e == 0, disable_logger=True)
    _run_episode(env)
    env.close()
    (clip,) = (tmp_path / "video").glob("*.mp4")
    reader = iio.get_reader(clip)
    meta = reader.get_meta_data()
    assert meta["fps"] == pytest.approx(50.0)
    assert reader.count_frames() / meta["fps"] == pytest.approx(0.4 + 0.02)  # the reset frame, then one per step


def test_render_cli_writes_a_real_time_gif(tmp_path):
    Image = pytest.importorskip("PIL.Image")
    from baselines.render_cli import main

    out = tmp_path / "clip.gif"
    assert main(["--policy", "ipdsmc", "--reference", "circle", "--duration", "0.4", "--fps", "25",
                 "--out", str(out)]) == 0
    im = Image.open(out)
    assert im.n_frames == 11 and im.info["duration"] == 40  # 0.4 s at 25 fps, plus the first frame


def test_render_cli_checks_before_simulating(tmp_path, capsys):
    from baselines.render_cli import main

    for argv, msg in ((["--out", str(tmp_path / "x.png")], "--out must end in"),
                      (["--fps", "30", "--out", str(tmp_path / "x.gif")], "--fps"),
                      (["--policy", "pid", "--out", str(tmp_path / "x.gif")], "--policy"),
                      (["--fps", "7", "--out", str(tmp_path / "x.mp4")], "whole number of control periods"),
                      (["--dt", "0", "--out", str(tmp_path / "x.gif")], "--dt"),  # was ZeroDivisionError
                      (["--dt", "nan", "--out", str(tmp_path / "x.gif")], "--dt"),
                      (["--dt", "-0.001", "--out", str(tmp_path / "x.gif")], "--dt")):
        with pytest.raises(SystemExit):
            main(argv)
        assert msg in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


# -- the SB3 VecEnv over the native batch -------------------------------------------------------------
needs_sb3 = pytest.mark.skipif(importlib.util.find_spec("stable_baselines3") is None,
                               reason="needs the rl extra (stable-baselines3)")


@needs_sb3
@pytest.mark.parametrize("preset", ["disturbed", "realistic"])
def test_sb3_vec_env_equals_make_vec_env(preset):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    from mecanum_env.sb3 import MecanumTrackSB3VecEnv

    kw = {"preset": preset, "duration": 0.03}
    ours = MecanumTrackSB3VecEnv(3, info_keys=("r_tracking", "state"), **kw)
    ref = make_vec_env(ENV_ID, n_envs=3, env_kwargs=kw, vec_env_cls=DummyVecEnv)
    assert ours.seed(11) == ref.seed(11)
    assert np.array_equal(ours.reset(), ref.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(75):  # two episode ends per robot
        a = rng.uniform(-5, 5, (3, 4)).astype(np.float32)
        o, r, d, info = ours.step(a)
        o2, r2, d2, info2 = ref.step(a)
        assert np.array_equal(o, o2) and np.array_equal(r, r2) and np.array_equal(d, d2)
        assert r.dtype == r2.dtype and o.dtype == o2.dtype
        for i in range(3):
            assert info[i]["TimeLimit.truncated"] == info2[i]["TimeLimit.truncated"]
            assert info[i]["r_tracking"] == info2[i]["r_tracking"]
            assert np.array_equal(info[i]["state"], info2[i]["state"])
            if d[i]:
                ends += 1
                assert np.array_equal(info[i]["terminal_observation"], info2[i]["terminal_observation"])
    assert ends == 6


@needs_sb3
def test_vec_video_recorder_on_the_native_batch_is_real_time(tmp_path):
    pytest.importorskip("moviepy")
    iio = pytest.importorskip("imageio.v2")
    from stable_baselines3.common.vec_env import VecVideoRecorder

    from mecanum_env.sb3 import MecanumTrackSB3VecEnv

    venv = MecanumTrackSB3VecEnv(2, dt=0.02, render_mode="rgb_array")
    rec = VecVideoRecorder(venv, str(tmp_path), record_video_trigger=lambda step: step == 0, video_length=10)
    rec.reset()
    for _ in range(10):
        rec.step(np.zeros((2, 4), np.float32))
    rec.close()
    (clip,) = tmp_path.glob("*.mp4")
    assert iio.get_reader(clip).get_meta_data()["fps"] == pytest.approx(50.0)


@needs_sb3
def test_sb3_vec_env_attributes_actions_and_render():
    from mecanum_env.sb3 import MecanumTrackSB3VecEnv

    venv = MecanumTrackSB3VecEnv(2, unit_actions=True, info_keys=("tau_applied",), render_mode="rgb_array",
                                 reference="step")
    assert venv.action_space.low.tolist() == [-1.0] * 4 and venv.action_space.high.tolist() == [1.0] * 4
    venv.seed(0)
    venv.reset()
    _, _, _, info = venv.step(np.array([[0.5, -1.0, 2.0, 0.0]] * 2, np.float32))
    np.testing.assert_allclose(info[0]["tau_applied"], [10.0, -20.0, 20.0, 0.0])
    assert venv.get_attr("reference_names") == ["step", "step"]
    assert venv.get_attr("dt", indices=[1]) == [1e-3]
    assert len(venv.get_attr("true_params")) == 2
    with pytest.raises(ValueError, match="indices must cover"):
        venv.set_attr("max_torque", 3.0, indices=[0])
    assert venv.render().shape == (800, 400, 3)
    venv.set_options([{"reference": "circle"}, {}])  # one episode each, as SB3's set_options
    venv.reset()
    assert venv.get_attr("reference_names") == ["circle", "step"]
    assert venv.env_method("close") == [None, None]
    with pytest.raises(ValueError, match="info_keys"):
        MecanumTrackSB3VecEnv(1, info_keys=("nope",))
    with pytest.raises(ValueError, match="preset"):
        MecanumTrackSB3VecEnv(1, preset="nope")


def test_sb3_vec_env_import_needs_only_the_rl_extra_when_used():
    code = ("import sys; sys.modules['stable_baselines3'] = None\n"
            "from mecanum_env.sb3 import MecanumTrackSB3VecEnv\n"
            "try:\n    MecanumTrackSB3VecEnv(1)\nexcept ImportError as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert "mecanum-track[rl]" in out.stdout


@needs_sb3
@pytest.mark.parametrize("algo", ["PPO", "SAC"])
def test_sb3_learns_on_the_native_batch(algo):
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import VecMonitor

    from mecanum_env.sb3 import MecanumTrackSB3VecEnv

    venv = VecMonitor(MecanumTrackSB3VecEnv(4, unit_actions=True, dt=0.01, duration=0.5))
    if algo == "PPO":
        model = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, n_epochs=2, seed=0, device="cpu")
    else:
        model = SAC("MlpPolicy", venv, learning_starts=64, batch_size=64, train_freq=1, gradient_steps=1,
                    seed=0, device="cpu", policy_kwargs={"net_arch": [32, 32]})
    before = [p.detach().clone() for p in model.policy.parameters()]
    model.learn(total_timesteps=384)
    assert model.num_timesteps >= 384
    assert len(model.ep_info_buffer) >= 4  # 50-step episodes ended and were counted
    assert all(np.isfinite(e["r"]) and e["l"] == 50 for e in model.ep_info_buffer)
    changed = [not torch.equal(a, b) for a, b in zip(before, model.policy.parameters(), strict=True)]
    assert any(changed)
    action, _ = model.predict(venv.reset(), deterministic=True)
    assert action.shape == (4, 4) and np.all(np.abs(action) <= 1.0)


# -- rl-zoo3 ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_rl_zoo3_hyperparameters_load(algo):
    yaml = pytest.importorskip("yaml")
    hp = yaml.safe_load((ROOT / "hyperparams" / f"{algo}.yml").read_text())[ENV_ID]
    kw = hp["env_kwargs"]
    env = gym.make(ENV_ID, **kw)
    assert env.spec.max_episode_steps == env.unwrapped.max_episode_steps == episode_steps(kw["duration"], kw["dt"])
    (wrapper,) = hp["env_wrapper"]
    assert wrapper == {"gymnasium.wrappers.RescaleAction": {"min_action": -1.0, "max_action": 1.0}}


def test_package_registers_on_import_for_gym_packages():
    assert ENV_ID in gym.registry
    mecanum_env.register_envs()  # idempotent
    assert gym.spec(ENV_ID).vector_entry_point == "mecanum_env.vector_env:MecanumTrackVectorEnv"


@pytest.mark.skipif(importlib.util.find_spec("rl_zoo3") is None, reason="needs the zoo extra (rl_zoo3)")
def test_rl_zoo3_trains_a_few_steps(tmp_path):
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", ENV_ID, "--gym-packages", "mecanum_env",
           "-conf", "hyperparams/ppo.yml", "--env-kwargs", "dt:0.01", "duration:0.5", "max_episode_steps:50",
           "--hyperparams", "n_envs:2", "n_steps:64", "batch_size:64", "n_epochs:1", "-n", "256",
           "--eval-freq", "-1", "--seed", "0", "--num-threads", "1", "--log-folder", str(tmp_path)]
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True, timeout=300)
    (run,) = (tmp_path / "ppo").iterdir()
    assert (run / f"{ENV_ID}.zip").is_file()
    rows = [line.split(",") for line in (run / "0.monitor.csv").read_text().splitlines()[2:]]
    assert len(rows) >= 2 and all(int(r[1]) == 50 for r in rows)  # 50-step episodes (max_episode_steps)


def test_tune_extra_reads_studies_as_data_frames():
    optuna = pytest.importorskip("optuna")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study()
    study.optimize(lambda t: t.suggest_float("lam", 1.0, 5.0) ** 2, n_trials=3)
    df = study.trials_dataframe()  # needs pandas, which the tune extra installs
    assert len(df) == 3 and "params_lam" in df.columns
