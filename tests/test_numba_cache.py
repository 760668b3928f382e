"""The kernels' cache folder follows the sources: a changed file anywhere in the kernel packages starts a new one."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numba
import pytest

import mecanum_env  # noqa: F401  (configures the cache)
from mecanum_env import _numba_cache as C

ROOT = Path(__file__).resolve().parents[1]


def test_digest_changes_with_any_kernel_source(tmp_path: Path) -> None:
    for pkg in C.KERNEL_PACKAGES:
        shutil.copytree(ROOT / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    before = C.source_digest(tmp_path)
    assert C.source_digest(tmp_path) == before  # deterministic
    # a change in another file than the caller's is what numba's own cache index does not see
    target = tmp_path / "mecanum_env" / "disturbances.py"
    target.write_text(target.read_text() + "\n# changed\n")
    changed = C.source_digest(tmp_path)
    assert changed != before
    (tmp_path / "baselines" / "new_kernels.py").write_text("x = 1\n")
    assert C.source_digest(tmp_path) not in (before, changed)


def test_numba_caches_into_the_folder_of_the_current_sources() -> None:
    assert Path(numba.config.CACHE_DIR).name == f"src-{C.source_digest()}"
    base = os.environ.get("NUMBA_CACHE_DIR")
    if base:
        assert Path(numba.config.CACHE_DIR).parent == Path(base)


def test_a_fresh_process_uses_the_user_base_folder(tmp_path: Path) -> None:
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "base")}
    out = subprocess.run([sys.executable, "-c", "import mecanum_env, numba; print(numba.config.CACHE_DIR)"],
                         env=env, check=True, capture_output=True, text=True).stdout.strip()
    assert Path(out) == tmp_path / "base" / f"src-{C.source_digest()}"


def test_kernels_compile_with_interleaving_and_put_llvm_back_to_its_default(monkeypatch) -> None:
    """A :func:`mecanum_env._jit.kernel` compiles (and compiles the kernels it calls) with LLVM's
    ``--force-vector-interleave`` at INTERLEAVE, ``--inline-threshold`` at INLINE_THRESHOLD,
    ``--unroll-max-upperbound`` and ``--enable-epilogue-vectorization`` at 0, set
    once around the outermost compilation and put back to LLVM's defaults after it, also when the
    compilation fails; other numba code is untouched."""
    import numpy as np

    from mecanum_env import _jit

    calls: list[str] = []
    real = _jit.llvm.set_option
    monkeypatch.setattr(_jit.llvm, "set_option", lambda prog, opt: (calls.append(opt), real(prog, opt)))

    @_jit.kernel()
    def inner(x):
        s = 0.0
        for v in x:
            s += v
        return s

    @_jit.kernel()
    def outer(x):
        return inner(x) * 2.0

    @numba.njit
    def plain(x):
        return x.sum()

    around = [f"--force-vector-interleave={_jit.INTERLEAVE}", f"--inline-threshold={_jit.INLINE_THRESHOLD}",
              "--unroll-max-upperbound=0", "--enable-epilogue-vectorization=0", "--force-vector-interleave=0",
              "--inline-threshold=250", "--unroll-max-upperbound=8", "--enable-epilogue-vectorization=1"]
    assert outer(np.arange(4.0)) == 12.0
    assert calls == around
    assert _jit._depth == 0
    calls.clear()
    assert plain(np.arange(4.0)) == 6.0 and calls == []
    with pytest.raises(numba.TypingError):
        outer("not an array")
    assert calls == around
    assert _jit._depth == 0


def test_a_stage_is_optimised_only_where_it_is_linked() -> None:
    """A stage (compiled with :data:`mecanum_env._jit.STAGE`) keeps its code in a library that LLVM
    neither optimises nor compiles to machine code on its own; the kernel that calls it links that code in, optimises it (its
    loop vectorised) without inlining it, and computes the same result. Kernels and other numba code get numba's own
    library."""
    import numpy as np
    from numba.core.codegen import JITCodeLibrary

    from mecanum_env import _jit

    @_jit.kernel(**{**_jit.STAGE, "cache": False})
    def stage(x, out):
        for i in range(x.shape[0]):
            out[i] = x[i] * x[i]

    @_jit.kernel()
    def caller(x, out):
        stage(x, out)

    @numba.njit
    def plain(x):
        return x * x

    x, out = np.arange(37.0), np.zeros(37)
    caller(x, out)
    assert np.array_equal(out, plain(x))
    (stage_cres,) = stage.overloads.values()
    (caller_cres,) = caller.overloads.values()
    (plain_cres,) = plain.overloads.values()
    assert type(stage_cres.library) is _jit._StageLibrary
    # no machine code of its own (its object code defines no function): only the caller's copy runs
    stage_name = stage_cres.fndesc.llvm_func_name.encode()
    assert stage_name not in stage_cres.library._get_compiled_object()
    assert stage_name in caller_cres.library._get_compiled_object()
    assert type(caller_cres.library) is JITCodeLibrary and type(plain_cres.library) is JITCodeLibrary
    assert "x double>" not in str(stage_cres.library._final_module)  # no vector: not optimised
    assert "x double>" in str(caller_cres.library._final_module)
    # called, not inlined: optimised once however many places call it
    body = str(caller_cres.library.get_function(caller_cres.fndesc.llvm_func_name))
    assert stage_cres.fndesc.llvm_func_name in body
