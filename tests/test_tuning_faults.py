"""Faults of tuning runs: Ctrl-C, hang-up and SIGKILL of real worker processes and of their parent,
dead workers' RUNNING trials, leftover workers beside a rerun. Every study must end with exactly
``--trials`` finished trials, none duplicated, none lost, and no worker may outlive its parent.

The process tests run real ``python -m tuning`` trees on tiny episodes (1 episode of 1 s), a few
seconds each.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import optuna
import pytest
from optuna.trial import TrialState

from tuning.config import TuneConfig
from tuning.liveness import OWNER_KEY, fail_running, owner, owner_alive, recover_stale
from tuning.objective import EvalSpec
from tuning.storage import STORAGE_ENV, open_storage
from tuning.study import open_study, study_counts
from tuning.worker import run_worker
from tuning.workers import worker_command, worker_environment

pytestmark = [pytest.mark.skipif(not sys.platform.startswith("linux"), reason="process tests read /proc"),
              pytest.mark.filterwarnings("ignore:Heartbeat of storage is supposed to be used:UserWarning")]
optuna.logging.set_verbosity(optuna.logging.WARNING)

ROOT = Path(__file__).resolve().parent.parent
TINY = ["--episodes", "1", "--duration", "1.0", "--report-every", "0.5", "--no-holdout", "--no-plots",
        "--no-progress", "--batch", "1"]


def _argv(db: Path, trials: int, workers: int, *extra: str) -> list[str]:
    return [sys.executable, "-m", "tuning", "--controller", "ipd", "--trials", str(trials), "--workers", str(workers),
            "--storage", str(db), *TINY, *extra]


def _env() -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop(STORAGE_ENV, None)
    return env


def _study(db: Path, name: str = "ipd") -> optuna.Study:
    return optuna.load_study(study_name=name, storage=open_storage(str(db)))


def _wait_finished(db: Path, n: int, proc: subprocess.Popen, timeout: float = 90.0) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline:
        assert proc.poll() is None, "the run ended before it could be interrupted"
        if db.exists():
            with contextlib.suppress(Exception):
                c = study_counts(_study(db))
                if c["COMPLETE"] + c["PRUNED"] >= n:
                    return
        time.sleep(0.1)
    raise AssertionError(f"fewer than {n} finished trials after {timeout} s")


def _wait_running_owned_by(db: Path, pid: int, proc: subprocess.Popen, timeout: float = 90.0) -> None:
    """Until a RUNNING trial records ``pid`` as its owner (so that killing ``pid`` leaves it RUNNING)."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        assert proc.poll() is None, "the run ended before it could be interrupted"
        with contextlib.suppress(Exception):
            for t in _study(db).get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
                if (t.user_attrs.get(OWNER_KEY) or {}).get("pid") == pid:
                    return
        time.sleep(0.02)
    raise AssertionError(f"no RUNNING trial of worker {pid} after {timeout} s")


def _children(pid: int) -> list[int]:
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        with contextlib.suppress(OSError):
            out += [int(x) for x in (task / "children").read_text().split()]
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def _wait_gone(pids: list[int], timeout: float = 15.0) -> None:
    deadline = time.time() + timeout
    while time.time() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    assert not [p for p in pids if _alive(p)], "a worker outlived its parent"


