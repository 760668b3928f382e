"""Env-steps/s of SB3 VecEnvs on MecanumTrack-v0: the native batch against ``make_vec_env``.

Measures ``venv.step`` (random actions drawn beforehand, autoresets included: 1 s episodes) for
:class:`mecanum_env.sb3.MecanumTrackSB3VecEnv` and for ``make_vec_env(n_envs=N)`` with
``DummyVecEnv`` and ``SubprocVecEnv``, in the same run. Run::

    python benchmarks/bench_sb3_vec.py                       # N = 1, 8, 64; SubprocVecEnv up to N = 8
    python benchmarks/bench_sb3_vec.py --n-envs 16 256 --seconds 3

Prints a Markdown table of robot-steps per second (N × vector steps / wall time).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

import mecanum_env  # noqa: F401  (registers MecanumTrack-v0)
from mecanum_env import ENV_ID
from mecanum_env.sb3 import MecanumTrackSB3VecEnv

ENV_KWARGS = {"preset": "realistic", "duration": 1.0}


def steps_per_second(make: Callable[[], object], n: int, *, seconds: float) -> float:
    """Robot-steps/s of ``make()``'s VecEnv with ``n`` robots over about ``seconds`` of stepping."""
    venv = make()
    try:
        venv.seed(0)
        venv.reset()
        acts = np.random.default_rng(0).uniform(-5, 5, (256, n, 4)).astype(np.float32)
        for k in range(20):  # warm-up: compiled code, worker processes, first resets
            venv.step(acts[k % 256])
        done, t0 = 0, time.perf_counter()
        while True:
            for k in range(50):
                venv.step(acts[k % 256])
            done += 50
            elapsed = time.perf_counter() - t0
            if elapsed >= seconds:
                return n * done / elapsed
    finally:
        venv.close()


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-envs", type=int, nargs="+", default=[1, 8, 64], help="robots per VecEnv")
    ap.add_argument("--seconds", type=float, default=2.0, help="stepping time per measurement [s]")
    ap.add_argument("--subproc-max", type=int, default=8, help="largest N to run SubprocVecEnv with")
    args = ap.parse_args(argv)
    if any(n < 1 for n in args.n_envs):
        ap.error(f"--n-envs must be >= 1, got {args.n_envs}")
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    print(f"MecanumTrack-v0 {ENV_KWARGS}, {os.cpu_count()} CPUs; robot-steps/s (higher is better)\n")
    print("| N | MecanumTrackSB3VecEnv | make_vec_env + DummyVecEnv | make_vec_env + SubprocVecEnv | native / Dummy |")
    print("|---:|---:|---:|---:|---:|")
    for n in args.n_envs:
        ours = steps_per_second(lambda n=n: MecanumTrackSB3VecEnv(n, **ENV_KWARGS), n, seconds=args.seconds)
        dummy = steps_per_second(lambda n=n: make_vec_env(ENV_ID, n_envs=n, env_kwargs=ENV_KWARGS,
                                                          vec_env_cls=DummyVecEnv), n, seconds=args.seconds)
        if n <= args.subproc_max:
            sub = steps_per_second(lambda n=n: make_vec_env(ENV_ID, n_envs=n, env_kwargs=ENV_KWARGS,
                                                            vec_env_cls=SubprocVecEnv), n, seconds=args.seconds)
            sub_s = f"{sub:,.0f}"
        else:
            sub_s = "—"
        print(f"| {n} | {ours:,.0f} | {dummy:,.0f} | {sub_s} | {ours / dummy:.1f}× |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
