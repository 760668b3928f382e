"""A function run in a forked child process while this one goes on: a :class:`~baselines.pool.ForkPool` of one.

``mecanum-tune`` draws its study plots this way beside the held-out selection. The child inherits
the caller's arguments (closures, large arrays) and imported modules without pickling them, ignores
Ctrl-C (the parent handles it and stops the child) and dies with the parent
(:func:`baselines.lifeline.die_with_parent`); an exception in the child comes back as a
``RuntimeError`` naming it (:class:`~baselines.pool.TaskFailed`), a child that exited without a
result as one giving its exit status (:class:`~baselines.pool.WorkersGone`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from .pool import ForkPool

__all__ = ["ForkedCall"]


class ForkedCall:
    """``fn(*args)`` in a forked child, started at once.

    Args:
        fn: The function; its return value must be picklable.
        *args: Its arguments (inherited by the fork, not pickled).
        what: What the child does, for error messages (e.g. ``"the plotting process"``).
    """

    def __init__(self, fn: Callable[..., Any], *args: Any, what: str = "the forked process") -> None:
        self.what = what
        # one task; the child keeps the caller's thread settings (a plot, not a numeric job)
        self._pool = ForkPool(lambda _: fn(*args), [None], 1, one_thread=False, what=what)

    def result(self, *, poll: float = 0.5) -> Any:
        """Wait for the child's return value, then stop it (at once if the wait is interrupted).

        Raises:
            RuntimeError: The child raised (named) or exited without a result (its exit status).
            OSError: The child's ``OSError`` (a full disk), with its errno and path.
        """
        try:
            got = next(self._pool.results(poll=poll), None)
        except BaseException:
            self.stop()
            raise
        self.stop(wait=5.0)
        if got is None:  # asked again: the one result was handed back already
            raise RuntimeError(f"the result of {self.what} was taken already")
        return got[1]

    def stop(self, *, wait: float = 0.0) -> None:
        """End the child: wait up to ``wait`` s for it to exit, then terminate it (again: nothing)."""
        self._pool.close(wait=wait)
