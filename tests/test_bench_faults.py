"""The benchmark's CLI contract and fault tolerance: bad arguments, a busy or damaged output folder,
stale or damaged resume state, a broken model file, Ctrl-C, and the provenance of what it writes."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import baselines.benchmark.policies as pol
import baselines.benchmark.run as R
from baselines.benchmark import cli, default_policies, resume, run_benchmark, select_policies
from baselines.io import file_sha256
from baselines.registry import PolicyEntry

ROOT = Path(__file__).resolve().parents[1]
FAST = ["--suites", "paper", "--duration", "0.2", "--no-plots", "--no-progress", "--jobs", "1"]


def _entries(*labels: str) -> list[PolicyEntry]:
    return select_policies(default_policies(tuned_file=None), list(labels))


def _cli_error(capsys, argv: list[str]) -> str:
    with pytest.raises(SystemExit) as ex:
        cli.main(argv)
    assert ex.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("mecanum-bench: error:")
    return err[-1]


@pytest.fixture
def no_compute(monkeypatch):
    def boom(*a, **k):
        raise AssertionError("the benchmark ran although its arguments were bad")

    monkeypatch.setattr(cli, "run_benchmark", boom)


@pytest.mark.parametrize(("argv", "names"), [
    (["--seeds", "0"], "--seeds"), (["--seeds", "abc"], "--seeds"), (["--sweep-seeds", "0"], "--sweep-seeds"),
    (["--jobs", "-1"], "--jobs"), (["--duration", "0"], "--duration"), (["--duration", "nan"], "--duration"),
    (["--duration", "inf"], "--duration"), (["--duration", "601"], "--duration"), (["--suites", "nope"], "--suites"),
    (["--out", "/proc/x"], "--out"), (["--tuned", "/typo.json"], "/typo.json"),
    (["--model", "/no/such/model.zip"], "/no/such/model.zip"), (["--policies", "nope"], "--policies"),
    (["--seeds", "1000000000"], "--seeds"), (["--seeds", "9" * 400], "--seeds"), (["--sweep-seeds", "10001"], "--sweep-seeds"),
    (["--jobs", "100000"], "--jobs"), (["--out", ""], "--out"),
    # a name too long for the file system: OSError 'File name too long' tracebacks
    (["--model", "x" * 300 + ".zip"], "--model"), (["--tuned", "x" * 300], "--tuned"), (["--out", "x" * 256], "--out"),
])
def test_every_bad_argument_is_one_line_naming_it_before_any_work(capsys, no_compute, tmp_path, argv, names):
    out = ["--out", str(tmp_path / "out")] if "--out" not in argv else []
    assert names in _cli_error(capsys, [*argv, *out])
    assert not (tmp_path / "out").exists()  # a refused run creates nothing


IPD = '{"controllers": {"ipd": {"gains": {"kp": %s, "kd": 6.0, "omega0": 100.0, "alpha": 1.2}}}}'


@pytest.mark.parametrize("text, key", [
    ("{not json", "not valid JSON"), ('{"controllers": {"ipd": {"gains": {"kp": 1}}}}', "controllers.ipd.gains"),
    ("[]", "'controllers'"), (IPD % ("9" * 401), "401 digits"), ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    (IPD % "NaN", "NaN"), (IPD % "-9.0", "controllers.ipd.gains: kp"), (IPD % "1e300", "controllers.ipd.gains"),
])
def test_a_damaged_tuned_gains_file_is_an_error_naming_it(capsys, no_compute, tmp_path, text, key):
    """Tampered files: before any folder or lock exists, one line naming the file and the key."""
    bad = tmp_path / "gains.json"
    bad.write_text(text)
    err = _cli_error(capsys, ["--tuned", str(bad), "--out", str(tmp_path / "out")])
    assert str(bad) in err and key in err
    assert not (tmp_path / "out").exists()


def _one_gb_of_memory() -> None:
    import resource

    resource.setrlimit(resource.RLIMIT_AS, (1536 * 2**20, 1536 * 2**20))


@pytest.mark.parametrize("kind", ["device", "fifo", "folder"])
def test_a_file_to_read_that_is_not_a_regular_file_is_refused_unread(tmp_path, kind):
    """``--tuned /dev/zero`` was read until the memory ran out (a size of 0 and no end), a FIFO waited for a
    writer for ever: one line, exit 2, nothing read (``baselines.io.read_file_bytes``); the same for a
    ``--vecnormalize`` statistics file. Run in a child with 1.5 GB of address space and a timeout, so that a
    regression fails here instead of exhausting the machine."""
    target = {"device": Path("/dev/zero"), "fifo": tmp_path / "fifo", "folder": tmp_path / "folder"}[kind]
    if kind == "fifo":
        os.mkfifo(target)
    elif kind == "folder":
        target.mkdir()
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = tmp_path / "out"
    bench = subprocess.run([sys.executable, "-m", "baselines.benchmark", "--tuned", str(target), "--out", str(out)],
                           env=env, capture_output=True, text=True, timeout=120, check=False,
                           preexec_fn=_one_gb_of_memory)
    lines = bench.stderr.strip().splitlines()
    assert bench.returncode == 2 and len(lines) == 1, bench.stderr
    assert lines[0].startswith(f"mecanum-bench: error: tuned-gains file {target} is not a regular file")
    assert not out.exists()
    code = ("from train.sb3_zip import read_vecnormalize\ntry:\n    read_vecnormalize(%r, obs_dim=19)\n"
            "except ValueError as e:\n    print(e)" % str(target))
    stats = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120,
                           check=False, preexec_fn=_one_gb_of_memory)
    assert stats.stdout.strip() == f"--vecnormalize {target} is not a regular file", stats.stderr


@pytest.mark.parametrize("label", ["evil\n| injected | row |", "a|b", "x" * 101, 5])
def test_a_model_label_that_would_break_the_tables_is_refused(capsys, tmp_path, label):
    import shutil

    from train.policy import read_model_config, shipped_models

    src = shipped_models()[0]
    model = tmp_path / "m.zip"
    shutil.copyfile(src, model)
    meta = read_model_config(src)
    meta["label"] = label
    (tmp_path / "m.json").write_text(json.dumps(meta))
    err = _cli_error(capsys, ["--model", str(model), "--out", str(tmp_path / "out"), *FAST])
    assert "m.json: key 'label'" in err and "printable" in err
    assert not (tmp_path / "out").exists()


def test_a_suite_named_twice_runs_once(tmp_path):
    rows, _ = run_benchmark(_entries("ipd"), suites=["paper", "paper"], n_seeds=1, duration=0.1, out=tmp_path,
                            plots=False, show_progress=False)
    assert len(rows) == 6
    assert (tmp_path / "benchmark.md").read_text().count("## Suite `paper`") == 1


def test_a_newline_in_an_argument_is_not_a_line_of_benchmark_md(tmp_path):
    """An --out (or --model) whose name holds a newline: the command in benchmark.md's header stays one line,
    in bash's $'...' quoting (it was joined as it was, so the newline started a line of its own)."""
    from baselines.io import provenance

    out = tmp_path / "a\n| injected | row |"
    origin = provenance(["mecanum-bench", "--out", str(out)])
    assert origin["command"] == f"mecanum-bench --out $'{tmp_path}/a\\n| injected | row |'"
    run_benchmark(_entries("ipd"), suites=["paper"], n_seeds=1, duration=0.1, out=out, plots=False,
                  show_progress=False, origin=origin)
    lines = (out / "benchmark.md").read_text().splitlines()
    assert not [line for line in lines if line.startswith("| injected")]
    assert f"- command: {origin['command']}" in lines


