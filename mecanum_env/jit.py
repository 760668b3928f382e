"""How the project's numba functions are compiled: the decorator :func:`kernel` and the options
:data:`STAGE`, :data:`STAGE_OPTIMISED` and :data:`LIGHT` of its roles.

Two pipelines give the same machine arithmetic, so the same results bit for bit:

* ``"tuned"`` (:mod:`mecanum_env._jit_tuned`): numba's pipeline with LLVM options and code libraries
  of the project's own, for a faster step and a shorter cold start. It relies on numba internals, so it
  is used only where the installed numba and llvmlite are the tested ones and those internals have the
  shape it expects;
* ``"stock"``: ``numba.njit`` with only its public options, LLVM's defaults and numba's own libraries.
  Used elsewhere, or wherever the environment variable ``MECANUM_JIT=stock`` asks for it.

:data:`PIPELINE` says which one this process uses and :data:`STOCK_REASON` why, if stock. Each
function compiled with ``cache=True`` is cached by :mod:`mecanum_env._numba_cache` (keyed on its own
sources, the versions and the pipeline). docs/speed.md has what each part of the tuned pipeline saves.

The roles: a *stage* of the step (:data:`STAGE`) is called only by the step's kernels, never from
Python, so the tuned pipeline makes no Python or C wrapper for it (calling one from Python then
raises) and optimises it only where it is linked; :data:`STAGE_OPTIMISED` is a stage that LLVM
vectorises only when it optimises it on its own first; a *light* kernel (:data:`LIGHT`) runs once per
reset, not per step, and skips LLVM's module optimisation. ``error_model="numpy"``: a division by zero
gives inf or NaN as in numpy, without a branch that would stop a loop over robots from being vectorised.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numba as nb

from . import _numba_cache
from ._numba_compat import untested

__all__ = ["PIPELINE", "STOCK_REASON", "ROLES", "STAGE", "STAGE_OPTIMISED", "LIGHT", "kernel"]

#: The roles a function can be compiled as (``role=`` of :func:`kernel`; None: a kernel).
ROLES: tuple[str | None, ...] = (None, "stage", "stage_optimised", "light")
#: Options of :func:`kernel` for a stage of the step (cached, no GIL, numpy error model).
STAGE: dict[str, object] = {"cache": True, "nogil": True, "error_model": "numpy", "role": "stage"}
#: :data:`STAGE`, for a stage whose loops LLVM vectorises only when it optimises it on its own (the
#: references' evaluation, docs/speed.md).
STAGE_OPTIMISED: dict[str, object] = {**STAGE, "role": "stage_optimised"}
#: Options of :func:`kernel` for a kernel run once per reset, not per step (no LLVM module optimisation).
LIGHT: dict[str, object] = {"cache": True, "nogil": True, "role": "light"}


def _asked() -> str:
    asked = os.environ.get("MECANUM_JIT", "").strip().lower()
    if asked not in ("", "tuned", "stock"):
        raise ValueError(f"MECANUM_JIT must be 'tuned' or 'stock' (or unset), got {asked!r}")
    return asked


#: Why the pipeline is stock (one line), or None where it is tuned.
STOCK_REASON: str | None = "MECANUM_JIT=stock" if _asked() == "stock" else untested()
if STOCK_REASON is None:
    try:  # a module-level import: its source is part of every kernel's cache key
        from . import _jit_tuned
    except Exception as e:  # internals of another shape may fail in any way: fall back
        STOCK_REASON = f"numba's internals are not those this project was tested with ({type(e).__name__}: {e})"
    else:
        STOCK_REASON = _jit_tuned.unsupported()
#: The pipeline of this process: "tuned" or "stock".
PIPELINE: str = "stock" if STOCK_REASON else "tuned"


def kernel(*, role: str | None = None, cache: bool = False, **options: Any) -> Callable[[Callable[..., Any]], Any]:
    """``numba.njit(**options)`` for the project's functions, compiled by :data:`PIPELINE` as ``role``.

    Args:
        role: one of :data:`ROLES` (see the module); None for a kernel or a helper.
        cache: cache the compiled code on disk, keyed on the function's sources (:mod:`mecanum_env._numba_cache`).
        **options: numba's public ``njit`` options (``nogil``, ``inline``, ``error_model``, ...).

    Returns:
        The decorator.
    """
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    if PIPELINE == "tuned":
        options = {**options, **_jit_tuned.njit_options(role)}

    def decorate(fn: Callable[..., Any]) -> Any:
        dispatcher = nb.njit(**options)(fn)
        if cache:
            _numba_cache.enable(dispatcher, variant=PIPELINE)
        return dispatcher
    return decorate
