"""The benchmark driver: every policy on every suite, in worker processes, resumable, then the outputs.

Each policy's results are kept under ``<out>/.partial/`` as soon as it finishes
(:mod:`baselines.benchmark.resume`), so an interrupted run loses at most the policies in progress;
the same call again resumes. Workers, for the policies and for the plots, are a
:class:`~baselines.pool.ForkPool`: forked processes that inherit their job (no module state) and
ignore SIGINT (the parent alone decides, on Ctrl-C, to stop them). They die with the parent however
it ends (:func:`baselines.lifeline.die_with_parent`: SIGKILL from the kernel on Linux, a watchdog
elsewhere), and do not hold the output folder's lock (:class:`OutputLock`).
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mecanum_env.optional import try_import

from ..io import atomic_write_json, atomic_write_text, check_writable_dir, file_sha256, provenance
from ..pool import ForkPool, TaskFailed, WorkersGone
from ..registry import PolicyEntry
from ..suites import ScenarioSpec, suite_specs
from ..threads import one_thread_meanwhile
from .evaluate import episodes, evaluate_policy_on
from .report import make_table, write_csv
from .resume import OutputLock, PartialStore, entry_key

with try_import("tqdm", extra="dev") as _tqdm:
    from tqdm import tqdm

__all__ = ["MAX_DURATION", "MAX_JOBS", "MAX_SEEDS", "BenchJob", "run_benchmark"]

#: Longest episode the benchmark accepts [s].
MAX_DURATION = 600.0
#: Most episodes per randomised suite (and per sweep point): 10 000 × 20 s is a day of one core, and
#: the episode list, metrics and traces of a run stay within a few GB.
MAX_SEEDS = 10_000
#: Most worker processes.
MAX_JOBS = 256
Result = tuple[list[dict[str, Any]], dict[str, Any]]


@dataclass(frozen=True)
class BenchJob:
    """What every policy of a run is evaluated on (the forked workers inherit it: no module state)."""

    entries: tuple[PolicyEntry, ...]
    specs: tuple[ScenarioSpec, ...]
    n_seeds: int
    duration: float

    def evaluate(self, index: int, progress: Callable[[int], None] | None = None) -> Result:
        """Evaluate entry ``index`` on all specs."""
        return evaluate_policy_on(self.entries[index], list(self.specs), n_seeds=self.n_seeds,
                                  duration=self.duration, progress=progress)


def _run_pooled(job: BenchJob, indices: Sequence[int], n_workers: int,
                on_done: Callable[[int, Result], None], *, local: Sequence[int] = (),
                evaluate_here: Callable[[int], Result] | None = None) -> None:
    """Evaluate ``indices`` in ``n_workers`` forked workers (:class:`~baselines.pool.ForkPool`), and
    ``local`` in this process meanwhile.

    This process evaluates ``local`` first (with ``evaluate_here``), then takes its share of
    ``indices`` from the same queue as the workers; between its own evaluations it hands on what
    the workers finished.

    Raises:
        RuntimeError: A policy failed in a worker (named by its label).
        WorkersGone: Every worker ended with policies left (one killed, say); the finished ones are kept.
    """
    helping = evaluate_here is not None
    # fork: the workers inherit the job (the policy factories are closures) and the compiled kernels
    with ForkPool(job.evaluate, list(indices), n_workers, parent_takes=helping,
                  what="a benchmark worker process") as pool:

        def hand_on(timeout: float | None) -> bool:
            """Hand on one result of a worker; False if none came within ``timeout`` (None: do not wait)."""
            got = pool.next_result(timeout)
            if got is not None:
                on_done(indices[got[0]], got[1])
            return got is not None

        def evaluate_and_hand_on(i: int) -> None:
            """Evaluate ``i`` here, hand on what the workers finished meanwhile, then ``i``'s result."""
            assert evaluate_here is not None
            res = evaluate_here(i)
            while hand_on(None):
                pass
            on_done(i, res)

        try:
            with one_thread_meanwhile():  # this process evaluates beside its workers
                for i in local:
                    evaluate_and_hand_on(i)
                while helping and (item := pool.take()) is not None:  # help the workers with the rest
                    evaluate_and_hand_on(item[1])
                while pool.left:
                    hand_on(1.0)
        except TaskFailed as exc:
            raise RuntimeError(f"policy {job.entries[indices[exc.index]].label!r} failed: {exc.detail}") from None
        except WorkersGone as exc:
            raise WorkersGone(f"{exc}; rerun the same command to resume") from None