@pytest.mark.parametrize("args", [["--policies", "iPDSMC (paper)", "iPD (tuned)"], ["--out", "a b/it's $HOME"],
                                  ["--out", "x\ny", "--model", "tab\there", "é"], ["--name", ""],
                                  ["--out", "a\x85b", "--name", "x\udcffy"]])  # a C1 control; a non-UTF-8 byte
def test_a_recorded_command_pastes_back_as_the_same_arguments(args):
    """The command a results file records is what bash reads back as the same words (a label with a
    space, a quote, a $, a newline), so it can be pasted to rerun."""
    from baselines.io import provenance

    command = provenance(["/usr/bin/mecanum-bench", *args])["command"]
    assert len(command.splitlines()) == 1
    for locale in ("C.UTF-8", "C"):  # bash reads \u escapes back only in a UTF-8 locale: none are written
        out = subprocess.run(["bash", "-c", "f() { printf '%s\\0' \"$@\"; }; f " + command], capture_output=True,
                             check=True, env={**os.environ, "LC_ALL": locale}).stdout
        assert out.decode("utf-8", "surrogateescape").split("\0")[:-1] == ["mecanum-bench", *args], locale


def test_a_second_run_on_the_same_folder_is_refused(tmp_path, capsys):
    with resume.OutputLock(tmp_path):
        with pytest.raises(ValueError, match="in use by another running benchmark"):
            run_benchmark(_entries("ipd"), suites=["paper"], n_seeds=1, duration=0.1, out=tmp_path, plots=False,
                          show_progress=False)
        assert "in use" in _cli_error(capsys, ["--policies", "ipd", "--out", str(tmp_path), *FAST])
    rows, _ = run_benchmark(_entries("ipd"), suites=["paper"], n_seeds=1, duration=0.1, out=tmp_path, plots=False,
                            show_progress=False)  # released: the folder is usable again
    assert len(rows) == 6


