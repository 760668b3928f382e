"""The compiler layer: the tuned pipeline only on the tested numba, numba's stock pipeline as the fallback
with the same results bit for bit, and no LLVM option that could exit the process."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import numba
import numpy as np
import pytest

from mecanum_env import jit, _numba_compat

ROOT = Path(__file__).resolve().parents[1]
tuned_only = pytest.mark.skipif(jit.PIPELINE != "tuned", reason=f"stock pipeline here: {jit.STOCK_REASON}")

# Step results of every preset (one robot, and 130: a full block of 128 and a partial one, the first
# spinning beyond the vectorised integration's range) and closed loops of the compiled controllers,
# hashed: printed by a child process, or run here with exec.
_ROLLOUT = r"""
import hashlib
import gymnasium as gym
import numpy as np
import mecanum_env  # noqa: F401
from baselines.policies import make_policy

h = hashlib.sha256()
for preset in ("ideal", "disturbed", "randomized", "realistic"):
    for n in (1, 130):
        env = gym.make_vec("MecanumTrack-v0", num_envs=n, vectorization_mode="vector_entry_point", preset=preset)
        opts = {"env_options": [{"initial_state": [0.0, 0.0, 0.0, 0.0, 0.0, 30.0]}] + [{}] * (n - 1)}
        obs, _ = env.reset(seed=3, options=opts)
        rng = np.random.default_rng(0)
        for _ in range(100):
            out = env.step(rng.uniform(-2.0, 2.0, (n, 4)).astype(np.float32))
            for a in (obs, *out[1:4]):
                h.update(np.ascontiguousarray(a).tobytes())
            obs = out[0]
    for name in ("ipdsmc", "smc"):
        env = gym.make_vec("MecanumTrack-v0", num_envs=4, vectorization_mode="vector_entry_point", preset=preset)
        policy = make_policy(name, max_torque=env.unwrapped.max_torque)
        obs, _ = env.reset(seed=5)
        for _ in range(100):
            action, _ = policy.predict(obs)
            obs = env.step(action)[0]
            h.update(np.ascontiguousarray(action).tobytes())
