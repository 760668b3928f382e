"""How the project's numba kernels are compiled: the decorator :func:`kernel` and the options
:data:`STAGE` of the kernel stages (optimised where they are linked, see the end).

A function compiled by numba gets, besides its machine code, a wrapper that Python can call and
one for C callers; for the stages of the step, which only the step calls, those wrappers are
compile time spent at the first step for nothing, so they are not made (calling such a function
from Python raises). ``error_model="numpy"``: a division by zero gives inf or NaN as in numpy,
without a branch that would stop a loop over robots from being vectorised.

:func:`kernel` is ``numba.njit`` whose compilations run with LLVM's loop vectoriser told to
interleave :data:`INTERLEAVE` vectors in every loop it vectorises. The loops over a block of robots
are long chains of dependent arithmetic (the polynomials of sin/cos and log in the disturbance, the
references and the sensor noise), and LLVM's own choice for them is mostly one vector at a time;
with four independent chains in flight the realistic preset's step takes about 10 % less time
(``benchmarks/bench_env.py``). The setting is LLVM's global ``--force-vector-interleave``, set for
the duration of a kernel's compilation only (under numba's compiler lock, so that no other
compilation sees it) and then put back to LLVM's default: code that users compile with numba is
left to LLVM's own choice. (A value a user set for this very option with
``llvmlite.binding.set_option`` is not restored but reset to the default: LLVM offers no way to
read it back.) It changes no result: the vectoriser reorders no floating-point operation
without fast-math, which these kernels do not use.

For the same span LLVM's inliner takes functions up to a cost of :data:`INLINE_THRESHOLD` (its own
default for numba's -O3 is 250, put back after). The small arithmetic functions of the step (sin/cos,
log, the dynamics' accelerations, one RK4 step) are therefore compiled once each, as functions of
their own, and LLVM inlines them where the step calls them, before it vectorises the loops; numba's
own inlining (``inline="always"``) types a function again at every call site, which cost the cold
start 0.4-1 of its 10-11 CPU-seconds (``benchmarks/bench_coldstart.py``, alternating runs). The
machine code is the same arithmetic: the same bits. (Functions that take arrays stay inlined by
numba: called per robot inside a loop, a separately compiled one would update reference counts.)

LLVM's loop unroller is also told not to unroll a loop for its upper bound alone
(``--unroll-max-upperbound=0``, LLVM's default 8 put back after): the loops over a block's robots
run at most BLOCK times (:func:`~mecanum_env.vmath.at_most_block`), which would otherwise make it
unroll the vectorised loops' remainders, for about a second of compilation and no speed.
Nor does the vectoriser vectorise a loop's remainder (``--enable-epilogue-vectorization=0``, LLVM's
default 1 put back after): with four vectors of four interleaved, every vectorised loop got a second
vectorised copy for its last iterations, which the full blocks of 128 robots never run; without it
the first step compiles 0.4-0.6 CPU-s faster (alternating runs) and steps as fast.

A stage is optimised and compiled to machine code by LLVM only where it is linked. numba links the
code of every function a kernel calls into the kernel's own module, then optimises and compiles that
whole module; the stage's own optimised machine code is never run (no Python calls it), yet
optimising it cost the cold start 1.4 of its 10.5 CPU-seconds, and more for every loop added to a
stage. So a stage's code is kept in a :class:`_StageLibrary`, which skips LLVM's module passes
(numba's per-function clean-up still runs) and makes machine code only of the stage's global
variables (numba's environment pointers: 0.4-0.5 CPU-s less again, alternating runs); the kernel's
optimisation of the linked module is then the only one, and as the stage is marked not to be inlined
there, it is optimised once however many places of the kernel call it (it is called once per block
of robots: the call costs nothing measurable). The same arithmetic comes out (without fast-math LLVM
reorders no floating-point operation): the same bits, at the same speed
(``benchmarks/bench_env.py``), but for one stage whose loops LLVM vectorises only when it has
optimised it on its own first, which keeps numba's way (:data:`STAGE_OPTIMISED`).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import llvmlite.binding as llvm
import numba as nb
from numba.core.codegen import JITCodeLibrary
from numba.core.compiler import Compiler
from numba.core.compiler_lock import global_compiler_lock

__all__ = ["STAGE", "STAGE_OPTIMISED", "LIGHT", "INTERLEAVE", "INLINE_THRESHOLD", "kernel"]


class _LinkedLibrary(JITCodeLibrary):
    """Code that LLVM's module passes do not optimise on its own: a stage's, optimised where it is
    linked (in the kernel that calls it), or a :data:`LIGHT` kernel's."""

    def _optimize_final_module(self) -> None:
        pass

    def add_llvm_module(self, ll_module: Any) -> None:
        # Not inlined where it is linked either: a stage called at several places of a kernel is
        # optimised and compiled once there, not once per call site (a call per block of robots).
        for fn in ll_module.functions:
            if not fn.is_declaration:
                fn.add_function_attribute("noinline")
        super().add_llvm_module(ll_module)


