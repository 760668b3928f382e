"""Typical episode returns of MecanumTrack-v0, per scripted controller and preset, split by reward term.

What an RL user needs to read a learning curve: the return (and its tracking, effort and smoothness
sums) that the paper's controllers reach on the default 30 s episode of each preset. Run::

    python benchmarks/reward_scale.py                 # 8 seeds per cell, the table of README.md
    python benchmarks/reward_scale.py --seeds 2 --duration 5

It prints a Markdown table (mean over seeds; diverged episodes count with their return up to the end).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence

import gymnasium as gym
import numpy as np

import mecanum_env
from baselines.policies import make_policy
from mecanum_env import ENV_ID

TERMS = ("r_tracking", "r_effort", "r_smoothness")
POLICIES = ("ipd", "smc", "ipdsmc")


def episode_returns(policy: str, preset: str, *, seeds: Sequence[int], duration: float | None,
                    dt: float = 1e-3) -> dict[str, np.ndarray]:
    """Return and per-term sums of one episode per seed, shape (len(seeds),) each, plus ``diverged``."""
    kwargs = {"preset": preset, "dt": dt}
    if duration is not None:
        kwargs["duration"] = duration
    env = gym.make_vec(ENV_ID, num_envs=len(seeds), vectorization_mode="vector_entry_point", **kwargs)
    pol = make_policy(policy, dt=dt, max_torque=float(env.unwrapped.max_torque))
    obs, _ = env.reset(seed=list(seeds))
    n = len(seeds)
    sums = {k: np.zeros(n) for k in ("return",) + TERMS}
    alive = np.ones(n, dtype=bool)
    diverged = np.zeros(n, dtype=bool)
    start = np.ones(n, dtype=bool)
    while alive.any():
        action, _ = pol.predict(obs, episode_start=start)
        start[:] = False
        obs, reward, term, trunc, info = env.step(action)
        sums["return"][alive] += reward[alive]
        for k in TERMS:
            sums[k][alive] += info[k][alive]
        diverged |= alive & term
        alive &= ~(term | trunc)
    env.close()
    return {**sums, "diverged": diverged}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=8, help="episodes per (controller, preset)")
    ap.add_argument("--duration", type=float, default=None, help="episode length [s] (default: the env's 30 s)")
    ap.add_argument("--presets", nargs="+", default=list(mecanum_env.PRESETS), choices=list(mecanum_env.PRESETS))
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error(f"--seeds must be >= 1, got {args.seeds}")
    t0 = time.perf_counter()
    print("| preset | controller | return | r_tracking | r_effort | r_smoothness | diverged |")
    print("|---|---|---:|---:|---:|---:|---:|")
    for preset in args.presets:
        for policy in POLICIES:
            r = episode_returns(policy, preset, seeds=range(args.seeds), duration=args.duration)
            cells = " | ".join(f"{r[k].mean():.1f}" for k in ("return",) + TERMS)
            print(f"| {preset} | {policy} | {cells} | {int(r['diverged'].sum())}/{args.seeds} |", flush=True)
    print(f"\n{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
