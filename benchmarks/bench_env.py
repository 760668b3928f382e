"""Steps per second of MecanumTrack-v0 on every preset and in closed loop, beside Gymnasium's CartPole.

Everything runs in one process on one thread (numpy and numba), after a warm-up that compiles:

* single env: ``gym.make`` of MecanumTrack-v0 (ideal) and CartPole-v1, pre-sampled actions;
* vector env: MecanumTrack-v0's native vector env on each preset against Gymnasium's
  ``CartPoleVectorEnv`` at the same N, pre-sampled uniform ±2 N·m torques (the size tracking needs),
  autoreset on;
* closed loop: ``policy.predict(obs)`` + vector step for iPD, iPDSMC and the classical SMC
  (:func:`baselines.make_policy`, paper gains) on the realistic preset, beside that preset's
  env-only figure at the same N;
* cold start (``--coldstart``): :mod:`benchmarks.bench_coldstart` in fresh processes;
* the speed goals these figures measure, each with its figure and whether it is met.

Rates are robot-steps per CPU-second of this process (``time.process_time``): on a shared machine
the wall clock also counts the time other jobs hold the core, the CPU time does not. Each
measurement is repeated ``--repeats`` times, interleaved with its reference, and the best is kept.
The load average is printed with the table.

    python benchmarks/bench_env.py [--seconds 1.0] [--sizes 64 1024 8192] [--coldstart] [--out results/bench_env.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

import mecanum_env  # noqa: F401
from baselines import make_policy
from baselines.io import atomic_write_text

PRESETS = ("ideal", "disturbed", "randomized", "realistic")
CONTROLLERS = ("ipd", "ipdsmc", "smc")
_clock = time.process_time


def _rate(step, n_robots: int, seconds: float) -> float:
    """Robot-steps per CPU-second of ``step()`` (one call = one step of ``n_robots``)."""
    n, t0 = 0, _clock()
    while _clock() - t0 < seconds:
        for _ in range(32):
            step()
        n += 32
    return n * n_robots / (_clock() - t0)


def _single(env_id: str, **kwargs):
    env = gym.make(env_id, **kwargs)
    env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(4096)]
    env.reset(seed=0)
    it = iter(range(1 << 62))

    def step():
        _, _, te, tr, _ = env.step(acts[next(it) % 4096])
        if te or tr:
            env.reset()
    for _ in range(512):
        step()
    return step


def _cartpole_vector(n: int):
    env = CartPoleVectorEnv(num_envs=n)
    env.action_space.seed(0)
    acts = [env.action_space.sample() for _ in range(64)]
    env.reset(seed=0)
    it = iter(range(1 << 62))

    def step():
        env.step(acts[next(it) % 64])
    for _ in range(8):
        step()
    return step


def _mecanum_vector(n: int, preset: str):
    env = gym.make_vec("MecanumTrack-v0", num_envs=n, vectorization_mode="vector_entry_point", preset=preset,
                       duration=3600.0)
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-2.0, 2.0, (n, 4)).astype(np.float32) for _ in range(64)]
    env.reset(seed=0)
    it = iter(range(1 << 62))

    def step():
        env.step(acts[next(it) % 64])
    for _ in range(8):
        step()
    return step


def _closed_loop(n: int, preset: str, controller: str):
    env = gym.make_vec("MecanumTrack-v0", num_envs=n, vectorization_mode="vector_entry_point", preset=preset,
                       duration=3600.0)
    policy = make_policy(controller, max_torque=env.unwrapped.max_torque)
    obs = [env.reset(seed=0)[0]]

    def step():
        action, _ = policy.predict(obs[0])
        obs[0] = env.step(action)[0]
    for _ in range(8):
        step()
    return step


def _best(pairs: list[tuple], seconds: float, repeats: int) -> list[float]:
    """Best rate of each (step, n) over ``repeats`` interleaved rounds."""
    best = [0.0] * len(pairs)
    for _ in range(repeats):
        for j, (step, n) in enumerate(pairs):
            best[j] = max(best[j], _rate(step, n, seconds))
    return best


def _met(ok: bool) -> str:
    return "met" if ok else "**not met**"


def _goals(env_rate: dict[tuple[int, str], float], cart_rate: dict[int, float],
           loop_rate: dict[tuple[int, str], float], cold: dict[str, list[float]] | None) -> list[str]:
    """One line per speed goal these figures measure: the figure, the goal, met or not.

    The cold start is judged on CPU seconds (the compile work; on a shared machine the wall clock
    also counts other jobs), the rates as measured (per CPU-second).
    """
    out = []
    if cold is not None:
        wall, cpu = cold["single"]
        out.append(f"* Cold start, first single-env step: {cpu:.1f} CPU-s ({wall:.1f} s wall); goal <= 10 s: "
                   f"{_met(cpu <= 10.0)}.")
        wall, cpu = cold["vector"]
        out.append(f"* Then the first vector-env step: {cpu:.1f} CPU-s more ({wall:.1f} s wall); "
                   f"goal <= 10 s more: {_met(cpu <= 10.0)}.")
    for n in sorted(cart_rate):
        ratio = env_rate[(n, "ideal")] / min(env_rate[(n, p)] for p in PRESETS)
        cart = env_rate[(n, "realistic")] / cart_rate[n]
        line = f"* N = {n}: slowest preset / ideal {ratio:.2f}x, goal <= 1.5x: {_met(ratio <= 1.5)}; "
        line += f"realistic / CartPoleVectorEnv {cart:.2f}x"
        out.append(line + (f", goal >= 0.3x: {_met(cart >= 0.3)}." if n == 1024 else "."))
    for n, c in sorted(k for k in loop_rate if k[1] != "env"):
        r = loop_rate[(n, c)] / loop_rate[(n, "env")]
        out.append(f"* Closed loop {c}, realistic, N = {n}: {r:.2f}x the env alone, "
                   f"goal >= 0.5x: {_met(r >= 0.5)}.")
    return out


def main(argv: list[str] | None = None) -> str:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=1.0, help="CPU time per measurement [s]")
    ap.add_argument("--repeats", type=int, default=2, help="interleaved rounds; the best is kept")
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 1024, 8192], help="vector env sizes N")
    ap.add_argument("--loop-sizes", type=int, nargs="+", default=[256, 1024], help="closed-loop sizes N")
    ap.add_argument("--coldstart", action="store_true", help="also measure the cold start (fresh processes)")
    ap.add_argument("--out", default=None, help="also write the tables to this Markdown file")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    sec, rep = args.seconds, args.repeats
    lines = []

    cp, mt = _best([(_single("CartPole-v1"), 1), (_single("MecanumTrack-v0", preset="ideal", duration=3600.0), 1)],
                   sec, rep)
    lines += ["**Single env** (`gym.make`, default wrappers):", "",
              "| env | CartPole-v1 steps/s | MecanumTrack-v0 (ideal) steps/s | ratio |", "|---|---:|---:|---:|",
              f"| single env | {cp:,.0f} | {mt:,.0f} | {mt / cp:.2f}x |", ""]

    lines += ["**Native vector env**, ±2 N·m torques (robot-steps/s; ratios to CartPoleVectorEnv and to ideal):", "",
              "| N | CartPoleVectorEnv | " + " | ".join(PRESETS) + " | slowest / ideal |",
              "|---:|---:|" + "---:|" * len(PRESETS) + "---:|"]
    env_rate: dict[tuple[int, str], float] = {}
    cart_rate: dict[int, float] = {}
    loop_rate: dict[tuple[int, str], float] = {}
    for n in args.sizes:
        pairs = [(_cartpole_vector(n), n)] + [(_mecanum_vector(n, p), n) for p in PRESETS]
        rates = _best(pairs, sec, rep)
        cart_rate[n] = rates[0]
        for p, r in zip(PRESETS, rates[1:]):
            env_rate[(n, p)] = r
        cells = [f"{r / 1e6:.2f}M ({r / rates[0]:.2f}x)" for r in rates[1:]]
        lines.append(f"| {n} | {rates[0] / 1e6:.2f}M | " + " | ".join(cells)
                     + f" | {rates[1] / min(rates[1:]):.2f}x |")
    lines.append("")

    lines += [("**Closed loop** on the realistic preset: `policy.predict(obs)` + vector step (robot-steps/s; "
               "ratio to the env alone):"), "",
              "| N | env only | " + " | ".join(CONTROLLERS) + " |", "|---:|---:|" + "---:|" * len(CONTROLLERS)]
    for n in args.loop_sizes:
        pairs = [(_mecanum_vector(n, "realistic"), n)] + [(_closed_loop(n, "realistic", c), n) for c in CONTROLLERS]
        rates = _best(pairs, sec, rep)
        loop_rate[(n, "env")] = rates[0]
        for c, r in zip(CONTROLLERS, rates[1:]):
            loop_rate[(n, c)] = r
        cells = [f"{r / 1e6:.2f}M ({r / rates[0]:.2f}x)" for r in rates[1:]]
        lines.append(f"| {n} | {rates[0] / 1e6:.2f}M | " + " | ".join(cells) + " |")
    lines.append("")

    cold = None
    if args.coldstart:
        from benchmarks.bench_coldstart import measure, table

        cold, warm, c_load0, c_load1 = measure()
        lines += ["**Cold start** (fresh processes, empty private numba cache, then warm):", "",
                  table(cold, warm, c_load0, c_load1), ""]

    lines += ["**Speed goals**, from the figures above:", ""]
    lines += _goals(env_rate, cart_rate, loop_rate, cold) + [""]

    load1 = os.getloadavg()[0]
    head = [(f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, 1 thread; numpy "
             f"{np.__version__}, gymnasium {gym.__version__}; load average {load0:.1f} at the start, {load1:.1f} "
             "at the end; rates per CPU-second of the process."), ""]
    text = "\n".join(head + lines).rstrip() + "\n"
    print(text)
    if args.out:
        atomic_write_text(args.out, text)
    return text


if __name__ == "__main__":
    main()