DIGEST = h.hexdigest()
"""


def _child(code: str, **env_vars: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), **env_vars}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900,
                          check=False)


@tuned_only
def test_the_stock_pipeline_gives_the_same_step_results_bit_for_bit() -> None:
    """``MECANUM_JIT=stock`` compiles with numba's public API only (no module of numba internals loaded, no
    wrapper-less stage) and steps every preset, and runs the compiled controllers, to the same bits as here
    (its cold-start cost: docs/speed.md)."""
    here: dict = {}
    exec(_ROLLOUT, here)  # noqa: S102 - this file's own code
    check = ("import sys\nfrom mecanum_env import jit, core\n"
             "assert jit.PIPELINE == 'stock' and jit.STOCK_REASON == 'MECANUM_JIT=stock'\n"
             + _ROLLOUT +
             "assert 'mecanum_env._jit_tuned' not in sys.modules\n"
             "assert not any('no_cpython_wrapper' in d.targetoptions for d in (core._integrate, core._finish, core._fill))\n"
             "print(DIGEST)\n")
    out = _child(check, MECANUM_JIT="stock")
    assert out.returncode == 0, out.stderr
    assert out.stdout.split()[-1] == here["DIGEST"]


def test_a_bad_pipeline_request_is_one_line_naming_the_variable() -> None:
    out = _child("import mecanum_env", MECANUM_JIT="fast")
    assert out.returncode != 0
    assert out.stderr.strip().splitlines()[-1] == (
        "ValueError: MECANUM_JIT must be 'tuned' or 'stock' (or unset), got 'fast'")


def test_versions_outside_the_tested_range_select_the_stock_pipeline(monkeypatch: pytest.MonkeyPatch) -> None:
    import llvmlite

    assert _numba_compat.untested() is None  # this install is the tested one: its pipeline is tuned
    assert jit.PIPELINE == "tuned"
    assert _numba_compat.version_tuple("0.68.1") == (0, 68, 1)
    assert _numba_compat.version_tuple("0.69.0rc1") == (0, 69, 0)
    assert _numba_compat.version_tuple("0.70.0.dev0+12.gabc") == (0, 70, 0)
    for module, version in ((numba, "0.69.0"), (numba, "0.67.2"), (llvmlite, "0.51.0rc1")):
        with monkeypatch.context() as m:
            m.setattr(module, "__version__", version)
            reason = _numba_compat.untested()
            assert reason is not None and version in reason and "outside the tested range" in reason


def test_pyproject_declares_the_tested_range() -> None:
    tomllib = pytest.importorskip("tomllib")
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["dependencies"]
    for name, (low, high) in _numba_compat.TESTED.items():
        declared = [d.replace(" ", "") for d in deps if re.match(rf"{name}\b", d)]
        assert declared == [f"{name}>={'.'.join(map(str, low))},<{'.'.join(map(str, high))}"]


@tuned_only
def test_the_capability_check_names_a_missing_or_reshaped_internal(monkeypatch: pytest.MonkeyPatch) -> None:
    from numba.core.codegen import JITCodeLibrary

    from mecanum_env import _jit_tuned

    assert _jit_tuned.unsupported() is None
    with monkeypatch.context() as m:
        m.setattr(JITCodeLibrary, "_verify_declare_only_symbols", None)
        assert "_verify_declare_only_symbols" in _jit_tuned.unsupported()
    with monkeypatch.context() as m:
        m.setattr(JITCodeLibrary, "_optimize_final_module", lambda self, level: None)
        assert "_optimize_final_module" in _jit_tuned.unsupported()


@tuned_only
def test_kernels_compile_with_the_llvm_options_and_put_llvm_back_to_its_default(monkeypatch) -> None:
    """A kernel compiles (and compiles the kernels it calls) with the options of ``_jit_tuned.OPTIONS``, set
    once around the outermost compilation and put back to LLVM's defaults after it, also when the
    compilation fails; other numba code is untouched."""
    from mecanum_env import _jit_tuned as T

    calls: list[str] = []
    real = T.llvm.set_option
    monkeypatch.setattr(T.llvm, "set_option", lambda prog, opt: (calls.append(opt), real(prog, opt)))

    @jit.kernel()
    def inner(x):
        s = 0.0
        for v in x:
            s += v
        return s

    @jit.kernel()
    def outer(x):
        return inner(x) * 2.0

    @numba.njit
    def plain(x):
        return x.sum()

    around = [f"--force-vector-interleave={T.INTERLEAVE}", f"--inline-threshold={T.INLINE_THRESHOLD}",
              "--unroll-max-upperbound=0", "--enable-epilogue-vectorization=0", "--force-vector-interleave=0",
              "--inline-threshold=250", "--unroll-max-upperbound=8", "--enable-epilogue-vectorization=1"]
    assert outer(np.arange(4.0)) == 12.0
    assert calls == around
    assert T._depth == 0
    calls.clear()
    assert outer(np.arange(3.0)) == 6.0 and calls == []  # compiled: nothing set
    assert plain(np.arange(4.0)) == 6.0 and calls == []
    with pytest.raises(numba.TypingError):
        outer("not an array")
    assert calls == around
    assert T._depth == 0


@tuned_only
def test_an_option_this_llvm_does_not_know_is_never_set(monkeypatch) -> None:
    """An option LLVM does not know can exit the process: only those LLVM lists (in a child process), with
    values of their kind, are set; a made-up name, a negative count or a flag set to 2 are left out."""
    from mecanum_env import _jit_tuned as T

    listed = T._listed()
    assert listed["--force-vector-interleave"] == "uint" and listed["--enable-epilogue-vectorization"] is None
    bogus = (("--mecanum-no-such-option", 1, 0), ("--force-vector-interleave", -1, 0),
             ("--enable-epilogue-vectorization", 2, 1))
    monkeypatch.setattr(T, "OPTIONS", T.OPTIONS + bogus)
    monkeypatch.setattr(T, "_known", None)
    assert T.known_options() == T.OPTIONS[:-3]
    calls: list[str] = []
    real = T.llvm.set_option
    monkeypatch.setattr(T.llvm, "set_option", lambda prog, opt: (calls.append(opt), real(prog, opt)))

    @jit.kernel()
    def twice(x):
        return x * 2.0

    assert twice(1.5) == 3.0
    assert calls == [f"{n}={v}" for n, v, _ in T.OPTIONS[:-3]] + [f"{n}={v}" for n, _, v in T.OPTIONS[:-3]]


@tuned_only
def test_a_stage_is_optimised_only_where_it_is_linked() -> None:
    """A stage (compiled with :data:`mecanum_env.jit.STAGE`) keeps its code in a library that LLVM
    neither optimises nor compiles to machine code on its own; the kernel that calls it links that code in,
    optimises it (its loop vectorised) without inlining it, and computes the same result. Kernels and other
    numba code get numba's own library."""
    from numba.core.codegen import JITCodeLibrary

    from mecanum_env import _jit_tuned

    @jit.kernel(**{**jit.STAGE, "cache": False})
    def stage(x, out):
        for i in range(x.shape[0]):
            out[i] = x[i] * x[i]

    @jit.kernel()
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
    assert type(stage_cres.library) is _jit_tuned._StageLibrary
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


def test_an_unknown_role_is_refused() -> None:
    with pytest.raises(ValueError, match="role must be one of"):
        jit.kernel(role="fast")
