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
import functools
import os
import signal
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from baselines.cli_kit import Parser, number, path, text
from baselines.forked import ForkedCall
from baselines.io import os_error_line
from baselines.lifeline import stop_signals_interrupt

from . import spaces
from .config import DEFAULT_OUTPUT, DEFAULT_PLOTS_DIR, DEFAULT_STORAGE, LIMITS, TuneConfig, TuneError
from .objective import CostSpec, EvalSpec
from .storage import STORAGE_ENV, open_storage, resolve_storage_url, safe_url

__all__ = ["build_parser", "configs_from_args", "main", "worker_argv"]

_PROG = "mecanum-tune"


_seed = number(int, 0, LIMITS["seed"], none=True)


_int_in = functools.partial(number, int)


def _float_in(low: float, high: float, *, low_open: bool = True) -> Callable[[str], float]:
    return number(float, low, high, low_open=low_open)


def build_parser() -> Parser:
    """The ``mecanum-tune`` argument parser; its forwarded options are what :func:`worker_argv` writes."""
    ap = Parser(
        prog=_PROG,
        description="Tune the controllers' gains with Optuna on the robust tracking cost (docs/tuning.md). "
                    "A rerun with the same study resumes it; Ctrl-C keeps every finished trial.",
    )
    fw = ap.forward  # the options local workers get (worker_command): the study's definition
    g = ap.add_argument_group("study")
    fw(g.add_argument("--controller", default="ipdsmc", choices=[*spaces.CONTROLLERS, "all"],
                      help="controller to tune; 'all' tunes each of them one after the other with the same budget"))
    fw(g.add_argument("--trials", type=_int_in(1, LIMITS["trials"]), default=200,
                      help="the study's total of finished (complete or pruned) trials; a rerun continues up to it"))
    fw(g.add_argument("--batch", type=_int_in(1, LIMITS["batch"]), default=25,
                      help="trials asked at once and run as one vector-env batch (batch x episodes robots)"))
    g.add_argument("--workers", type=_int_in(1, LIMITS["workers"]), default=1,
                   help="worker processes to start on this machine, all on the same storage")
    fw(g.add_argument("--seed", type=_seed, default=0, help="sampler seed ('none': random); worker i uses seed + i"))
    g.add_argument("--storage", default=None,
                   help=f"Optuna storage URL (sqlite:///FILE.db, postgresql://USER:PASS@HOST:PORT/DB) or a .db path; "
                        f"a SQLite file's folder must exist [default: ${STORAGE_ENV}, else {DEFAULT_STORAGE}]")
    fw(g.add_argument("--study-name", type=text(max_chars=500, what="a name"), default=None,
                      help="study to create or resume [default: the controller's name, plus -mo / -alpha]; with "
                           "--controller all, a prefix"))
    fw(g.add_argument("--multi-objective", action="store_true",
                      help="two objectives, tracking error and chattering (Pareto front; no pruning)"))
    fw(g.add_argument("--tune-alpha", action="store_true", help="also tune the ultra-local model's alpha (ipd, ipdsmc)"))
    fw(g.add_argument("--pruner", choices=("median", "none"), default="median",
                      help="pruner of single-objective studies (intermediate values every --report-every s)"))
    g.add_argument("--fail-running", action="store_true",
                   help="first mark every RUNNING trial of the study FAIL (only when no worker is alive; dead "
                        "workers' trials are otherwise failed automatically, see --grace-period)")
    e = ap.add_argument_group("evaluation (part of the study's signature)")
    fw(e.add_argument("--episodes", type=_int_in(1, LIMITS["robots"]), default=16, help="training episodes per trial"))
    fw(e.add_argument("--duration", type=_float_in(0.0, 86_400.0), default=30.0, help="episode length [s]"))
    fw(e.add_argument("--dt", type=_float_in(0.0, 0.1), default=1e-3, help="control period [s]"))
    fw(e.add_argument("--report-every", type=_float_in(0.0, 86_400.0), default=5.0,
                      help="simulated seconds between intermediate values"))
    fw(e.add_argument("--chatter-weight", type=_float_in(0.0, 1e6, low_open=False), default=1.0,
                      help="weight of the chattering term (1: 1000 N·m/s of chattering = 1 cm of position RMS)"))
    h = ap.add_argument_group("selection and output (checked before the study runs)")
    h.add_argument("--top", type=_int_in(1, LIMITS["top"]), default=5, help="top trials re-evaluated on held-out seeds")
    h.add_argument("--holdout-episodes", type=_int_in(1, LIMITS["robots"]), default=32,
                   help="held-out episodes per candidate")
    h.add_argument("--output", type=path, default=None,
                   help=f"tuned-gains file to merge the winner into [default: {DEFAULT_OUTPUT} for single-objective "
                        "studies; multi-objective studies write one only when given]. The shipped file is "
                        "baselines/data/tuned_gains.json")
    h.add_argument("--no-holdout", action="store_true", help="skip the held-out selection and the tuned-gains file")
    h.add_argument("--plots-dir", type=path, default=DEFAULT_PLOTS_DIR,
                   help="folder of the study plots and Pareto exports (one subfolder per study)")
    h.add_argument("--no-plots", action="store_true", help="skip the plots")
    fw(h.add_argument("--no-progress", action="store_true", help="no progress bar"))
    h.add_argument("--verbose", action="store_true", help="Optuna's per-trial log lines")
    w = ap.add_argument_group("workers (on this machine or others)")
    fw(w.add_argument("--worker-only", action="store_true",
                      help="only run trials (no selection, file or plots): what extra workers on other machines run"))
    fw(w.add_argument("--worker-index", type=_int_in(0, LIMITS["worker_index"]), default=0,
                      help="this worker's index (sampler seed offset); give each machine a distinct one"))
    fw(w.add_argument("--heartbeat", type=_int_in(1, 3600), default=5,
                      help="seconds between the heartbeats a worker records for its running trials"))
    fw(w.add_argument("--grace-period", type=_int_in(2, 86_400), default=30,
                      help="seconds without a heartbeat after which another worker's running trial is failed and rerun"))
    return ap