def _interrupted_run(tmp_path: Path, monkeypatch) -> tuple[list[PolicyEntry], dict]:
    """A run of two policies interrupted in the second: the first is kept in .partial."""
    entries = _entries("ipd", "ipdsmc")
    kw = {"suites": ["paper"], "n_seeds": 1, "duration": 0.2, "out": tmp_path, "plots": False, "show_progress": False}
    real = R.evaluate_policy_on

    def second_interrupts(entry, *a, **k):
        if entry.label == "iPDSMC (paper)":
            raise KeyboardInterrupt
        return real(entry, *a, **k)

    monkeypatch.setattr(R, "evaluate_policy_on", second_interrupts)
    with pytest.raises(KeyboardInterrupt):
        run_benchmark(entries, **kw)
    monkeypatch.setattr(R, "evaluate_policy_on", real)
    return entries, kw


@pytest.mark.parametrize("damage", ["garbage", "empty rows", "truncated npz", "no npz"])
def test_a_damaged_resume_file_is_recomputed_with_a_warning(tmp_path, monkeypatch, damage):
    entries, kw = _interrupted_run(tmp_path, monkeypatch)
    js = next((tmp_path / ".partial").glob("*.json"))
    npz = js.with_suffix(".npz")
    if damage == "garbage":
        js.write_text("{garbage")
    elif damage == "empty rows":
        js.write_text(json.dumps({"key": js.stem, "rows": []}))
    elif damage == "truncated npz":
        npz.write_bytes(npz.read_bytes()[:100])
    else:
        npz.unlink()
    with pytest.warns(RuntimeWarning, match="damaged resume file"):
        rows, _ = run_benchmark(entries, **kw)
    assert len(rows) == 12 and {r["policy"] for r in rows} == {"iPD (paper)", "iPDSMC (paper)"}


def test_resume_state_is_plain_data(tmp_path, monkeypatch):
    _interrupted_run(tmp_path, monkeypatch)
    files = sorted((tmp_path / ".partial").iterdir())
    assert [f.suffix for f in files] == [".json", ".npz"]
    json.loads(files[0].read_text())
    with np.load(files[1], allow_pickle=False) as z:  # object arrays would need pickle: refused here
        assert all(z[k].dtype != object for k in z.files)


