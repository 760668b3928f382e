"""mecanum-train's argument checks, default paths, model hashes and the vanishing residual."""

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines.suites import TRAIN_OPTIONS
from train.residual import ERROR_FEATURES, AgentConfig, log_tracking
from train.vec_env import AgentVecEnv

REPO = Path(__file__).resolve().parent.parent
OPTS = dict(TRAIN_OPTIONS, duration=1.0)
TINY = ["--steps", "160", "--n-envs", "2", "--duration", "1", "--learning-starts", "60", "--batch-size", "16",
        "--net-arch", "8", "--eval-episodes", "1", "--eval-duration", "0.2", "--eval-freq", "0",
        "--checkpoint-freq", "0", "--actor-delay", "0", "--no-progress", "--no-tensorboard"]


@pytest.mark.parametrize("args, flag", [
    (["--n-envs", "0"], "--n-envs"),
    (["--gamma", "1"], "--gamma"),
    (["--gamma", "2"], "--gamma"),
    (["--threads", "-1"], "--threads"),
    (["--device", "foo"], "--device"),
    (["--ent-coef", "abc"], "--ent-coef"),
    (["--ent-coef", "auto_x"], "--ent-coef"),
    (["--net-arch", "0"], "--net-arch"),
    (["--batch-size", "0"], "--batch-size"),
    (["--eval-freq", "-5"], "--eval-freq"),
    (["--eval-episodes", "-1"], "--eval-episodes"),
    (["--steps", "0"], "--steps"),
    (["--seed", "100"], "--seed"),
    (["--seed", "-5"], "--seed"),
    (["--agent-hz", "0"], "--agent-hz"),
    (["--agent-hz", "nan"], "--agent-hz"),
    (["--budget", "-1"], "--budget"),
    (["--duration", "inf"], "--duration"),
    (["--lr", "0"], "--lr"),
    (["--log-weight", "-1"], "--log-weight"),
    (["--gradient-steps", "0"], "--gradient-steps"),
    (["--init-std", "0"], "--init-std"),
    (["--out", "/proc/forbidden"], "--out"),
    (["--log-dir", "/proc/forbidden"], "--log-dir"),
    (["--base-gains", "/no/such/file.json"], "--base-gains"),
    (["--base-gains", "x" * 300], "--base-gains"),  # File name too long: an OSError traceback
    (["--vanishing", "--algo", "td3"], "--vanishing"),
    (["--agent-hz", "30"], "agent_hz"),
    (["--gate-mode", "signed"], "gate_mode"),
    (["--gate-mode", "foo"], "--gate-mode"),
    (["--name", "x" * 300], "--name"),
    (["--name", "a\nb"], "--name"),
    (["--agent-hz", "1e-300"], "agent_hz"),
])
def test_bad_arguments_are_one_line_errors(args, flag, capsys, tmp_path):
    from train.cli import main

    with pytest.raises(SystemExit) as exc:
        main(["--out", str(tmp_path / "o"), "--log-dir", str(tmp_path / "l"), *args])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("mecanum-train: error:") and flag in err[-1], err
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())


IPD = '{"controllers": {"ipd": {"gains": {"kp": %s, "kd": 6.0, "omega0": 100.0, "alpha": 1.2}}}}'