def worker_argv(cfg: TuneConfig, *, worker_index: int) -> list[str]:
    """The arguments of one local worker of ``cfg`` (``--worker-only``): the parser's forwarded options.

    Written by :meth:`baselines.cli_kit.Parser.argv_for` from the same declarations the worker
    parses, so a study option cannot be parsed but not forwarded (it raises), and every value is
    checked to parse back to itself. The storage URL is not among them (it travels in the
    environment).
    """
    values = {"controller": cfg.controller, "trials": cfg.trials, "batch": cfg.batch, "seed": cfg.seed,
              "study_name": cfg.name, "multi_objective": cfg.multi_objective, "tune_alpha": cfg.tune_alpha,
              "pruner": cfg.pruner, "episodes": cfg.eval.episodes, "duration": cfg.eval.duration,
              "dt": cfg.eval.dt, "report_every": cfg.eval.report_every, "chatter_weight": cfg.cost.chatter_weight,
              "no_progress": True, "worker_only": True, "worker_index": worker_index, "heartbeat": cfg.heartbeat,
              "grace_period": cfg.grace_period}
    return build_parser().argv_for(values)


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

    files = study_plots(study, out_dir, cfg.controller, command=command)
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
    files = plotting.result() if plotting is not None else None
    if files is not None:
        print(f"plots: {', '.join(files)}")
    if entry is not None:
        from .gainsfile import write_tuned_gains

        write_tuned_gains(cfg.output, cfg.controller, entry)
        print(f"held-out ({cfg.holdout_episodes} episodes) cost: tuned {entry['objective']['holdout']['cost']:.4g} "
              f"(trial {entry['trial']}), paper {entry['paper']['holdout']['cost']:.4g}; training cost: tuned "
              f"{entry['objective']['train']['cost']:.4g}, paper {entry['paper']['train']['cost']:.4g}")
        print(f"wrote {cfg.controller} to {cfg.output}: {entry['gains']}")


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
