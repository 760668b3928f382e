"""Bring your own policy: ``mecanum-bench --model plain_sb3.zip [--vecnormalize PATH]`` and ``--policy module:attr``.

A plain SB3 zip (no mecanum-train sidecar) is read without unpickling anything and acts as SB3's own
``predict`` does; its VecNormalize statistics go through a restricted unpickler; a user's object needs
only ``predict(obs)``. Both are checked before any work and run beside the default and plugin rows.
"""

from __future__ import annotations

import base64
import json
import pickle
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import gymnasium as gym  # noqa: E402

import mecanum_env  # noqa: E402,F401
from baselines.benchmark import cli  # noqa: E402
from baselines.benchmark.policies import default_policies  # noqa: E402
from train.sb3_zip import plain_entry, read_vecnormalize  # noqa: E402

FAST = ["--suites", "paper", "--duration", "0.05", "--no-plots", "--no-progress", "--jobs", "1", "--no-tuned"]


class _Payload:
    """Unpickling it writes ``marker``."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    """A PPO zip trained with VecNormalize (ReLU, [32, 32]) and a SAC zip, both on gym.make("MecanumTrack-v0")."""
    import torch as th
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    root = tmp_path_factory.mktemp("byo")
    venv = VecNormalize(make_vec_env("MecanumTrack-v0", n_envs=1, seed=0), norm_reward=False)
    ppo = PPO("MlpPolicy", venv, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu",
              policy_kwargs={"net_arch": [32, 32], "activation_fn": th.nn.ReLU})
    ppo.learn(total_timesteps=128)
    ppo.save(root / "ppo_vn.zip")
    venv.save(root / "vecnormalize.pkl")
    sac = SAC("MlpPolicy", gym.make("MecanumTrack-v0"), learning_starts=32, batch_size=16, buffer_size=1000,
              seed=0, device="cpu", policy_kwargs={"net_arch": [16]})
    sac.learn(total_timesteps=64)
    sac.save(root / "sac.zip")
    obs = np.random.default_rng(0).normal(size=(6, 19)).astype(np.float32) * 3
    return {"root": root, "ppo": ppo, "venv": venv, "sac": sac, "obs": obs}


def test_a_plain_zip_acts_as_sb3s_own_predict(models):
    obs = models["obs"]
    e = plain_entry(models["root"] / "ppo_vn.zip", vecnormalize=models["root"] / "vecnormalize.pkl")
    assert e.label == "ppo_vn.zip" and e.info["env_id"] == "MecanumTrack-v0" and e.info["activation"] == "relu"
    got, _ = e.make(1e-3, {}).predict(obs)
    want, _ = models["ppo"].predict(models["venv"].normalize_obs(obs), deterministic=True)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)  # float64 rebuild vs SB3's float32 network
    s = plain_entry(models["root"] / "sac.zip")
    got, _ = s.make(1e-3, {}).predict(obs)
    want, _ = models["sac"].predict(obs, deterministic=True)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-4)
    assert np.abs(got).max() <= 20.0 and s.info["budget"]["method"] == "SAC (a plain SB3 zip)"
    with pytest.raises(ValueError, match="acts every 0.001 s"):
        s.make(2e-3, {})


def _rewrite(src: Path, dst: Path, change) -> Path:
    with zipfile.ZipFile(src) as z:
        data = json.loads(z.read("data"))
        change(data)
        with zipfile.ZipFile(dst, "w") as out:
            for info in z.infolist():
                out.writestr(info, json.dumps(data).encode() if info.filename == "data" else z.read(info))
    return dst


def test_a_pickle_payload_in_a_plain_zip_or_its_statistics_runs_nothing(models, tmp_path):
    from stable_baselines3 import PPO

    marker = tmp_path / "ran"

    def evil(data):
        data["observation_space"][":serialized:"] = base64.b64encode(pickle.dumps(_Payload(marker))).decode()

    zip_path = _rewrite(models["root"] / "ppo_vn.zip", tmp_path / "evil.zip", evil)
    with pytest.raises(Exception):  # SB3's loader unpickles data: the payload runs (then SB3 fails)
        PPO.load(zip_path, device="cpu")
    assert marker.read_text() == "ran"
    marker.unlink()
    out = tmp_path / "out"
    assert cli.main(["--model", str(zip_path), "--policies", "evil.zip", "--out", str(out), *FAST]) == 0
    assert not marker.exists() and "evil.zip" in (out / "benchmark.csv").read_text()
    stats = tmp_path / "evil.pkl"
    stats.write_bytes(pickle.dumps(_Payload(marker)))
    with pytest.raises(ValueError, match="builtins.exec, which VecNormalize statistics do not need"):
        read_vecnormalize(stats, obs_dim=19)
    assert not marker.exists()


def _write_policy_file(tmp_path: Path) -> Path:
    path = tmp_path / "my_policy.py"
    path.write_text(textwrap.dedent("""
        import numpy as np

        class Brake:
            '''Zero torque, through a plain predict(obs).'''
            def __init__(self, dt=1e-3):
                self.dt = dt

            def predict(self, obs):
                return np.zeros((np.asarray(obs).shape[0], 4))

        class Sb3Style:
            def predict(self, obs, state=None, episode_start=None, deterministic=True):
                assert episode_start is not None
                return np.zeros((obs.shape[0], 4), dtype=np.float32), state

        brake = Brake()

        class Wrong:
            def predict(self, obs):
                return np.zeros(3)

        class NoPredict:
            pass
        """))
    return path


def test_own_rows_run_beside_the_default_and_plugin_rows(models, tmp_path):
    pol = _write_policy_file(tmp_path)
    entries = default_policies(tuned_file=None, models=[models["root"] / "sac.zip"], discover=True,
                               user_policies=[f"{pol}:Brake", f"{pol}:brake", f"{pol}:Sb3Style"])
    labels = [e.label for e in entries]
    assert {"sac.zip", "Brake", "brake", "Sb3Style", "iPD (paper)"} <= set(labels)
    assert any(e.info.get("sha256") for e in entries)  # a shipped model's row (the plugin entry point) is kept
    out = tmp_path / "out"
    rc = cli.main(["--model", str(models["root"] / "sac.zip"), "--policy", f"{pol}:Brake", "--policy",
                   f"{pol}:Sb3Style", "--policies", "sac.zip", "Brake", "Sb3Style", "iPD (paper)",
                   "--out", str(out), *FAST])
    assert rc == 0
    text = (out / "benchmark.csv").read_text()
    assert all(label in text for label in ("sac.zip", "Brake", "Sb3Style", "iPD (paper)"))


@pytest.fixture
def no_compute(monkeypatch):
    monkeypatch.setattr(cli, "run_benchmark", lambda *a, **k: pytest.fail("ran although the command was bad"))


def test_bad_own_policies_are_one_line_before_any_work(models, tmp_path, capsys, no_compute):
    pol = _write_policy_file(tmp_path)
    other = _rewrite(models["root"] / "sac.zip", tmp_path / "other.zip",
                     lambda d: d["action_space"].update(low="[-5. -5. -5. -5.]", high="[5. 5. 5. 5.]"))
    cases = [
        (["--policy", "no_such_module_xyz:Thing"], "cannot import"),
        (["--policy", f"{pol}:Missing"], "has no attribute"),
        (["--policy", f"{pol}:NoPredict"], "no predict method"),
        (["--policy", f"{pol}:Wrong"], "shape (3,)"),
        (["--policy", "nocolon"], "module:attr"),
        (["--vecnormalize", str(models["root"] / "vecnormalize.pkl")], "--vecnormalize needs"),
        (["--model", str(other)], "no registered MecanumTrack* id has its spaces"),
        (["--model", str(models["root"] / "ppo_vn.zip"), "--vecnormalize", str(tmp_path / "nope.pkl")],
         "does not exist"),
    ]
    for argv, text in cases:
        out = tmp_path / "out"
        with pytest.raises(SystemExit) as ex:
            cli.main([*argv, "--out", str(out), *FAST])
        assert ex.value.code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("mecanum-bench: error:") and text in err[0], (argv, err)
        assert not out.exists()


def test_a_newly_registered_id_is_matched_by_the_zips_spaces(models, tmp_path):
    """The ids are read from Gymnasium's registry: one registered later (here one with a 1 N·m actuator bound) is found."""
    unit = _rewrite(models["root"] / "sac.zip", tmp_path / "unit.zip",
                    lambda d: d["action_space"].update(low="[-1. -1. -1. -1.]", high="[1. 1. 1. 1.]"))
    with pytest.raises(ValueError, match="no registered MecanumTrack"):
        plain_entry(unit)
    gym.register(id="MecanumTrackUnitTest-v0", entry_point="mecanum_env.env:MecanumTrackEnv",
                 kwargs={"max_torque": 1.0}, max_episode_steps=30_000)
    try:
        with pytest.raises(ValueError, match="trained on MecanumTrackUnitTest-v0 \\(matched by its spaces\\)"):
            plain_entry(unit)
    finally:
        del gym.registry["MecanumTrackUnitTest-v0"]


