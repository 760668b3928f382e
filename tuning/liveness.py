"""Which running trials still have a live worker: owners, heartbeats and stale-trial recovery.

A worker killed with SIGKILL (or a machine that went away) leaves its trials RUNNING. Three signs
tell a rerun that such a trial is dead, so that it is marked FAIL (FAIL trials do not count toward
``--trials``) and the budget is run again:

1. **Owner gone** (same machine): every trial records its worker as the user attribute ``owner``
   (host, boot id, pid, process start time); if that process no longer exists, the trial is dead
   at once.
2. **Heartbeat stale** (any machine): each worker records a heartbeat for its running trials every
   ``heartbeat`` seconds (:class:`Heartbeat`, Optuna's RDB heartbeat table); a trial without one
   for ``grace_period`` seconds is failed by Optuna's :func:`optuna.storages.fail_stale_trials`.
3. **Never owned**: a running trial with neither, older than ``grace_period`` (a worker killed in
   the instant between asking a trial and recording its owner).

:func:`fail_running` marks every RUNNING trial FAIL (``--fail-running``), for when no worker is alive
and one does not want to wait for the grace period.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import os
import socket
import threading
import warnings
from collections.abc import Iterable
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING, Any

import optuna
from optuna.trial import FrozenTrial, TrialState

from baselines.lifeline import STOP_SIGNALS, quiet_thread

if TYPE_CHECKING:  # typing.Self is Python 3.11+; the annotations are strings (postponed evaluation)
    from typing import Self

__all__ = ["OWNER_KEY", "STOP_SIGNALS", "Heartbeat", "fail_running", "owner", "owner_alive", "quiet_thread",
           "recover_stale"]

OWNER_KEY = "owner"
@lru_cache(maxsize=1)
def _machine() -> str:
    boot = ""
    with contextlib.suppress(OSError):
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    return f"{socket.gethostname()}/{boot}"


def _start_time(pid: int) -> str | None:
    """The process's start time in clock ticks since boot (Linux), which tells a reused pid apart.

    None if there is no such process or it has exited (a zombie waiting for its parent's ``wait``).
    """
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None
    return None if fields[0] in ("Z", "X") else fields[19]


def owner() -> dict[str, Any]:
    """This process as the owner of a trial: ``{"machine", "pid", "start"}``."""
    return {"machine": _machine(), "pid": os.getpid(), "start": _start_time(os.getpid())}


def owner_alive(info: Any) -> bool | None:
    """Whether the owner recorded by :func:`owner` is alive: True, False, or None (another machine, unknown)."""
    if not isinstance(info, dict) or info.get("machine") != _machine() or not isinstance(info.get("pid"), int):
        return None
    if info.get("start") is None or not Path("/proc/self/stat").exists():
        return None
    return _start_time(info["pid"]) == info["start"]


def _stale_reason(t: FrozenTrial, grace_period: float, now: _dt.datetime) -> str | None:
    info = t.user_attrs.get(OWNER_KEY)
    if info is not None:
        return "its worker process is gone" if owner_alive(info) is False else None
    started = t.datetime_start
    if started is not None and (now - started).total_seconds() > grace_period:
        return f"no worker claimed it for {grace_period:g} s"
    return None


def recover_stale(study: optuna.Study, *, grace_period: float) -> list[int]:
    """Mark the RUNNING trials of dead workers FAIL (see the module docstring); return their numbers.

    Safe while other workers run: a live worker's trials keep their owner and heartbeat. A trial
    failed by mistake (a worker that missed ``grace_period`` of heartbeats) only costs its rerun:
    that worker's result is dropped when it tells it.
    """
    before = {t.number for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))}
    if not before:
        return []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        optuna.storages.fail_stale_trials(study)
    now = _dt.datetime.now()
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        if _stale_reason(t, grace_period, now) is not None:
            with contextlib.suppress(optuna.exceptions.UpdateFinishedTrialError):
                study.tell(t.number, state=TrialState.FAIL)
    # Only the trials that were RUNNING and are now FAIL without their own worker saying why: one that
    # finished meanwhile (COMPLETE, PRUNED) or that its worker told FAIL (over budget, interrupted) is
    # not a dead worker's (it used to be reported as one).
    failed = {t.number for t in study.get_trials(deepcopy=False, states=(TrialState.FAIL,))
              if t.number in before and not t.user_attrs.get("over_budget") and not t.user_attrs.get("interrupted")}
    return sorted(failed)


def fail_running(study: optuna.Study) -> int:
    """Mark all the study's RUNNING trials FAIL (``--fail-running``: only when no worker is alive)."""
    n = 0
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        with contextlib.suppress(optuna.exceptions.UpdateFinishedTrialError):
            study.tell(t.number, state=TrialState.FAIL)
            n += 1
    return n


class Heartbeat:
    """A thread that records a heartbeat for this worker's running trials every ``interval`` seconds.

    Uses the storage's public heartbeat API (:meth:`optuna.storages.RDBStorage.record_heartbeat`);
    a storage without heartbeats makes it a no-op. Use as a context manager around the worker loop.
    """

    def __init__(self, study: optuna.Study, storage: optuna.storages.BaseStorage, interval: float) -> None:
        self._storage = storage
        self._enabled = isinstance(storage, optuna.storages.RDBStorage) and storage.heartbeat_interval is not None
        self._study_id = storage.get_study_id_from_name(study.study_name) if self._enabled else -1
        self._interval = float(interval)
        self._ids: set[int] = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def track(self, numbers: Iterable[int]) -> None:
        """Beat for these trial numbers from now on (one beat at once, so the trial is never bare)."""
        if not self._enabled:
            return
        ids = [self._storage.get_trial_id_from_study_id_trial_number(self._study_id, n) for n in numbers]
        with self._lock:
            self._ids = set(ids)
        self._beat(ids)

    def clear(self) -> None:
        """Stop beating for the current trials (they are told)."""
        with self._lock:
            self._ids = set()

    def _beat(self, ids: Iterable[int]) -> None:
        for trial_id in ids:
            with contextlib.suppress(Exception):  # a missed beat only risks a false stale (a rerun)
                self._storage.record_heartbeat(trial_id)  # type: ignore[attr-defined]

    def _run(self) -> None:
        while not self._stop.wait(self._interval):
            with self._lock:
                ids = list(self._ids)
            self._beat(ids)

    def __enter__(self) -> Self:
        if self._enabled:
            self._thread = quiet_thread(self._run, "mecanum-tune-heartbeat")
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
