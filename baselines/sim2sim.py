"""Sim-to-sim: the scripted controllers, gains unchanged, on MuJoCo episodes paired with eq. 13's.

    python -m baselines.sim2sim                          # 8 seeds per suite, 20 s, 2 workers, runs/sim2sim/
    python -m baselines.sim2sim --seeds 16 --duration 30 --workers 2 --out results/

Every policy runs every episode twice: on MecanumTrack-v0 (eq. 13) and on MecanumTrackMuJoCo-v0
(passive rollers in contact with a floor, docs/mujoco.md). The same seed draws the same scenario on
both (true parameters, reference, τ_d, loads, initial pose, noise stream), so each MuJoCo episode is
paired with its eq. 13 twin: the table reports the paired ratio of the position RMSE, which says
whether a controller tuned and validated on eq. 13 keeps its accuracy on another plant.

Writes ``<out>/sim2sim.md`` (the table, with provenance) and ``<out>/sim2sim.csv`` (one row per
policy × physics × episode), atomically; the finished jobs (one policy, physics and suite each) are
kept under ``--cache`` (default ``runs/sim2sim-jobs/``) so that an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import mecanum_env  # noqa: F401  (registers the environments)
from mecanum_env import ENV_ID

from . import metrics as M
from .cli_kit import Parser, number, path, usage_errors, write_errors
from .gains import SHIPPED_TUNED_GAINS
from .io import atomic_write_json, atomic_write_text, check_writable_dir, provenance, read_json
from .pool import ForkPool, TaskFailed
from .registry import PolicyEntry
from .suites import SUITES, TRAIN_OPTIONS, ScenarioSpec

__all__ = ["PHYSICS", "SIM2SIM_SPECS", "main", "run_sim2sim", "scripted_entries", "write_report"]

MUJOCO_ENV_ID = "MecanumTrackMuJoCo-v0"
#: The two plants, by the name the table uses, and their Gymnasium ids.
PHYSICS: dict[str, str] = {"eq13": ENV_ID, "mujoco": MUJOCO_ENV_ID}
#: The randomized suite of the benchmark, and the realistic preset (noise, 5 N·m) on benchmark seeds.
SIM2SIM_SPECS: list[ScenarioSpec] = [
    SUITES["randomized"][0],
    ScenarioSpec("realistic", "realistic", dict(TRAIN_OPTIONS), seed_offset=6000),
]
LATE_WINDOW = 5.0
_CSV_FIRST = ["policy", "physics", "suite", "scenario", "seed", "reference"]

# the entries of a run, inherited by the worker processes (fork): factories need not pickle
def scripted_entries(*, tuned_file: str | Path | None = SHIPPED_TUNED_GAINS) -> list[PolicyEntry]:
    """The benchmark's scripted rows that can run on another plant: every registered controller with a
    paper-gain row that does not need the true plant, with its paper and its tuned gains
    (:func:`baselines.benchmark.policies.controller_rows`).

    Args:
        tuned_file: A tuned-gains file (``mecanum-tune``); None for the paper's gains only.
    """
    from .benchmark.policies import controller_rows

    return controller_rows(tuned_file=tuned_file, where=lambda spec: spec.paper_row is not None and not spec.true_model)


def _episodes(entry: PolicyEntry, physics: str, spec: ScenarioSpec, seeds: Sequence[int], duration: float,
              dt: float, mujoco: Mapping[str, Any] | None) -> list[dict[str, Any]]:
    """One policy on the episodes ``seeds`` of ``spec`` on one plant: one metrics row per episode.

    The episodes run side by side (one environment each, the policy on the batch of observations).
    """
    extra = {"mujoco": dict(mujoco)} if physics == "mujoco" and mujoco else {}
    envs = [gym.make(PHYSICS[physics], dt=dt, duration=duration, **extra) for _ in seeds]
    try:
        n, steps = len(seeds), max(1, round(duration / dt))
        resets = [env.reset(seed=int(s), options=dict(spec.options)) for env, s in zip(envs, seeds)]
        obs = np.stack([o for o, _ in resets])
        limits = np.array([info["params"].max_torque for _, info in resets])
        policy = entry.make(dt, {})
        err = np.full((steps, n, 3), np.nan)
        tau = np.full((steps, n, 4), np.nan)
        alive = np.ones(n, dtype=bool)
        length = np.full(n, steps)
        diverged = np.zeros(n, dtype=bool)
        start = np.ones(n, dtype=bool)
        for k in range(steps):
            act, _ = policy.predict(obs, episode_start=start)
            start[:] = False
            for i in np.flatnonzero(alive):
                o, _, term, trunc, info = envs[i].step(act[i])
                obs[i] = o
                err[k, i] = info["error"]
                tau[k, i] = info["tau_applied"]
                if term or trunc:
                    alive[i] = False
                    length[i] = k + 1
                    diverged[i] = term
            if not alive.any():
                break
    finally:
        for env in envs:
            env.close()
    m = M.episode_metrics(err, tau, dt=dt, limit=limits, late_window=LATE_WINDOW, length=length,
                          diverged=diverged)
    rows = []
    for i, seed in enumerate(seeds):
        row: dict[str, Any] = {"policy": entry.label, "physics": physics, "suite": spec.suite,
                               "scenario": spec.name, "seed": int(seed), "reference": resets[i][1]["reference"]}
        row.update({k: (bool(v[i]) if v.dtype == bool else float(v[i])) for k, v in m.items()})
        rows.append(row)
    return rows


_JobArgs = tuple[int, str, ScenarioSpec, list[int], float, float, "dict[str, Any] | None"]


def _job(entries: Sequence[PolicyEntry], args: _JobArgs) -> list[dict[str, Any]]:
    index, physics, spec, seeds, duration, dt, mujoco = args
    return _episodes(entries[index], physics, spec, seeds, duration, dt, mujoco)


def _job_key(entry: PolicyEntry, physics: str, spec: ScenarioSpec, seeds: Sequence[int], duration: float,
             dt: float, mujoco: Mapping[str, Any] | None) -> str:
    # the MuJoCo options do not change an eq. 13 episode: runs on other floors share those jobs
    mj = dict(mujoco or {}) if physics == "mujoco" else {}
    ident = json.dumps([entry.label, entry.info.get("gains"), physics, spec.key, dict(spec.options), list(seeds),
                        duration, dt, mj], sort_keys=True, default=str)
    return hashlib.sha256(ident.encode()).hexdigest()[:16]


def _plan(entries: Sequence[PolicyEntry], specs: Sequence[ScenarioSpec], n_seeds: int, duration: float,
          dt: float, mujoco: Mapping[str, Any] | None) -> list[tuple[str, _JobArgs]]:
    """One job per entry × physics × suite, with its resume key, in report order."""
    jobs = []
    for index, entry in enumerate(entries):
        for physics in PHYSICS:
            for spec in specs:
                seeds = spec.seeds("benchmark", n_seeds)
                key = _job_key(entry, physics, spec, seeds, duration, dt, mujoco)
                mj = dict(mujoco) if mujoco else None
                jobs.append((key, (index, physics, spec, seeds, duration, dt, mj)))
    return jobs


def _cached(jobs: Sequence[tuple[str, _JobArgs]], cache: Path | None) -> dict[str, list[dict[str, Any]]]:
    """The rows of the jobs already finished in ``cache`` (NaN is stored as null: JSON has no NaN)."""
    done: dict[str, list[dict[str, Any]]] = {}
    if cache is not None:
        for key, _ in jobs:
            path = cache / f"{key}.json"
            if path.is_file():
                done[key] = [{k: (float("nan") if v is None else v) for k, v in r.items()}
                             for r in read_json(path, what="sim2sim job file")]
    return done


def run_sim2sim(entries: Sequence[PolicyEntry], *, n_seeds: int = 8, duration: float = 20.0, workers: int = 2,
                out: str | Path | None = None, cache: str | Path | None = None,
                specs: Sequence[ScenarioSpec] | None = None, dt: float = 1e-3,
                mujoco: Mapping[str, Any] | None = None, progress: bool = True) -> list[dict[str, Any]]:
    """Every entry on both plants, on the same episodes; one metrics row per policy × physics × episode.

    Args:
        entries: The policies (:class:`~baselines.registry.PolicyEntry`; their factories are called in
            the worker processes).
        n_seeds: Episodes per suite (>= 1).
        duration: Episode length [s] (> 0).
        workers: Worker processes (>= 1; 1 runs in this process): forked
            (:class:`~baselines.pool.ForkPool`), they die with this process however it ends.
        out: Folder of the report (``sim2sim.md``, ``sim2sim.csv``); None writes none.
        cache: Folder of the finished jobs, read to resume and written as jobs finish; None keeps none.
        specs: The scenario suites (default :data:`SIM2SIM_SPECS`).
        dt: Control period [s].
        mujoco: :class:`~mecanum_env.mujoco.model.MuJoCoOptions` fields of the MuJoCo plant.
        progress: Print one line per finished job to stderr.

    Returns:
        The rows, in the order entries × physics × specs × seeds.

    Raises:
        ValueError: Bad arguments (one line naming the parameter), before any work.
        RuntimeError: A job failed in a worker (named: policy, physics, suite), or every worker died.
    """
    from mecanum_env.mujoco import available

    if not entries:
        raise ValueError("entries must hold at least one PolicyEntry")
    if int(n_seeds) != n_seeds or n_seeds < 1:
        raise ValueError(f"n_seeds must be an integer >= 1, got {n_seeds!r}")
    if not (np.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a finite number > 0 s, got {duration!r}")
    if int(workers) != workers or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    if not available():
        raise ValueError("the MuJoCo plant needs the mujoco extra: pip install 'mecanum-track[mujoco]'")
    specs = list(SIM2SIM_SPECS if specs is None else specs)
    if out is not None:
        check_writable_dir(out, name="out")
    if cache is not None:
        cache = check_writable_dir(cache, name="cache", create=True)
    jobs = _plan(entries, specs, int(n_seeds), float(duration), float(dt), mujoco)
    done = _cached(jobs, cache)
    todo = [(key, args) for key, args in jobs if key not in done]
    t0 = time.monotonic()

    def finished(key: str, rows: list[dict[str, Any]]) -> None:
        done[key] = rows
        if cache is not None:
            atomic_write_json(cache / f"{key}.json", [{k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                                                      for k, v in r.items()} for r in rows])
        if progress:
            r = rows[0]
            print(f"[sim2sim] {len(done)}/{len(jobs)} {r['policy']} on {r['physics']} {r['suite']} "
                  f"({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)

    if workers == 1 or len(todo) <= 1:
        for key, args in todo:
            finished(key, _job(entries, args))
    else:
        # forked workers that die with this process; the entries (closures) come with the fork
        with ForkPool(lambda args: _job(entries, args), [args for _, args in todo], min(int(workers), len(todo)),
                      what="a sim2sim worker process") as pool:
            try:
                for i, rows in pool.results():
                    finished(todo[i][0], rows)
            except TaskFailed as exc:
                index, physics, spec = todo[exc.index][1][:3]
                raise RuntimeError(f"policy {entries[index].label!r} on {physics} {spec.key} failed: "
                                   f"{exc.detail}") from None
    rows = [row for key, _ in jobs for row in done[key]]
    if out is not None:
        write_report(rows, Path(out), n_seeds=int(n_seeds), duration=float(duration), mujoco=mujoco)
    return rows


def _fmt(x: float, scale: float = 1.0, digits: int = 3) -> str:
    return "–" if x is None or not np.isfinite(x) else f"{x * scale:.{digits}g}"


def summary(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per policy and suite: median RMSEs on both plants, the paired RMSE ratio and failures.

    The ratio is MuJoCo's position RMSE over eq. 13's on the same episode; its median and a 95 %
    bootstrap interval of the mean log-ratio (reported as a ratio) summarise the pairs.
    """
    out = []
    keys = sorted({(r["policy"], r["suite"]) for r in rows}, key=lambda k: ([r["policy"] for r in rows].index(k[0]), k[1]))
    for policy, suite in keys:
        sel = {ph: {r["seed"]: r for r in rows if r["policy"] == policy and r["suite"] == suite and r["physics"] == ph}
               for ph in PHYSICS}
        seeds = sorted(set(sel["eq13"]) & set(sel["mujoco"]))
        a = np.array([sel["eq13"][s]["rmse_pos"] for s in seeds])
        b = np.array([sel["mujoco"][s]["rmse_pos"] for s in seeds])
        fa = np.array([sel["eq13"][s]["failed"] for s in seeds], dtype=bool)
        fb = np.array([sel["mujoco"][s]["failed"] for s in seeds], dtype=bool)
        ok = ~(fa | fb)
        logr = np.log(b[ok] / a[ok]) if ok.any() else np.array([])
        ci = M.bootstrap_ci(logr, rng=0) if logr.size > 1 else None
        out.append({
            "policy": policy, "suite": suite, "n": len(seeds),
            "rmse_pos_eq13": float(np.median(a)), "rmse_pos_mujoco": float(np.median(b)),
            "rmse_phi_eq13": float(np.median([sel["eq13"][s]["rmse_phi"] for s in seeds])),
            "rmse_phi_mujoco": float(np.median([sel["mujoco"][s]["rmse_phi"] for s in seeds])),
            "ratio_median": float(np.exp(np.median(logr))) if logr.size else float("nan"),
            "ratio_low": float(np.exp(ci.low)) if ci else float("nan"),
            "ratio_high": float(np.exp(ci.high)) if ci else float("nan"),
            "chattering_eq13": float(np.median([sel["eq13"][s]["chattering"] for s in seeds])),
            "chattering_mujoco": float(np.median([sel["mujoco"][s]["chattering"] for s in seeds])),
            "failed_eq13": int(fa.sum()), "failed_mujoco": int(fb.sum()),
        })
    return out


