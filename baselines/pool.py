"""One pool of forked worker processes that die with their parent: the benchmark's, sim2sim's and the plots'.

:class:`ForkPool` runs ``fn(task)`` for a list of tasks in ``n`` forked workers and hands the results
back as they finish, each with its task's index. Fork, not spawn: the workers inherit ``fn``, its
closures (the benchmark's policy factories), the tasks and the compiled kernels without pickling
them; only task indices go out and results come back, a result pickled in the worker (so one that
cannot be pickled is reported, not lost in a queue's feeder thread). Each worker

- is born ignoring SIGINT (the parent alone decides, on Ctrl-C, to stop it; there is no window
  between the fork and its own handler), with SIGTERM's default action (a stopped worker just ends);
- dies with its parent however the parent ends (:func:`baselines.lifeline.die_with_parent`: SIGKILL
  from the kernel on Linux, a watchdog elsewhere), so a killed run leaves no worker holding its
  locks (the benchmark's ``<out>/.bench.lock``), cores or output pipes;
- runs its numeric libraries single-threaded unless told otherwise (the workers share the cores).

The parent may take tasks from the same queue itself (``parent_takes``, :meth:`ForkPool.take`: the
benchmark evaluates beside its workers). A task that raises ends the wait with :class:`TaskFailed`,
which carries the task's index for the caller to name it; workers that all exited with tasks left
end it with :class:`WorkersGone`. Leaving the ``with`` block (or :meth:`ForkPool.close`) terminates
whatever still runs. :class:`baselines.forked.ForkedCall` is this pool with one task.
"""

from __future__ import annotations

import multiprocessing as mp
import pickle
import queue
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from .lifeline import die_with_parent, fork_parent
from .threads import use_one_thread

__all__ = ["ForkPool", "TaskFailed", "WorkersGone"]


class TaskFailed(RuntimeError):
    """A task raised in its worker (or its result could not be pickled).

    Attributes:
        index: The task's position in the pool's task list.
        detail: ``"ExceptionType: message"`` from the worker.
    """

    def __init__(self, index: int, detail: str, what: str) -> None:
        super().__init__(f"{what} failed: {detail}")
        self.index = index
        self.detail = detail


class WorkersGone(RuntimeError):
    """Every worker exited with tasks left (killed, crashed, or out of memory)."""


def _ending(code: int | None) -> str:
    """How a worker ended, from its exit code: ``"exit status 3"``, or ``"killed by SIGKILL"``."""
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            pass
    return f"exit status {code}"


def _work(fn: Callable[[Any], Any], tasks: Sequence[Any], todo: Any, results: Any, parent: tuple[int, bool],
          one_thread: bool) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # again: a pool made in a helper thread could not block it
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the parent's handler: a stopped worker just ends
    die_with_parent(parent[0], signum=signal.SIGKILL, kernel=parent[1], name="pool-parent-watchdog")
    if one_thread:
        use_one_thread()
    while (index := todo.get()) is not None:
        try:
            results.put((index, "ok", pickle.dumps(fn(tasks[index]))))
        except OSError as exc:  # a full disk, say: the parent raises it again, with its path
            if exc.errno is None:
                results.put((index, "error", f"{type(exc).__name__}: {exc}"))
            else:
                results.put((index, "oserror", (exc.errno, exc.strerror, _plain(exc.filename), _plain(exc.filename2))))
        except BaseException as exc:  # noqa: BLE001 - reported by the parent, which names the task
            results.put((index, "error", f"{type(exc).__name__}: {exc}"))


def _plain(name: Any) -> str | bytes | int | None:
    """An OSError's filename as something a queue can carry (a path-like object as its text)."""
    return name if name is None or isinstance(name, (str, bytes, int)) else str(name)


