"""Cold start of MecanumTrack-v0: what a fresh clone pays before its first step, and again when warm.

Each measurement runs in a fresh Python process with a private, initially empty ``NUMBA_CACHE_DIR``
(a temporary folder this script creates and removes), one thread:

1. cold: ``import mecanum_env``; the first ``gym.make("MecanumTrack-v0")`` + ``reset()`` + ``step()``;
   then the first step of a native vector env (N = 8) in the same process;
2. warm: the same, in a new process that finds the cache the first one filled.

Wall-clock and CPU seconds of the process are reported, its child processes' included (CPU time is
what compilation costs; on a shared machine the wall clock also counts the time other jobs hold the
core). The environment is passed on: ``MECANUM_JIT=stock python benchmarks/bench_coldstart.py``
measures numba's stock pipeline (mecanum_env.jit). The load average is
printed beside the figures.

    python benchmarks/bench_coldstart.py [--out results/bench_coldstart.md]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
from baselines.cli_kit import usage_errors, write_errors
from baselines.io import atomic_write_text, check_writable_dir

_CHILD = r"""
import json, resource, time
def cpu():  # this process's, and its children's (the one that lists LLVM's options at the first compilation)
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + r.ru_utime + r.ru_stime
t0, c0 = time.perf_counter(), cpu()
import gymnasium as gym
import numpy as np
import mecanum_env
t1, c1 = time.perf_counter(), cpu()
env = gym.make("MecanumTrack-v0")
env.reset(seed=0)
env.step(env.action_space.sample())
t2, c2 = time.perf_counter(), cpu()
venv = gym.make_vec("MecanumTrack-v0", num_envs=8, vectorization_mode="vector_entry_point")
venv.reset(seed=0)
venv.step(venv.action_space.sample())
t3, c3 = time.perf_counter(), cpu()
print(json.dumps({"import": [t1 - t0, c1 - c0], "single": [t2 - t1, c2 - c1], "vector": [t3 - t2, c3 - c2]}))
"""


def _run(cache: str) -> dict[str, list[float]]:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache, NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1",
               MKL_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", _CHILD], env=env, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def measure() -> tuple[dict[str, list[float]], dict[str, list[float]], float, float]:
    """Cold and warm [wall s, CPU s] of each stage (import, single, vector); the load average before and after."""
    cache = tempfile.mkdtemp(prefix="mecanum-numba-cache-")
    try:
        load0 = os.getloadavg()[0]
        cold = _run(cache)
        warm = _run(cache)
        load1 = os.getloadavg()[0]
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    return cold, warm, load0, load1


def table(cold: dict[str, list[float]], warm: dict[str, list[float]], load0: float, load1: float) -> str:
    """The Markdown table of :func:`measure`'s figures."""
    lines = [(f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, 1 thread; "
              f"load average {load0:.1f} before, {load1:.1f} after."), "",
             "| stage | cold cache: wall s | cold: CPU s | warm cache: wall s | warm: CPU s |",
             "|---|---:|---:|---:|---:|"]
    names = {"import": "import mecanum_env", "single": "first gym.make + reset + step",
             "vector": "then first vector-env (N = 8) reset + step"}
    for key, label in names.items():
        lines.append(f"| {label} | {cold[key][0]:.1f} | {cold[key][1]:.1f} | {warm[key][0]:.1f} | {warm[key][1]:.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=None, help="also write the table to this Markdown file")
    args = ap.parse_args(argv)
    if args.out:
        with usage_errors(ap):  # before the measurement
            check_writable_dir(Path(args.out).parent, name="--out's folder")
    text = table(*measure())
    print(text)
    if args.out:
        with write_errors(ap):
            atomic_write_text(args.out, text + "\n")
    return text


if __name__ == "__main__":
    main()