def test_the_resume_key_follows_the_code_and_the_model_file(tmp_path, monkeypatch):
    model = tmp_path / "m.zip"
    model.write_bytes(b"one")
    entry = PolicyEntry("m", lambda dt, ov: None, {"model": str(model)})
    kw = {"suites": ["paper"], "n_seeds": 1, "duration": 1.0}
    k1 = resume.entry_key(entry, **kw)
    assert resume.entry_key(entry, **kw) == k1
    model.write_bytes(b"two")
    k2 = resume.entry_key(entry, **kw)
    assert k2 != k1
    monkeypatch.setattr(resume, "code_version", lambda extra=(): "other code")
    assert resume.entry_key(entry, **kw) != k2
    assert resume.entry_key(entry, **dict(kw, duration=2.0)) != k2


def test_stale_results_of_other_code_are_not_reused(tmp_path, monkeypatch):
    entries, kw = _interrupted_run(tmp_path, monkeypatch)
    monkeypatch.setattr(resume, "code_version", lambda extra=(): "edited sources")
    calls = []
    real = R.evaluate_policy_on
    monkeypatch.setattr(R, "evaluate_policy_on", lambda e, *a, **k: calls.append(e.label) or real(e, *a, **k))
    run_benchmark(entries, **kw)
    assert calls == ["iPD (paper)", "iPDSMC (paper)"]


def test_a_broken_model_breaks_only_its_own_row(tmp_path, monkeypatch):
    truncated = tmp_path / "broken.zip"
    truncated.write_bytes(b"PK\x03\x04 truncated")

    def make(dt, overrides):
        raise ValueError(f"model file {truncated} is truncated")

    monkeypatch.setattr(pol, "discovered_policies", lambda: [PolicyEntry("broken", make, {"model": str(truncated)})])
    entries = default_policies(tuned_file=None, discover=True)
    assert "broken" in [e.label for e in entries]  # listed without opening the file
    assert cli.main(["--policies", "iPD (paper)", "--out", str(tmp_path / "out"), *FAST]) == 0
    with pytest.raises(ValueError, match="truncated"):
        run_benchmark(select_policies(entries, ["broken"]), suites=["paper"], n_seeds=1, duration=0.1,
                      out=tmp_path / "b", plots=False, show_progress=False)


def test_every_output_records_its_provenance(tmp_path):
    run_benchmark(_entries("ipd"), suites=["paper"], n_seeds=1, duration=0.1, out=tmp_path, plots=False,
                  show_progress=False, origin={"command": "probe", "git_revision": "abc", "git_dirty": True,
                                               "versions": {"numpy": np.__version__}})
    prov = json.loads((tmp_path / "benchmark.provenance.json").read_text())
    assert prov["command"] == "probe" and prov["versions"]["numpy"] == np.__version__
    assert prov["files"]["benchmark.csv"] == file_sha256(tmp_path / "benchmark.csv")
    md = (tmp_path / "benchmark.md").read_text()
    assert "- command: probe" in md and "git abc (modified)" in md


def _bench_cmd(out: Path, duration: str) -> tuple[list[str], dict[str, str]]:
    """A real ``python -m baselines.benchmark`` of 4 controllers on the paper suite with 2 jobs."""
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [sys.executable, "-m", "baselines.benchmark", "--policies", "ipd", "smc", "ipdsmc", "computed_torque",
           "--suites", "paper", "--duration", duration, "--jobs", "2", "--no-plots", "--no-progress", "--no-tuned",
           "--model", "--out", str(out)]
    return cmd, env


def _bench_until_a_policy_is_kept(out: Path, duration: str) -> tuple[subprocess.Popen, list[str], dict[str, str]]:
    """:func:`_bench_cmd` started, once its first policy is kept."""
    cmd, env = _bench_cmd(out, duration)
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 240
    while not list((out / ".partial").glob("*.json")) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, proc.communicate()
    return proc, cmd, env


@pytest.mark.parametrize("target", ["parent", "group"])
def test_ctrl_c_keeps_finished_work_and_says_how_to_resume(tmp_path, target):
    """A real SIGINT to the parent process only, or to its process group as a terminal's Ctrl-C sends it."""
    proc, _, _ = _bench_until_a_policy_is_kept(tmp_path, "15")
    if target == "parent":
        os.kill(proc.pid, signal.SIGINT)
    else:
        os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "rerun the same command to resume" in lines[0], err
    kept = list((tmp_path / ".partial").glob("*.json"))
    assert 1 <= len(kept) < 4
    assert not (tmp_path / "benchmark.csv").exists()


