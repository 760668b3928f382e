"""The benchmark's rows: the scripted controllers, the computed-torque reference, tuned gains and
whatever installed packages register (trained models, through :mod:`baselines.registry`)."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..controller_registry import ControllerSpec, controller_spec, controller_specs
from ..gains import SHIPPED_TUNED_GAINS, tuned_budgets
from ..io import file_sha256
from ..policies import load_checked_gains
from ..registry import PolicyEntry, discovered_policies, entry_for_file

__all__ = [
    "REFERENCE_POLICY",
    "controller_entry",
    "controller_rows",
    "default_policies",
    "select_policies",
]

REFERENCE_POLICY = "iPDSMC (paper)"


def __getattr__(name: str) -> Any:
    # read from the controller registry on each access, so a controller registered later has its rows
    if name == "PAPER_LABELS":  # labels of the rows with each controller's registered gains
        return {s.name: s.paper_row for s in controller_specs() if s.paper_row}
    if name == "TUNED_LABELS":  # labels of the tuned rows, by controller
        return {s.name: s.tuned_row for s in controller_specs() if s.tuned_row}
    if name == "REFERENCE_CT_GAINS":  # the computed-torque reference row's gains
        return dict(controller_spec("computed_torque").benchmark_gains)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class _TrueModelPolicy:
    """A controller on the true plant (the computed-torque reference): rebuilt on each batch with every
    episode's true parameters."""

    def __init__(self, name: str, dt: float, gains: Mapping[str, Any]) -> None:
        from ..policies import make_policy

        self._make = lambda model: make_policy(name, dt=dt, model=model, **gains)
        self._policy = self._make(None)

    @property
    def controller(self) -> Any:
        """The current computed-torque controller."""
        return self._policy.controller

    def bind_env(self, venv: Any) -> None:
        """Rebuild the controller on the batch's true plants (``venv.true_params``)."""
        self._policy = self._make(venv.true_params)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """SB3's ``predict``."""
        return self._policy.predict(observation, state=state, episode_start=episode_start,
                                    deterministic=deterministic)


def controller_entry(label: str, name: str, gains: Mapping[str, Any], **info: Any) -> PolicyEntry:
    """A row for a scripted controller with ``gains``; scenario overrides replace the gains they name."""
    from ..policies import make_policy

    true_model = controller_spec(name).true_model

    def make(dt: float, overrides: Mapping[str, Any]) -> Any:
        g = dict(gains)
        if true_model:
            return _TrueModelPolicy(name, dt, g)
        g.update({k: v for k, v in overrides.items() if k in g})
        return make_policy(name, dt=dt, **g)

    return PolicyEntry(label, make, dict(info, controller=name, gains=dict(gains)))


def default_policies(*, tuned_file: str | os.PathLike[str] | None = SHIPPED_TUNED_GAINS,
                     models: Sequence[str | os.PathLike[str]] | None = (),
                     discover: bool = False, vecnormalize: str | os.PathLike[str] | None = None,
                     user_policies: Sequence[str] = ()) -> list[PolicyEntry]:
    """Paper-gain controllers, the computed-torque reference, tuned gains (:func:`controller_rows`), trained
    models and the user's own.

    Args:
        tuned_file: A tuned-gains file (read and validated by :func:`baselines.policies.load_checked_gains`;
            a missing or bad file is an error); None for no tuned rows.
        models: Model files the user names (each through :func:`baselines.registry.entry_for_file`: a
            ``mecanum-train`` model or a plain SB3 zip). A file that is a discovered row's model (the
            same bytes) is that row; another file with a row's label is labelled ``"<label> (<file stem>)"``.
        discover: Also add the entries installed packages register (:func:`discovered_policies`:
            the shipped models). Their files are opened only when a row's ``make`` is called.
        vecnormalize: SB3 ``VecNormalize`` statistics for the plain SB3 zips among ``models``.
        user_policies: ``module:attr`` specs of objects with ``predict(obs)``
            (:func:`~baselines.benchmark.user_policy.user_policy_entry`).

    Raises:
        ValueError: One line naming the tuned-gains or model file that cannot be used.
    """
    entries = controller_rows(tuned_file=tuned_file)
    if discover:
        entries.extend(discovered_policies())
    if vecnormalize is not None and not models:
        raise ValueError("--vecnormalize needs a plain SB3 zip given with --model")
    for path in models or ():
        entry = entry_for_file(path, vecnormalize=vecnormalize)
        entry.info.setdefault("model", str(path))
        entry.info.setdefault("model_sha256", file_sha256(path))
        same = next((e for e in entries if e.label == entry.label), None)
        if same is not None:
            if _model_sha256(same) == entry.info["model_sha256"]:
                continue  # a shipped or installed model named again: one row
            # another file with a model's label (e.g. another seed of a shipped command): told apart by its name
            entry = dataclasses.replace(entry, label=f"{entry.label} ({Path(path).stem})")
        entries.append(entry)
    if user_policies:
        from .user_policy import user_policy_entry

        entries.extend(user_policy_entry(spec) for spec in dict.fromkeys(user_policies))
    labels = [e.label for e in entries]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ValueError(f"two policies share the label(s) {dup}; rename a model or drop a duplicate --model")
    return entries


def _model_sha256(entry: PolicyEntry) -> str | None:
    """The SHA-256 of the model file behind ``entry``, or None for a row without one."""
    if entry.info.get("model_sha256"):
        return str(entry.info["model_sha256"])
    model = entry.info.get("model")
    return file_sha256(model) if model and Path(model).is_file() else None


def controller_rows(*, tuned_file: str | os.PathLike[str] | None = SHIPPED_TUNED_GAINS,
                    where: Callable[[ControllerSpec], bool] | None = None) -> list[PolicyEntry]:
    """The scripted controllers' rows: each registered controller's :attr:`~ControllerSpec.paper_row`
    (with its :attr:`~ControllerSpec.benchmark_gains`), then its :attr:`~ControllerSpec.tuned_row`
    where ``tuned_file`` holds its gains, in registration order.

    Args:
        tuned_file: A tuned-gains file (read and validated by :func:`baselines.policies.load_checked_gains`;
            a missing or bad file is an error); None for no tuned rows.
        where: Only the controllers whose spec it accepts (default all).

    Raises:
        ValueError: One line naming the tuned-gains file that cannot be used.
    """
    specs = [s for s in controller_specs() if where is None or where(s)]
    entries = [controller_entry(s.paper_row, s.name, s.benchmark_gains) for s in specs if s.paper_row]
    if tuned_file is not None:
        tuned = load_checked_gains(tuned_file)
        budgets = tuned_budgets(tuned_file)
        for spec in specs:
            if spec.tuned_row and spec.name in tuned:
                extra = {"budget": budgets[spec.name]} if spec.name in budgets else {}
                entries.append(controller_entry(spec.tuned_row, spec.name, tuned[spec.name], source=str(tuned_file),
                                                **extra))
    return entries


def select_policies(entries: Sequence[PolicyEntry], wanted: Sequence[str] | None) -> list[PolicyEntry]:
    """The entries whose label or controller name is in ``wanted`` (all when None), in entry order.

    Raises:
        ValueError: One line naming the unknown names and the available labels.
    """
    if not wanted:
        return list(entries)
    want = set(wanted)
    chosen = [e for e in entries if e.label in want or e.info.get("controller") in want]
    missing = want - {e.label for e in chosen} - {e.info.get("controller") for e in chosen}
    if missing:
        raise ValueError(f"--policies: unknown {sorted(missing)}; available: {[e.label for e in entries]}")
    return chosen

