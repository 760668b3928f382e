"""The ``mecanum-tune`` command line's declarations: its parser, and the arguments of a local worker.

Apart from :mod:`tuning.cli` so that :mod:`tuning.workers` writes a worker's command line from the
same declarations without importing the command itself.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from baselines.cli_kit import Parser, number, path, text

from . import spaces
from .config import DEFAULT_OUTPUT, DEFAULT_PLOTS_DIR, DEFAULT_STORAGE, LIMITS, MAX_STUDY_NAME, TuneConfig
from .storage import STORAGE_ENV

__all__ = ["PROG", "build_parser", "worker_argv"]

PROG = "mecanum-tune"


_seed = number(int, 0, LIMITS["seed"], none=True)


_int_in = functools.partial(number, int)


def _float_in(low: float, high: float, *, low_open: bool = True) -> Callable[[str], float]:
    return number(float, low, high, low_open=low_open)


def build_parser() -> Parser:
    """The ``mecanum-tune`` argument parser; its forwarded options are what :func:`worker_argv` writes."""
    ap = Parser(
        prog=PROG,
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
    fw(g.add_argument("--study-name", type=text(max_chars=MAX_STUDY_NAME, what="a name"), default=None,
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