def test_a_shipped_model_named_again_is_one_row_and_another_seed_is_told_apart(tmp_path):
    """``--model train/models/X.zip`` beside the discovered shipped row is that row; a copy of X trained by
    the same command with another seed (other bytes, the same label) gets its file's name in its label."""
    import shutil

    from train.policy import config_path, shipped_models

    shipped = sorted(shipped_models())[0]
    discovered = {e.label: e for e in default_policies(tuned_file=None, models=(), discover=True)}
    again = default_policies(tuned_file=None, models=[shipped], discover=True)
    assert sorted(e.label for e in again) == sorted(discovered)
    other = tmp_path / "seed7.zip"
    shutil.copyfile(shipped, other)
    with zipfile.ZipFile(other, "a") as z:  # other bytes: a second model of the same command
        z.writestr("note.txt", "another seed")
    meta = json.loads(config_path(shipped).read_text())
    meta["sha256"] = __import__("hashlib").sha256(other.read_bytes()).hexdigest()
    config_path(other).write_text(json.dumps(meta))
    labels = [e.label for e in default_policies(tuned_file=None, models=[shipped, other], discover=True)]
    base = next(label for label in discovered if discovered[label].info.get("model") and
                Path(discovered[label].info["model"]).name == Path(shipped).name)
    assert labels.count(base) == 1 and f"{base} (seed7)" in labels
