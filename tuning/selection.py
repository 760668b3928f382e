"""Held-out selection: re-evaluate the best trials on seeds the search never saw and pick the winner."""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import optuna
from optuna.trial import TrialState

from baselines.io import provenance

from . import spaces
from .config import TuneConfig, TuneError
from .objective import TrialResult, evaluate
from .storage import display_url, resolve_storage_url
from .study import study_counts

__all__ = ["select_winner", "top_trials"]

_TRAIN_KEYS = ("tracking", "chattering", "rmse_pos_m", "rmse_phi_rad", "chattering_Nm_per_s", "n_failed")


def top_trials(study: optuna.Study, cfg: TuneConfig) -> list[optuna.trial.FrozenTrial]:
    """The ``cfg.top`` best distinct trials: by training cost, or (multi-objective) the Pareto front by cost."""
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
                  evaluate_fn: Callable[..., list[TrialResult]] = evaluate, *,
                  command: Sequence[str] | None = None) -> dict[str, Any]:
    """Re-evaluate the top ``cfg.top`` trials on ``cfg.holdout_episodes`` held-out seeds; pick the best.

    The top trials (:func:`top_trials`) and the paper's gains run as one batch on
    ``SEED_BASE["tune_holdout"] + i``, seeds the search never saw; the winner is the candidate with
    the lowest held-out cost (the paper's gains are a reference, not a candidate, unless a trial
    holds them). The paper's training cost is evaluated too.

    Args:
        study: The study.
        cfg: Its run.
        evaluate_fn: The evaluation (:func:`tuning.objective.evaluate`).
        command: The command line to record (default ``sys.argv``).

    Returns:
        The tuned-gains entry of the controller (see :func:`tuning.gainsfile.write_tuned_gains`),
        with :func:`baselines.io.provenance` (command, git revision and dirty flag, versions).

    Raises:
        TuneError: The study has no complete trial.
    """
    cands = top_trials(study, cfg)
    if not cands:
        raise TuneError(f"study {cfg.name!r} has no complete trial to select from")
    ctrl = cfg.controller
    gains = [spaces.full_gains(ctrl, t.params) for t in cands]
    paper = spaces.reference_gains(ctrl)
    hold_spec = cfg.holdout_spec
    hold = evaluate_fn(ctrl, gains + [paper], spec=hold_spec, cost=cfg.cost)
    paper_train = _paper_trial_summary(study, ctrl, paper)
    if paper_train is None:
        paper_train = evaluate_fn(ctrl, [paper], spec=cfg.eval, cost=cfg.cost)[0].summary()
    best = int(np.argmin([r.cost for r in hold[:-1]]))
    win = cands[best]
    train = {"cost": win.user_attrs.get("cost", None if cfg.multi_objective else win.value),
             **({"values": list(win.values)} if cfg.multi_objective else {}),
             **{k: win.user_attrs.get(k) for k in _TRAIN_KEYS}}
    return {
        "gains": gains[best],
        "params": dict(win.params),
        "derived": spaces.derived(ctrl, gains[best]),
        "trial": win.number,
        "objective": {"train": train, "holdout": hold[best].summary()},
        "paper": {"gains": paper, "train": paper_train, "holdout": hold[-1].summary()},
        "candidates": [{"trial": t.number, "train_cost": t.user_attrs.get("cost"), "holdout_cost": float(r.cost),
                        "params": dict(t.params)} for t, r in zip(cands, hold[:-1])],
        "seeds": {"train": cfg.eval.seeds, "holdout": hold_spec.seeds},
        "evaluation": {"train": cfg.eval.to_dict(), "holdout": hold_spec.to_dict()},
        "cost": cfg.cost.to_dict(),
        "study": _study_record(study, cfg),
        **provenance(command),
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }


def _paper_trial_summary(study: optuna.Study, controller: str, paper: dict[str, float]) -> dict[str, Any] | None:
    """The training result of the paper's gains as the study ran them (trial 0, enqueued by
    :func:`tuning.study.open_study`), or None if no complete trial ran exactly those gains.

    The same gains on the same episodes give the same result bit for bit (each robot of a batch is
    simulated alone), so the stored summary stands for a new evaluation of 16 × 30 s episodes.
    """
    keys = ("cost", *_TRAIN_KEYS, "n_episodes", "pruned_at_s")
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        if (t.user_attrs.get("paper") is True and spaces.full_gains(controller, t.params) == paper
                and all(k in t.user_attrs for k in keys) and t.user_attrs["pruned_at_s"] is None):
            return {k: t.user_attrs[k] for k in keys}
    return None


def _study_record(study: optuna.Study, cfg: TuneConfig) -> dict[str, Any]:
    counts = study_counts(study)
    return {"name": cfg.name, "wall_s": _wall_span(study), "storage": display_url(resolve_storage_url(cfg.storage)),
            "objectives": cfg.objective_names, "directions": cfg.directions, "n_trials": len(study.trials),
            "n_complete": counts["COMPLETE"], "n_pruned": counts["PRUNED"], "n_failed": counts["FAIL"],
            "sampler": "TPESampler(multivariate, constant_liar)",
            "pruner": "none" if cfg.multi_objective else cfg.pruner, "seed": cfg.seed, "batch": cfg.batch,
            "trials_target": cfg.trials}


def _wall_span(study: optuna.Study) -> float | None:
    """Seconds from the first trial's start to the last trial's end (the study's wall time when it ran in
    one go; idle time between resumed runs counts too), or None without finished trials."""
    trials = [t for t in study.get_trials(deepcopy=False) if t.datetime_start and t.datetime_complete]
    if not trials:
        return None
    span = max(t.datetime_complete for t in trials) - min(t.datetime_start for t in trials)
    return round(span.total_seconds(), 1)
