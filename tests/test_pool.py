"""baselines.pool.ForkPool: tasks in forked workers, results as they finish, failures named by task,
the parent helping, Ctrl-C left to the parent, and workers that die with their parent (real process trees)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from baselines.pool import ForkPool, TaskFailed, WorkersGone

ROOT = Path(__file__).resolve().parents[1]


def _square_with_pid(x):
    return x * x, os.getpid()


def _wait_until(cond, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        time.sleep(0.02)
    return cond()


def test_every_task_runs_once_in_another_process_and_tasks_are_not_pickled():
    tasks = [lambda k=k: k for k in range(10)]  # closures: a queue could not pickle them
    with ForkPool(lambda f: _square_with_pid(f()), tasks, 3) as pool:
        got = dict(pool.results(poll=0.05))
        assert len(pool.pids) == 3 and pool.left == 0
    assert {i: v for i, (v, _) in got.items()} == {i: i * i for i in range(10)}
    assert os.getpid() not in {pid for _, pid in got.values()}


def _gated(args):
    """Task 0 waits for the gate file, which the test creates only once task 1's result is back."""
    index, gate = args
    if index == 0:
        while not os.path.exists(gate):
            time.sleep(0.01)
    return index


def test_results_come_as_they_finish_with_their_task_index(tmp_path):
    gate = tmp_path / "gate"
    with ForkPool(_gated, [(0, gate), (1, gate)], 2) as pool:
        first = pool.next_result(30.0)
        assert first == (1, 1)  # task 0 cannot finish before: it waits for the gate
        assert pool.next_result(None) is None and pool.left == 1
        gate.touch()
        assert list(pool.results(poll=0.05)) == [(0, 0)]


def test_the_parent_takes_tasks_from_the_same_queue():
    with ForkPool(_square_with_pid, list(range(6)), 1, parent_takes=True) as pool:
        mine = []
        while (item := pool.take()) is not None:
            assert item[1] == item[0]  # (index, task)
            mine.append(item[0])
            if len(mine) == 2:
                break
        got = dict(pool.results(poll=0.05))
    assert set(mine).isdisjoint(got) and set(mine) | set(got) == set(range(6))


def test_take_ends_with_none_for_good_and_needs_parent_takes():
    with ForkPool(_square_with_pid, [1], 1, parent_takes=True) as pool:
        while pool.take() is not None:
            pass
        assert pool.take() is None  # not a wait for a stop mark that will never come
    with ForkPool(_square_with_pid, [1], 1) as pool, pytest.raises(RuntimeError, match="parent_takes"):
        pool.take()


def _fail_on_three(x):
    if x == 3:
        raise ValueError("three")
    return x


def test_a_failing_task_is_named_by_its_index():
    with ForkPool(_fail_on_three, [1, 2, 3], 2, what="the squarer") as pool:
        with pytest.raises(TaskFailed, match="the squarer failed: ValueError: three") as exc:
            list(pool.results(poll=0.05))
    assert exc.value.index == 2 and exc.value.detail == "ValueError: three"


def _write_to_a_full_disk(x):
    import errno

    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), Path("/full") / f"{x}.png")


def test_a_tasks_os_error_is_raised_again_with_its_errno_and_path():
    """A full disk in a worker is an OSError in the parent, with the file's path, so that the command's one-line
    handler names it (it was a TaskFailed, a RuntimeError: mecanum-tune's plots on a full disk were a traceback)."""
    import errno

    with ForkPool(_write_to_a_full_disk, [7], 1) as pool:
        with pytest.raises(OSError) as exc:
            list(pool.results(poll=0.05))
    assert exc.value.errno == errno.ENOSPC and exc.value.filename == "/full/7.png"
    assert not isinstance(exc.value, TaskFailed)


def test_a_result_that_cannot_be_pickled_is_a_failure_of_its_task():
    with ForkPool(lambda x: (lambda: x) if x else x, [0, 1], 1) as pool:
        with pytest.raises(TaskFailed, match="(P|p)ickl") as exc:
            list(pool.results(poll=0.05))
    assert exc.value.index == 1


def _exit(x):
    os._exit(5)


def _kill_self(x):
    os.kill(os.getpid(), signal.SIGKILL)


@pytest.mark.parametrize(("fn", "ending"), [(_exit, "exit status 5"), (_kill_self, "killed by SIGKILL")])
def test_workers_that_all_died_are_reported_with_how_they_ended(fn, ending):
    with ForkPool(fn, [1, 2, 3], 2, what="a squarer") as pool, pytest.raises(
            WorkersGone, match=rf"^a squarer ended \({ending}\) with 3 task\(s\) left and no worker to run them$"):
        list(pool.results(poll=0.05))


def _kill_self_on_one(x):
    if x == 1:
        _kill_self(x)
    return x