class ForkPool:
    """``fn(task)`` for every task, in ``n_workers`` forked processes started at once (module docstring).

    Args:
        fn: The function of one task; its result must be picklable.
        tasks: The tasks (inherited by the fork, not pickled).
        n_workers: Worker processes (an int >= 1).
        parent_takes: The parent takes tasks from the queue too, with :meth:`take`.
        one_thread: Limit each worker's numeric libraries to one thread (:func:`baselines.threads.use_one_thread`).
        what: What a worker is, for messages (``"a benchmark worker process"``); naming the task
            (``"policy 'iPD (paper)'"``) is the caller's, from :attr:`TaskFailed.index`.

    Raises:
        ValueError: ``n_workers`` is not an int >= 1.
    """

    def __init__(self, fn: Callable[[Any], Any], tasks: Sequence[Any], n_workers: int, *,
                 parent_takes: bool = False, one_thread: bool = True, what: str = "a worker process") -> None:
        if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 1:
            raise ValueError(f"n_workers must be an int >= 1, got {n_workers!r}")
        ctx = mp.get_context("fork")
        self.what = what
        self._parent_takes = parent_takes
        self._parent_done = False
        self._tasks = list(tasks)
        self._todo, self._results = ctx.Queue(), ctx.Queue()
        for index in range(len(self._tasks)):
            self._todo.put(index)
        for _ in range(n_workers + parent_takes):  # a stop mark for each process that takes tasks
            self._todo.put(None)
        self._left = len(self._tasks)
        self._closed = False
        parent = fork_parent()
        self._procs = [ctx.Process(target=_work, args=(fn, self._tasks, self._todo, self._results, parent, one_thread),
                                   daemon=True) for _ in range(n_workers)]
        main_thread = threading.current_thread() is threading.main_thread()
        # the workers are born ignoring SIGINT: no window for a traceback between the fork and a handler
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main_thread else None
        try:
            for p in self._procs:
                p.start()
        except BaseException:
            self.close()
            raise
        finally:
            if main_thread:
                signal.signal(signal.SIGINT, previous)

    @property
    def pids(self) -> list[int]:
        """The workers' process ids."""
        return [p.pid for p in self._procs if p.pid is not None]

    @property
    def left(self) -> int:
        """Tasks neither handed back (:meth:`next_result`) nor taken by the parent (:meth:`take`)."""
        return self._left

    def take(self, *, poll: float = 0.1) -> tuple[int, Any] | None:
        """A task for the parent to run itself, ``(index, task)``; None once the queue is empty (and after).

        The parent then owns it: the pool no longer waits for its result.

        Raises:
            RuntimeError: The pool was made without ``parent_takes`` (the parent would take a
                worker's stop mark).
        """
        if not self._parent_takes:
            raise RuntimeError("ForkPool.take needs parent_takes=True")
        if self._parent_done:
            return None
        while True:
            try:
                index = self._todo.get(timeout=poll)
            except queue.Empty:  # the queue's feeder thread has not delivered yet
                continue
            if index is None:
                self._parent_done = True
                return None
            self._left -= 1
            return index, self._tasks[index]

    def next_result(self, timeout: float | None) -> tuple[int, Any] | None:
        """One finished task, ``(index, result)``; None if none finished within ``timeout`` s (None: do not wait).

        Raises:
            TaskFailed: The task raised in its worker.
            OSError: The task's ``OSError`` (a full disk, a folder removed under the run), raised again with
                its errno, message and path, so that a command's one-line error names the file.
            WorkersGone: Every worker exited with tasks left.
        """
        try:
            index, status, payload = (self._results.get(timeout=timeout) if timeout is not None
                                      else self._results.get_nowait())
        except queue.Empty:
            if not (self._left and not any(p.is_alive() for p in self._procs)):
                return None
            try:  # the last one may have delivered just before it exited
                index, status, payload = self._results.get(timeout=0.5)
            except queue.Empty:
                # the workers that ended normally took a stop mark; the others are the news
                endings = ", ".join(sorted({_ending(p.exitcode) for p in self._procs if p.exitcode != 0}))
                raise WorkersGone(f"{self.what} ended ({endings or 'exit status 0'}) with {self._left} task(s) "
                                  f"left and no worker to run them") from None
        self._left -= 1
        if status == "oserror":
            errno, strerror, filename, filename2 = payload
            raise OSError(errno, strerror, filename, None, filename2)
        if status != "ok":
            raise TaskFailed(index, payload, self.what)
        return index, pickle.loads(payload)

    def results(self, *, poll: float = 0.5) -> Iterator[tuple[int, Any]]:
        """Every result still due, ``(index, result)``, in the order they finish (``poll``: seconds
        between checks that the workers are alive)."""
        while self._left:
            got = self.next_result(poll)
            if got is not None:
                yield got

    def close(self, *, wait: float = 0.0) -> None:
        """End the workers: wait up to ``wait`` s for them to exit, then terminate them (again: nothing)."""
        if self._closed:
            return
        self._closed = True
        started = [p for p in self._procs if p.pid is not None]
        for p in started:
            p.join(timeout=wait)
        for p in started:
            if p.is_alive():
                p.terminate()
        for p in started:
            p.join()
        for q in (self._todo, self._results):  # nothing left to deliver: exit without waiting on the pipes
            q.cancel_join_thread()
            q.close()

    def __enter__(self) -> ForkPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
