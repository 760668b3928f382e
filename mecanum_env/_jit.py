"""numba options of the compiled kernels that only other kernels call.

A function compiled by numba gets, besides its machine code, a wrapper that Python can call and
one for C callers; for the stages of the step, which only the step calls, those wrappers are
compile time spent at the first step for nothing, so they are not made (calling such a function
from Python raises). ``error_model="numpy"``: a division by zero gives inf or NaN as in numpy,
without a branch that would stop a loop over robots from being vectorised.
"""

from __future__ import annotations

__all__ = ["STAGE"]

#: ``numba.njit`` options of a kernel stage (cached, no GIL, numpy error model, no Python wrapper).
STAGE: dict[str, object] = {"cache": True, "nogil": True, "error_model": "numpy", "no_cpython_wrapper": True,
                            "no_cfunc_wrapper": True}
