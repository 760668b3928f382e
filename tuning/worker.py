"""One worker: ask a batch of trials, evaluate them as one vector-env batch, tell them; until the study is full.

``cfg.trials`` is the study's total of finished (COMPLETE or PRUNED) trials, whoever ran them. Before
each batch a worker recovers the trials of dead workers (:func:`tuning.liveness.recover_stale`) and
asks only the free part of the budget (``trials - finished - running``); when every remaining trial
is running elsewhere it waits for them, so a study ends with exactly ``trials`` finished trials even
if another worker is interrupted. Two workers that ask at the same instant cannot overshoot: after
asking, a trial whose rank among the study's finished and running trials (by number) is beyond the
budget is told FAIL at once (user attribute ``over_budget``) and never evaluated.
"""

from __future__ import annotations

import bisect
import contextlib
import copy
import signal
import threading
import time
import warnings
from collections.abc import Callable, Iterator, Sequence

import optuna
from optuna.trial import TrialState

from . import spaces
from .config import TuneConfig
from .liveness import OWNER_KEY, STOP_SIGNALS, Heartbeat, owner, recover_stale
from .objective import TrialResult, evaluate
from .storage import open_storage
from .study import open_study

__all__ = ["run_worker"]

_ACTIVE = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.RUNNING)
#: Seconds of waiting for other workers' trials before saying so.
_WAIT_NOTICE = 10.0

Pending = list[tuple[optuna.Trial, dict[str, float]]]


def run_worker(cfg: TuneConfig, storage: optuna.storages.BaseStorage | None = None, *,
               on_trial: Callable[[optuna.Study, optuna.trial.FrozenTrial], None] | None = None,
               on_message: Callable[[str], None] | None = None, poll: float = 0.5) -> int:
    """Run trials of ``cfg``'s study until it holds ``cfg.trials`` finished trials.

    Each round asks up to ``cfg.batch`` trials, evaluates them in one batch, and tells them. On any
    exception (Ctrl-C included) the trials of the unfinished round are told FAIL and the exception
    propagates: every finished trial is already in the storage, and a rerun continues the study.

    Args:
        cfg: The run.
        storage: An open storage (default: ``open_storage(cfg.storage)`` with ``cfg``'s heartbeat).
        on_trial: Called with each trial this worker told.
        on_message: Called with one-line notices (dead workers' trials recovered, waiting for others).
        poll: Seconds between checks while the rest of the budget runs elsewhere.

    Returns:
        The number of trials this worker finished.
    """
    storage = storage if storage is not None else open_storage(cfg.storage, heartbeat=cfg.heartbeat,
                                                               grace_period=cfg.grace_period)
    study = open_study(cfg, storage)
    say = on_message or (lambda msg: None)
    done = 0
    round_no = 0
    pending: Pending = []
    with Heartbeat(study, storage, cfg.heartbeat) as heart:
        try:
            while (want := _free_budget(study, cfg, say, poll)) > 0:
                pending = []
                _ask(study, cfg, want, heart, pending)
                if not pending:
                    continue
                t0 = time.perf_counter()
                results = evaluate(cfg.controller, [g for _, g in pending], spec=cfg.eval, cost=cfg.cost,
                                   on_checkpoint=_pruning_callback([t for t, _ in pending], cfg))
                seconds = (time.perf_counter() - t0) / len(pending)
                with _signals_deferred():
                    told = [_tell(study, trial, res, cfg, batch=f"{cfg.worker_index}-{round_no}", seconds=seconds)
                            for (trial, _), res in zip(pending, results)]
                    heart.clear()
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


def _free_budget(study: optuna.Study, cfg: TuneConfig, say: Callable[[str], None], poll: float) -> int:
    """Trials to ask now (0: the study is full); waits while the rest of the budget runs elsewhere."""
    waited_since: float | None = None
    noticed = False
    while True:
        recovered = recover_stale(study, grace_period=cfg.grace_period)
        if recovered:
            say(f"marked trial(s) {', '.join(map(str, recovered))} of {cfg.name!r} FAIL: their worker is gone "
                "(FAIL trials do not count toward --trials; they are run again)")
        counts = {s: 0 for s in TrialState}
        for t in study.get_trials(deepcopy=False):
            counts[t.state] += 1
        finished = counts[TrialState.COMPLETE] + counts[TrialState.PRUNED]
        if finished >= cfg.trials:
            return 0
        free = cfg.trials - finished - counts[TrialState.RUNNING]
        if free > 0:
            return min(cfg.batch, free)
        waited_since = waited_since or time.monotonic()
        if not noticed and time.monotonic() - waited_since > _WAIT_NOTICE:
            noticed = True
            say(f"waiting for {counts[TrialState.RUNNING]} RUNNING trial(s) of other workers of {cfg.name!r}; "
                f"a dead worker's trials are failed within {cfg.grace_period} s (or stop every worker and rerun "
                "with --fail-running)")
        time.sleep(poll)


