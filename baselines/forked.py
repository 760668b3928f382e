"""A function run in a forked child process while this one goes on; its result comes back by a queue.

The benchmark draws part of its plots this way, and ``mecanum-tune`` its study plots beside the
held-out selection. Fork, not spawn: the child inherits the caller's arguments (closures, large
arrays) and imported modules without pickling them. The child ignores Ctrl-C (the parent handles it
and stops the child) and dies with the parent (:func:`baselines.lifeline.die_with_parent`); an exception in the child comes back as a ``RuntimeError`` naming it.
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
import queue
import signal
from collections.abc import Callable
from typing import Any

from .lifeline import die_with_parent, fork_parent

__all__ = ["ForkedCall"]


def _run(done: Any, fn: Callable[..., Any], args: tuple[Any, ...], parent: tuple[int, bool]) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler: a stopped child just ends
    die_with_parent(parent[0], signum=signal.SIGKILL, kernel=parent[1], name="forked-parent-watchdog")
    try:
        # pickled here, not by the queue's feeder thread, where a failure would go unreported
        done.put(("ok", pickle.dumps(fn(*args))))
    except BaseException as exc:  # noqa: BLE001 - reported by the parent
        done.put(("error", f"{type(exc).__name__}: {exc}"))


class ForkedCall:
    """``fn(*args)`` in a forked child, started at once.

    Args:
        fn: The function; its return value must be picklable.
        *args: Its arguments (inherited by the fork, not pickled).
        what: What the child does, for error messages (e.g. ``"the plotting process"``).
    """

    def __init__(self, fn: Callable[..., Any], *args: Any, what: str = "the forked process") -> None:
        ctx = mp.get_context("fork")
        self.what = what
        self._done = ctx.Queue()
        self._stopped = False
        self._proc = ctx.Process(target=_run, args=(self._done, fn, args, fork_parent()), daemon=True)
        self._proc.start()

    def result(self, *, poll: float = 0.5) -> Any:
        """Wait for the child's return value, then stop it (at once if the wait is interrupted).

        Raises:
            RuntimeError: The child raised (named) or exited without a result (its exit status).
        """
        try:
            status, payload = self._wait(poll)
        except BaseException:
            self.stop()
            raise
        self.stop(wait=5.0)
        if status != "ok":
            raise RuntimeError(f"{self.what} failed: {payload}")
        return pickle.loads(payload)

    def _wait(self, poll: float) -> tuple[str, Any]:
        while True:
            try:
                return self._done.get(timeout=poll)
            except queue.Empty:
                if self._proc.exitcode is not None:
                    try:  # it may have delivered just before it exited
                        return self._done.get(timeout=poll)
                    except queue.Empty:
                        raise RuntimeError(f"{self.what} exited with status {self._proc.exitcode}") from None

    def stop(self, *, wait: float = 0.0) -> None:
        """End the child: wait up to ``wait`` s for it to exit, then terminate it (again: nothing)."""
        if self._stopped:
            return
        self._stopped = True
        self._proc.join(timeout=wait)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join()
        self._done.cancel_join_thread()
        self._done.close()
