"""Evolution strategies for the residual on the tuned constant (train.es): layout, selection, resume, checks."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from train.es import ActorLayout, ESSettings, PopulationActor, evaluate_heldout, run_es  # noqa: E402
from train.es.search import STATE_FILE, _config, _set_theta, _template, _theta_of  # noqa: E402

TINY = dict(iterations=2, directions=2, duration=0.2, eval_every=1, eval_episodes=2, eval_duration=0.2,
            net_arch=(4,))


def test_population_rows_run_their_own_actor_and_equal_the_saved_actor():
    layout = ActorLayout(5, (3, 4), 2)
    rng = np.random.default_rng(0)
    thetas = rng.standard_normal((3, layout.n_params))
    obs = rng.standard_normal((3, 5))
    act, _ = PopulationActor(layout, thetas).predict(obs)
    for n in range(3):
        one = layout.actor(thetas[n])(obs[n:n + 1])
        np.testing.assert_allclose(act[n], one[0], rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="population of 3"):
        PopulationActor(layout, thetas).predict(obs[:2])


def test_theta_is_the_ppo_actor_and_round_trips_through_the_model():
    s = ESSettings(**TINY)
    config, _ = _config(s)
    model = _template(s, config)
    layout = ActorLayout(config.obs_dim, s.net_arch, config.action_dim)
    theta = _theta_of(model, layout)
    assert theta.size == layout.n_params
    w_out = layout.split(theta)[-1][0]
    assert not np.any(w_out), "the untrained output layer is zero: the fixed row bit for bit"
    new = np.arange(theta.size, dtype=np.float64) / theta.size
    _set_theta(model, layout, new)
    np.testing.assert_array_equal(_theta_of(model, layout), new.astype(np.float32).astype(np.float64))


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("es")
    s = ESSettings(**TINY, name="tiny", out=out, log_dir=out)
    path, meta = run_es(s, command="python -m train.es (test)")
    return s, path, meta


def test_saved_model_is_the_selected_one_and_loads_as_a_benchmark_row(tiny_run):
    from train.policy import load_policy, model_budget

    s, path, meta = tiny_run
    assert meta["algo"] == "es" and "residual" in meta["label"] and "constant" in meta["label"]
    hist = meta["eval"]["history"]
    assert [h["iteration"] for h in hist] == [0, 1, 2]
    best = min(hist, key=lambda h: h["J"])
    assert meta["training"]["best_iteration"] == best["iteration"]
    held = evaluate_heldout(load_policy(path), s)
    assert float(np.mean(held["J"])) == best["J"], "the loaded model scores exactly what was selected"
    b = model_budget(meta)
    assert "iterations" in b["evaluations"] and b["wall_s"] > 0 and b["robot_s"] > 0


def test_interrupted_run_resumes_exactly(tiny_run, tmp_path):
    s0, path0, meta0 = tiny_run
    s = ESSettings(**TINY, name="tiny", out=tmp_path, log_dir=tmp_path)

    def stop_after_first(it, total, row):
        if it == 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_es(s, progress=stop_after_first)
    assert (tmp_path / "tiny" / STATE_FILE).is_file() and not (tmp_path / "tiny.zip").exists()
    path, meta = run_es(s, command="python -m train.es (test)")
    assert meta["eval"]["history"] == meta0["eval"]["history"]
    from train.actor import read_weights

    a, b = read_weights(path), read_weights(path0)
    assert all(np.array_equal(a[k].numpy(), b[k].numpy()) for k in a if k.startswith(("mlp_extractor.policy", "action")))
    # other settings in the same run folder are refused, not mixed
    with pytest.raises(ValueError, match="other settings"):
        run_es(ESSettings(**{**TINY, "sigma": 0.1}, name="tiny", out=tmp_path, log_dir=tmp_path))


@pytest.mark.parametrize("key, value", [("sigma", 0.0), ("directions", 0), ("seed", 100), ("duration", float("nan")),
                                        ("net_arch", (0,)), ("name", "../x"), ("iterations", True),
                                        ("boost_floor", 1.5), ("boost_floor", -0.1)])
def test_bad_settings_name_the_parameter(key, value):
    with pytest.raises(ValueError, match=key):
        ESSettings(**{key: value})


def test_cli_refuses_bad_flags_in_one_line_before_creating_anything(tmp_path):
    out = tmp_path / "never"
    r = subprocess.run([sys.executable, "-m", "train.es", "--sigma", "0", "--out", str(out), "--log-dir", str(out)],
                       capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("python -m train.es: error: argument --sigma: must be"), lines
    assert "Traceback" not in r.stderr and not out.exists()


@pytest.mark.parametrize("gains", ["/nonexistent/g.json", "/tmp/" + "x" * 300])
def test_a_base_gains_file_that_cannot_exist_is_one_line(tmp_path, gains):
    """A --base-gains path too long for the file system was an OSError traceback (Path.is_file raises)."""
    r = subprocess.run([sys.executable, "-m", "train.es", "--base-gains", gains, "--out", str(tmp_path / "o")],
                       capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "argument --base-gains: must be paper, tuned or an existing" in lines[0]
    assert not (tmp_path / "o").exists()


def test_the_printed_row_label_is_the_one_the_benchmark_gives(tiny_run):
    """A model with a shipped model's label is told apart by its file name in mecanum-bench --model; the
    shipped file itself keeps the plain label (train.es and mecanum-train print this label)."""
    from train.policy import benchmark_label, shipped_models

    from baselines.benchmark.policies import default_policies

    s, path, meta = tiny_run
    assert benchmark_label(path) == f"{meta['label']} (tiny)"
    shipped = next(p for p in shipped_models() if p.stem == "residual_es")
    assert benchmark_label(shipped) == meta["label"]
    for model in (path, shipped):  # what the benchmark itself calls the row of --model MODEL
        labels = [e.label for e in default_policies(models=[model], discover=True)]
        assert benchmark_label(model) in labels
    assert f"{meta['label']} (tiny)" in [e.label for e in default_policies(models=[path], discover=True)]


def test_a_resume_is_announced_only_when_the_state_is_accepted(tmp_path):
    """The notice comes after the run state passed its checks: a damaged state is refused without it."""
    argv = [sys.executable, "-m", "train.es", "--iterations", "1", "--directions", "1", "--duration", "0.2",
            "--eval-every", "1", "--eval-episodes", "1", "--eval-duration", "0.2", "--net-arch", "4",
            "--no-progress", "--name", "r", "--out", str(tmp_path), "--log-dir", str(tmp_path)]
    root = Path(__file__).resolve().parents[1]
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / STATE_FILE).write_bytes(b"not a run state")
    bad = subprocess.run(argv, capture_output=True, text=True, cwd=root)
    assert bad.returncode == 2 and "damaged" in bad.stderr and "resuming" not in bad.stderr
    (tmp_path / "r" / STATE_FILE).unlink()
    assert subprocess.run(argv, capture_output=True, text=True, cwd=root).returncode == 0
    again = subprocess.run(argv, capture_output=True, text=True, cwd=root)
    assert again.returncode == 0 and f"resuming the run in {tmp_path / 'r'} after iteration 1 of 1" in again.stderr


def test_a_missing_model_file_is_named_not_its_sidecar(tmp_path):
    from train.policy import read_model_config

    with pytest.raises(ValueError, match=f"model file {tmp_path}/nope.zip does not exist"):
        read_model_config(tmp_path / "nope.zip")


def test_shipped_es_model_is_the_documented_command_under_the_current_defaults():
    """train/models/residual_es.zip records docs/rl.md's command, and that command under the current
    defaults gives the settings it was trained with (a changed default would need a retrained model)."""
    import json

    from train.policy import read_model_config

    root = Path(__file__).resolve().parents[1]
    meta = read_model_config(root / "train" / "models" / "residual_es.zip")
    command = meta["training"]["command"]
    assert command == "python -m train.es --seed 0 --name residual_es --out train/models"
    docs = " ".join((root / "docs" / "rl.md").read_text(encoding="utf-8").replace("\\\n", " ").split())
    assert command in docs
    from train.es.cli import build_parser, settings_from_args

    ap = build_parser()
    s = settings_from_args(ap, ap.parse_args(command.split()[3:]))
    assert json.loads(json.dumps(s.signature(), default=str)) == meta["training"]["es"]
    assert meta["agent"]["boost_floor"] == s.boost_floor == 1.0
    assert meta["provenance"]["git_dirty"] is False
