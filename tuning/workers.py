"""Local worker processes (``--workers N``): start them, watch them, stop them; they never outlive the parent.

- The storage URL reaches the workers through the environment (:data:`tuning.storage.STORAGE_ENV`),
  never their command line, which ``ps`` shows to every user of the machine.
- Each worker runs in its own session (a terminal's Ctrl-C or hang-up reaches only the parent, which
  forwards SIGTERM once) and is bound to the parent by :func:`bind_to_parent`: Linux's
  ``PR_SET_PDEATHSIG`` sends it SIGTERM when the parent dies (even by SIGKILL), and a watchdog
  thread checks the parent pid every half second (other systems, or a parent that died before the
  worker started). A worker stopped this way tells its unfinished trials FAIL and exits.
- No quotas: every worker runs until the study holds ``--trials`` finished trials
  (:func:`tuning.worker.run_worker`), so the others finish the budget of one that died.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import optuna

from baselines.lifeline import die_with_parent
from baselines.threads import one_thread_env

from .config import TuneConfig, TuneError
from .storage import STORAGE_ENV, open_storage, resolve_storage_url
from .study import finished_count, open_study

__all__ = ["PARENT_ENV", "WorkerError", "bind_to_parent", "run_local_workers", "worker_command", "worker_environment"]

#: Environment variable with the parent's pid, set for local workers.
PARENT_ENV = "MECANUM_TUNE_PARENT"
_PACKAGE_ROOT = Path(__file__).resolve().parent.parent  # the folder that holds the tuning package


class WorkerError(RuntimeError):
    """A local worker exited with an error or was killed (its own message, if any, was shown)."""


def worker_command(cfg: TuneConfig, *, worker_index: int) -> list[str]:
    """The ``python -m tuning`` command line of one local worker of ``cfg`` (without the storage URL).

    Its arguments are :func:`tuning.cli.worker_argv`: derived from the parser's declarations.
    """
    from .cli import worker_argv

    return [sys.executable, "-m", "tuning", *worker_argv(cfg, worker_index=worker_index)]


def worker_environment(cfg: TuneConfig) -> dict[str, str]:
    """The environment of a local worker: the storage URL, the parent's pid, one thread per process."""
    env = dict(os.environ)
    one_thread_env(env)
    env["PYTHONPATH"] = os.pathsep.join([str(_PACKAGE_ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    env[STORAGE_ENV] = resolve_storage_url(cfg.storage)
    env[PARENT_ENV] = str(os.getpid())
    return env


def _describe(rc: int) -> str:
    if rc < 0:
        with contextlib.suppress(ValueError):
            return f"was killed by {signal.Signals(-rc).name}"
    return f"exited with status {rc}"


def run_local_workers(cfg: TuneConfig, storage: optuna.storages.BaseStorage | None = None,
                      on_progress: Callable[[int], None] | None = None, poll: float = 2.0, *,
                      on_message: Callable[[str], None] | None = None) -> list[int]:
    """Start up to ``cfg.workers`` worker processes on this machine, all on ``cfg``'s storage; wait for them.

    Worker ``i`` seeds its sampler with ``seed + worker_index + i``. Ctrl-C, SIGTERM or SIGHUP of this
    process (as KeyboardInterrupt) is forwarded to every worker as SIGTERM: each tells its
    unfinished trials FAIL and exits; then KeyboardInterrupt propagates. No worker is left running
    when this function returns or raises.

    A worker that fails or is killed while the others fill the study is reported through
    ``on_message``; if the study is left short of ``cfg.trials``, :class:`WorkerError` is raised.

    Returns:
        The pids of the workers (all of them have exited).

    Raises:
        WorkerError: A worker failed or was killed and the study is short; the message names the
            worker and the study's count.
    """
    storage = storage if storage is not None else open_storage(cfg.storage, heartbeat=cfg.heartbeat,
                                                               grace_period=cfg.grace_period)
    study = open_study(cfg, storage)  # create (and sign, and enqueue trial 0) before the workers start
    start = finished_count(study)
    n = min(cfg.workers, cfg.trials - start)
    if n <= 0:
        return []
    env = worker_environment(cfg)
    procs: list[subprocess.Popen[bytes]] = []
    try:
        for i in range(n):
            procs.append(subprocess.Popen(worker_command(cfg, worker_index=cfg.worker_index + i), env=env,
                                          start_new_session=True))
        _watch(procs, study, start, on_progress, poll)
    except KeyboardInterrupt:
        _stop(procs, signal.SIGTERM, wait=60.0)
        raise
    finally:
        _stop(procs, signal.SIGKILL, wait=5.0)  # only workers still alive after an unexpected error
    bad = [f"worker #{cfg.worker_index + i} (pid {p.pid}) {_describe(p.returncode)}"
           for i, p in enumerate(procs) if p.returncode != 0]
    if bad:
        have = finished_count(study)
        msg = f"{'; '.join(bad)}; study {cfg.name!r} has {have} of {cfg.trials} finished trials"
        if have < cfg.trials:
            raise WorkerError(msg + ": rerun the same command to continue")
        if on_message is not None:
            on_message(msg + " (the other workers ran its share)")
    return [p.pid for p in procs]


def _watch(procs: list[subprocess.Popen[bytes]], study: optuna.Study, start: int,
           on_progress: Callable[[int], None] | None, poll: float) -> None:
    """Wait for the workers; count the study's finished trials every ``poll`` s and once at the end.

    A count reads every unfinished trial of the study from the storage, so it is done only as often
    as a progress bar needs; the workers' exits are noticed within 0.1 s.
    """
    last = start
    next_count = time.monotonic() + poll
    while True:
        alive = any(p.poll() is None for p in procs)
        if on_progress is not None and (not alive or time.monotonic() >= next_count):
            next_count = time.monotonic() + poll
            now = finished_count(study)
            if now != last:
                on_progress(now - last)
                last = now
        if not alive:
            return
        time.sleep(min(poll, 0.1))


def _stop(procs: list[subprocess.Popen[bytes]], sig: signal.Signals, *, wait: float) -> None:
    for p in procs:  # SIGTERM, not SIGINT: a worker started in the background may ignore SIGINT
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                p.send_signal(sig)
    deadline = time.monotonic() + wait
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def bind_to_parent(parent: int, *, interval: float = 0.5, grace: float = 60.0) -> None:
    """Make this process receive SIGTERM when process ``parent`` dies (a local worker calls it first).

    :func:`baselines.lifeline.die_with_parent`: Linux's ``prctl(PR_SET_PDEATHSIG, SIGTERM)`` plus a
    daemon thread that checks ``os.getppid()`` every ``interval`` s; if the worker has not exited
    ``grace`` s after its SIGTERM, the thread ends it. A parent that already died is caught by the
    first check.

    Raises:
        TuneError: ``parent`` is not a pid.
    """
    if parent < 1:
        raise TuneError(f"{PARENT_ENV} must be a process id >= 1, got {parent}")
    die_with_parent(parent, signum=signal.SIGTERM, interval=interval, grace=grace, name="mecanum-tune-parent-watchdog")
