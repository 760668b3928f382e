"""Studies as jobs: storage, creation and resumption, batched ask-and-tell workers, held-out selection.

- :func:`open_storage` validates a ``--storage`` URL and opens it as an Optuna
  :class:`~optuna.storages.RDBStorage` (SQLite file by default, PostgreSQL for many machines).
- :func:`open_study` creates a study (recording its :func:`signature` and enqueuing the paper's
  gains as trial 0) or resumes it after checking that the signature matches.
- :func:`run_worker` is one worker: it asks ``batch`` trials, evaluates them as one vector-env
  batch (:func:`tuning.objective.evaluate`), reports intermediate values for the pruner and tells
  the results. Any number of workers, in one process tree (:func:`run_local_workers`) or on many
  machines, share a study through its storage. ``--trials`` is the study's total of finished
  (complete or pruned) trials: a rerun continues where the last run stopped.
- :func:`select_winner` re-evaluates the top trials on held-out seeds and
  :func:`write_tuned_gains` merges the winner into ``results/tuned_gains.json`` atomically.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime as _dt
import fcntl
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import optuna
from optuna.trial import TrialState

from baselines.gains import SHIPPED_TUNED_GAINS

from . import spaces
from .objective import CostSpec, EvalSpec, TrialResult, evaluate

__all__ = [
    "DEFAULT_STORAGE",
    "PLOTS_DIR",
    "REPO_ROOT",
    "SIGNATURE_KEY",
    "TUNED_GAINS_FILE",
    "TuneConfig",
    "TuneError",
    "export_pareto",
    "fail_running",
    "open_storage",
    "open_study",
    "resolve_storage_url",
    "run_local_workers",
    "run_worker",
    "safe_url",
    "select_winner",
    "signature",
    "study_counts",
    "worker_command",
    "write_tuned_gains",
]

REPO_ROOT = Path(__file__).resolve().parent.parent
#: The default storage: a local SQLite file (no server), relative to the repository.
DEFAULT_STORAGE = "sqlite:///studies/mecanum.db"
TUNED_GAINS_FILE = SHIPPED_TUNED_GAINS
PLOTS_DIR = REPO_ROOT / "results" / "tuning"
SIGNATURE_KEY = "mecanum_signature"
FORMAT = "mecanum-tune/1"
TUNED_SCHEMA = "mecanum-track/tuned-gains/1"

_ACCEPTED = ("--storage takes an Optuna RDB storage URL: sqlite:///PATH.db (a local file, the default "
             f"{DEFAULT_STORAGE}), postgresql://USER:PASSWORD@HOST:PORT/DATABASE (many machines), "
             "mysql+pymysql://USER:PASSWORD@HOST/DATABASE; or a path to a .db file")
_BACKENDS = ("sqlite", "postgresql", "mysql", "mariadb", "oracle", "mssql")


class TuneError(ValueError):
    """A user error with a message meant for the command line (bad storage, mismatched study, ...)."""


# --------------------------------------------------------------------------------------------- config

@dataclass
class TuneConfig:
    """Everything a study run needs; the CLI flags map one to one (see ``mecanum-tune --help``)."""

    controller: str = "ipdsmc"
    trials: int = 200
    batch: int = 25
    workers: int = 1
    seed: int | None = 0
    storage: str | None = None  #: None: :data:`DEFAULT_STORAGE`
    study_name: str | None = None  #: None: the controller's name (+ "-mo", "-alpha")
    multi_objective: bool = False
    tune_alpha: bool = False
    pruner: str = "median"
    eval: EvalSpec = field(default_factory=EvalSpec)
    cost: CostSpec = field(default_factory=CostSpec)
    holdout_episodes: int = 32
    top: int = 5
    output: Path | None = TUNED_GAINS_FILE
    plots_dir: Path | None = PLOTS_DIR
    progress: bool = True

    def __post_init__(self) -> None:
        if self.controller not in spaces.CONTROLLERS:
            raise TuneError(f"unknown controller {self.controller!r}; tunable: {list(spaces.CONTROLLERS)}")
        for name, low in (("trials", 1), ("batch", 1), ("workers", 1), ("holdout_episodes", 1), ("top", 1)):
            v = getattr(self, name)
            if int(v) != v or v < low:
                raise TuneError(f"{name} must be an integer >= {low}, got {v!r}")
        if self.pruner not in ("median", "none"):
            raise TuneError(f"pruner must be 'median' or 'none', got {self.pruner!r}")

    @property
    def name(self) -> str:
        if self.study_name:
            return self.study_name
        return self.controller + ("-mo" if self.multi_objective else "") + ("-alpha" if self.tune_alpha else "")

    @property
    def storage_url(self) -> str:
        return resolve_storage_url(self.storage)

    @property
    def directions(self) -> list[str]:
        return ["minimize", "minimize"] if self.multi_objective else ["minimize"]

    @property
    def objective_names(self) -> list[str]:
        return ["tracking", "chattering"] if self.multi_objective else ["cost"]

    @property
    def holdout_spec(self) -> EvalSpec:
        return dataclasses.replace(self.eval, episodes=self.holdout_episodes, use="tune_holdout")


def signature(cfg: TuneConfig) -> dict[str, Any]:
    """What makes two runs the same study: controller, objectives, search space, episodes, cost."""
    sig = {"format": FORMAT, "controller": cfg.controller, "objectives": cfg.objective_names,
           "directions": cfg.directions,
           "space": spaces.space_signature(cfg.controller, tune_alpha=cfg.tune_alpha),
           "evaluation": cfg.eval.to_dict(), "cost": cfg.cost.to_dict()}
    return json.loads(json.dumps(sig))


# -------------------------------------------------------------------------------------------- storage

def resolve_storage_url(url: str | None) -> str:
    """The storage URL to open: the default SQLite file (in the repository), a URL, or a .db path."""
    if url is None or url == "":
        return "sqlite:///" + str(REPO_ROOT / "studies" / "mecanum.db")
    if "://" not in url:
        if url.endswith((".db", ".sqlite", ".sqlite3")):
            return "sqlite:///" + str(Path(url).expanduser().resolve())
        raise TuneError(f"bad --storage {url!r}: not a URL. {_ACCEPTED}")
    return url


def safe_url(url: str) -> str:
    """``url`` with any password masked (for messages and the tuned-gains file)."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # noqa: BLE001 - unparsable: nothing to hide reliably
        return url.split("@")[-1] if "@" in url else url


