"""Studies: create one (signed, with the paper's gains queued as trial 0) or resume it after checking its signature.

A study's identity is its :func:`tuning.config.signature` (controller, objectives, search space,
episodes, cost weights), stored as a study attribute: resuming with any of these changed is refused.
"""

from __future__ import annotations

import time
import warnings
from typing import Any

import numpy as np
import optuna
from optuna.trial import TrialState

from . import spaces
from .config import SIGNATURE_KEY, TuneConfig, TuneError, signature
from .storage import open_storage, resolve_storage_url, safe_url, use_wal

__all__ = ["FINISHED", "finished_count", "open_study", "stored_signature", "study_counts"]

#: The states that count toward ``--trials``.
FINISHED = (TrialState.COMPLETE, TrialState.PRUNED)


def _sampler(cfg: TuneConfig, resumed_at: int = 0) -> optuna.samplers.BaseSampler:
    """TPE seeded with ``cfg.sampler_seed``; in a resumed study (``resumed_at`` trials) a seed derived
    from both, so that a rerun does not draw the first run's random startup points again."""
    seed = cfg.sampler_seed
    if seed is not None and resumed_at > 0:
        seed = int(np.random.SeedSequence([seed, resumed_at]).generate_state(1)[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        # constant_liar: trials asked but not yet told (the rest of a batch, other workers' trials)
        # count as bad, so that one batch spreads out instead of asking K times the same point.
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True,
                                          n_startup_trials=10)


def _pruner(cfg: TuneConfig) -> optuna.pruners.BasePruner:
    if cfg.multi_objective or cfg.pruner == "none":
        return optuna.pruners.NopPruner()
    return optuna.pruners.MedianPruner(n_startup_trials=5, n_warmup_steps=0, interval_steps=1)


def open_study(cfg: TuneConfig, storage: optuna.storages.BaseStorage | None = None, *,
               create: bool = True) -> optuna.Study:
    """Create the study of ``cfg`` or resume it (after checking its signature).

    A new study records :func:`~tuning.config.signature` as a study attribute and enqueues the
    paper's gains (clipped into the space) as its first trial, so the search starts from the
    published design. The sampler is seeded with ``cfg.sampler_seed`` (mixed with the number of
    trials already in a resumed study).

    Raises:
        TuneError: The study exists with another signature (search space, objectives, episodes,
            cost weights, the simulation's and controllers' source hash), or was not made by this
            tool; or ``create`` is False and it is missing.
    """
    storage = storage if storage is not None else open_storage(cfg.storage)
    expected = signature(cfg)
    sampler, pruner = _sampler(cfg), _pruner(cfg)
    try:
        if not create:
            raise optuna.exceptions.DuplicatedStudyError
        study = optuna.create_study(storage=storage, study_name=cfg.name, directions=cfg.directions,
                                    sampler=sampler, pruner=pruner)
    except optuna.exceptions.DuplicatedStudyError:
        try:
            study = optuna.load_study(study_name=cfg.name, storage=storage, sampler=sampler, pruner=pruner)
        except KeyError:
            raise TuneError(f"study {cfg.name!r} does not exist in "
                            f"{safe_url(resolve_storage_url(cfg.storage))!r}") from None
    else:
        # a system attribute: `optuna studies` prints every user attribute, and the signature is long
        storage.set_study_system_attr(storage.get_study_id_from_name(study.study_name), SIGNATURE_KEY, expected)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study.set_metric_names(cfg.objective_names)
        study.enqueue_trial(spaces.paper_params(cfg.controller, tune_alpha=cfg.tune_alpha), user_attrs={"paper": True})
        use_wal(storage)
        return study
    n = len(study.get_trials(deepcopy=False))
    if n:
        study = optuna.load_study(study_name=cfg.name, storage=storage, sampler=_sampler(cfg, n), pruner=pruner)
    stored = stored_signature(study, storage)
    for _ in range(50):  # another worker may have created it an instant ago and not yet signed it
        if stored is not None:
            break
        time.sleep(0.1)
        stored = stored_signature(study, storage)
    if isinstance(stored, dict) and stored.get("code") != expected["code"]:
        raise TuneError(f"study {cfg.name!r} was scored with other simulation or controller code (source hash "
                        f"{stored.get('code')!r} of mecanum_env and baselines, now {expected['code']!r}): its "
                        "trials and new ones would not be comparable; restore that code, or start a new study "
                        "with another --study-name")
    try:
        spaces.check_signature(stored, expected, study_name=cfg.name)
    except spaces.SignatureMismatch as exc:
        raise TuneError(str(exc)) from None
    use_wal(storage)  # only now: a refused study's file keeps its journal mode
    return study


def stored_signature(study: optuna.Study, storage: optuna.storages.BaseStorage) -> Any:
    """The signature a study was created with (None if it has none).

    A study system attribute; studies created before it moved there keep it as a user attribute.
    """
    study_id = storage.get_study_id_from_name(study.study_name)
    found = storage.get_study_system_attrs(study_id).get(SIGNATURE_KEY)
    return found if found is not None else storage.get_study_user_attrs(study_id).get(SIGNATURE_KEY)


def study_counts(study: optuna.Study) -> dict[str, int]:
    """Number of trials by state name (``COMPLETE``, ``PRUNED``, ``RUNNING``, ``FAIL``, ``WAITING``)."""
    out = {s.name: 0 for s in TrialState}
    for t in study.get_trials(deepcopy=False):
        out[t.state.name] += 1
    return out


def finished_count(study: optuna.Study) -> int:
    """The study's trials that count toward ``--trials`` (COMPLETE or PRUNED)."""
    return len(study.get_trials(deepcopy=False, states=FINISHED))
