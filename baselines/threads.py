"""One thread per process while the project's worker processes share the cores.

OpenMP pools (torch's intra-op threads) and BLAS pools busy-wait between calls, so processes that
each start a pool as wide as the machine slow each other down (the cost is in docs/speed.md). Every
job that runs processes side by side (the benchmark's and sim2sim's forked workers, the tuning
workers) therefore runs them one thread each; a thread count the user set in the environment is kept.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator, MutableMapping

__all__ = ["THREAD_ENV", "one_thread_env", "one_thread_meanwhile", "use_one_thread"]

#: The variables that size the thread pools of numba, OpenMP (torch), MKL and OpenBLAS, read when
#: each library is first used.
THREAD_ENV = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def one_thread_env(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """Set every :data:`THREAD_ENV` variable the mapping lacks to ``"1"`` (for a worker subprocess); returns it."""
    for key in THREAD_ENV:
        env.setdefault(key, "1")
    return env


def use_one_thread() -> None:
    """In a worker process: the pools started from now on have one thread, and torch, if this process
    has imported it already, uses one (unless the user set ``OMP_NUM_THREADS``)."""
    user_set = "OMP_NUM_THREADS" in os.environ
    one_thread_env(os.environ)
    torch = sys.modules.get("torch")
    if torch is not None and not user_set:
        torch.set_num_threads(1)


@contextlib.contextmanager
def one_thread_meanwhile() -> Iterator[None]:
    """In the parent of workers, while they run: torch, if imported, uses one thread; restored after
    (unless the user set ``OMP_NUM_THREADS``, which is then left to decide)."""
    torch = sys.modules.get("torch")
    if torch is None or "OMP_NUM_THREADS" in os.environ:
        yield
        return
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)
