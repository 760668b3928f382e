"""Child processes that die with their parent, and helper threads that leave signals to the main thread.

A worker whose parent is killed (SIGKILL, or SIGTERM without a handler) is re-parented and, left
alone, runs on: it holds the parent's inherited locks (the benchmark's ``<out>/.bench.lock``) and
its cores. :func:`die_with_parent` binds a process to its parent twice: Linux's
``prctl(PR_SET_PDEATHSIG)`` has the kernel send a signal the moment the parent dies, and a watchdog
thread, the portable fallback (and the catch for a parent that died before the call), compares
``os.getppid()`` with the parent's pid every ``interval`` seconds. The workers of
:class:`baselines.pool.ForkPool` (the benchmark's, sim2sim's, the plots' and
:class:`baselines.forked.ForkedCall`'s) and ``mecanum-tune``'s local workers call it first.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

__all__ = ["STOP_SIGNALS", "die_with_parent", "fork_parent", "quiet_thread", "stop_signals_interrupt"]

#: The signals that stop a run (as KeyboardInterrupt in the main thread).
STOP_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM, signal.SIGHUP})
_PR_SET_PDEATHSIG = 1


@contextlib.contextmanager
def stop_signals_interrupt(signals: Iterable[int] = (signal.SIGTERM, signal.SIGHUP)) -> Iterator[list[int]]:
    """``signals`` raise KeyboardInterrupt in the main thread, once, inside the block (as Ctrl-C does).

    A kill, a batch system or a closed terminal then stops a run like Ctrl-C: its cleanup runs.
    Yields the list that receives the first such signal's number (empty for none, or for a Ctrl-C
    that ``signals`` does not name), so the caller can exit with 128 + it. A second signal during the
    cleanup is ignored, so it cannot cut the cleanup short. Outside the main thread, nothing is installed.
    """
    stopped: list[int] = []

    def handler(signum: int, frame: Any) -> None:
        if not stopped:
            stopped.append(signum)
            raise KeyboardInterrupt

    previous = {}
    hook = sys.unraisablehook

    def unraisable(info: Any) -> None:
        # the interrupt landed in a finalizer (e.g. a weakref callback of SQLAlchemy's), where Python
        # can only print it: it is recorded in ``stopped``, which the caller acts on, so print nothing
        if not (stopped and isinstance(info.exc_value, KeyboardInterrupt)):
            hook(info)

    installed = threading.current_thread() is threading.main_thread()
    if installed:
        for sig in signals:
            previous[sig] = signal.signal(sig, handler)
        sys.unraisablehook = unraisable
    try:
        yield stopped
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)
        if installed:
            sys.unraisablehook = hook


def fork_parent() -> tuple[int, bool]:
    """What a parent passes to the child it forks: (its pid, whether it forks from its main thread)."""
    return os.getpid(), threading.current_thread() is threading.main_thread()


def quiet_thread(target: Callable[[], None], name: str) -> threading.Thread:
    """A started daemon thread that never receives :data:`STOP_SIGNALS`.

    Python runs signal handlers in the main thread, but the kernel may deliver a signal to any
    thread that does not block it; a helper thread that blocks them leaves the main thread's own
    mask in charge.
    """
    thread = threading.Thread(target=target, name=name, daemon=True)
    if hasattr(signal, "pthread_sigmask"):
        old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)  # the new thread inherits the mask
        try:
            thread.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, old)
    else:
        thread.start()
    return thread


def die_with_parent(parent: int, *, signum: int = signal.SIGTERM, interval: float = 0.5, grace: float = 60.0,
                    kernel: bool = True, name: str = "parent-watchdog") -> None:
    """Have this process receive ``signum`` when process ``parent`` dies; exit if it survives that.

    Args:
        parent: The parent's pid, taken by the parent before it started this process.
        signum: What the process receives (SIGTERM: its handler may clean up; SIGKILL: nothing to clean).
        interval: Seconds between the watchdog's checks of ``os.getppid()``.
        grace: Seconds the watchdog waits after sending ``signum`` before ``os._exit(128 + signum)``
            (a handler that did not end the process, e.g. stuck on a lock).
        kernel: Also ask Linux for ``PR_SET_PDEATHSIG``. It fires when the *thread* that started this
            process ends, so a parent that forks from a helper thread passes False (watchdog only).

    Raises:
        ValueError: ``parent`` is not a pid, or ``interval``/``grace`` not > 0.
    """
    if type(parent) is not int or parent < 1:
        raise ValueError(f"parent must be a process id >= 1, got {parent!r}")
    if not (interval > 0 and grace > 0):
        raise ValueError(f"interval and grace must be > 0 [s], got {interval}, {grace}")
    if kernel and sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signum), 0, 0, 0)

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(interval)
        os.kill(os.getpid(), signum)
        time.sleep(grace)
        os._exit(128 + int(signum))

    quiet_thread(watch, name)
