"""``mecanum-tune``: Optuna studies of the controllers' gains (docs/tuning.md).

Examples::

    mecanum-tune --controller ipdsmc --trials 200              # one worker; everything under runs/tune/
    mecanum-tune --controller all --workers 2 --output baselines/data/tuned_gains.json \\
        --plots-dir results/tuning                              # the documented reproduction run
    MECANUM_TUNE_STORAGE=postgresql://u:p@db:5432/mecanum mecanum-tune --controller ipdsmc --worker-only

A rerun of the same command resumes the study (``--trials`` is the study's total); Ctrl-C keeps every
finished trial. Every argument is checked, and every output path tried, before any work: a bad one
is a one-line error naming it, exit status 2.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from baselines.forked import ForkedCall
from baselines.io import os_error_line
from baselines.lifeline import stop_signals_interrupt

from . import spaces
from .arguments import PROG as _PROG
from .arguments import build_parser, worker_argv
from .config import DEFAULT_OUTPUT, TuneConfig, TuneError
from .objective import CostSpec, EvalSpec
from .storage import STORAGE_ENV, open_storage, resolve_storage_url, safe_url

__all__ = ["build_parser", "configs_from_args", "main", "worker_argv"]



_FLAGS = {"episodes": "--episodes", "duration": "--duration", "dt": "--dt", "report_every": "--report-every",
          "chatter_weight": "--chatter-weight", "trials": "--trials", "batch": "--batch", "workers": "--workers",
          "top": "--top", "holdout_episodes": "--holdout-episodes", "worker_index": "--worker-index",
          "seed": "--seed", "heartbeat": "--heartbeat", "grace_period": "--grace-period",
          "study_name": "--study-name", "batch x episodes": "--batch x --episodes",
          "(top + 1) x holdout_episodes": "(--top + 1) x --holdout-episodes"}


def _as_flags(message: str) -> str:
    """A config error in the CLI's words: its leading field name replaced by the flag."""
    for field_name in sorted(_FLAGS, key=len, reverse=True):
        if message.startswith(field_name + " "):
            return _FLAGS[field_name] + message[len(field_name):]
    return message


def configs_from_args(args: argparse.Namespace) -> list[TuneConfig]:
    """One :class:`TuneConfig` per controller named by the parsed arguments.

    Raises:
        TuneError: A combination of arguments is out of range (the message names the flags).
    """
    controllers = list(spaces.CONTROLLERS) if args.controller == "all" else [args.controller]
    storage = args.storage if args.storage is not None else os.environ.get(STORAGE_ENV) or None
    output = args.output if args.output is not None else (None if args.multi_objective else DEFAULT_OUTPUT)
    out = []
    try:
        eval_spec = EvalSpec(episodes=args.episodes, duration=args.duration, dt=args.dt,
                             report_every=args.report_every)
        cost = CostSpec(chatter_weight=args.chatter_weight)
        for ctrl in controllers:
            name = args.study_name
            if name and len(controllers) > 1:
                name = f"{name}-{ctrl}"
            out.append(TuneConfig(controller=ctrl, trials=args.trials, batch=args.batch, workers=args.workers,
                                  seed=args.seed, worker_index=args.worker_index, storage=storage, study_name=name,
                                  multi_objective=args.multi_objective, tune_alpha=args.tune_alpha,
                                  pruner=args.pruner, eval=eval_spec, cost=cost,
                                  holdout_episodes=args.holdout_episodes, top=args.top,
                                  output=None if (args.no_holdout or args.worker_only) else output,
                                  plots_dir=None if (args.no_plots or args.worker_only) else args.plots_dir,
                                  progress=not args.no_progress, heartbeat=args.heartbeat,
                                  grace_period=args.grace_period))
    except ValueError as exc:
        raise TuneError(_as_flags(str(exc))) from None
    return out


def _preflight(configs: Sequence[TuneConfig]) -> Any:
    """Every check that needs no study: output paths writable, plotting available; then open the storage."""
    from .gainsfile import check_output

    for cfg in configs:
        if cfg.output is not None:
            check_output(cfg.output)
        if cfg.plots_dir is not None:
            from .plots import check_plots_dir

            check_plots_dir(cfg.plots_dir)
    cfg = configs[0]
    return open_storage(cfg.storage, heartbeat=cfg.heartbeat, grace_period=cfg.grace_period)