def _first_importable(*candidates: tuple[str, str]) -> str | None:
    import importlib.util

    for module, driver in candidates:
        if importlib.util.find_spec(module) is not None:
            return driver
    return None


def open_storage(url: str | None) -> optuna.storages.RDBStorage:
    """Open ``url`` (see :func:`resolve_storage_url`) as an Optuna RDB storage.

    SQLite gets a 60 s busy timeout, so that several worker processes on one file wait for each
    other's writes instead of failing with "database is locked"; server databases get pre-ping
    and a 10 s connect timeout.

    Raises:
        TuneError: The URL does not parse, names an unknown backend, or the database cannot be
            reached; the message names the URL (password hidden) and the accepted forms.
    """
    full = resolve_storage_url(url)
    shown = safe_url(full)
    try:
        from sqlalchemy.engine import make_url

        parsed = make_url(full)
        backend = parsed.get_backend_name()
    except Exception as exc:  # noqa: BLE001
        raise TuneError(f"bad --storage {shown!r}: {exc}. {_ACCEPTED}") from None
    if backend not in _BACKENDS:
        raise TuneError(f"bad --storage {shown!r}: unknown database backend {backend!r}. {_ACCEPTED}")
    if parsed.drivername == "postgresql":  # SQLAlchemy 2.1 defaults to psycopg 3; the 'tune' extra has psycopg2
        driver = _first_importable(("psycopg", "psycopg"), ("psycopg2", "psycopg2"))
        if driver is None:
            raise TuneError(f"cannot open --storage {shown!r}: no PostgreSQL driver; pip install psycopg2-binary "
                            "(the 'tune' extra) or psycopg")
        parsed = parsed.set(drivername=f"postgresql+{driver}")
        full = parsed.render_as_string(hide_password=False)
    if backend == "sqlite":
        db = parsed.database
        if not db or db == ":memory:":
            raise TuneError(f"bad --storage {shown!r}: an in-memory SQLite database cannot be shared or resumed; "
                            f"give a file. {_ACCEPTED}")
        Path(db).expanduser().parent.mkdir(parents=True, exist_ok=True)
        engine_kwargs: dict[str, Any] = {"connect_args": {"timeout": 60}}
    else:
        engine_kwargs = {"pool_pre_ping": True}
        if backend == "postgresql":
            engine_kwargs["connect_args"] = {"connect_timeout": 10}
    try:
        storage = optuna.storages.RDBStorage(full, engine_kwargs=engine_kwargs)
    except Exception as exc:  # noqa: BLE001 - sqlalchemy/driver errors of every kind
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise TuneError(f"cannot open --storage {shown!r}: {type(exc).__name__}: {msg}. {_ACCEPTED}") from None
    if backend == "sqlite":
        _serialise_sqlite(storage.engine)
    return storage