def _descendants(pid: int) -> list[int]:
    """Every live (not zombie) process whose parent chain leads to ``pid``."""
    parents: dict[int, int] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            parents[int(stat.parent.name)] = int(fields[1])
    found, frontier = [], [pid]
    while frontier:
        kids = [c for c, p in parents.items() if p in frontier]
        found += kids
        frontier = kids
    return found


_KILL_DURATION = "8"  # long enough that the parent is killed with policies still running

#: The rerun, the same command line, with each evaluation logged (by label) to the file named by
#: $BENCH_EVALUATED: the forked workers inherit the wrapped method, so their evaluations are logged too.
_LOGGED_RERUN = """
import os, sys
import baselines.benchmark.run as R
from baselines.benchmark.cli import main
evaluate = R.BenchJob.evaluate
def logged(self, index, progress=None):
    with open(os.environ["BENCH_EVALUATED"], "a") as log:
        log.write(self.entries[index].label + "\\n")
    return evaluate(self, index, progress)
R.BenchJob.evaluate = logged
raise SystemExit(main(sys.argv[1:]))
"""


@pytest.fixture(scope="module")
def uninterrupted_csv(tmp_path_factory) -> bytes:
    """benchmark.csv of the killed tests' command, run to the end without interruption."""
    out = tmp_path_factory.mktemp("uninterrupted")
    cmd, env = _bench_cmd(out, _KILL_DURATION)
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stderr
    return (out / "benchmark.csv").read_bytes()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_a_killed_benchmark_leaves_no_worker_and_its_rerun_resumes(tmp_path, sig, uninterrupted_csv, still_running):
    """A real process tree (2 jobs): SIGKILL or SIGTERM of the parent once its workers run and a policy
    is kept. The workers (by pid) are gone within seconds (before, they were re-parented and ran on,
    holding ``.bench.lock``), the lock is free, and the same command again evaluates only the policies
    not kept and writes the benchmark.csv of an uninterrupted run, byte for byte."""
    proc, cmd, env = _bench_until_a_policy_is_kept(tmp_path, _KILL_DURATION)
    workers = _descendants(proc.pid)
    assert len(workers) >= 2, f"the benchmark started {len(workers)} worker process(es), not 2"
    os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == (-signal.SIGKILL if sig == signal.SIGKILL else 128 + signal.SIGTERM), err
    deadline = time.monotonic() + 10
    while still_running(workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not still_running(workers), f"workers {still_running(workers)} outlived their parent"
    kept = {json.loads(p.read_text())["rows"][0]["policy"] for p in (tmp_path / ".partial").glob("*.json")}
    assert 1 <= len(kept) < 4
    with resume.OutputLock(tmp_path):  # free: nobody holds it
        pass
    log = tmp_path / "evaluated.txt"
    again = subprocess.run([sys.executable, "-c", _LOGGED_RERUN, *cmd[3:]], env=dict(env, BENCH_EVALUATED=str(log)),
                           capture_output=True, text=True, timeout=300, check=False)
    assert again.returncode == 0, again.stderr
    evaluated = log.read_text().split("\n")[:-1]
    labels = {e.label for e in _entries("ipd", "smc", "ipdsmc", "computed_torque")}
    assert sorted(evaluated) == sorted(labels - kept)  # each missing policy once, no kept one again
    assert (tmp_path / "benchmark.csv").read_bytes() == uninterrupted_csv
    assert not (tmp_path / ".partial").exists()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_killed_worker_loses_only_its_policy_with_one_line_and_the_rerun_resumes(tmp_path, uninterrupted_csv):
    """SIGKILL of one worker (as the OOM killer sends it), the parent left alone: the other worker
    finishes the policies left, then one line names how the worker ended, exit 1; the rerun
    computes the lost policy and writes the uninterrupted run's benchmark.csv."""
    proc, cmd, env = _bench_until_a_policy_is_kept(tmp_path, _KILL_DURATION)
    workers = _descendants(proc.pid)
    assert len(workers) >= 2, f"the benchmark started {len(workers)} worker process(es), not 2"
    os.kill(workers[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=120)
    lines = err.strip().splitlines()
    assert proc.returncode == 1 and len(lines) == 1, err
    assert lines[0].startswith("mecanum-bench: error: a benchmark worker process ended (killed by SIGKILL)"), err
    assert lines[0].endswith("rerun the same command to resume"), err
    assert len(list((tmp_path / ".partial").glob("*.json"))) == 3  # the lost policy alone is missing
    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, check=False)
    assert again.returncode == 0, again.stderr
    assert (tmp_path / "benchmark.csv").read_bytes() == uninterrupted_csv


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_a_killed_sim2sim_leaves_no_worker_and_its_rerun_resumes(tmp_path, sig, still_running):
    """The same for ``python -m baselines.sim2sim --workers 2`` (the benchmark's pool, baselines.pool):
    killed after a job finished, its workers are gone within seconds and the rerun resumes from the
    cache. (It used ProcessPoolExecutor, whose workers were not bound to the parent.)"""
    pytest.importorskip("mujoco")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""),
               NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    cache = tmp_path / "cache"
    cmd = [sys.executable, "-m", "baselines.sim2sim", "--seeds", "1", "--duration", "1", "--workers", "2",
           "--out", str(tmp_path / "out"), "--cache", str(cache)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not (cache.is_dir() and any(cache.glob("*.json"))) and time.monotonic() < deadline:
            assert proc.poll() is None, proc.communicate()
            time.sleep(0.05)
        workers = _descendants(proc.pid)
        assert workers, "sim2sim started no worker process"
        os.kill(proc.pid, sig)
        proc.communicate(timeout=60)
        deadline = time.monotonic() + 10
        while still_running(workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not still_running(workers), f"workers {still_running(workers)} outlived their parent"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    kept = len(list(cache.glob("*.json")))
    again = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert again.returncode == 0, again.stderr
    assert again.stderr.count("[sim2sim]") <= len(list(cache.glob("*.json"))) - kept  # the kept jobs are not rerun
    assert (tmp_path / "out" / "sim2sim.md").is_file()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_the_watchdog_alone_ends_a_child_whose_parent_was_killed(tmp_path, still_running):
    """The portable fallback of die_with_parent (no PR_SET_PDEATHSIG): a parent killed by SIGKILL; its
    child notices the new parent pid and ends within a second."""
    child = ("import os, sys, time; from baselines.lifeline import die_with_parent; "
             "die_with_parent(int(sys.argv[1]), kernel=False, interval=0.05); "
             "open(sys.argv[2], 'w').write(str(os.getpid())); time.sleep(60)")
    parent = ("import subprocess, sys, os, time; "
              f"subprocess.Popen([sys.executable, '-c', {child!r}, str(os.getpid()), sys.argv[1]]); time.sleep(60)")
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    marker = tmp_path / "child.pid"
    proc = subprocess.Popen([sys.executable, "-c", parent, str(marker)], env=env, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not (marker.exists() and marker.read_text()) and time.monotonic() < deadline:
            time.sleep(0.05)
        pid = int(marker.read_text())
        assert still_running([pid])
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 5
        while still_running([pid]) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not still_running([pid])
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


def test_a_full_disk_is_one_line_naming_the_path_exit_1(full_disk):
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = full_disk / "bench"
    cmd = [sys.executable, "-m", "baselines.benchmark", "--policies", "ipd", "--suites", "paper", "--duration", "0.5",
           "--jobs", "1", "--no-plots", "--no-progress", "--no-tuned", "--model", "--out", str(out)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300, check=False)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 1, res.stderr
    assert len(lines) == 1 and lines[0].startswith("mecanum-bench: error: No space left on device: ")
    assert str(out) in lines[0]
