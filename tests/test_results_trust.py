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


def episode_bits(duration: float = 1.0) -> dict[str, list[list[str]]]:
    """Every default row (the paper and tuned controllers, the shipped models) on the paper suite and two
    randomized episodes: each episode's metrics as exact float hex strings, by label."""
    specs = [*SUITES["paper"], *SUITES["randomized"]]
    return {entry.label: [[float(row[k]).hex() for k in M.EPISODE_KEYS]
                          for row in evaluate_policy_on(entry, specs, n_seeds=2, duration=duration, keep_traces=False)[0]]
            for entry in default_policies(discover=True)}


def _other_cpu_env() -> dict[str, str]:
    """The environment of a process that computes as an older x86 CPU would: numpy's baseline kernels only
    (every dispatched SIMD target this CPU runs turned off), the C library's functions without AVX or FMA
    (glibc picks its libm variants by CPU: with FMA, ``math.sin`` gives other bits for some arguments),
    OpenBLAS's and torch's plain kernels, and numba's code compiled for a generic x86-64."""
    import os

    from numpy.lib.introspect import opt_func_info

    targets = {t["current"] for f in opt_func_info().values() for t in f.values()}
    env = dict(os.environ)
    env["NPY_DISABLE_CPU_FEATURES"] = " ".join(sorted(t for t in targets if not t.startswith("baseline")))
    env["GLIBC_TUNABLES"] = "glibc.cpu.hwcaps=-AVX512F,-AVX2,-FMA,-AVX"
    env["OPENBLAS_CORETYPE"] = "Nehalem"  # numpy's BLAS: SSE kernels, other blocking than AVX-512's
    env["ATEN_CPU_CAPABILITY"] = "default"  # torch's kernels without AVX2 or AVX-512
    env["MKL_ENABLE_INSTRUCTIONS"] = "SSE4_2"
    # numba compiles the plant and the controllers for a plain x86-64 (no AVX, no FMA); numba's cache keeps
    # that build beside this CPU's, so only the first run compiles (about 25 s)
    env["NUMBA_CPU_NAME"] = "generic"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), str(ROOT / "tests"), env.get("PYTHONPATH", "")])
    return env


def test_every_default_row_gives_the_same_bits_on_an_older_cpu():
    """The benchmark's rows, RL ones included, are the same bits in a process that computes as an older
    x86 CPU (:func:`_other_cpu_env`): numpy's SIMD kernels, OpenBLAS's AVX-512 kernels, torch's vector
    kernels and glibc's FMA variants off, numba's kernels compiled for a generic x86-64. The RL actors sum in float64 in a fixed order with their own tanh
    (``train.actor``); the env's kernels have their own sin, cos and log (``mecanum_env.vmath``). An actor
    run as a float32 matrix product (what SB3's torch network is) fails this test: its BLAS kernel sums
    in another order on the older CPU, and the closed loop carries the last-bit differences into every
    metric (the 1.2 % per-episode change of the RL rows on another machine)."""
    import json
    import subprocess
    import sys

    import platform

    if platform.machine() not in ("x86_64", "AMD64"):
        pytest.skip("the emulation of an older CPU (glibc's, OpenBLAS's and numba's CPU names) is x86's")
    env = _other_cpu_env()
    if not env["NPY_DISABLE_CPU_FEATURES"]:
        pytest.skip("this CPU runs numpy's baseline kernels only: there is no older CPU to compare with")
    code = ("import json, numpy.lib.introspect as i, test_results_trust as t; "
            "print(json.dumps({'targets': sorted({d['current'] for f in i.opt_func_info().values() for d in f.values()}), "
            "'bits': t.episode_bits()}))")
    out = subprocess.run([sys.executable, "-c", code], env=env, cwd=ROOT, capture_output=True, text=True, timeout=600,
                         check=True)
    other = json.loads(out.stdout.strip().splitlines()[-1])
    assert all(t.startswith("baseline") for t in other["targets"]), other["targets"]  # the emulation held
    here = episode_bits()
    assert {k for k in here if k not in PAPER_LABELS.values()} and here.keys() == other["bits"].keys()
    for label, bits in here.items():
        assert bits == other["bits"][label], label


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