def _serialise_sqlite(engine: Any) -> None:
    """Make every SQLite transaction ``BEGIN IMMEDIATE`` (take the write lock when it starts).

    Optuna's RDB storage relies on ``SELECT ... FOR UPDATE`` for read-modify-write steps, e.g. popping
    a queued (WAITING) trial; SQLite ignores it, so two processes could both read "WAITING" and both
    run the same trial. With the write lock taken up front, such steps are serialised (the busy
    timeout makes the others wait). This is SQLAlchemy's documented pysqlite recipe.
    """
    from sqlalchemy import event

    @event.listens_for(engine, "connect")
    def _no_implicit_begin(dbapi_connection: Any, record: Any) -> None:
        dbapi_connection.isolation_level = None  # let SQLAlchemy, not pysqlite, emit BEGIN

    @event.listens_for(engine, "begin")
    def _begin_immediate(conn: Any) -> None:
        conn.exec_driver_sql("BEGIN IMMEDIATE")

    engine.dispose()  # connections opened by the table check predate the listeners


# ---------------------------------------------------------------------------------------------- study

def _sampler(cfg: TuneConfig, worker_index: int) -> optuna.samplers.BaseSampler:
    seed = None if cfg.seed is None else int(cfg.seed) + worker_index
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        # constant_liar: trials asked but not yet told (the rest of a batch, other workers' trials)
        # count as bad, so that one batch spreads out instead of asking K times the same point.
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True, n_startup_trials=10)


def _pruner(cfg: TuneConfig) -> optuna.pruners.BasePruner:
    if cfg.multi_objective or cfg.pruner == "none":
        return optuna.pruners.NopPruner()
    return optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=0, interval_steps=1)


def open_study(cfg: TuneConfig, storage: optuna.storages.BaseStorage | None = None, *, worker_index: int = 0,
               create: bool = True) -> optuna.Study:
    """Create the study of ``cfg`` or resume it (after checking its signature).

    A new study records :func:`signature` as a study attribute and enqueues the paper's gains
    (clipped into the space) as its first trial, so the search starts from the published design.

    Raises:
        TuneError: The study exists with another signature (search space, objectives, episodes,
            cost weights), or was not made by this tool; or ``create`` is False and it is missing.
    """
    storage = storage if storage is not None else open_storage(cfg.storage)
    expected = signature(cfg)
    sampler, pruner = _sampler(cfg, worker_index), _pruner(cfg)
    created = False
    try:
        if not create:
            raise optuna.exceptions.DuplicatedStudyError
        study = optuna.create_study(storage=storage, study_name=cfg.name, directions=cfg.directions,
                                    sampler=sampler, pruner=pruner)
        created = True
    except optuna.exceptions.DuplicatedStudyError:
        try:
            study = optuna.load_study(study_name=cfg.name, storage=storage, sampler=sampler, pruner=pruner)
        except KeyError:
            raise TuneError(f"study {cfg.name!r} does not exist in {safe_url(cfg.storage_url)!r}") from None
    if created:
        study.set_user_attr(SIGNATURE_KEY, expected)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study.set_metric_names(cfg.objective_names)
        study.enqueue_trial(spaces.paper_params(cfg.controller, tune_alpha=cfg.tune_alpha), user_attrs={"paper": True})
        return study
    stored = study.user_attrs.get(SIGNATURE_KEY)
    for _ in range(50):  # another worker may have created it an instant ago and not yet signed it
        if stored is not None:
            break
        time.sleep(0.1)
        stored = optuna.load_study(study_name=cfg.name, storage=storage).user_attrs.get(SIGNATURE_KEY)
    try:
        spaces.check_signature(stored, expected, study_name=cfg.name)
    except spaces.SignatureMismatch as exc:
        raise TuneError(str(exc)) from None
    return study


_FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)


def study_counts(study: optuna.Study) -> dict[str, int]:
    """Number of trials by state name (``COMPLETE``, ``PRUNED``, ``RUNNING``, ``FAIL``, ``WAITING``)."""
    out = {s.name: 0 for s in TrialState}
    for t in study.get_trials(deepcopy=False):
        out[t.state.name] += 1
    return out


def fail_running(study: optuna.Study) -> int:
    """Mark the study's RUNNING trials FAIL (left by a killed worker; only when no worker is alive)."""
    n = 0
    for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        study.tell(t.number, state=TrialState.FAIL)
        n += 1
    return n


def run_worker(cfg: TuneConfig, storage: optuna.storages.BaseStorage | None = None, *, worker_index: int = 0,
               quota: int | None = None, on_trial: Callable[[optuna.Study, optuna.trial.FrozenTrial], None] | None = None
               ) -> int:
    """Run trials of ``cfg``'s study until its total reaches ``cfg.trials`` (or ``quota`` are done here).

    Each round asks up to ``cfg.batch`` trials, evaluates them in one batch, and tells them. On any
    exception (Ctrl-C included) the trials of the unfinished round are told FAIL and the exception
    propagates: every finished trial is already in the storage, and a rerun continues the study.

    Returns:
        The number of trials this worker finished.
    """
    storage = storage if storage is not None else open_storage(cfg.storage)
    study = open_study(cfg, storage, worker_index=worker_index)
    done = 0
    round_no = 0
    pending: list[tuple[optuna.Trial, dict[str, float]]] = []
    try:
        while True:
            if quota is not None:
                want = min(cfg.batch, quota - done)
            else:
                c = study_counts(study)
                want = min(cfg.batch, cfg.trials - c["COMPLETE"] - c["PRUNED"] - c["RUNNING"])
            if want <= 0:
                break
            pending = []
            for _ in range(want):
                with _signals_deferred():  # a Ctrl-C here would leave a trial RUNNING that no one tracks
                    trial = study.ask()
                    pending.append((trial, spaces.suggest(cfg.controller, trial, tune_alpha=cfg.tune_alpha)))
            t0 = time.perf_counter()
            results = evaluate(cfg.controller, [g for _, g in pending], spec=cfg.eval, cost=cfg.cost,
                               on_checkpoint=_pruning_callback([t for t, _ in pending], cfg))
            seconds = (time.perf_counter() - t0) / len(pending)
            with _signals_deferred():
                told = [_tell(study, trial, res, cfg, worker=worker_index, batch=f"{worker_index}-{round_no}",
                              seconds=seconds) for (trial, _), res in zip(pending, results)]
                done += len(pending)
                pending = []
            if on_trial is not None:
                for frozen in told:
                    on_trial(study, frozen)
            round_no += 1
    except BaseException:
        for trial, _ in pending:
            with contextlib.suppress(Exception):
                trial.set_user_attr("interrupted", True)
                study.tell(trial, state=TrialState.FAIL)
        raise
    return done


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM until the block ends (they are delivered, as KeyboardInterrupt, right after)."""
    sigs = {signal.SIGINT, signal.SIGTERM}
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, sigs)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _pruning_callback(trials: Sequence[optuna.Trial], cfg: TuneConfig
                      ) -> Callable[[float, list[float | None]], list[int]] | None:
    if cfg.multi_objective:  # Optuna does not prune multi-objective trials
        return None

    def report(t: float, costs: list[float | None]) -> list[int]:
        stop = []
        step = round(t * 1000)  # ms of simulated time
        for j, (trial, c) in enumerate(zip(trials, costs)):
            if c is None:
                continue
            trial.report(c, step)
            if trial.should_prune():
                stop.append(j)
        return stop

    return report


def _tell(study: optuna.Study, trial: optuna.Trial, res: TrialResult, cfg: TuneConfig, *, worker: int, batch: str,
          seconds: float) -> optuna.trial.FrozenTrial:
    attrs = {**res.summary(), "worker": worker, "batch": batch, "eval_seconds": seconds}
    try:
        for key, val in attrs.items():
            trial.set_user_attr(key, val)
    except optuna.exceptions.UpdateFinishedTrialError:
        pass  # reported by the tell below
    try:
        if res.pruned_at is not None:
            return study.tell(trial, state=TrialState.PRUNED)
        return study.tell(trial, [res.tracking, res.chattering] if cfg.multi_objective else res.cost)
    except optuna.exceptions.UpdateFinishedTrialError:  # finished meanwhile elsewhere (e.g. --fail-running)
        warnings.warn(f"trial {trial.number} was finished by another process; its result here is dropped",
                      stacklevel=2)
        return study.get_trials(deepcopy=False)[trial.number]


# ------------------------------------------------------------------------------------- local workers

def worker_command(cfg: TuneConfig, *, worker_index: int, quota: int | None) -> list[str]:
    """The ``python -m tuning`` command line of one worker of ``cfg`` (what runs on each machine)."""
    cmd = [sys.executable, "-m", "tuning", "--controller", cfg.controller, "--trials", str(cfg.trials),
           "--batch", str(cfg.batch), "--storage", cfg.storage_url, "--study-name", cfg.name,
           "--episodes", str(cfg.eval.episodes), "--duration", repr(cfg.eval.duration), "--dt", repr(cfg.eval.dt),
           "--report-every", repr(cfg.eval.report_every), "--chatter-weight", repr(cfg.cost.chatter_weight),
           "--pruner", cfg.pruner, "--worker-only", "--no-progress", "--worker-index", str(worker_index)]
    cmd += ["--seed", "none" if cfg.seed is None else str(cfg.seed)]
    if quota is not None:
        cmd += ["--quota", str(quota)]
    if cfg.multi_objective:
        cmd.append("--multi-objective")
    if cfg.tune_alpha:
        cmd.append("--tune-alpha")
    return cmd


def run_local_workers(cfg: TuneConfig, storage: optuna.storages.BaseStorage | None = None,
                      on_progress: Callable[[int], None] | None = None, poll: float = 0.5) -> int:
    """Start ``cfg.workers`` worker processes on this machine, all on ``cfg``'s storage; wait for them.

    The remaining budget (``cfg.trials`` minus the finished and running trials) is split into exact
    per-worker quotas, so the study ends with exactly ``cfg.trials`` finished trials. Worker ``i``
    seeds its sampler with ``seed + i``. Ctrl-C (or SIGTERM) of this process is forwarded to every
    worker: each tells its unfinished trials FAIL and exits; then KeyboardInterrupt propagates.

    Returns:
        The number of trials the workers were asked to run.

    Raises:
        TuneError: A worker failed (its stderr was shown).
    """
    storage = storage if storage is not None else open_storage(cfg.storage)
    study = open_study(cfg, storage)  # create (and sign, and enqueue trial 0) before the workers start
    c = study_counts(study)
    start = c["COMPLETE"] + c["PRUNED"]
    remaining = max(0, cfg.trials - start - c["RUNNING"])
    n = max(1, min(cfg.workers, remaining))
    quotas = [remaining // n + (1 if i < remaining % n else 0) for i in range(n)]
    if remaining == 0:
        return 0
    env = dict(os.environ)
    for key in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        env.setdefault(key, "1")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    # each worker in its own session: a terminal's Ctrl-C reaches only this process, which forwards it
    # once (a second SIGINT could cut a worker's cleanup short)
    procs = [subprocess.Popen(worker_command(cfg, worker_index=i, quota=q), env=env, cwd=str(REPO_ROOT),
                              start_new_session=True)
             for i, q in enumerate(quotas) if q > 0]
    last = start
    try:
        while any(p.poll() is None for p in procs):
            time.sleep(poll)
            if on_progress is not None:
                cc = study_counts(study)
                now = cc["COMPLETE"] + cc["PRUNED"]
                if now != last:
                    on_progress(now - last)
                    last = now
    except KeyboardInterrupt:
        for p in procs:  # SIGTERM, not SIGINT: a worker started in the background may ignore SIGINT
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
        raise
    if on_progress is not None:
        cc = study_counts(study)
        now = cc["COMPLETE"] + cc["PRUNED"]
        if now != last:
            on_progress(now - last)
    bad = [(i, p.returncode) for i, p in enumerate(procs) if p.returncode != 0]
    if bad:
        raise TuneError(f"worker(s) failed: {', '.join(f'#{i} exit code {rc}' for i, rc in bad)} (see their messages above)")
    return remaining


# ---------------------------------------------------------------------------------- holdout and file

def _top_trials(study: optuna.Study, cfg: TuneConfig) -> list[optuna.trial.FrozenTrial]:
    if cfg.multi_objective:
        pool = sorted(study.best_trials, key=lambda t: t.user_attrs.get("cost", math.inf))
    else:
        pool = sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: t.value)
    out: list[optuna.trial.FrozenTrial] = []
    seen: set[tuple[tuple[str, float], ...]] = set()
    for t in pool:
        key = tuple(sorted(t.params.items()))
        if key not in seen:
            seen.add(key)
            out.append(t)
        if len(out) >= cfg.top:
            break
    return out


def select_winner(study: optuna.Study, cfg: TuneConfig,
                  evaluate_fn: Callable[..., list[TrialResult]] = evaluate) -> dict[str, Any]:
    """Re-evaluate the top ``cfg.top`` trials on ``cfg.holdout_episodes`` held-out seeds; pick the best.

    The top trials are the best complete trials by training cost (single-objective), or the
    Pareto-optimal trials with the lowest scalar cost (multi-objective). They and the paper's gains
    run as one batch on ``SEED_BASE["tune_holdout"] + i``, seeds the search never saw; the winner is
    the candidate with the lowest held-out cost (the paper's gains are a reference, not a
    candidate, unless a trial holds them). The paper's training cost is evaluated too.

    Returns:
        The tuned-gains entry of the controller (see :func:`write_tuned_gains`).
    """
    cands = _top_trials(study, cfg)
    if not cands:
        raise TuneError(f"study {cfg.name!r} has no complete trial to select from")
    ctrl = cfg.controller
    gains = [spaces.full_gains(ctrl, t.params) for t in cands]
    paper = dict(spaces.PAPER_GAINS[ctrl])
    hold_spec = cfg.holdout_spec
    hold = evaluate_fn(ctrl, gains + [paper], spec=hold_spec, cost=cfg.cost)
    paper_train = evaluate_fn(ctrl, [paper], spec=cfg.eval, cost=cfg.cost)[0]
    best = int(np.argmin([r.cost for r in hold[:-1]]))
    win = cands[best]
    counts = study_counts(study)
    return {
        "gains": gains[best],
        "params": dict(win.params),
        "derived": spaces.derived(ctrl, gains[best]),
        "trial": win.number,
        "objective": {
            "train": {"cost": win.user_attrs.get("cost", win.value if not cfg.multi_objective else None),
                      **({"values": list(win.values)} if cfg.multi_objective else {}),
                      **{k: win.user_attrs.get(k) for k in ("tracking", "chattering", "rmse_pos_m", "rmse_phi_rad",
                                                           "chattering_Nm_per_s", "n_failed")}},
            "holdout": hold[best].summary(),
        },
        "paper": {"gains": paper, "train": paper_train.summary(), "holdout": hold[-1].summary()},
        "candidates": [{"trial": t.number, "train_cost": t.user_attrs.get("cost"), "holdout_cost": float(r.cost),
                        "params": dict(t.params)} for t, r in zip(cands, hold[:-1])],
        "seeds": {"train": cfg.eval.seeds, "holdout": hold_spec.seeds},
        "evaluation": {"train": cfg.eval.to_dict(), "holdout": hold_spec.to_dict()},
        "cost": cfg.cost.to_dict(),
        "study": {"name": cfg.name, "storage": _display_url(cfg.storage_url), "objectives": cfg.objective_names,
                  "directions": cfg.directions, "n_trials": len(study.trials), "n_complete": counts["COMPLETE"],
                  "n_pruned": counts["PRUNED"], "n_failed": counts["FAIL"], "sampler": "TPESampler(multivariate, "
                  "constant_liar)", "pruner": "none" if cfg.multi_objective else cfg.pruner, "seed": cfg.seed,
                  "batch": cfg.batch, "trials_target": cfg.trials},
        "versions": _versions(),
        **_git(),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }


def _display_url(url: str) -> str:
    """The storage URL for the file: repository paths relative (portable), passwords hidden."""
    default = resolve_storage_url(None)
    if url == default:
        return DEFAULT_STORAGE
    prefix = "sqlite:///" + str(REPO_ROOT) + os.sep
    if url.startswith(prefix):
        return "sqlite:///" + url[len(prefix):]
    return safe_url(url)


def _versions() -> dict[str, str | None]:
    from importlib import metadata

    out: dict[str, str | None] = {"python": sys.version.split()[0]}
    for pkg in ("mecanum-track", "optuna", "numpy", "gymnasium", "numba", "sqlalchemy"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def _git() -> dict[str, Any]:
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], check=False, cwd=REPO_ROOT, capture_output=True, text=True, timeout=10)
        if rev.returncode != 0:
            return {"git_revision": None, "git_dirty": None}
        st = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], check=False,
                            cwd=REPO_ROOT,
                            capture_output=True, text=True, timeout=10)
        return {"git_revision": rev.stdout.strip(), "git_dirty": bool(st.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"git_revision": None, "git_dirty": None}


@contextlib.contextmanager
def _locked(directory: Path) -> Iterator[None]:
    """An exclusive lock on ``directory`` (flock on the directory itself: no lock file left behind)."""
    fd = os.open(directory, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def write_tuned_gains(path: Path, controller: str, entry: Mapping[str, Any]) -> dict[str, Any]:
    """Merge ``entry`` as ``controllers[controller]`` into the tuned-gains file, atomically.

    The file is read, updated and replaced (write to a temporary file in the same directory, then
    ``os.replace``) under a lock on the directory, so concurrent writers for different controllers
    never lose each other's entries and a reader never sees a half-written file. The benchmark
    reads ``controllers[name]["gains"]``.

    Returns:
        The whole file's content after the merge.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _locked(path.parent):
        data: dict[str, Any] = {}
        if path.is_file():
            try:
                data = json.loads(path.read_text())
            except json.JSONDecodeError as exc:
                raise TuneError(f"{path} is not valid JSON ({exc}); fix or delete it") from None
        data["schema"] = TUNED_SCHEMA
        data["description"] = ("Gains tuned by mecanum-tune (docs/tuning.md): per controller, the winner of the "
                               "top trials re-evaluated on held-out seeds; the benchmark reads controllers.*.gains.")
        data.setdefault("controllers", {})
        data["controllers"][controller] = _json_clean(entry)
        data["controllers"] = dict(sorted(data["controllers"].items()))
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "w") as fh:
                json.dump(data, fh, indent=2, allow_nan=False)
                fh.write("\n")
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise
    return data


def _json_clean(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {str(k): _json_clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _json_clean(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def export_pareto(study: optuna.Study, out_dir: Path) -> list[Path]:
    """Write the Pareto-optimal trials of a multi-objective study as ``pareto.csv`` and ``pareto.json``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    names = study.metric_names or [f"objective_{i}" for i in range(len(study.directions))]
    rows = []
    for t in sorted(study.best_trials, key=lambda t: t.values[0]):
        rows.append({"trial": t.number, **dict(zip(names, t.values)), "cost": t.user_attrs.get("cost"),
                     **{f"param_{k}": v for k, v in sorted(t.params.items())}})
    csv_path, json_path = out_dir / "pareto.csv", out_dir / "pareto.json"
    cols = list(rows[0]) if rows else ["trial", *names]
    lines = [",".join(cols)] + [",".join("" if r.get(c) is None else repr(r.get(c)) if isinstance(r.get(c), float)
                                         else str(r.get(c)) for c in cols) for r in rows]
    csv_path.write_text("\n".join(lines) + "\n")
    json_path.write_text(json.dumps({"study": study.study_name, "objectives": names, "trials": _json_clean(rows)},
                                    indent=2) + "\n")
    return [csv_path, json_path]