def _check_exact(st: optuna.Study, n: int) -> None:
    trials = st.trials
    finished = [t for t in trials if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    assert len(finished) == n, study_counts(st)
    assert not [t for t in trials if t.state == TrialState.RUNNING]
    assert len({tuple(sorted(t.params.items())) for t in finished}) == n  # none duplicated


def _worker_pids(parent: int, timeout: float = 30.0) -> list[int]:
    deadline = time.time() + timeout
    while time.time() < deadline:
        kids = _children(parent)
        with contextlib.suppress(OSError):  # a child that has not yet exec'd still shows the parent's argv
            if len(kids) == 2 and all(b"--worker-only" in Path(f"/proc/{k}/cmdline").read_bytes() for k in kids):
                return kids
        time.sleep(0.05)
    raise AssertionError(f"expected 2 workers, found {_children(parent)}")


# ------------------------------------------------------------------------------ signals to the parent

@pytest.mark.parametrize("sig", [signal.SIGINT, pytest.param(signal.SIGHUP, marks=pytest.mark.slow)],
                         ids=["SIGINT", "SIGHUP"])  # SIGHUP takes SIGTERM's path, tested with SIGINT's
def test_ctrl_c_or_hangup_stops_two_workers_and_a_plain_rerun_finishes_exactly(tmp_path, sig):
    """A real Ctrl-C (or a closed terminal) of a parent with two workers: status 130, no trial left
    RUNNING, no worker left; the same command again ends with exactly --trials finished trials."""
    db = tmp_path / "s.db"
    argv = _argv(db, 16, 2)
    proc = subprocess.Popen(argv, env=_env(), stderr=subprocess.PIPE, text=True)
    workers = _worker_pids(proc.pid)
    for pid in workers:  # the storage URL reached them through the environment, not their command line
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().decode()
        assert str(db) not in cmdline and "--storage" not in cmdline
        assert f"{STORAGE_ENV}=sqlite:///{db}" in Path(f"/proc/{pid}/environ").read_bytes().decode()
    _wait_finished(db, 2, proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Run the same command again" in err and "Traceback" not in err
    _wait_gone(workers, timeout=5)
    c = study_counts(_study(db))
    assert c["RUNNING"] == 0 and 2 <= c["COMPLETE"] + c["PRUNED"] < 16
    rerun = subprocess.run(argv, env=_env(), capture_output=True, text=True, timeout=180, check=False)
    assert rerun.returncode == 0, rerun.stderr
    _check_exact(_study(db), 16)


def test_sigkill_of_a_worker_then_of_the_parent_and_a_plain_rerun_finishes_exactly(tmp_path):
    """SIGKILL of one worker (its trial stays RUNNING), then SIGKILL of the parent: the other worker
    fails the dead one's trial and goes on, then dies with its parent (PR_SET_PDEATHSIG); a plain
    rerun ends with exactly --trials finished trials."""
    db = tmp_path / "s.db"
    argv = _argv(db, 40, 2)  # enough that the parent dies before the survivor has run them all
    proc = subprocess.Popen(argv, env=_env(), stderr=subprocess.PIPE, text=True)
    workers = _worker_pids(proc.pid)
    _wait_finished(db, 2, proc)
    _wait_running_owned_by(db, workers[0], proc)  # killed between two trials it would leave nothing RUNNING
    os.kill(workers[0], signal.SIGKILL)
    done_at_kill = study_counts(_study(db))["COMPLETE"]
    _wait_finished(db, done_at_kill + 2, proc)  # the survivor keeps working
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    _wait_gone(workers, timeout=10)
    st = _study(db)
    c = study_counts(st)
    assert c["COMPLETE"] + c["PRUNED"] < 40
    rerun = subprocess.run(argv, env=_env(), capture_output=True, text=True, timeout=180, check=False)
    assert rerun.returncode == 0, rerun.stderr
    st = _study(db)
    _check_exact(st, 40)
    assert c["FAIL"] + c["RUNNING"] >= 1  # the killed worker's trial, failed by the survivor or the rerun


def test_a_leftover_worker_beside_a_rerun_does_not_overshoot(tmp_path):
    """Three processes ask batches of 3 from one study at once: exactly --trials finish."""
    db = tmp_path / "s.db"
    open_study(TuneConfig(controller="ipd", storage=str(db), eval=EvalSpec(episodes=1, duration=1.0,
                                                                           report_every=0.5), trials=10, batch=3))
    leftover = subprocess.Popen(_argv(db, 10, 1, "--worker-only", "--worker-index", "7", "--batch", "3"),
                                env=_env(), stderr=subprocess.PIPE, text=True)
    run = subprocess.run(_argv(db, 10, 2, "--batch", "3"), env=_env(), capture_output=True, text=True, timeout=180,
                         check=False)
    leftover.communicate(timeout=60)
    assert run.returncode == 0 and leftover.returncode == 0, run.stderr
    st = _study(db)
    _check_exact(st, 10)
    extra = [t for t in st.trials if t.state == TrialState.FAIL]
    assert all(t.user_attrs.get("over_budget") for t in extra)  # refused before any evaluation


# ------------------------------------------------------------------------------- dead workers' trials

def _cfg(tmp_path: Path, **kw) -> TuneConfig:
    base = {"controller": "ipd", "trials": 3, "batch": 1, "storage": str(tmp_path / "s.db"),
            "eval": EvalSpec(episodes=1, duration=0.3, report_every=0.1), "progress": False,
            "heartbeat": 1, "grace_period": 2}
    base.update(kw)
    return TuneConfig(**base)


def _dead_owner() -> dict:
    child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        info = {"machine": owner()["machine"], "pid": child.pid,
                "start": Path(f"/proc/{child.pid}/stat").read_text().rsplit(")", 1)[1].split()[19]}
        assert owner_alive(info) is True
    finally:
        child.kill()
        child.wait()
    assert owner_alive(info) is False
    return info


def test_running_trials_of_dead_workers_are_failed_and_rerun_to_the_exact_total(tmp_path):
    cfg = _cfg(tmp_path)
    storage = open_storage(cfg.storage, heartbeat=cfg.heartbeat, grace_period=cfg.grace_period)
    study = open_study(cfg, storage)
    dead = study.ask()  # the paper's trial 0, owned by a process that no longer exists
    dead.set_user_attr(OWNER_KEY, _dead_owner())
    mine = study.ask()
    mine.set_user_attr(OWNER_KEY, owner())  # alive: kept
    unowned = study.ask()  # never claimed; stale only after the grace period
    assert recover_stale(study, grace_period=60) == [dead.number]
    assert recover_stale(study, grace_period=0.0) == [unowned.number]
    study.tell(mine, state=TrialState.FAIL)
    messages: list[str] = []
    assert run_worker(cfg, storage, on_message=messages.append) == 3
    _check_exact(optuna.load_study(study_name=cfg.name, storage=storage), 3)
    assert [t.state.name for t in study.trials[:3]] == ["FAIL", "FAIL", "FAIL"]


def test_a_worker_waits_for_trials_running_elsewhere_and_recovers_them_by_heartbeat(tmp_path, monkeypatch):
    """A trial RUNNING on "another machine": the worker waits (saying so, naming --fail-running), and
    once its heartbeat is older than the grace period, fails it and runs the budget."""
    import tuning.worker as tw

    monkeypatch.setattr(tw, "_WAIT_NOTICE", 0.0)
    cfg = _cfg(tmp_path, trials=1)
    storage = open_storage(cfg.storage, heartbeat=cfg.heartbeat, grace_period=cfg.grace_period)
    study = open_study(cfg, storage)
    remote = study.ask()
    remote.set_user_attr(OWNER_KEY, {"machine": "elsewhere/0", "pid": 1, "start": "1"})
    sid = storage.get_study_id_from_name(cfg.name)
    storage.record_heartbeat(storage.get_trial_id_from_study_id_trial_number(sid, remote.number))
    messages: list[str] = []
    t0 = time.time()
    assert run_worker(cfg, storage, on_message=messages.append, poll=0.2) == 1
    assert time.time() - t0 >= cfg.grace_period
    assert any("--fail-running" in m for m in messages) and any("FAIL" in m for m in messages)
    st = optuna.load_study(study_name=cfg.name, storage=storage)
    assert [t.state.name for t in st.trials] == ["FAIL", "COMPLETE"]


def test_fail_running_clears_every_running_trial(tmp_path):
    cfg = _cfg(tmp_path)
    study = open_study(cfg)
    for _ in range(2):
        study.ask().set_user_attr(OWNER_KEY, owner())
    assert fail_running(study) == 2 and study_counts(study)["RUNNING"] == 0


def test_worker_command_never_holds_the_password(tmp_path):
    cfg = TuneConfig(controller="ipd", storage="postgresql://tuner:s3cret@db.example:5432/mecanum")
    assert not any("s3cret" in a for a in worker_command(cfg, worker_index=0))
    assert worker_environment(cfg)[STORAGE_ENV] == "postgresql://tuner:s3cret@db.example:5432/mecanum"


@pytest.mark.postgres
def test_workers_on_postgresql_get_the_url_with_its_password_only_through_the_environment(tmp_path):
    import uuid

    from sqlalchemy.engine import make_url

    url = os.environ.get("MECANUM_PG_URL")
    if not url:
        pytest.skip("MECANUM_PG_URL is not set (.ci/run starts a PostgreSQL server and sets it)")
    name = f"ci-{uuid.uuid4().hex[:8]}"
    env = dict(_env(), **{STORAGE_ENV: url})
    argv = [sys.executable, "-m", "tuning", "--controller", "ipd", "--trials", "6", "--workers", "2",
            "--study-name", name, *TINY]
    proc = subprocess.Popen(argv, env=env, stderr=subprocess.PIPE, text=True)
    try:
        secret = make_url(url).password
        for pid in _worker_pids(proc.pid):
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().decode()
            assert url not in cmdline and "--storage" not in cmdline
            assert not secret or secret not in cmdline
        _, err = proc.communicate(timeout=180)
        assert proc.returncode == 0, err
        assert not secret or secret not in err
        _check_exact(optuna.load_study(study_name=name, storage=open_storage(url)), 6)
    finally:
        if proc.poll() is None:
            proc.kill()
        with contextlib.suppress(KeyError):
            optuna.delete_study(study_name=name, storage=open_storage(url))


def test_a_full_disk_under_the_plots_is_one_line_naming_the_file_exit_1(full_disk, tmp_path):
    """A real full filesystem under --plots-dir (the plots are drawn in a forked child): one line naming the
    file, exit 1 (it was the child's TaskFailed traceback); the trials are in the storage and the tuned
    gains are written to --output all the same (a full plots folder used to block them)."""
    (full_disk / "fill").write_bytes(b"\0" * (os.statvfs(full_disk).f_bavail * os.statvfs(full_disk).f_frsize - 4096))
    db = tmp_path / "s.db"
    argv = [a for a in _argv(db, 2, 1) if a not in ("--no-plots", "--no-holdout")]
    proc = subprocess.run([*argv, "--holdout-episodes", "1", "--top", "1", "--output", str(tmp_path / "tuned.json"), "--plots-dir",
                           str(full_disk / "plots")], env=_env(), capture_output=True, text=True, timeout=300,
                          check=False)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1, proc.stderr
    assert lines[-1].startswith(f"mecanum-tune: error: No space left on device: {full_disk / 'plots' / 'ipd'}/")
    assert "Traceback" not in proc.stderr
    assert len(_study(db).get_trials(states=(optuna.trial.TrialState.COMPLETE,))) == 2
    from baselines.policies import load_checked_gains

    assert "ipd" in load_checked_gains(tmp_path / "tuned.json")
    assert "wrote ipd to" in proc.stdout


def test_a_full_disk_under_the_storage_is_one_line_exit_1(full_disk):
    """A real full filesystem under the SQLite storage: one line naming the storage and the cause, exit 1
    (it used to be Optuna's StorageInternalError chain of three tracebacks)."""
    db = full_disk / "s.db"
    proc = subprocess.run([*_argv(db, 4, 1), "--output", str(full_disk / "tuned.json")], env=_env(),
                          capture_output=True, text=True, timeout=300, check=False)
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 1, proc.stderr
    assert len(lines) == 1 and lines[0].startswith(f"mecanum-tune: error: cannot write to --storage sqlite:///{db}")
    assert "disk is full" in lines[0]
