"""Steps per second of MecanumTrackMuJoCo-v0 beside MecanumTrack-v0, in one process, one thread.

Single envs (``gym.make``, default wrappers), 1 ms control period, the ``ideal`` preset, pre-sampled
actions uniform in ±3 N·m (within traction, so that no episode diverges), reset on episode end
(30 s episodes). Also: MuJoCo's bare ``mj_step`` on the same model (no environment around it), the
capsule rollers, the time of a reset (which settles the robot on its rollers), and the ratio of an
env step to a bare ``mj_step`` (the same actions on the env's own model, in alternating rounds, the
median round: the Python around ``mj_step`` that the environment costs).

    python benchmarks/bench_mujoco.py [--seconds 2] [--out results/mujoco/bench.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym
import numpy as np

import mecanum_env  # noqa: F401
from baselines.io import atomic_write_text, provenance


def _time_env(env_id: str, seconds: float, **kwargs) -> float:
    env = gym.make(env_id, preset="ideal", **kwargs)
    acts = np.random.default_rng(0).uniform(-3, 3, size=(2048, 4)).astype(np.float32)
    env.reset(seed=0)
    for a in acts[:256]:  # warm-up (compilation, caches)
        env.step(a)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for a in acts:
            _, _, te, tr, _ = env.step(a)
            if te or tr:
                env.reset()
        n += len(acts)
    return n / (time.perf_counter() - t0)


def _time_mj_step(seconds: float, **options) -> float:
    import mujoco

    from mecanum_env import RobotParams
    from mecanum_env.mujoco.model import MuJoCoOptions, compile_model

    model = compile_model(RobotParams(), MuJoCoOptions(**options))
    data = mujoco.MjData(model)
    data.ctrl[:] = [1.5, 1.0, 1.5, 1.0]
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(1000):
            mujoco.mj_step(model, data)
        n += 1000
    return n / (time.perf_counter() - t0)


def _time_reset(env_id: str, preset: str = "randomized", n: int = 50, rounds: int = 5) -> float:
    """Median over ``rounds`` of the mean time of ``n`` seeded resets [s]."""
    env = gym.make(env_id, preset=preset)
    env.reset(seed=0)
    times = []
    for r in range(rounds):
        t0 = time.perf_counter()
        for s in range(n):
            env.reset(seed=r * n + s)
        times.append((time.perf_counter() - t0) / n)
    return float(np.median(times))


def _step_ratio(seconds: float, rounds: int = 9) -> tuple[float, float, float]:
    """(env step [s], bare ``mj_step`` [s], their ratio), medians of alternating rounds on the env's own model."""
    import mujoco

    env = gym.make("MecanumTrackMuJoCo-v0", preset="ideal")
    acts = np.random.default_rng(0).uniform(-3, 3, size=(1024, 4)).astype(np.float32)
    env.reset(seed=0)
    model = env.unwrapped.model
    data = mujoco.MjData(model)
    mujoco.mj_copyData(data, model, env.unwrapped.data)
    for a in acts[:256]:
        env.step(a)
    n = max(1, round(seconds / rounds / 1e-4 / len(acts)))  # about ``seconds`` in all at 100 µs a step
    env_t, raw_t = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        for _ in range(n):
            for a in acts:
                data.ctrl[:] = a
                mujoco.mj_step(model, data)
        raw_t.append((time.perf_counter() - t0) / (n * len(acts)))
        t0 = time.perf_counter()
        for _ in range(n):
            for a in acts:
                _, _, te, tr, _ = env.step(a)
                if te or tr:
                    env.reset()
        env_t.append((time.perf_counter() - t0) / (n * len(acts)))
    ratios = np.array(env_t) / np.array(raw_t)
    return float(np.median(env_t)), float(np.median(raw_t)), float(np.median(ratios))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="timing per case [s] (default 2)")
    ap.add_argument("--out", default=None, help="write a Markdown table here (e.g. results/mujoco/bench.md)")
    args = ap.parse_args(argv)
    if not args.seconds > 0:
        ap.error(f"--seconds must be > 0, got {args.seconds}")
    mj_id = "MecanumTrackMuJoCo-v0"
    rows = [
        ("MecanumTrack-v0 (eq. 13, RK4 1 ms)", _time_env("MecanumTrack-v0", args.seconds)),
        (f"{mj_id} (ellipsoid rollers, default)", _time_env(mj_id, args.seconds)),
        (f"{mj_id} (capsule rollers)", _time_env(mj_id, args.seconds, mujoco={"roller_shape": "capsule"})),
        ("bare mujoco.mj_step, ellipsoid rollers", _time_mj_step(args.seconds)),
        ("bare mujoco.mj_step, capsule rollers", _time_mj_step(args.seconds, roller_shape="capsule")),
    ]
    env_t, raw_t, ratio = _step_ratio(args.seconds * 2)
    resets = {p: (_time_reset("MecanumTrack-v0", p), _time_reset(mj_id, p)) for p in ("ideal", "randomized")}
    lines = [f"# MuJoCo plant speed ({platform.processor() or platform.machine()}, one thread)", "",
             "| what | steps/s |", "|---|---|"]
    lines += [f"| {name} | {v:,.0f} |" for name, v in rows]
    lines += ["", f"env step / bare `mj_step` (alternating rounds, median): {1e6 * env_t:.1f} µs / "
              f"{1e6 * raw_t:.1f} µs = **{ratio:.2f}×**", ""]
    lines += [f"reset (`{p}`): MecanumTrack-v0 {1e3 * a:.2f} ms, {mj_id} **{1e3 * b:.2f} ms** "
              "(includes settling on the rollers)" for p, (a, b) in resets.items()]
    lines += ["", f"load average at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())} "
              f"({os.cpu_count()} cores)", "",
              "Command: `python benchmarks/bench_mujoco.py" + (f" --out {args.out}`" if args.out else "`"), "",
              "Provenance:", "", "```", str(provenance()), "```", ""]
    text = "\n".join(lines)
    print(text)
    if args.out:
        atomic_write_text(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
