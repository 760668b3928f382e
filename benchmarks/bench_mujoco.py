"""Steps per second of MecanumTrackMuJoCo-v0 beside MecanumTrack-v0, in one process, one thread.

Single envs (``gym.make``, default wrappers), 1 ms control period, the ``ideal`` preset, pre-sampled
actions uniform in ±3 N·m (within traction, so that no episode diverges), reset on episode end
(30 s episodes). Also: MuJoCo's bare ``mj_step`` on the same model (no environment around it), the
capsule rollers, the time of a reset (which settles the robot on its rollers) and of its settling
steps alone, and the ratio of an env step to a bare ``mj_step`` (the same actions on the env's own
model, in alternating chunks of 16 steps, the median: the Python around ``mj_step`` that the
environment costs), split into Gymnasium's wrappers and the environment itself. The load average at the start
and at the end says how busy the machine was.

    python benchmarks/bench_mujoco.py [--seconds 2] [--out results/mujoco/bench.md]
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import gymnasium as gym
import numpy as np

import mecanum_env  # noqa: F401
from baselines.cli_kit import usage_errors, write_errors
from baselines.io import atomic_write_text, check_writable_dir, provenance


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


def _time_resets(env_ids: tuple[str, ...], presets: tuple[str, ...], rounds: int = 200
                 ) -> dict[tuple[str, str], float]:
    """The time of a seeded reset [s] of each env of ``env_ids`` on each preset of ``presets``: the median of
    ``rounds`` resets, the cases taking turns (on a shared machine another process takes the core for a
    few ms every few resets: the median keeps those resets out, and a burst falls on all cases alike)."""
    envs = {(e, p): gym.make(e, preset=p) for e in env_ids for p in presets}
    for env in envs.values():
        env.reset(seed=0)
    times: dict[tuple[str, str], list[float]] = {case: [] for case in envs}
    for r in range(rounds):
        for case, env in envs.items():
            t0 = time.perf_counter()
            env.reset(seed=r + 1)
            times[case].append(time.perf_counter() - t0)
    return {case: float(np.median(t)) for case, t in times.items()}


def _step_ratio(seconds: float, chunk: int = 16) -> dict[str, float]:
    """An env step beside a bare ``mj_step`` on the env's own model, in alternating chunks of ``chunk`` steps
    (about ``seconds`` in all; the three take turns in rotating order, so that none always follows the
    same one): the medians over the rounds (one chunk of each) of the env step (``gym.make``'s env)
    ``env``, the same env without Gymnasium's wrappers (``env.unwrapped``) ``bare`` and the bare
    ``mj_step`` ``raw`` [s], of their ratio ``ratio`` and of the wrappers' share ``wrappers`` [s];
    ``lo``, ``hi``: the quartiles of the rounds' ratios; ``chunk``. Short chunks (under a millisecond) and
    medians keep out the rounds in which another process took the core (for a few ms at a time)."""
    import mujoco

    env = gym.make("MecanumTrackMuJoCo-v0", preset="ideal")
    bare = gym.make("MecanumTrackMuJoCo-v0", preset="ideal").unwrapped
    acts = np.random.default_rng(0).uniform(-3, 3, size=(1024, 4)).astype(np.float32)
    env.reset(seed=0)
    bare.reset(seed=0)
    model = env.unwrapped.model
    data = mujoco.MjData(model)
    mujoco.mj_copyData(data, model, env.unwrapped.data)
    for a in acts[:256]:
        env.step(a)
        bare.step(a)

    def run_env(e: gym.Env, block: np.ndarray) -> float:
        t0 = time.perf_counter()
        for a in block:
            _, _, te, tr, _ = e.step(a)
            if te or tr:
                e.reset()
        return time.perf_counter() - t0

    def run_raw(block: np.ndarray) -> float:
        t0 = time.perf_counter()
        for a in block:
            data.ctrl[:] = a
            mujoco.mj_step(model, data)
        return time.perf_counter() - t0

    runs = (run_raw, lambda block: run_env(env, block), lambda block: run_env(bare, block))
    rounds = max(9, round(seconds / (3 * chunk * 1e-4)))  # at about 100 µs a step
    t = np.empty((rounds, 3))
    for r in range(rounds):
        block = acts[(r * chunk) % len(acts):][:chunk]
        for j in range(3):
            k = (r + j) % 3
            t[r, k] = runs[k](block) / len(block)
    raw_t, env_t, bare_t = t.T
    ratios = env_t / raw_t
    return {"env": float(np.median(env_t)), "bare": float(np.median(bare_t)), "raw": float(np.median(raw_t)),
            "ratio": float(np.median(ratios)), "lo": float(np.percentile(ratios, 25)),
            "hi": float(np.percentile(ratios, 75)), "wrappers": float(np.median(env_t - bare_t)), "chunk": chunk}


def _time_settle(rounds: int = 200) -> tuple[int, float]:
    """(physics steps a reset settles for, their time [s]): that many ``mj_step`` of the robot at rest on its
    rollers (the state a reset leaves, restored by ``mj_copyData`` before each, untimed), the median of
    ``rounds``."""
    import mujoco

    from mecanum_env.mujoco.env import RESETTLE_TIME

    env = gym.make("MecanumTrackMuJoCo-v0", preset="ideal")
    env.reset(seed=0)
    model, settled = env.unwrapped.model, env.unwrapped.data
    data = mujoco.MjData(model)
    steps = max(1, round(RESETTLE_TIME / model.opt.timestep))
    settle_t = []
    for _ in range(rounds):
        mujoco.mj_copyData(data, model, settled)
        t0 = time.perf_counter()
        mujoco.mj_step(model, data, nstep=steps)
        settle_t.append(time.perf_counter() - t0)
    return steps, float(np.median(settle_t))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="timing per case [s] (default 2)")
    ap.add_argument("--out", default=None, help="write a Markdown table here (e.g. results/mujoco/bench.md)")
    args = ap.parse_args(argv)
    if not args.seconds > 0:
        ap.error(f"--seconds must be > 0, got {args.seconds}")
    if args.out:
        with usage_errors(ap):  # before the measurement
            check_writable_dir(Path(args.out).parent, name="--out's folder")
    mj_id = "MecanumTrackMuJoCo-v0"
    rows = [
        ("MecanumTrack-v0 (eq. 13, RK4 1 ms)", _time_env("MecanumTrack-v0", args.seconds)),
        (f"{mj_id} (ellipsoid rollers, default)", _time_env(mj_id, args.seconds)),
        (f"{mj_id} (capsule rollers)", _time_env(mj_id, args.seconds, mujoco={"roller_shape": "capsule"})),
        ("bare mujoco.mj_step, ellipsoid rollers", _time_mj_step(args.seconds)),
        ("bare mujoco.mj_step, capsule rollers", _time_mj_step(args.seconds, roller_shape="capsule")),
    ]
    load0 = os.getloadavg()
    r = _step_ratio(args.seconds * 2)
    presets = ("ideal", "randomized")
    reset_t = _time_resets(("MecanumTrack-v0", mj_id), presets)
    resets = {p: (reset_t["MecanumTrack-v0", p], reset_t[mj_id, p]) for p in presets}
    settle_steps, settle = _time_settle()
    lines = [f"# MuJoCo plant speed ({platform.processor() or platform.machine()}, one thread)", "",
             "| what | steps/s |", "|---|---|"]
    lines += [f"| {name} | {v:,.0f} |" for name, v in rows]
    lines += ["", f"env step / bare `mj_step` (alternating chunks of {r['chunk']:.0f} steps, median): {1e6 * r['env']:.1f} µs / "
              f"{1e6 * r['raw']:.1f} µs = **{r['ratio']:.2f}×** (half the rounds within {r['lo']:.2f}-{r['hi']:.2f}×); of the "
              f"{1e6 * (r['env'] - r['raw']):.1f} µs over `mj_step`, Gymnasium's wrappers (`gym.make`) "
              f"{1e6 * r['wrappers']:.1f} µs, the environment itself (`env.unwrapped.step`) "
              f"{1e6 * (r['bare'] - r['raw']):.1f} µs", ""]
    lines += [f"reset (`{p}`): MecanumTrack-v0 {1e3 * a:.2f} ms, {mj_id} **{1e3 * b:.2f} ms** "
              "(includes settling on the rollers)" for p, (a, b) in resets.items()]
    lines += ["", f"of which settling: {settle_steps} `mj_step` of the robot at rest on its rollers, {1e3 * settle:.2f} ms"]
    lines += ["", f"load average at the start: {', '.join(f'{x:.1f}' for x in load0)}, at the end: "
              f"{', '.join(f'{x:.1f}' for x in os.getloadavg())} ({os.cpu_count()} cores)", "",
              "Command: `python benchmarks/bench_mujoco.py" + (f" --out {args.out}`" if args.out else "`"), "",
              "Provenance:", "", "```", str(provenance()), "```", ""]
    text = "\n".join(lines)
    print(text)
    if args.out:
        with write_errors(ap):
            atomic_write_text(args.out, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