class _StageLibrary(_LinkedLibrary):
    """A stage's :class:`_LinkedLibrary`: nothing runs its own machine code (no Python or C caller,
    every kernel runs the copy linked into it), so only its global variables get any."""

    def _finalize_final_module(self) -> None:
        full = self._final_module
        try:
            stub = llvm.parse_assembly("\n".join(
                [f'target triple = "{full.triple}"', f'target datalayout = "{full.data_layout}"']
                + [str(gv) for gv in full.global_variables if not gv.is_declaration]))
            stub.verify()
        except RuntimeError:  # a global that refers to a function: compile it all, as numba does
            super()._finalize_final_module()
            return
        self._verify_declare_only_symbols()
        # numba's own finalisation, of the stub; the full module stays for linking into kernels
        self._final_module = stub
        try:
            super()._finalize_final_module()
        finally:
            self._final_module = full


class _StageCompiler(Compiler):
    """numba's compiler, with the function's code kept in a :class:`_LinkedLibrary`."""

    library_class: type[_LinkedLibrary] = _StageLibrary

    def compile_extra(self, func: Callable[..., Any]) -> Any:
        if self.state.library is None:
            self.state.library = self.library_class(self.state.targetctx.codegen(), func.__qualname__)
            self.state.library.enable_object_caching()  # as numba's own lowering does, for the cache
        return super().compile_extra(func)


class _LightCompiler(_StageCompiler):
    """numba's compiler, with the function's code kept in a :class:`_LinkedLibrary` (and run)."""

    library_class = _LinkedLibrary


#: ``numba.njit`` options of a kernel stage (cached, no GIL, numpy error model, no Python wrapper,
#: optimised only where linked).
STAGE: dict[str, object] = {"cache": True, "nogil": True, "error_model": "numpy", "no_cpython_wrapper": True,
                            "no_cfunc_wrapper": True, "pipeline_class": _StageCompiler}
#: :data:`STAGE`, but compiled as numba compiles (optimised by LLVM on its own, and inlinable where
#: it is linked): for a stage whose loops LLVM vectorises only that way. The references' evaluation
#: (``ref_eval``) is one: optimised only where linked, its loops over the robots were left scalar
#: and ideal's step took 45 % longer (150 against 105 ns per robot-step at N = 1024, alternating runs).
STAGE_OPTIMISED: dict[str, object] = {**STAGE, "pipeline_class": Compiler}
#: ``numba.njit`` options of a kernel that runs once per reset, not per step (evaluating one
#: reference at the start, say): only numba's per-function clean-up, no LLVM module optimisation,
#: which would cost the first reset half a second for code whose speed does not matter.
LIGHT: dict[str, object] = {"cache": True, "nogil": True, "pipeline_class": _LightCompiler}

#: Vectors the loop vectoriser interleaves in each vectorised loop of a :func:`kernel`.
INTERLEAVE = 4
#: LLVM's inlining threshold while a :func:`kernel` compiles (see the module).
INLINE_THRESHOLD = 2000
#: The LLVM options a kernel's compilation sets: (option, its value then, the value put back after).
_OPTIONS = (("--force-vector-interleave", INTERLEAVE, 0), ("--inline-threshold", INLINE_THRESHOLD, 250),
            ("--unroll-max-upperbound", 0, 8), ("--enable-epilogue-vectorization", 0, 1))
_depth = 0  # compilations of kernels in progress (a kernel compiles the kernels it calls inside its own)


def _compile(compile_: Callable[[Any], Any], sig: Any) -> Any:
    global _depth
    with global_compiler_lock:
        if _depth == 0:
            for name, during, _ in _OPTIONS:
                llvm.set_option("", f"{name}={during}")
        _depth += 1
        try:
            return compile_(sig)
        finally:
            _depth -= 1
            if _depth == 0:
                for name, _, after in _OPTIONS:
                    llvm.set_option("", f"{name}={after}")  # LLVM's defaults


def kernel(**options: Any) -> Callable[[Callable[..., Any]], Any]:
    """``numba.njit(**options)`` for the project's kernels: compiled with :data:`INTERLEAVE` (see the module)."""
    def decorate(fn: Callable[..., Any]) -> Any:
        dispatcher = nb.njit(**options)(fn)
        dispatcher.compile = functools.partial(_compile, dispatcher.compile)
        return dispatcher
    return decorate