class _Progress:
    """A tqdm bar of finished trials with the best value so far."""

    def __init__(self, total: int, enabled: bool, name: str) -> None:
        self._bar = None
        if enabled and total > 0:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=total, desc=name, unit="trial")

    @property
    def enabled(self) -> bool:
        """Whether a bar is shown (else nothing needs the study's counts)."""
        return self._bar is not None

    def advance(self, study: Any, n: int = 1) -> None:
        if self._bar is None:
            return
        self._bar.update(n)
        if len(study.directions) == 1:
            with contextlib.suppress(ValueError):  # no complete trial yet
                self._bar.set_postfix(best=f"{study.best_value:.4g}")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


def _say(message: str) -> None:
    print(f"{_PROG}: {message}", file=sys.stderr, flush=True)


def _run_trials(cfg: TuneConfig, args: argparse.Namespace, storage: Any) -> Any:
    """Run the study's trials (here or in local workers); return the study."""
    from .liveness import fail_running
    from .study import finished_count, open_study, study_counts
    from .worker import run_worker
    from .workers import run_local_workers

    study = open_study(cfg, storage)
    if args.fail_running:
        print(f"marked {fail_running(study)} RUNNING trial(s) of {cfg.name!r} FAIL")
    c = study_counts(study)
    finished0 = c["COMPLETE"] + c["PRUNED"]
    if not args.worker_only:
        print(f"study {cfg.name!r} in {safe_url(resolve_storage_url(cfg.storage))}: {finished0} finished trial(s), "
              f"target {cfg.trials}; {cfg.workers} worker(s), batch {cfg.batch}, {cfg.eval.episodes} episodes x "
              f"{cfg.eval.duration:g} s", flush=True)
    bar = _Progress(max(0, cfg.trials - finished0), cfg.progress, cfg.name)
    t0 = time.perf_counter()
    try:
        if cfg.workers > 1:
            run_local_workers(cfg, storage, on_progress=(lambda k: bar.advance(study, k)) if bar.enabled else None,
                              on_message=_say)
        else:
            run_worker(cfg, storage, on_trial=lambda s, t: bar.advance(s), on_message=_say)
    finally:
        bar.close()
    elapsed = time.perf_counter() - t0
    if not args.worker_only:
        c = study_counts(study)
        ran = finished_count(study) - finished0
        rate = f", {ran / elapsed * 60:.1f} trials/min" if ran and elapsed > 0 else ""
        print(f"{cfg.name}: {ran} trial(s) in {elapsed:.1f} s{rate}; study now {c['COMPLETE']} complete, "
              f"{c['PRUNED']} pruned, {c['FAIL']} failed")
    return study


def _draw_study_plots(study: Any, out_dir: Path, cfg: TuneConfig, command: Sequence[str]) -> list[str]:
    """The study's plots (and Pareto export) into ``out_dir``; runs in a forked child (see :func:`_results`)."""
    import matplotlib

    matplotlib.use("Agg")  # the CLI draws files only; library code leaves the backend to its caller
    from .export import export_pareto
    from .plots import study_plots

    files = study_plots(study, out_dir, cfg.controller, command=command, on_skip=_say)
    if cfg.multi_objective:
        files += export_pareto(study, out_dir, command=command)
    return [str(f) for f in files]


def _start_plots(cfg: TuneConfig, study: Any, command: Sequence[str]) -> ForkedCall:
    """Draw the study's plots in a forked process (while this one runs the held-out selection).

    The child gets an in-memory copy of the study: a database connection must not cross a fork.
    """
    import warnings

    import optuna

    copy = optuna.create_study(storage=optuna.storages.InMemoryStorage(), study_name=study.study_name,
                               directions=study.directions)
    if study.metric_names:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            copy.set_metric_names(study.metric_names)
    copy.add_trials(study.get_trials(deepcopy=False))
    return ForkedCall(_draw_study_plots, copy, Path(cfg.plots_dir) / cfg.name, cfg, command,
                      what="the plotting process")


