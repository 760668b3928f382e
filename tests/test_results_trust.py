"""The committed results are tied to the code: the paper-gain rows of results/benchmark.csv rerun to the
same numbers, the README's results table is the one generated from that CSV, and results/rl (the RL
benchmark and its paired comparisons) agrees with that CSV and with train.compare."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from baselines import metrics as M
from baselines.benchmark import default_policies, evaluate_policy_on, read_csv, select_policies
from baselines.benchmark.policies import PAPER_LABELS
from baselines.benchmark.readme import BEGIN, END, readme_table, replace_table, results_table
from baselines.suites import SUITES

ROOT = Path(__file__).resolve().parents[1]
CSV = ROOT / "results" / "benchmark.csv"
#: Measured: 0 (bit-identical) on the machine that wrote the CSV; the tolerance leaves room for another
#: CPU's rounding of the same arithmetic, far below any change of behaviour (the smallest metric
#: differences between two controllers are ~1e-3 relative).
RTOL = 1e-7


#: The rows the golden test reruns: the paper-gain controllers and a shipped RL model (its float64
#: actor, train.actor, sums in a fixed order, so it reruns to the same bits on any machine).
#: Also the tuned constant (the shipped tuned-gains file) and the residuals on it (their own float64 actors).
GOLDEN = [*(PAPER_LABELS[c] for c in ("ipd", "smc", "ipdsmc")), "iPDSMC + residual PPO",
          "iPDSMC (tuned) + tuned constant", "iPDSMC (tuned) + tuned constant + residual PPO",
          "iPDSMC (tuned) + tuned constant + residual ES"]


@pytest.mark.parametrize("label", GOLDEN)
def test_the_committed_paper_suite_rows_rerun_to_the_same_numbers(label):
    committed = [r for r in read_csv(CSV) if r["policy"] == label and r["suite"] == "paper"]
    assert len(committed) == len(SUITES["paper"])
    assert not any(r["failed"] for r in committed)  # so each row's duration is the run's episode length
    durations = {r["duration"] for r in committed}
    assert len(durations) == 1
    specs = [s for s in SUITES["paper"] if s.name in {r["scenario"] for r in committed}]
    assert len(specs) == len(committed)
    entry = select_policies(default_policies(discover=label not in PAPER_LABELS.values()), [label])[0]
    rows, _ = evaluate_policy_on(entry, specs, n_seeds=1, duration=durations.pop(), keep_traces=False)
    by_key = {(r["scenario"], r["seed"]): r for r in committed}
    for row in rows:
        ref = by_key[(row["scenario"], row["seed"])]
        assert row["reference"] == ref["reference"]
        for key in M.EPISODE_KEYS:
            a, b = float(row[key]), float(ref[key])
            if math.isnan(b):
                assert math.isnan(a), (row["scenario"], key)
            else:
                assert a == pytest.approx(b, rel=RTOL, abs=1e-12), (row["scenario"], key, a, b)


def test_the_readme_table_is_generated_from_the_csv():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert readme_table(CSV) in readme, "run `python -m baselines.benchmark.readme --write`"


def test_the_readme_speed_tables_are_results_bench_env_md():
    """The README's speed tables are the output of `benchmarks/bench_env.py` in results/bench_env.md, verbatim."""
    from benchmarks.bench_env import README_BEGIN, README_END, readme_block

    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    i, j = readme.find(README_BEGIN), readme.find(README_END)
    assert 0 <= i < j
    assert readme[i:j + len(README_END)] == readme_block((ROOT / "results" / "bench_env.md").read_text(encoding="utf-8"))


def test_results_table_means_and_failures():
    rows = [{"policy": "A", "suite": "paper", "rmse_pos": 0.001, "rmse_phi": 0.0, "chattering": 0.0, "failed": False},
            {"policy": "A", "suite": "paper", "rmse_pos": 0.003, "rmse_phi": math.radians(1), "chattering": 500.0,
             "failed": True},
            {"policy": "B", "suite": "ood", "rmse_pos": float("nan"), "rmse_phi": 0.0, "chattering": 0.0, "failed": True}]
    # J: 0.1 and 0.3 + 1 + 0.5 -> mean 0.95
    assert results_table(rows).splitlines() == [
        "| policy | paper | ood |", "|---|---:|---:|", "| A | 2.00 / 0.950 (50% failed) | – |",
        "| B | – | – (100% failed) |"]
    with pytest.raises(ValueError, match="markers"):
        replace_table("no table here", "x")
    assert replace_table(f"a\n{BEGIN}\nold\n{END}\nb", "NEW") == "a\nNEW\nb"