def _ask(study: optuna.Study, cfg: TuneConfig, want: int, heart: Heartbeat, pending: Pending) -> None:
    """Ask ``want`` trials into ``pending`` (each owned by this process); tell FAIL those beyond the budget.

    ``pending`` is filled in place, so that an interrupt delivered as the block ends finds every
    asked trial there (and the caller tells it FAIL).
    """
    with _signals_deferred():  # a Ctrl-C here would leave a trial RUNNING that no one tracks
        me = owner()
        for _ in range(want):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "heartbeat is supposed to be used with Study.optimize"
                trial = study.ask()
            pending.append((trial, {}))
            trial.set_user_attr(OWNER_KEY, me)
            trial.set_user_attr("worker", cfg.worker_index)
            pending[-1] = (trial, spaces.suggest(cfg.controller, trial, tune_alpha=cfg.tune_alpha))
        heart.track(t.number for t, _ in pending)
        active = sorted(t.number for t in study.get_trials(deepcopy=False, states=_ACTIVE))
        for trial, gains in list(pending):
            if bisect.bisect_left(active, trial.number) >= cfg.trials:  # another worker took this slot first
                trial.set_user_attr("over_budget", True)
                study.tell(trial, state=TrialState.FAIL)
                pending.remove((trial, gains))
        heart.track(t.number for t, _ in pending)


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Hold SIGINT, SIGTERM and SIGHUP until the block ends (they are delivered right after).

    This process's helper threads block them for good (:func:`tuning.liveness.quiet_thread`), so
    the kernel can deliver them only to the main thread, and only after this block.
    """
    if not hasattr(signal, "pthread_sigmask") or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


class _Snapshot:
    """The part of a study a pruner reads (``direction``, ``get_trials``), from one read of the storage.

    Optuna's ``Trial.should_prune`` reads the study's trials once per trial; a checkpoint of a batch
    asks for all its trials at once, so it reads them once and hands the pruner this snapshot.
    """

    def __init__(self, study: optuna.Study) -> None:
        self.direction = study.direction
        self.directions = study.directions
        self.trials = study.get_trials(deepcopy=False)

    def get_trials(self, deepcopy: bool = True, states: Sequence[TrialState] | None = None
                   ) -> list[optuna.trial.FrozenTrial]:
        out = [t for t in self.trials if states is None or t.state in states]
        return [copy.deepcopy(t) for t in out] if deepcopy else out


def _pruning_callback(trials: Sequence[optuna.Trial], cfg: TuneConfig
                      ) -> Callable[[float, list[float | None]], list[int]] | None:
    if cfg.multi_objective:  # Optuna does not prune multi-objective trials
        return None

    def report(t: float, costs: list[float | None]) -> list[int]:
        step = round(t * 1000)  # ms of simulated time
        running = [(j, trial) for j, (trial, c) in enumerate(zip(trials, costs)) if c is not None]
        for j, trial in running:
            trial.report(costs[j], step)
        if not running:
            return []
        study = running[0][1].study
        snap = _Snapshot(study)
        frozen = {t.number: t for t in snap.trials}
        return [j for j, trial in running if study.pruner.prune(snap, frozen[trial.number])]  # type: ignore[arg-type]

    return report


def _tell(study: optuna.Study, trial: optuna.Trial, res: TrialResult, cfg: TuneConfig, *, batch: str,
          seconds: float) -> optuna.trial.FrozenTrial:
    attrs = {**res.summary(), "batch": batch, "eval_seconds": seconds}
    try:
        for key, val in attrs.items():
            trial.set_user_attr(key, val)
        if res.pruned_at is not None:
            return study.tell(trial, state=TrialState.PRUNED)
        return study.tell(trial, [res.tracking, res.chattering] if cfg.multi_objective else res.cost)
    except optuna.exceptions.UpdateFinishedTrialError:  # failed meanwhile elsewhere (stale, --fail-running)
        warnings.warn(f"trial {trial.number} was finished by another process; its result here is dropped",
                      stacklevel=2)
        return study.get_trials(deepcopy=False)[trial.number]