def _check(n_seeds: int, duration: float, jobs: int) -> None:
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or not 1 <= n_seeds <= MAX_SEEDS:
        raise ValueError(f"n_seeds must be an int in [1, {MAX_SEEDS}], got {n_seeds!r}")
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and 0 < duration <= MAX_DURATION):
        raise ValueError(f"duration must be in (0, {MAX_DURATION:g}] s, got {duration!r}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or not 1 <= jobs <= MAX_JOBS:
        raise ValueError(f"jobs must be an int in [1, {MAX_JOBS}], got {jobs!r}")


class _Progress:
    """A tqdm bar over steps (one job) or policies (several), or nothing."""

    def __init__(self, *, enabled: bool, total: int, steps_per_entry: int, by_steps: bool) -> None:
        self.by_steps, self.steps = by_steps, steps_per_entry
        self.bar = None
        if enabled and _tqdm.is_successful():
            self.bar = tqdm(total=total * (steps_per_entry if by_steps else 1), unit="step" if by_steps else "policy",
                            desc="benchmark", file=sys.stderr, mininterval=1.0)

    def entry_done(self, label: str, *, counted: bool = False) -> None:
        if self.bar is not None:
            self.bar.set_postfix_str(label)
            if not counted:
                self.bar.update(self.steps if self.by_steps else 1)

    def step_callback(self) -> Callable[[int], None] | None:
        if self.bar is None or not self.by_steps:
            return None
        last = [0]

        def tick(k: int) -> None:
            self.bar.update(k - last[0] if k > last[0] else k)
            last[0] = k

        return tick

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def models_may_fork() -> bool:
    """Whether forked workers may load and run trained models: only while this process has not
    imported torch (its thread pools do not survive a fork; a worker that imports it itself is fine)."""
    return "torch" not in sys.modules


def _compute(job: BenchJob, todo: Sequence[int], jobs: int, bar: _Progress,
             on_done: Callable[[int, Result], None]) -> None:
    models = [i for i in todo if "model" in job.entries[i].info]
    if models_may_fork():
        # every policy shares the queue, the models (the longest tasks) first
        order = models + [i for i in todo if i not in models]
        pooled = order if jobs > 1 and len(todo) > 1 else []
    else:
        # torch's thread pools do not survive a fork: models run in this process, controllers in forked
        # workers; with models to run, this process is one of the ``jobs`` (models first, then controllers)
        pooled = [i for i in todo if i not in models] if jobs > 1 and len(todo) > 1 else []
    local = [i for i in todo if i not in pooled]

    def here(i: int) -> Result:
        return job.evaluate(i, progress=bar.step_callback())

    if pooled:
        n_workers = min(jobs - 1 if local else jobs, len(pooled))
        _run_pooled(job, pooled, n_workers, on_done, local=local, evaluate_here=here if local else None)
        return
    for i in local:
        on_done(i, here(i))


def _draw(tasks: Sequence[str | None], rows: list[dict[str, Any]], traces: Mapping[str, dict[str, Any]],
          labels: Sequence[str], suites: Sequence[str], folder: Path) -> list[Path]:
    """Draw the scenario plots of ``tasks`` (``suite/scenario`` keys; None: the RMSE box plot)."""
    from ..plots import plot_rmse_box, plot_scenario

    return [plot_rmse_box(rows, labels, suites, folder / "rmse_by_suite.png") if key is None
            else plot_scenario(key, traces[key], folder) for key in tasks]


def _plot(rows: list[dict[str, Any]], traces: Mapping[str, dict[str, Any]], *, labels: Sequence[str],
          suites: Sequence[str], folder: Path, jobs: int) -> list[Path]:
    """Every plot of a run (scenarios, then the box plot), drawn by this process and ``jobs − 1`` forked ones."""
    from .. import plots  # noqa: F401  (matplotlib imported once, before the fork)

    tasks: list[str | None] = [*traces, None]
    shares = [tasks[i::jobs] for i in range(min(jobs, len(tasks)))]
    if len(shares) == 1:
        return _draw(tasks, rows, traces, labels, suites, folder)
    with ForkPool(lambda share: _draw(share, rows, traces, labels, suites, folder), shares[1:], len(shares) - 1,
                  one_thread=False, what="a plotting process") as pool:
        paths = dict(zip(shares[0], _draw(shares[0], rows, traces, labels, suites, folder)))
        for i, drawn in pool.results():
            paths.update(zip(shares[1 + i], drawn))
    return [paths[key] for key in tasks]


def _write_outputs(rows: list[dict[str, Any]], traces: Mapping[str, dict[str, Any]], *, labels: Sequence[str],
                   suites: Sequence[str], out: Path, plots: bool, meta: dict[str, Any],
                   prov: Mapping[str, Any], jobs: int = 1,
                   budgets: Mapping[str, Mapping[str, Any] | None] | None = None) -> str:
    meta = dict(meta)
    config = {"n_seeds": meta.pop("n_seeds"), "duration": meta.pop("duration")}
    text = make_table(rows, policies=labels, suites=suites, meta=meta, budgets=budgets)
    write_csv(rows, out / "benchmark.csv")
    atomic_write_text(out / "benchmark.md", text + "\n")
    written = ["benchmark.csv", "benchmark.md"]
    if plots:
        written.extend(str(p.relative_to(out)) for p in _plot(rows, traces, labels=labels, suites=suites,
                                                             folder=out / "plots", jobs=jobs))
    atomic_write_json(out / "benchmark.provenance.json",
                      {**prov, "policies": list(labels), "suites": list(suites), **config, "files": {name: file_sha256(out / name) for name in written}})
    return text


def run_benchmark(entries: Sequence[PolicyEntry], *, suites: Sequence[str], n_seeds: int, duration: float,
                  out: str | os.PathLike[str], plots: bool = True, show_progress: bool = True,
                  jobs: int = 1, origin: Mapping[str, Any] | None = None) -> tuple[list[dict[str, Any]], str]:
    """Evaluate every entry on every suite; write the CSV, the Markdown table, the plots and the provenance.

    Args:
        entries: The policies (labels unique).
        suites: Suite names (see :data:`baselines.suites.SUITES`).
        n_seeds: Episodes per randomised suite, >= 1.
        duration: Episode length [s], in (0, 600].
        out: Output folder: checked for writing before any work, locked against a second run.
        plots: Write the PNG plots (needs matplotlib).
        show_progress: A progress bar on stderr (steps with one job, policies with several).
        jobs: Worker processes, one policy each at a time (each single-threaded); results do not
            depend on it.
        origin: What the results record about their origin (default :func:`baselines.io.provenance`).

    Returns:
        ``(rows, markdown)``: the CSV rows and the report.

    Raises:
        ValueError: A bad argument, an unwritable ``out``, or ``out`` in use by another run.
        KeyboardInterrupt: Interrupted; the finished policies are kept under ``<out>/.partial/``
            and the same call resumes from them.
        baselines.pool.WorkersGone: Every worker process ended with policies left (killed, out of
            memory); kept likewise.
        RuntimeError: A policy failed in a worker process (named by its label).
    """
    _check(n_seeds, duration, jobs)
    suites = list(dict.fromkeys(suites))  # a suite named twice runs once
    specs = tuple(suite_specs(suites))
    labels = [e.label for e in entries]
    if len(set(labels)) != len(labels):
        raise ValueError(f"entries must have unique labels, got {labels}")
    out = check_writable_dir(out, name="out", create=True)
    prov = dict(origin) if origin is not None else provenance()
    job = BenchJob(tuple(entries), specs, n_seeds, float(duration))
    n_rows = len(episodes(specs, n_seeds))
    with OutputLock(out):
        store = PartialStore(out / ".partial")
        keys = [entry_key(e, suites=suites, n_seeds=n_seeds, duration=duration) for e in entries]
        results: list[Result | None] = [store.load(k, n_rows=n_rows, label=e.label) for k, e in zip(keys, entries)]
        bar = _Progress(enabled=show_progress, total=len(entries), steps_per_entry=round(duration / 1e-3),
                        by_steps=jobs == 1)
        for r, e in zip(results, entries):
            if r is not None:
                bar.entry_done(e.label)

        def done(i: int, res: Result) -> None:
            results[i] = res
            store.save(keys[i], res[0], res[1])
            bar.entry_done(entries[i].label, counted=bar.by_steps)

        t0 = time.perf_counter()
        try:
            _compute(job, [i for i, r in enumerate(results) if r is None], jobs, bar, done)
        finally:
            bar.close()
        wall = time.perf_counter() - t0
        rows: list[dict[str, Any]] = []
        traces: dict[str, dict[str, Any]] = {}
        for entry, res in zip(entries, results):
            assert res is not None
            rows.extend(res[0])
            for key, trace in res[1].items():
                traces.setdefault(key, {})[entry.label] = trace
        meta = {"command": prov.get("command"),
                "code": f"git {prov.get('git_revision')}" + (" (modified)" if prov.get("git_dirty") else ""),
                "episodes": f"{len(rows)} ({len(entries)} policies × {len(rows) // max(1, len(entries))})",
                "episode length": f"{duration:g} s at a 1 kHz control rate",
                "wall time": f"{wall:.1f} s with {jobs} worker process(es)",
                "simulated robot-seconds per wall-second": f"{sum(x['duration'] for x in rows) / max(wall, 1e-9):,.0f}",
                "n_seeds": n_seeds, "duration": float(duration)}
        text = _write_outputs(rows, traces, labels=labels, suites=suites, out=out, plots=plots, meta=meta, prov=prov,
                              jobs=jobs, budgets={e.label: e.info.get("budget") for e in entries})
        store.clear()
    return rows, text