@pytest.mark.parametrize("change", ["untracked", "modified"])
def test_ci_refuses_a_tree_with_untracked_or_modified_files(tmp_path, change):
    import shutil
    import subprocess

    (tmp_path / ".ci").mkdir()
    shutil.copy(ROOT / ".ci" / "run", tmp_path / ".ci" / "run")
    (tmp_path / "tracked.txt").write_text("a\n")
    git = ["git", "-c", "user.name=ci", "-c", "user.email=ci@example.invalid"]
    for cmd in (["init", "-q"], ["add", "-A"], ["commit", "-q", "-m", "x"]):
        subprocess.run([*git, *cmd], cwd=tmp_path, check=True, capture_output=True)
    if change == "untracked":
        (tmp_path / "model.zip").write_bytes(b"untracked model")
    else:
        (tmp_path / "tracked.txt").write_text("b\n")
    out = subprocess.run(["bash", str(tmp_path / ".ci" / "run")], cwd=tmp_path, capture_output=True, text=True,
                         timeout=60, check=False)
    assert out.returncode == 1
    assert "refusing to run" in out.stderr and ("model.zip" in out.stderr or "tracked.txt" in out.stderr)


RL = ROOT / "results" / "rl"
#: The pairs of docs/rl.md's ``python -m train.compare`` command (results/rl/paired.md).
RL_PAIRS = [("iPDSMC (tuned) + tuned constant + residual ES", "iPDSMC (tuned) + tuned constant"),
            ("iPDSMC (tuned) + tuned constant + residual PPO", "iPDSMC (tuned) + tuned constant"),
            ("iPDSMC (tuned) + tuned constant", "iPDSMC (tuned)"), ("iPDSMC (tuned) + residual PPO", "iPDSMC (tuned)"),
            ("iPDSMC + residual PPO", "iPDSMC (paper)"),
            ("iPDSMC + residual SAC", "iPDSMC (paper)"), ("iPDSMC (tuned) + constant gain", "iPDSMC (tuned)"),
            ("iPDSMC + constant gain", "iPDSMC (paper)")]


def test_results_rl_rows_are_those_of_results_benchmark():
    """results/rl/benchmark.csv (the RL benchmark of docs/rl.md) and results/benchmark.csv run the same
    episodes with the same code: every row of a policy that both hold is the same, field for field, so
    the golden check of results/benchmark.csv holds for results/rl as well. Its provenance is clean."""
    import json

    rl = {(r["policy"], r["suite"], r["scenario"], r["seed"]): r for r in read_csv(RL / "benchmark.csv")}
    main = {(r["policy"], r["suite"], r["scenario"], r["seed"]): r for r in read_csv(CSV)}
    common = set(rl) & set(main)
    assert {k[0] for k in common} >= {"iPDSMC (paper)", "iPDSMC (tuned)", "iPDSMC + residual PPO",
                                      "iPDSMC (tuned) + residual PPO", "iPDSMC (tuned) + tuned constant",
                                      "iPDSMC (tuned) + tuned constant + residual PPO",
                                      "iPDSMC (tuned) + tuned constant + residual ES"}
    assert all(rl[k] == main[k] for k in common)
    prov = json.loads((RL / "benchmark.provenance.json").read_text(encoding="utf-8"))
    assert prov["git_dirty"] is False


def test_results_rl_paired_md_is_train_compare_of_the_committed_csv(tmp_path, monkeypatch, capsys):
    """results/rl/paired.md is what ``python -m train.compare`` (docs/rl.md's command) writes from
    results/rl/benchmark.csv, and docs/rl.md's tables are that file's."""
    from train.compare import main

    src = tmp_path / "runs" / "bench-rl" / "shipped"
    src.mkdir(parents=True)
    (src / "benchmark.csv").write_bytes((RL / "benchmark.csv").read_bytes())
    monkeypatch.chdir(tmp_path)
    argv = ["runs/bench-rl/shipped/benchmark.csv", "--out", "paired.md"]
    for cand, base in RL_PAIRS:
        argv += ["--pair", cand, base]
    assert main(argv) == 0
    capsys.readouterr()
    assert (tmp_path / "paired.md").read_text(encoding="utf-8") == (RL / "paired.md").read_text(encoding="utf-8")
    # and docs/rl.md quotes it as it is (everything after the "Source:" line)
    body = (RL / "paired.md").read_text(encoding="utf-8").split("\n", 2)[2].strip()
    assert body in (ROOT / "docs" / "rl.md").read_text(encoding="utf-8")