def write_report(rows: Sequence[Mapping[str, Any]], out: Path, *, n_seeds: int, duration: float,
                 mujoco: Mapping[str, Any] | None = None) -> None:
    """``out/sim2sim.csv`` (every row) and ``out/sim2sim.md`` (the summary), atomically."""
    prov = provenance()  # before the CSV below changes the tree
    keys = _CSV_FIRST + [k for k in M.EPISODE_KEYS]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow(r)
    atomic_write_text(out / "sim2sim.csv", buf.getvalue())
    lines = [
        "# Sim-to-sim: eq. 13 → MuJoCo, gains unchanged",
        "",
        f"{n_seeds} episodes per suite, {duration:g} s each, every episode on both plants (same seed, same "
        "scenario). Medians over the episodes; *ratio* is MuJoCo's position RMSE over eq. 13's on the same "
        "episode (median, and the 95 % bootstrap interval of the geometric mean), failed episodes excluded. "
        f"MuJoCo options: {dict(mujoco or {}) or 'defaults'} (docs/mujoco.md).",
        "",
        "| policy | suite | RMSE pos eq. 13 [mm] | RMSE pos MuJoCo [mm] | ratio | 95 % CI | RMSE φ eq. 13 [mrad] "
        "| RMSE φ MuJoCo [mrad] | chattering eq. 13 / MuJoCo [N·m/s] | failed eq. 13 / MuJoCo |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for s in summary(rows):
        lines.append(
            f"| {s['policy']} | {s['suite']} | {_fmt(s['rmse_pos_eq13'], 1e3)} | {_fmt(s['rmse_pos_mujoco'], 1e3)} "
            f"| {_fmt(s['ratio_median'])} | {_fmt(s['ratio_low'])}–{_fmt(s['ratio_high'])} "
            f"| {_fmt(s['rmse_phi_eq13'], 1e3)} | {_fmt(s['rmse_phi_mujoco'], 1e3)} "
            f"| {_fmt(s['chattering_eq13'])} / {_fmt(s['chattering_mujoco'])} "
            f"| {s['failed_eq13']}/{s['n']} / {s['failed_mujoco']}/{s['n']} |")
    lines += ["", "Provenance:", "", "```json", json.dumps(prov, indent=2), "```", ""]
    atomic_write_text(out / "sim2sim.md", "\n".join(lines))


def main(argv: Sequence[str] | None = None) -> int:
    """The command line (see the module docstring)."""
    from .benchmark.run import MAX_DURATION, MAX_JOBS, MAX_SEEDS

    ap = Parser(prog="python -m baselines.sim2sim", description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=number(int, 1, MAX_SEEDS), default=8, help="episodes per suite")
    ap.add_argument("--duration", type=number(float, 0, MAX_DURATION, low_open=True), default=20.0,
                    help="episode length [s]")
    ap.add_argument("--workers", type=number(int, 1, MAX_JOBS), default=2, help="worker processes")
    ap.add_argument("--out", type=path, default=Path("runs/sim2sim"), help="output folder")
    ap.add_argument("--cache", type=path, default=Path("runs/sim2sim-jobs"), help="finished jobs, to resume")
    ap.add_argument("--tuned", type=path, default=SHIPPED_TUNED_GAINS, help="tuned-gains file (default: shipped)")
    ap.add_argument("--ground-friction", type=float, default=None, help="MuJoCo floor friction μ (default 1)")
    args = ap.parse_args(argv)
    with write_errors(ap), usage_errors(ap):  # a full disk under --out or --cache: one line naming the file
        entries = scripted_entries(tuned_file=args.tuned)
        mujoco = {} if args.ground_friction is None else {"ground_friction": args.ground_friction}
        if mujoco:
            from mecanum_env.mujoco.model import MuJoCoOptions

            MuJoCoOptions(**mujoco)  # validate before any work
        run_sim2sim(entries, n_seeds=args.seeds, duration=args.duration, workers=args.workers, out=args.out,
                    cache=args.cache, mujoco=mujoco or None)
    print(f"wrote {args.out / 'sim2sim.md'} and {args.out / 'sim2sim.csv'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
