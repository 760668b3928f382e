"""The tuned compilation of the project's kernels: numba's pipeline with LLVM options and code libraries
of its own (see docs/speed.md for what each saves).

This module subclasses numba internals (``JITCodeLibrary`` and its final-module hooks, ``Compiler``)
and uses njit flags that numba does not document; :mod:`mecanum_env.jit` imports it only where the
installed numba and llvmlite are the tested ones (:mod:`mecanum_env._numba_compat`) and
:func:`unsupported` finds these internals with the shape it expects. Every choice here changes how
long a compilation takes and how fast the code runs, never a result: without fast-math LLVM reorders
no floating-point operation, so the machine code computes the same bits as numba's stock pipeline.

* LLVM options, set for a kernel's compilation only (:data:`OPTIONS`): the loop vectoriser interleaves
  :data:`INTERLEAVE` vectors (the loops over a block of robots are long chains of dependent arithmetic,
  which LLVM would run one vector at a time); the inliner takes functions up to :data:`INLINE_THRESHOLD`
  (the small arithmetic functions are compiled once and inlined by LLVM instead of being typed again
  at every call site by numba); loops are not unrolled for their upper bound alone, nor their
  remainders vectorised a second time. They are LLVM's process-wide command-line options: each is
  set only if this LLVM knows it, with a value of its kind (:func:`known_options`: an unknown one can
  exit the process), only while a kernel compiles (under numba's compiler lock, so that no other
  compilation sees them), and then put back to LLVM's default, so that code users compile with numba
  is left to LLVM's choice (a value a user set for one of these options is reset to the default: LLVM
  offers no way to read it).
* A stage of the step (:data:`mecanum_env.jit.STAGE`) keeps its code in a :class:`_StageLibrary`: LLVM optimises it only
  where it is linked into the kernel that calls it, where it is not inlined (optimised once however
  many places call it), and only its global variables get machine code (nothing runs its own).
* A light kernel (run once per reset) skips LLVM's module optimisation (:class:`_LinkedLibrary`).
"""

from __future__ import annotations

import inspect
import re
import subprocess
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import llvmlite.binding as llvm
from numba.core.codegen import JITCodeLibrary
from numba.core.compiler import Compiler
from numba.core.compiler_lock import global_compiler_lock

__all__ = ["INTERLEAVE", "INLINE_THRESHOLD", "OPTIONS", "ROLES", "known_options", "llvm_options",
           "njit_options", "unsupported"]

#: Vectors the loop vectoriser interleaves in each vectorised loop of a kernel.
INTERLEAVE = 4
#: LLVM's inlining threshold while a kernel compiles (LLVM's default for numba's -O3 is 250).
INLINE_THRESHOLD = 2000
#: The LLVM options a kernel's compilation sets: (option, its value then, LLVM's default put back after).
OPTIONS: tuple[tuple[str, int, int], ...] = (
    ("--force-vector-interleave", INTERLEAVE, 0), ("--inline-threshold", INLINE_THRESHOLD, 250),
    ("--unroll-max-upperbound", 0, 8), ("--enable-epilogue-vectorization", 0, 1))

# LLVM lists its options (``--name=<kind>``, a flag without ``=``) for --help-list-hidden, then exits: in a child
_LIST = "import llvmlite.binding as b\nb.set_option('', '--help-list-hidden')\n"
_LISTED = re.compile(r"^\s+(--[\w.-]+)(?:=<(\w+)>)?\s", re.MULTILINE)
_known: tuple[tuple[str, int, int], ...] | None = None
_depth = 0  # compilations of kernels in progress (a kernel compiles the kernels it calls inside its own)


def _listed() -> dict[str, str | None]:
    """``option -> its kind`` ("uint", "int", ...; None for a flag) of every option this LLVM knows, as LLVM
    lists them in a child process (empty where it cannot run one)."""
    if not sys.executable:
        return {}
    try:
        done = subprocess.run([sys.executable, "-c", _LIST], capture_output=True, text=True, timeout=120,
                              check=False)
    except (OSError, subprocess.SubprocessError):
        return {}
    return {m.group(1): m.group(2) for m in _LISTED.finditer(done.stdout)}


def _valid(kind: str | None, value: int) -> bool:
    if kind is None:
        return value in (0, 1)
    return kind == "int" or (kind == "uint" and value >= 0)


def known_options() -> tuple[tuple[str, int, int], ...]:
    """The entries of :data:`OPTIONS` that this LLVM knows, with values of their kind: LLVM is asked once per
    process, at the first kernel compilation (a cached kernel asks nothing). An option LLVM does not know is
    never set: depending on how llvmlite hands it to LLVM, LLVM ignores it or exits the process."""
    global _known
    if _known is None:
        listed = _listed()
        _known = tuple((name, during, after) for name, during, after in OPTIONS
                       if name in listed and all(isinstance(v, int) and _valid(listed[name], v)
                                                 for v in (during, after)))
    return _known


