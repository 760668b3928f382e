"""Steps per second of MecanumTrack-v0 beside Gymnasium's CartPole-v1, in one process.

Single env: ``gym.make`` of both (default wrappers), pre-sampled actions, reset on episode end.
Vector env: MecanumTrack-v0's native vector env against CartPole-v1's native vector env
(``vectorization_mode="vector_entry_point"``) at the same N, pre-sampled actions, autoreset on.
Everything runs on one thread (numpy and numba); the machine's other core is left idle.

    python benchmarks/bench_env.py [--seconds 1.5] [--sizes 1 64 1024 8192] [--out results/bench_env.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import mecanum_env  # noqa: E402,F401


def _time_single(env_id: str, seconds: float, **kwargs) -> float:
    env = gym.make(env_id, **kwargs)
    env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(4096)]
    env.reset(seed=0)
    for a in acts[:512]:  # warm-up (compilation, caches)
        _, _, te, tr, _ = env.step(a)
        if te or tr:
            env.reset()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for a in acts:
            _, _, te, tr, _ = env.step(a)
            if te or tr:
                env.reset()
        n += len(acts)
    return n / (time.perf_counter() - t0)


def _time_vector(env_id: str, num_envs: int, seconds: float, **kwargs) -> float:
    env = gym.make_vec(env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs)
    env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(64)]
    env.reset(seed=0)
    for a in acts[:8]:
        env.step(a)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for a in acts:
            env.step(a)
        n += len(acts)
    return n * num_envs / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=1.5, help="time per measurement [s]")
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 64, 1024, 8192], help="vector env sizes N")
    ap.add_argument("--out", default=None, help="also write the table to this Markdown file")
    args = ap.parse_args(argv)
    mt_kwargs = dict(preset="ideal", duration=3600.0)
    rows = []
    cp = _time_single("CartPole-v1", args.seconds)
    mt = _time_single("MecanumTrack-v0", args.seconds, **mt_kwargs)
    rows.append(("single env (gym.make)", "1", cp, mt))
    for n in args.sizes:
        cp = _time_vector("CartPole-v1", n, args.seconds)
        mt = _time_vector("MecanumTrack-v0", n, args.seconds, **mt_kwargs)
        rows.append(("native vector env", str(n), cp, mt))
    lines = [f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, 1 thread; "
             f"numpy {np.__version__}, gymnasium {gym.__version__}.", "",
             "| env | N | CartPole-v1 steps/s | MecanumTrack-v0 steps/s | ratio |",
             "|---|---:|---:|---:|---:|"]
    for kind, n, cp, mt in rows:
        lines.append(f"| {kind} | {n} | {cp:,.0f} | {mt:,.0f} | {mt / cp:.2f}x |")
    text = "\n".join(lines)
    print(text)
    if args.out:
        os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
        tmp = args.out + ".tmp"
        with open(tmp, "w") as fh:
            fh.write(text + "\n")
        os.replace(tmp, args.out)


if __name__ == "__main__":
    main()