@pytest.mark.parametrize("text, key", [
    (IPD % ("9" * 401), "401 digits"), ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    (IPD % "-9.0", "controllers.ipd.gains: kp"), (IPD % "NaN", "NaN"),
])
def test_a_tampered_base_gains_file_is_one_line_naming_it(text, key, capsys, tmp_path):
    """A 401-digit integer, 100 000 nested brackets or a gain out of range in ``--base-gains``: one line
    naming the file and the key, exit 2, before any folder exists (they are read by baselines.io.read_json)."""
    from train.cli import main

    bad = tmp_path / "gains.json"
    bad.write_text(text)
    with pytest.raises(SystemExit) as exc:
        main(["--out", str(tmp_path / "o"), "--log-dir", str(tmp_path / "l"), "--base-gains", str(bad)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("mecanum-train: error:") and str(bad) in err[0] and key in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gains.json"]


def test_defaults_write_only_into_the_ignored_runs_folder(monkeypatch):
    from train.cli import main

    def status():
        return subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=REPO, check=True,
                              capture_output=True, text=True).stdout

    before = status()
    monkeypatch.chdir(REPO)
    name = "pytest_tiny_defaults"
    try:
        assert main([*TINY, "--name", name]) == 0
        assert (REPO / "runs" / "train" / f"{name}.zip").is_file()
        assert status() == before
    finally:
        for p in (REPO / "runs" / "train").glob(f"{name}*"):
            shutil.rmtree(p) if p.is_dir() else p.unlink()


def test_model_hash_is_checked_before_reading(tmp_path):
    from train.cli import main
    from train.policy import load_policy, model_entry

    assert main([*TINY, "--out", str(tmp_path), "--log-dir", str(tmp_path / "runs"), "--name", "m"]) == 0
    path = tmp_path / "m.zip"
    meta = json.loads((tmp_path / "m.json").read_text())
    assert len(meta["sha256"]) == 64 and meta["provenance"]["command"].startswith("mecanum-train")
    assert {"git_revision", "git_dirty", "versions"} <= set(meta["provenance"])
    load_policy(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])  # truncated
    entry = model_entry(path)  # reads only the sidecar: other rows are not affected
    assert entry is not None and entry.label == meta["label"]
    with pytest.raises(ValueError, match="does not match the sha256") as exc:
        entry.make(1e-3, {})
    assert "\n" not in str(exc.value)
    path.write_bytes(data)
    del meta["sha256"]
    (tmp_path / "m.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="records no sha256"):
        load_policy(path)
    assert model_entry(tmp_path / "m.json") is None


def test_benchmark_entry_honours_the_scenario_gain_overrides(tmp_path):
    from train.policy import shipped_policies

    entry = next(e for e in shipped_policies() if e.info["gains"])
    rows = np.full((3, 3), 100.0)
    rows[1] = 50.0
    pol = entry.make(1e-3, {"omega0": rows, "not_a_gain": rows})
    np.testing.assert_array_equal(pol.controller.omega0, rows)
    assert entry.info["gains"]["omega0"] == pol.config.base_gains["omega0"]


def _vanishing_model(venv):
    import torch as th

    from train.algos import make_model

    model = make_model("sac", venv, seed=0, residual=True, vanishing=True, net_arch=(16, 16),
                       overrides={"buffer_size": 1000})
    gen = th.Generator().manual_seed(0)
    with th.no_grad():  # an actor far from its zero init
        for p in model.actor.parameters():
            p.copy_(th.randn(p.shape, generator=gen))
    return model


def test_vanishing_residual_is_zero_at_zero_tracking_error(tmp_path):
    from stable_baselines3 import SAC

    venv = AgentVecEnv(4, AgentConfig(), OPTS, seed=0)
    model = _vanishing_model(venv)
    obs = venv.reset()
    obs[:, list(ERROR_FEATURES)] = np.random.default_rng(0).normal(size=(4, len(ERROR_FEATURES)))
    act, _ = model.predict(obs, deterministic=True)
    assert np.all(np.abs(act) > 1e-4)
    zero = obs.copy()
    zero[:, list(ERROR_FEATURES)] = 0.0
    np.testing.assert_array_equal(model.predict(zero, deterministic=True)[0], 0.0)
    model.save(tmp_path / "v.zip")
    loaded = SAC.load(tmp_path / "v.zip")
    np.testing.assert_array_equal(loaded.predict(zero, deterministic=True)[0], 0.0)
    np.testing.assert_array_equal(loaded.predict(obs, deterministic=True)[0], act)


def test_adapter_with_a_vanishing_residual_commands_the_base_at_zero_error(on_reference_observations):
    """Raw observations with q = q_ref and q̇ = q̇_ref: the adapter's torques are iPDSMC's, bit for bit."""
    from baselines import make_policy
    from train.policy import AgentPolicy

    venv = AgentVecEnv(4, AgentConfig(), OPTS, seed=0)
    pol = AgentPolicy(_vanishing_model(venv), AgentConfig(), label="vanishing")
    base = make_policy("ipdsmc")
    obs, exact = on_reference_observations(OPTS)
    np.testing.assert_array_equal(pol.predict(exact)[0], base.predict(exact)[0])
    assert pol.residual_rms == 0.0
    pol.reset()
    base.reset()
    assert not np.array_equal(pol.predict(obs)[0], base.predict(obs)[0])  # off the reference it acts


def test_log_tracking_term():
    e = np.array([[1e-3, 0.0, 0.0], [0.0, 0.0, 1e-3], [0.0, 0.0, 0.0], [np.nan, 0.0, 0.0]])
    np.testing.assert_allclose(log_tracking(e), [np.log(2.0), np.log(2.0), 0.0, 0.0])


def test_vec_env_rows_are_single_wrappers_with_the_log_term_and_the_gate(vec_rows_match_single_wrappers):
    def gate_in_unit_interval(info):
        assert np.all((info["gate"] >= 0) & (info["gate"] <= 1))

    vec_rows_match_single_wrappers(AgentConfig(log_weight=0.5, gate=0.05), dict(TRAIN_OPTIONS, duration=0.2),
                                   check_info=gate_in_unit_interval)


def test_vec_env_seed_none_leaves_the_global_rng_alone():
    np.random.seed(123)
    state = np.random.get_state()[1].copy()
    venv = AgentVecEnv(2, AgentConfig(), OPTS, seed=0)
    seeds = venv.seed(None)
    assert all(isinstance(s, int) for s in seeds)
    np.testing.assert_array_equal(np.random.get_state()[1], state)


def test_compare_pairs_episodes_and_checks_the_ratios():
    from train.compare import compare

    rows = []
    for seed in range(8):
        base = {"suite": "noisy", "scenario": "noisy", "seed": str(seed), "rmse_pos": 0.004 + 1e-4 * seed,
                "rmse_phi": 0.0, "late_rmse_pos": 0.001, "chattering": 2.0, "effort": 4.0, "failed": 0.0}
        rows.append({**base, "policy": "base"})
        rows.append({**base, "policy": "cand", "rmse_pos": base["rmse_pos"] - 1e-3, "late_rmse_pos": 0.002,
                     "chattering": 1.0})
    (s,) = compare(rows, "cand", "base")
    assert s["n"] == 8 and s["diff"] == pytest.approx(-1.0) and s["high"] < 0 and s["win"] == 1.0
    assert s["late_ratio"] == pytest.approx(2.0) and s["chatter_ratio"] == pytest.approx(0.5)
    assert s["effort_ratio"] == pytest.approx(1.0)
    # J: 1 mm less is 0.1, 1 N·m/s less chattering 0.001
    assert s["diff_J"] == pytest.approx(-0.101) and s["high_J"] < 0
    with pytest.raises(ValueError, match="no rows of policy 'other'"):
        compare(rows, "other", "base")


def test_learning_curves_from_the_shipped_sidecars(tmp_path):
    from train.curves import plot_learning_curves
    from train.policy import read_model_config, shipped_models

    path = plot_learning_curves([read_model_config(p) for p in shipped_models()], tmp_path / "c.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
