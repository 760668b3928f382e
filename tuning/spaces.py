"""Search spaces of the tuned controllers: one ``suggest`` function per controller.

A suggest function draws a trial's gains from Optuna and returns the *complete* keyword set of
:func:`baselines.make_policy` (untuned gains at their :data:`baselines.PAPER_GAINS` values); it
also records derived quantities as trial user attributes. Nothing here runs a simulation:
:mod:`tuning.objective` evaluates gains, whatever produced them.

The paper's constraints are built into the ranges rather than checked afterwards: every gain is
strictly positive (its lower bound is > 0), γ ∈ [1.05, 4] (γ > 1), β ∈ [0.05, 0.95] (0 < β < 1).
Gains that span decades (λ, k1, k2, Kp, Kd, ω0, k, Φ) are drawn on a log scale; the two powers
γ, β are drawn linearly. Every range contains the paper's value, which each new study evaluates
first (trial 0, see :func:`paper_params`).

:func:`search_space` returns the distributions (the same source as the suggest functions, by
running them on a scratch trial) and :func:`space_signature` a JSON form of them, stored with a
study so that a resumed study with another space is refused (:func:`check_signature`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import optuna
from optuna.distributions import BaseDistribution, FloatDistribution, distribution_to_json

from baselines.controller_registry import ControllerSpec, controller_names, controller_spec
from baselines.gains import PAPER_GAINS

__all__ = [
    "IPDSMC_BOOST_SPACE",
    "IPDSMC_SPACE",
    "IPD_SPACE",
    "PAPER_GAINS",
    "SMC_SPACE",
    "SearchSpace",
    "SignatureMismatch",
    "check_signature",
    "derived",
    "full_gains",
    "paper_params",
    "reference_gains",
    "search_space",
    "slice_params",
    "space_signature",
    "suggest",
    "suggest_ipd",
    "suggest_ipdsmc",
    "suggest_ipdsmc_boost",
    "suggest_smc",
]



@dataclass(frozen=True)
class SearchSpace:
    """What ``mecanum-tune`` draws a controller's gains from; a controller's
    :attr:`~baselines.controller_registry.ControllerSpec.search_space` names one.

    Args:
        suggest: ``(trial, *, tune_alpha) -> gains``: a trial's *complete* keyword set of
            :func:`baselines.make_policy` (untuned gains at :func:`untuned` values), recording derived
            quantities as trial attributes.
        derived: ``gains -> {name: value}``: quantities derived from the gains (trial attributes and
            the selection's record).
        slice_params: Parameters of the "slice" plot (cost against each).
        base: ``() -> gains``: the untuned gains where they are not the paper's (they are then part of
            the study's signature).
        start: The tuned parameters' values in the study's first trial, where not the paper's.
    """

    suggest: Callable[..., dict[str, float]]
    derived: Callable[[Mapping[str, float]], dict[str, float]] = lambda gains: {}
    slice_params: tuple[str, ...] = ()
    base: Callable[[], dict[str, float]] | None = None
    start: Mapping[str, float] | None = None


def __getattr__(name: str) -> Any:
    # read from the controller registry on each access, so a controller registered later shows
    if name == "CONTROLLERS":  # the tunable controllers, in the order ``--controller all`` runs them
        return controller_names(lambda spec: spec.search_space is not None)
    if name == "SLICE_PARAMS":
        return {c: slice_params(c) for c in controller_names(lambda spec: spec.search_space is not None)}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _space(controller: str) -> SearchSpace:
    """The search space registered for ``controller``, or a one-line error naming the tunable ones."""
    spec: ControllerSpec | None = None
    try:
        spec = controller_spec(controller)
    except ValueError:
        pass
    if spec is None or spec.search_space is None:
        raise ValueError(f"unknown controller {controller!r}; tunable: "
                         f"{list(controller_names(lambda s: s.search_space is not None))}")
    space = spec.space
    if not isinstance(space, SearchSpace):
        raise ValueError(f"the search space of {controller!r} must be a tuning.spaces.SearchSpace, got "
                         f"{type(space).__name__}")
    return space


def slice_params(controller: str) -> tuple[str, ...]:
    """The parameters of ``controller``'s "slice" plot."""
    return _space(controller).slice_params

# LESO bandwidth ω0 [rad/s]: below ~5 rad/s the observer cannot follow the disturbance (0.3-2 Hz in
# the training scenarios); at 1 kHz sampling, ω0·dt stays <= 0.4 (the exact discretisation is
# stable for any ω0, but noise amplification grows as ω0²: the cost's chattering term prices it).
_OMEGA0 = (5.0, 400.0)
# The ultra-local model's α (optional): the control's gain as the controller assumes it.
_ALPHA = (0.2, 8.0)


def _omega0_alpha(trial: optuna.Trial, tune_alpha: bool) -> dict[str, float]:
    out = {"omega0": trial.suggest_float("omega0", *_OMEGA0, log=True)}
    out["alpha"] = trial.suggest_float("alpha", *_ALPHA, log=True) if tune_alpha else PAPER_GAINS["ipd"]["alpha"]
    return out


def suggest_ipdsmc(trial: optuna.Trial, *, tune_alpha: bool = False) -> dict[str, float]:
    """iPDSMC (eq. 47): λ, k1, k2, γ, β, ω0 (and α with ``tune_alpha``).

    λ [1/s] ∈ [0.3, 30] log: the sliding surface's time constant 1/λ from 3 s down to 33 ms.
    k1, k2 ∈ [1e-2, 1e3] log: reaching gains (acceleration units), two decades below and three
    above the paper's 0.8 (a first 200-trial study put k1 at the old bound 100). γ ∈ [1.05, 4] (γ > 1), β ∈ [0.05, 0.95] (0 < β < 1).
    """
    gains = {
        "lam": trial.suggest_float("lam", 0.3, 30.0, log=True),
        "k1": trial.suggest_float("k1", 1e-2, 1e3, log=True),
        "k2": trial.suggest_float("k2", 1e-2, 1e3, log=True),
        "gamma": trial.suggest_float("gamma", 1.05, 4.0),
        "beta": trial.suggest_float("beta", 0.05, 0.95),
        **_omega0_alpha(trial, tune_alpha),
    }
    _record(trial, derived("ipdsmc", gains))
    return gains


def suggest_ipd(trial: optuna.Trial, *, tune_alpha: bool = False) -> dict[str, float]:
    """iPD (eq. 21): Kp, Kd, ω0 (and α with ``tune_alpha``).

    Kp [1/s²] ∈ [0.1, 1000] log and Kd [1/s] ∈ [0.1, 100] log: the error dynamics
    ë + Kd ė + Kp e = F̃ with natural frequency √Kp from 0.3 to 32 rad/s and any damping
    (recorded as the derived ``omega_n``, ``zeta``).
    """
    gains = {
        "kp": trial.suggest_float("kp", 0.1, 1000.0, log=True),
        "kd": trial.suggest_float("kd", 0.1, 100.0, log=True),
        **_omega0_alpha(trial, tune_alpha),
    }
    _record(trial, derived("ipd", gains))
    return gains


def suggest_smc(trial: optuna.Trial, *, tune_alpha: bool = False) -> dict[str, float]:
    """Classical SMC on the nominal model: λ, k and the boundary layer Φ.

    λ [1/s] ∈ [0.3, 30] log (as the iPDSMC); k ∈ [1e-2, 1e2] log (the largest unmodelled
    acceleration the law rejects); Φ ∈ [1e-4, 10] log: sat(s/Φ) instead of sign(s); Φ = 1e-4 is the
    discontinuous law in all but name (|s| stays far above it under the sensor noise). The paper's
    Φ = 0 is outside the log range, so trial 0 (the paper's gains) uses Φ = 1e-4. ``tune_alpha``
    is ignored (the classical SMC has no α).
    """
    del tune_alpha
    gains = {
        "lam": trial.suggest_float("lam", 0.3, 30.0, log=True),
        "k": trial.suggest_float("k", 1e-2, 1e2, log=True),
        "boundary_layer": trial.suggest_float("boundary_layer", 1e-4, 10.0, log=True),
    }
    _record(trial, derived("smc", gains))
    return gains


#: Where the boost study starts (trial 0): the residual's earlier constant action a = (1, 1, 1) of
#: docs/rl.md (budgets 1, 1, 0.3 N·m, gate 0.05 m/s) on the shipped tuned iPDSMC.
BOOST_START: dict[str, float] = {"boost_x": 1.0, "boost_y": 1.0, "boost_yaw": 0.3, "boost_gate": 0.05}


def boost_base_gains() -> dict[str, float]:
    """The base of the boost study: the shipped tuned iPDSMC gains (the paper's where the file has none).

    The boost is tuned on a fixed base, so that its row is the no-learning ablation of the residual
    that ``train`` puts on the same base; the base's gains are part of the study's signature."""
    from baselines.gains import SHIPPED_TUNED_GAINS, load_tuned_gains

    base = dict(PAPER_GAINS["ipdsmc"])
    if SHIPPED_TUNED_GAINS.is_file():
        base.update(load_tuned_gains(SHIPPED_TUNED_GAINS).get("ipdsmc", {}))
    return base


def suggest_ipdsmc_boost(trial: optuna.Trial, *, tune_alpha: bool = False) -> dict[str, float]:
    """The held reaching boost on the shipped tuned iPDSMC (:class:`baselines.boost.BoostedIPDSMC`).

    boost_x, boost_y [N·m per wheel] ∈ [0.05, 20] log (0.05 N·m is well below the disturbance, 20 N·m
    the actuator limit); boost_yaw ∈ [0.01, 10] log; boost_gate [m/s, rad/s] ∈ [1e-3, 1] log, from a
    gate inside the sensor noise of ė to one wider than any tracking transient. The base's gains stay
    at :func:`boost_base_gains`; ``tune_alpha`` is ignored.
    """
    del tune_alpha
    gains = {
        **_untuned("ipdsmc_boost"),
        "boost_x": trial.suggest_float("boost_x", 0.05, 20.0, log=True),
        "boost_y": trial.suggest_float("boost_y", 0.05, 20.0, log=True),
        "boost_yaw": trial.suggest_float("boost_yaw", 0.01, 10.0, log=True),
        "boost_gate": trial.suggest_float("boost_gate", 1e-3, 1.0, log=True),
    }
    _record(trial, derived("ipdsmc_boost", gains))
    return gains


def reference_gains(controller: str) -> dict[str, float]:
    """What a study of ``controller`` starts from and its selection compares with ("paper" in the files).

    The paper's gains (:data:`PAPER_GAINS`), except where the space has a ``base`` or a ``start``
    (``ipdsmc_boost``: :data:`BOOST_START` on :func:`boost_base_gains`)."""
    return {**_untuned(controller), **(_space(controller).start or {})}


def _untuned(controller: str) -> dict[str, float]:
    """The values of the gains a study of ``controller`` does not tune: :data:`PAPER_GAINS`, under the
    space's ``base`` (``ipdsmc_boost``: :func:`boost_base_gains`)."""
    space = _space(controller)
    gains = dict(PAPER_GAINS[controller])
    if space.base is not None:
        gains.update(space.base())
    return gains


def suggest(controller: str, trial: optuna.Trial, *, tune_alpha: bool = False) -> dict[str, float]:
    """The complete gains of ``controller`` for ``trial`` (see the per-controller functions)."""
    return _space(controller).suggest(trial, tune_alpha=tune_alpha)


def derived(controller: str, gains: Mapping[str, float]) -> dict[str, float]:
    """Quantities derived from the gains, recorded as trial attributes (the space's ``derived``)."""
    return _space(controller).derived({k: float(v) for k, v in gains.items()})


def _derived_ipdsmc(g: Mapping[str, float]) -> dict[str, float]:
    """The LESO gains β1 = 2ω0, β2 = ω0² (eq. 34), the observer-to-surface bandwidth ratio ω0/λ, and the
    double-power law's crossover |s| = (k2/k1)^(1/(γ−β)) where the two terms are equal."""
    return {"leso_beta1": 2 * g["omega0"], "leso_beta2": g["omega0"] ** 2, "omega0_over_lam": g["omega0"] / g["lam"],
            "s_crossover": (g["k2"] / g["k1"]) ** (1.0 / (g["gamma"] - g["beta"]))}


def _derived_ipd(g: Mapping[str, float]) -> dict[str, float]:
    """ω_n = √Kp, ζ = Kd/(2√Kp), ω0/ω_n, β1, β2."""
    wn = math.sqrt(g["kp"])
    return {"omega_n": wn, "zeta": g["kd"] / (2 * wn), "omega0_over_omega_n": g["omega0"] / wn,
            "leso_beta1": 2 * g["omega0"], "leso_beta2": g["omega0"] ** 2}


def _derived_smc(g: Mapping[str, float]) -> dict[str, float]:
    """The reaching time bound 1/k of a unit sliding variable and the steady error band Φ/λ inside the
    boundary layer."""
    return {"reach_time_unit_s": 1.0 / g["k"], "error_band": g["boundary_layer"] / g["lam"]}


def _derived_boost(g: Mapping[str, float]) -> dict[str, float]:
    """The boost's slope inside the gate, boost_i/boost_gate [N·m per m/s or per rad/s]."""
    return {f"boost_gain_{ax}": g[f"boost_{ax}"] / g["boost_gate"] for ax in ("x", "y", "yaw")}


def _record(trial: optuna.Trial, attrs: Mapping[str, float]) -> None:
    if isinstance(trial, optuna.Trial):  # FixedTrial has no storage to write to
        for key, val in attrs.items():
            trial.set_user_attr(key, float(val))


def search_space(controller: str, *, tune_alpha: bool = False) -> dict[str, BaseDistribution]:
    """The distributions the suggest function of ``controller`` draws from, by parameter name."""
    rec = _Recorder()
    suggest(controller, rec, tune_alpha=tune_alpha)  # type: ignore[arg-type]
    return dict(rec.distributions)


class _Recorder:
    """Stands in for a trial: records the distributions a suggest function asks for."""

    def __init__(self) -> None:
        self.distributions: dict[str, BaseDistribution] = {}

    def suggest_float(self, name: str, low: float, high: float, *, step: float | None = None,
                      log: bool = False) -> float:
        self.distributions[name] = FloatDistribution(low, high, step=step, log=log)
        return float(low)


def space_signature(controller: str, *, tune_alpha: bool = False) -> dict[str, Any]:
    """JSON-able form of the search space (parameter name → Optuna's distribution JSON); for
    ``ipdsmc_boost`` also the fixed base gains under ``"base"`` (a study on another base is refused)."""
    sig: dict[str, Any] = {name: distribution_to_json(d)
                           for name, d in sorted(search_space(controller, tune_alpha=tune_alpha).items())}
    base = _space(controller).base
    if base is not None:
        sig["base"] = json.dumps(base(), sort_keys=True)
    return sig


def paper_params(controller: str, *, tune_alpha: bool = False) -> dict[str, float]:
    """:func:`reference_gains` as the study's parameters (to enqueue as trial 0), clipped into the space."""
    space = search_space(controller, tune_alpha=tune_alpha)
    ref = reference_gains(controller)
    out = {}
    for name, dist in space.items():
        val = ref[name]
        out[name] = min(max(val, dist.low), dist.high)  # type: ignore[attr-defined]
    return out


def full_gains(controller: str, params: Mapping[str, float]) -> dict[str, float]:
    """The complete gains of :func:`baselines.make_policy` for a trial's parameters."""
    gains = _untuned(controller)
    unknown = set(params) - set(gains)
    if unknown:
        raise ValueError(f"unknown parameter(s) {sorted(unknown)} for {controller!r}; valid: {list(gains)}")
    gains.update({k: float(v) for k, v in params.items()})
    return gains


#: The search spaces of the built-in controllers (their registrations name them).
IPDSMC_SPACE = SearchSpace(suggest_ipdsmc, _derived_ipdsmc, slice_params=("omega0", "k2"))
IPD_SPACE = SearchSpace(suggest_ipd, _derived_ipd, slice_params=("omega0", "kd"))
SMC_SPACE = SearchSpace(suggest_smc, _derived_smc, slice_params=("lam", "k"))
IPDSMC_BOOST_SPACE = SearchSpace(suggest_ipdsmc_boost, _derived_boost, slice_params=("boost_y", "boost_gate"),
                                 base=boost_base_gains, start=BOOST_START)


class SignatureMismatch(ValueError):
    """A stored study was made with another controller, search space, cost or evaluation."""


def check_signature(stored: Mapping[str, Any] | None, expected: Mapping[str, Any], *, study_name: str) -> None:
    """Raise :class:`SignatureMismatch`, naming what differs, unless ``stored == expected``."""
    if stored is None:
        raise SignatureMismatch(
            f"study {study_name!r} exists in the storage but was not created by mecanum-tune (it has no "
            "search-space signature); pick another --study-name")
    if dict(stored) == dict(expected):
        return
    diffs = []
    for key in sorted(set(stored) | set(expected)):
        a, b = stored.get(key), expected.get(key)
        if a != b:
            if isinstance(a, Mapping) and isinstance(b, Mapping):
                sub = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
                diffs.append(f"{key} (differs in {', '.join(map(str, sub))})")
            else:
                diffs.append(f"{key} (stored {a!r}, requested {b!r})")
    raise SignatureMismatch(
        f"study {study_name!r} was created with a different search space or objective: {'; '.join(diffs)}. "
        "Resume it with the same settings, or start a new study with another --study-name")