def _results(cfg: TuneConfig, study: Any, command: Sequence[str]) -> None:
    """After the trials: the plots and Pareto export, the held-out selection and the tuned-gains file.

    The plots are drawn in a forked process while this one runs the held-out evaluation.
    """
    if cfg.multi_objective:
        print(f"Pareto front: {len(study.best_trials)} trial(s)")
    elif any(t.state.name == "COMPLETE" for t in study.get_trials(deepcopy=False)):
        print(f"best training cost {study.best_value:.4g} (trial {study.best_trial.number})")
    plotting = _start_plots(cfg, study, command) if cfg.plots_dir is not None else None
    entry = None
    try:
        if cfg.output is not None:
            from .selection import select_winner

            entry = select_winner(study, cfg, command=command)
    except BaseException:
        if plotting is not None:
            plotting.stop()
        raise
    files, plot_error = None, None
    if plotting is not None:
        try:
            files = plotting.result()
        except OSError as exc:  # e.g. a full --plots-dir: the tuned gains are still written, then it is reported
            plot_error = exc
    if files is not None:
        print(f"plots: {', '.join(files)}")
    if entry is not None:
        from .gainsfile import write_tuned_gains

        write_tuned_gains(cfg.output, cfg.controller, entry)
        print(f"held-out ({cfg.holdout_episodes} episodes) cost: tuned {entry['objective']['holdout']['cost']:.4g} "
              f"(trial {entry['trial']}), paper {entry['paper']['holdout']['cost']:.4g}; training cost: tuned "
              f"{entry['objective']['train']['cost']:.4g}, paper {entry['paper']['train']['cost']:.4g}")
        print(f"wrote {cfg.controller} to {cfg.output}: {entry['gains']}")
    if plot_error is not None:
        raise plot_error


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``mecanum-tune`` and ``python -m tuning``; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.command = [_PROG, *argv]

    # kill, a batch system, a closed terminal: like Ctrl-C, once (a second signal must not cut the
    # cleanup, telling trials FAIL, short)
    with stop_signals_interrupt((signal.SIGINT, signal.SIGTERM, signal.SIGHUP)):
        return _main(args)


def _storage_failure(exc: BaseException, args: argparse.Namespace) -> str:
    """One line for a storage write that failed: the storage (password hidden) and the root cause."""
    root: BaseException = exc
    while root.__cause__ is not None:
        root = root.__cause__
    cause = (str(root).splitlines() or [type(root).__name__])[0][:200]
    url = args.storage if args.storage is not None else os.environ.get(STORAGE_ENV) or None
    try:
        shown = safe_url(resolve_storage_url(url))
    except TuneError:
        shown = "the storage"
    return f"cannot write to --storage {shown}: {cause} (a full disk?); the finished trials are kept"


def _main(args: argparse.Namespace) -> int:
    import optuna

    from .workers import PARENT_ENV, WorkerError, bind_to_parent

    optuna.logging.set_verbosity(optuna.logging.INFO if args.verbose else optuna.logging.WARNING)
    try:
        if args.worker_only and os.environ.get(PARENT_ENV, "").isdigit():
            bind_to_parent(int(os.environ[PARENT_ENV]))
        configs = configs_from_args(args)
        storage = _preflight(configs)
        for cfg in configs:
            study = _run_trials(cfg, args, storage)
            if not args.worker_only:
                _results(cfg, study, args.command)
    except TuneError as exc:
        print(f"{_PROG}: error: {exc}", file=sys.stderr)
        return 2
    except WorkerError as exc:
        print(f"{_PROG}: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # a full disk, a folder removed under the run
        print(f"{_PROG}: error: {os_error_line(exc)}", file=sys.stderr)
        return 1
    except optuna.exceptions.StorageInternalError as exc:  # the database refused a write (e.g. a full disk)
        print(f"{_PROG}: error: {_storage_failure(exc, args)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"\n{_PROG}: interrupted; every finished trial is saved, unfinished ones are marked FAIL. "
              "Run the same command again to continue.", file=sys.stderr)
        return 130
    return 0
