"""``mecanum-tune``: Optuna studies of the controllers' gains (docs/tuning.md).

Examples::

    mecanum-tune --controller ipdsmc --trials 200              # one worker, local SQLite file
    mecanum-tune --controller all --workers 2                  # the documented default run
    mecanum-tune --controller ipdsmc --storage postgresql://u:p@db:5432/mecanum --worker-only
    mecanum-tune --controller ipdsmc --multi-objective --trials 100

A rerun of the same command resumes the study (``--trials`` is the study's total); Ctrl-C keeps every
finished trial.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from . import spaces
from .objective import CostSpec, EvalSpec
from .study import (
    DEFAULT_STORAGE,
    PLOTS_DIR,
    TUNED_GAINS_FILE,
    TuneConfig,
    TuneError,
    export_pareto,
    fail_running,
    open_storage,
    open_study,
    run_local_workers,
    run_worker,
    safe_url,
    select_winner,
    study_counts,
    write_tuned_gains,
)

__all__ = ["build_parser", "configs_from_args", "main"]


def _seed(text: str) -> int | None:
    if text.lower() == "none":
        return None
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed must be an integer or 'none', got {text!r}") from None


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def _nonneg_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {text!r}") from None
    if not v >= 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return v


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="mecanum-tune",
        description="Tune the controllers' gains with Optuna on the robust tracking cost (docs/tuning.md). "
                    "A rerun with the same study resumes it; Ctrl-C keeps every finished trial.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    g = ap.add_argument_group("study")
    g.add_argument("--controller", default="ipdsmc", choices=[*spaces.CONTROLLERS, "all"],
                   help="controller to tune; 'all' tunes ipdsmc, ipd and smc one after the other with the same budget")
    g.add_argument("--trials", type=_positive_int, default=200,
                   help="the study's total of finished (complete or pruned) trials; a rerun continues up to it")
    g.add_argument("--batch", type=_positive_int, default=25,
                   help="trials asked at once and run as one vector-env batch (batch x episodes robots)")
    g.add_argument("--workers", type=_positive_int, default=1,
                   help="worker processes to start on this machine, all on the same storage")
    g.add_argument("--seed", type=_seed, default=0, help="sampler seed ('none': random); worker i uses seed + i")
    g.add_argument("--storage", default=None,
                   help=f"Optuna storage URL (sqlite:///FILE.db, postgresql://USER:PASS@HOST:PORT/DB) or a .db path "
                        f"[default: {DEFAULT_STORAGE}, in the repository]")
    g.add_argument("--study-name", default=None,
                   help="study to create or resume [default: the controller's name, plus -mo / -alpha]; with "
                        "--controller all, a prefix")
    g.add_argument("--multi-objective", action="store_true",
                   help="two objectives, tracking error and chattering (Pareto front; no pruning)")
    g.add_argument("--tune-alpha", action="store_true", help="also tune the ultra-local model's alpha (ipd, ipdsmc)")
    g.add_argument("--pruner", choices=("median", "none"), default="median",
                   help="pruner of single-objective studies (intermediate values every --report-every s)")
    g.add_argument("--fail-running", action="store_true",
                   help="first mark the study's RUNNING trials FAIL (left by a killed run; only when no worker is alive)")
    e = ap.add_argument_group("evaluation (part of the study's signature)")
    e.add_argument("--episodes", type=_positive_int, default=16, help="training episodes per trial")
    e.add_argument("--duration", type=_positive_float, default=30.0, help="episode length [s]")
    e.add_argument("--dt", type=_positive_float, default=1e-3, help="control period [s]")
    e.add_argument("--report-every", type=_positive_float, default=5.0,
                   help="simulated seconds between intermediate values")
    e.add_argument("--chatter-weight", type=_nonneg_float, default=1.0,
                   help="weight of the chattering term (1: 1000 N·m/s of chattering = 1 cm of position RMS)")
    h = ap.add_argument_group("selection and output")
    h.add_argument("--top", type=_positive_int, default=5, help="top trials re-evaluated on held-out seeds")
    h.add_argument("--holdout-episodes", type=_positive_int, default=32, help="held-out episodes per candidate")
    h.add_argument("--output", type=Path, default=None,
                   help=f"tuned-gains file to merge the winner into [default: {TUNED_GAINS_FILE} for "
                        "single-objective studies; multi-objective studies write one only when given]")
    h.add_argument("--no-holdout", action="store_true", help="skip the held-out selection and the tuned-gains file")
    h.add_argument("--plots-dir", type=Path, default=PLOTS_DIR, help="folder of the study plots (one per study)")
    h.add_argument("--no-plots", action="store_true", help="skip the plots")
    h.add_argument("--no-progress", action="store_true", help="no progress bar")
    h.add_argument("--verbose", action="store_true", help="Optuna's per-trial log lines")
    w = ap.add_argument_group("worker mode (for extra workers, on this machine or others)")
    w.add_argument("--worker-only", action="store_true",
                   help="only run trials (no selection, file or plots): what extra workers on other machines run")
    w.add_argument("--worker-index", type=int, default=0, help="this worker's index (sampler seed offset)")
    w.add_argument("--quota", type=_positive_int, default=None,
                   help="run exactly this many trials here (set by --workers), instead of up to --trials in total")
    return ap


def configs_from_args(args: argparse.Namespace) -> list[TuneConfig]:
    """One :class:`TuneConfig` per controller named by the parsed arguments."""
    controllers = list(spaces.CONTROLLERS) if args.controller == "all" else [args.controller]
    eval_spec = EvalSpec(episodes=args.episodes, duration=args.duration, dt=args.dt, report_every=args.report_every)
    cost = CostSpec(chatter_weight=args.chatter_weight)
    output = args.output if args.output is not None else (None if args.multi_objective else TUNED_GAINS_FILE)
    out = []
    for ctrl in controllers:
        name = args.study_name
        if name and len(controllers) > 1:
            name = f"{name}-{ctrl}"
        out.append(TuneConfig(controller=ctrl, trials=args.trials, batch=args.batch, workers=args.workers,
                              seed=args.seed, storage=args.storage, study_name=name,
                              multi_objective=args.multi_objective, tune_alpha=args.tune_alpha, pruner=args.pruner,
                              eval=eval_spec, cost=cost, holdout_episodes=args.holdout_episodes, top=args.top,
                              output=None if args.no_holdout else output,
                              plots_dir=None if args.no_plots else args.plots_dir,
                              progress=not args.no_progress))
    return out


class _Progress:
    """Optuna's own progress bar (the one ``study.optimize(show_progress_bar=True)`` draws)."""

    def __init__(self, total: int, enabled: bool) -> None:
        self._bar = None
        self._t0 = time.perf_counter()
        if enabled and total > 0:
            try:
                from optuna.progress_bar import _ProgressBar

                self._bar = _ProgressBar(True, n_trials=total)
            except Exception:  # noqa: BLE001 - a private API; fall back to plain tqdm
                from tqdm.auto import tqdm

                self._bar = tqdm(total=total)

    def advance(self, study, n: int = 1) -> None:
        if self._bar is None:
            return
        for _ in range(n):
            if hasattr(self._bar, "_n_trials"):
                self._bar.update(time.perf_counter() - self._t0, study)
            else:
                self._bar.update(1)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _run_one(cfg: TuneConfig, args: argparse.Namespace) -> None:
    storage = open_storage(cfg.storage)
    study = open_study(cfg, storage, worker_index=args.worker_index)
    shown = safe_url(cfg.storage_url)
    if args.fail_running:
        n = fail_running(study)
        print(f"marked {n} RUNNING trial(s) of {cfg.name!r} FAIL")
    c = study_counts(study)
    finished0 = c["COMPLETE"] + c["PRUNED"]
    total = cfg.trials if args.quota is None else finished0 + args.quota
    if not args.worker_only:
        print(f"study {cfg.name!r} in {shown}: {finished0} finished trial(s), target {cfg.trials}; "
              f"{cfg.workers} worker(s), batch {cfg.batch}, {cfg.eval.episodes} episodes x {cfg.eval.duration:g} s")
    bar = _Progress(max(0, total - finished0 - c["RUNNING"]), cfg.progress)
    t0 = time.perf_counter()
    try:
        if cfg.workers > 1 and args.quota is None:
            run_local_workers(cfg, storage, on_progress=lambda k: bar.advance(study, k))
        else:
            run_worker(cfg, storage, worker_index=args.worker_index, quota=args.quota,
                       on_trial=lambda s, t: bar.advance(s))
    finally:
        bar.close()
    elapsed = time.perf_counter() - t0
    c = study_counts(study)
    ran = c["COMPLETE"] + c["PRUNED"] - finished0
    if args.worker_only:
        return
    rate = f", {ran / elapsed * 60:.1f} trials/min" if ran and elapsed > 0 else ""
    print(f"{cfg.name}: {ran} trial(s) in {elapsed:.1f} s{rate}; study now {c['COMPLETE']} complete, "
          f"{c['PRUNED']} pruned, {c['FAIL']} failed")
    if cfg.multi_objective:
        front = study.best_trials
        print(f"Pareto front: {len(front)} trial(s)")
    elif c["COMPLETE"]:
        print(f"best training cost {study.best_value:.4g} (trial {study.best_trial.number})")
    if cfg.plots_dir is not None:
        from .plots import study_plots

        out_dir = Path(cfg.plots_dir) / cfg.name
        files = study_plots(study, out_dir, cfg.controller)
        if cfg.multi_objective:
            files += export_pareto(study, out_dir)
        print(f"plots: {', '.join(str(f) for f in files)}")
    if cfg.output is not None and not args.no_holdout:
        entry = select_winner(study, cfg)
        write_tuned_gains(cfg.output, cfg.controller, entry)
        print(f"held-out ({cfg.holdout_episodes} episodes) cost: tuned {entry['objective']['holdout']['cost']:.4g} "
              f"(trial {entry['trial']}), paper {entry['paper']['holdout']['cost']:.4g}; "
              f"training cost: tuned {entry['objective']['train']['cost']:.4g}, paper {entry['paper']['train']['cost']:.4g}")
        print(f"wrote {cfg.controller} to {cfg.output}: {entry['gains']}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mecanum-tune`` and ``python -m tuning``; returns the exit status."""
    args = build_parser().parse_args(argv)

    def _terminate(signum, frame):  # SIGTERM (kill, a batch system) ends a run like Ctrl-C does
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    else:
        previous = None
    try:
        return _main(args)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _main(args: argparse.Namespace) -> int:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.INFO if args.verbose else optuna.logging.WARNING)
    try:
        configs = configs_from_args(args)
        for cfg in configs:
            _run_one(cfg, args)
    except TuneError as exc:
        print(f"mecanum-tune: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nmecanum-tune: interrupted; every finished trial is saved, unfinished ones are marked FAIL. "
              "Run the same command again to continue.", file=sys.stderr)
        return 130
    return 0