@contextmanager
def llvm_options() -> Iterator[None]:
    """:func:`known_options` set around the outermost kernel compilation in progress, put back after."""
    global _depth
    with global_compiler_lock:
        options = known_options()
        if _depth == 0:
            for name, during, _ in options:
                llvm.set_option("", f"{name}={during}")
        _depth += 1
        try:
            yield
        finally:
            _depth -= 1
            if _depth == 0:
                for name, _, after in options:
                    llvm.set_option("", f"{name}={after}")


class _TunedCompiler(Compiler):
    """numba's compiler, run with :func:`llvm_options`."""

    def compile_extra(self, func: Callable[..., Any]) -> Any:
        with llvm_options():
            return super().compile_extra(func)


class _LinkedLibrary(JITCodeLibrary):
    """Code that LLVM's module passes do not optimise on its own: a stage's, optimised where it is
    linked (in the kernel that calls it), or a light kernel's."""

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
        full = getattr(self, "_final_module", None)
        try:
            stub = llvm.parse_assembly("\n".join(
                [f'target triple = "{full.triple}"', f'target datalayout = "{full.data_layout}"']
                + [str(gv) for gv in full.global_variables if not gv.is_declaration]))
            stub.verify()
        except (AttributeError, RuntimeError):  # a global that refers to a function: compile it all, as numba does
            super()._finalize_final_module()
            return
        self._verify_declare_only_symbols()
        # numba's own finalisation, of the stub; the full module stays for linking into kernels
        self._final_module = stub
        try:
            super()._finalize_final_module()
        finally:
            self._final_module = full


class _StageCompiler(_TunedCompiler):
    """:class:`_TunedCompiler`, with the function's code kept in a :class:`_StageLibrary`."""

    library_class: type[_LinkedLibrary] = _StageLibrary

    def compile_extra(self, func: Callable[..., Any]) -> Any:
        if self.state.library is None:
            self.state.library = self.library_class(self.state.targetctx.codegen(), func.__qualname__)
            self.state.library.enable_object_caching()  # as numba's own lowering does, for the cache
        return super().compile_extra(func)


class _LightCompiler(_StageCompiler):
    """:class:`_TunedCompiler`, with the function's code kept in a :class:`_LinkedLibrary` (and run)."""

    library_class = _LinkedLibrary


_NO_WRAPPERS = {"no_cpython_wrapper": True, "no_cfunc_wrapper": True}
#: ``role -> the njit options that compile a function of that role`` (see :mod:`mecanum_env.jit`).
ROLES: dict[str | None, dict[str, object]] = {
    None: {"pipeline_class": _TunedCompiler},
    "stage": {**_NO_WRAPPERS, "pipeline_class": _StageCompiler},
    "stage_optimised": {**_NO_WRAPPERS, "pipeline_class": _TunedCompiler},
    "light": {"pipeline_class": _LightCompiler},
}


def njit_options(role: str | None) -> dict[str, object]:
    """The njit options of ``role`` (a key of :data:`ROLES`)."""
    return dict(ROLES[role])


def _arity(obj: object, name: str) -> int | None:
    fn = getattr(obj, name, None)
    if not callable(fn):
        return None
    try:
        return len(inspect.signature(fn).parameters)
    except (TypeError, ValueError):
        return None


def unsupported() -> str | None:
    """Why numba's internals lack the shape this module relies on (one line), or None if they have it."""
    expected = {(JITCodeLibrary, "_optimize_final_module"): 1, (JITCodeLibrary, "_finalize_final_module"): 1,
                (JITCodeLibrary, "_verify_declare_only_symbols"): 1, (JITCodeLibrary, "add_llvm_module"): 2,
                (JITCodeLibrary, "enable_object_caching"): 1, (JITCodeLibrary, "__init__"): 3,
                (Compiler, "compile_extra"): 2}
    for (cls, name), arity in expected.items():
        if _arity(cls, name) != arity:
            return f"numba's {cls.__name__}.{name} is not the method of {arity} parameter(s) this project expects"
    try:
        from numba.core.cpu import CPUTargetOptions
    except ImportError:
        return "numba.core.cpu.CPUTargetOptions is missing"
    for flag in _NO_WRAPPERS:
        if not hasattr(CPUTargetOptions, flag):
            return f"numba's njit has no {flag} flag"
    if not callable(getattr(llvm, "set_option", None)):
        return "llvmlite.binding.set_option is missing"
    return None