def test_the_other_workers_finish_the_queue_before_a_lost_task_is_reported():
    """One worker killed: its task is lost, the other worker still runs every task left, whose
    results come back before WorkersGone (the benchmark keeps them)."""
    got = []
    with ForkPool(_kill_self_on_one, [1, 2, 3, 4], 2) as pool, pytest.raises(
            WorkersGone, match=r"\(killed by SIGKILL\) with 1 task"):
        for _, x in pool.results(poll=0.05):
            got.append(x)
    assert sorted(got) == [2, 3, 4]


@pytest.mark.parametrize("n", [0, -1, True, 1.0, "2"])
def test_a_bad_worker_count_is_refused_before_any_fork(n):
    with pytest.raises(ValueError, match="n_workers must be an int >= 1"):
        ForkPool(_exit, [1], n)


def test_close_ends_a_running_worker_and_is_idempotent(still_running):
    pool = ForkPool(time.sleep, [60], 1)
    pids = pool.pids
    assert still_running(pids)
    pool.close()
    assert not still_running(pids)
    pool.close()


def _started_then_gated(args):
    marks, gate = args
    (marks / str(os.getpid())).touch()
    while not gate.exists():
        time.sleep(0.01)
    return os.getpid()


@pytest.mark.parametrize("maker", ["main thread", "helper thread"])
def test_workers_ignore_sigint_and_finish_their_task(tmp_path, maker):
    """Ctrl-C is the parent's to act on: a SIGINT that reaches the workers (a terminal sends it to the
    whole process group) does not end their task, also for a pool made from a helper thread (where
    the parent cannot block SIGINT around the fork)."""
    gate, marks = tmp_path / "gate", tmp_path / "marks"
    marks.mkdir()
    made: list[ForkPool] = []

    def make() -> None:
        made.append(ForkPool(_started_then_gated, [(marks, gate)] * 2, 2))

    if maker == "main thread":
        make()
    else:
        t = threading.Thread(target=make)
        t.start()
        t.join()
    with made[0] as pool:
        assert _wait_until(lambda: len(list(marks.iterdir())) == 2, 30)
        for pid in pool.pids:
            os.kill(pid, signal.SIGINT)
        time.sleep(0.2)
        gate.touch()
        got = sorted(pid for _, pid in pool.results(poll=0.05))
    assert got == sorted(pool.pids)


_PARENT = """
import os, sys, threading, time
from baselines.pool import ForkPool

def make():
    pool = ForkPool(time.sleep, [60, 60, 60], 2)
    open(sys.argv[1] + ".tmp", "w").write(" ".join(map(str, pool.pids)))
    os.replace(sys.argv[1] + ".tmp", sys.argv[1])
    with pool:
        list(pool.results())

try:
    if sys.argv[2] == "helper thread":
        t = threading.Thread(target=make, daemon=True)
        t.start()
        while t.is_alive():
            t.join(0.05)
    else:
        make()
except KeyboardInterrupt:
    print("stopped", file=sys.stderr)
    raise SystemExit(130)
"""


def _parent_with_workers(tmp_path: Path, maker: str, still_running) -> tuple[subprocess.Popen, list[int]]:
    """A real process tree: a Python parent whose ForkPool of 2 workers runs 60-s tasks."""
    marker = tmp_path / "pids"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-c", _PARENT, str(marker), maker], env=env, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    if not _wait_until(marker.exists, 30):
        proc.kill()
        pytest.fail(f"the parent started no pool: {proc.communicate()[1]}")
    pids = [int(p) for p in marker.read_text().split()]
    assert len(pids) == 2 and still_running(pids) == pids
    return proc, pids


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("maker", ["main thread", "helper thread"])
def test_workers_die_when_their_parent_is_killed(tmp_path, maker, still_running):
    """SIGKILL of the parent, which can clean nothing up: the kernel's PR_SET_PDEATHSIG (a pool made
    in the main thread) or the watchdog alone (a pool made in a helper thread, whose end would fire
    PR_SET_PDEATHSIG early) ends the workers within seconds instead of leaving them re-parented."""
    proc, pids = _parent_with_workers(tmp_path, maker, still_running)
    try:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        assert _wait_until(lambda: not still_running(pids), 5), f"workers {still_running(pids)} outlived their parent"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_of_the_process_group_stops_the_parent_which_ends_its_workers(tmp_path, still_running):
    """A terminal's Ctrl-C (SIGINT to the whole group): the parent alone acts on it (its
    KeyboardInterrupt, once), the pool's exit terminates the workers, and no worker prints a traceback."""
    proc, pids = _parent_with_workers(tmp_path, "main thread", still_running)
    try:
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 130 and err.strip() == "stopped", err
        assert _wait_until(lambda: not still_running(pids), 5), f"workers {still_running(pids)} outlived the interrupt"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
