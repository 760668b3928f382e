"""The controller registry: one :class:`ControllerSpec` per scripted controller, read by every tool.

:func:`baselines.make_policy`, the benchmark's rows (:mod:`baselines.benchmark.policies`), sim-to-sim
(:mod:`baselines.sim2sim`), tuning (``mecanum-tune``), the paper's figures and ``mecanum-render`` all
look a controller up here, so a new controller is its module plus one :func:`register_controller`
call::

    from baselines.controller_registry import ControllerSpec, register_controller

    register_controller(ControllerSpec(
        "my_ctrl", "my_package.my_module:MyController", paper_gains={"kp": 9.0, "kd": 6.0},
        label="mine", color="tab:purple", paper_row="mine (paper)", tuned_row="mine (tuned)",
        search_space="my_package.my_spaces:MY_SPACE"))

Class and search space may be given as objects or as ``"module:attribute"`` references, resolved on
first use (as Gymnasium's ``entry_point``): the registry itself imports no controller, and ``baselines``
never imports ``tuning`` (a search space is a :class:`tuning.spaces.SearchSpace`, which only tuning
reads). The built-in controllers are registered at the end of this module.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

__all__ = ["ControllerSpec", "controller_names", "controller_spec", "controller_specs", "register_controller",
           "resolve", "unregister_controller"]


def resolve(ref: Any) -> Any:
    """The object a ``"module:attribute"`` reference names; any other value as it is.

    Raises:
        ValueError: One line naming a reference that is malformed or cannot be imported.
    """
    if not isinstance(ref, str):
        return ref
    module, sep, attr = ref.partition(":")
    if not sep or not module or not attr:
        raise ValueError(f"reference must be 'module:attribute', got {ref!r}")
    try:
        obj: Any = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"cannot resolve {ref!r}: {exc}") from exc
    return obj


@dataclass(frozen=True)
class ControllerSpec:
    """Everything the tools need to know about one scripted controller.

    Args:
        name: Its name (``make_policy(name)``, ``--controller``, ``--policy``, tuned-gains keys).
        factory: The :class:`~baselines.controllers.Controller` class, or any callable
            ``(dt=, max_torque=, **gains, **options) -> Controller``, or its ``"module:attribute"``.
        paper_gains: The gains ``make_policy`` defaults to (the paper's, Table 3, where it has them);
            their names are the controller's gain keywords.
        options: Keyword options other than gains (e.g. ``"observer"``, ``"model"``).
        model_free: It knows only the robot's geometry: ``make_policy`` passes it ``geometry``.
        true_model: Its benchmark row is rebuilt on every batch's true plant (computed torque); such
            a controller cannot be rendered or run on another plant.
        label: Its short name in figures and tables (``"iPDSMC"``).
        color: Its matplotlib colour in figures.
        paper_row: The benchmark label of its row with :attr:`row_gains`; None: no such row.
        row_gains: The gains of that row where they are not :attr:`paper_gains`.
        tuned_row: The benchmark label of its row with tuned gains; None: a tuned-gains file may not
            hold this controller.
        search_space: What ``mecanum-tune`` draws its gains from (a :class:`tuning.spaces.SearchSpace`
            or its ``"module:attribute"``); None: not tunable.
    """

    name: str
    factory: Callable[..., Any] | str
    paper_gains: Mapping[str, float]
    options: tuple[str, ...] = ()
    model_free: bool = False
    true_model: bool = False
    label: str = ""
    color: str | None = None
    paper_row: str | None = None
    row_gains: Mapping[str, float] | None = None
    tuned_row: str | None = None
    search_space: Any = None
    _resolved: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"name must be an identifier, got {self.name!r}")
        if not isinstance(self.paper_gains, Mapping) or not self.paper_gains:
            raise ValueError(f"paper_gains of {self.name!r} must be a non-empty mapping of gain names to numbers")
        clash = sorted(set(self.paper_gains) & set(self.options))
        if clash:
            raise ValueError(f"{self.name!r}: {clash} are both gains and options")
        object.__setattr__(self, "paper_gains", MappingProxyType({k: float(v) for k, v in self.paper_gains.items()}))
        if self.row_gains is not None:
            object.__setattr__(self, "row_gains", MappingProxyType(dict(self.row_gains)))
        if not self.label:
            object.__setattr__(self, "label", self.name)

    @property
    def controller_class(self) -> Callable[..., Any]:
        """:attr:`factory`, resolved."""
        if "factory" not in self._resolved:
            self._resolved["factory"] = resolve(self.factory)
        return self._resolved["factory"]

    @property
    def space(self) -> Any:
        """:attr:`search_space`, resolved (None if not tunable)."""
        if "space" not in self._resolved:
            self._resolved["space"] = resolve(self.search_space)
        return self._resolved["space"]

    @property
    def benchmark_gains(self) -> Mapping[str, float]:
        """The gains of the :attr:`paper_row`: :attr:`row_gains`, else :attr:`paper_gains`."""
        return self.paper_gains if self.row_gains is None else self.row_gains


_REGISTRY: dict[str, ControllerSpec] = {}


def register_controller(spec: ControllerSpec) -> ControllerSpec:
    """Add ``spec`` to the registry (after those already there: the order of rows and choices).

    Raises:
        ValueError: Its name, or one of its row labels, is already registered.
    """
    if not isinstance(spec, ControllerSpec):
        raise ValueError(f"spec must be a ControllerSpec, got {type(spec).__name__}")
    if spec.name in _REGISTRY:
        raise ValueError(f"controller {spec.name!r} is already registered")
    taken = {row for s in _REGISTRY.values() for row in (s.paper_row, s.tuned_row) if row}
    clash = sorted({spec.paper_row, spec.tuned_row} & taken - {None})
    if clash:
        raise ValueError(f"controller {spec.name!r}: row label(s) {clash} are already registered")
    _REGISTRY[spec.name] = spec
    return spec


def unregister_controller(name: str) -> ControllerSpec:
    """Remove and return the spec registered as ``name``.

    Raises:
        ValueError: No controller of that name is registered.
    """
    try:
        return _REGISTRY.pop(name)
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; registered: {list(_REGISTRY)}") from None


def controller_spec(name: Any) -> ControllerSpec:
    """The spec registered as ``name``.

    Raises:
        ValueError: One line naming the registered controllers.
    """
    if not isinstance(name, str) or name not in _REGISTRY:
        shown = repr(name) if isinstance(name, str) else f"a {type(name).__name__}"
        raise ValueError(f"unknown controller {shown[:120]}; valid: {list(_REGISTRY)}")
    return _REGISTRY[name]


def controller_specs() -> tuple[ControllerSpec, ...]:
    """Every registered spec, in registration order."""
    return tuple(_REGISTRY.values())


def controller_names(where: Callable[[ControllerSpec], bool] | None = None) -> tuple[str, ...]:
    """The names of the registered controllers (those for which ``where(spec)`` holds), in order."""
    return tuple(s.name for s in _REGISTRY.values() if where is None or where(s))


class _PaperGainsView(Mapping[str, Mapping[str, float]]):
    """``{name: paper gains}`` of the registered controllers, live (a later registration shows)."""

    def __getitem__(self, name: str) -> Mapping[str, float]:
        try:
            return _REGISTRY[name].paper_gains
        except KeyError:
            raise KeyError(name) from None

    def __iter__(self) -> Iterator[str]:
        return iter(list(_REGISTRY))

    def __len__(self) -> int:
        return len(_REGISTRY)

    def __repr__(self) -> str:
        return repr({k: dict(v) for k, v in self.items()})


PAPER_GAINS_VIEW: Mapping[str, Mapping[str, float]] = _PaperGainsView()

# The built-in controllers. Where the paper gives no gain, the documented choices (docs/controllers.md):
# Kp = λ², Kd = 2λ (the iPD's error dynamics are the iPDSMC's surface with a linear reaching law),
# γ = 2, and for the classical SMC the iPDSMC's λ and k = k1 = k2 with the discontinuous sign(s).
_IPDSMC = {"lam": 3.0, "k1": 0.8, "k2": 0.8, "gamma": 2.0, "beta": 0.6, "omega0": 100.0, "alpha": 1.2}
register_controller(ControllerSpec(
    "ipd", "baselines.controllers:IPD", {"kp": 9.0, "kd": 6.0, "omega0": 100.0, "alpha": 1.2},
    options=("observer",), model_free=True, label="iPD", color="tab:blue", paper_row="iPD (paper)",
    tuned_row="iPD (tuned)", search_space="tuning.spaces:IPD_SPACE"))
register_controller(ControllerSpec(
    "smc", "baselines.model_based:ClassicalSMC", {"lam": 3.0, "k": 0.8, "boundary_layer": 0.0},
    options=("model",), label="SMC", color="tab:green", paper_row="SMC (paper)", tuned_row="SMC (tuned)",
    search_space="tuning.spaces:SMC_SPACE"))
register_controller(ControllerSpec(
    "ipdsmc", "baselines.controllers:IPDSMC", _IPDSMC, options=("observer",), model_free=True, label="iPDSMC",
    color="tab:red", paper_row="iPDSMC (paper)", tuned_row="iPDSMC (tuned)", search_space="tuning.spaces:IPDSMC_SPACE"))
# the computed-torque reference row: critically damped error dynamics at 10 rad/s on the true plant
# (its error is then bounded by the unmodelled disturbance and the sensor noise, not by the model)
register_controller(ControllerSpec(
    "computed_torque", "baselines.model_based:ComputedTorque", {"kp": 9.0, "kd": 6.0}, options=("model",),
    true_model=True, label="computed torque", color="tab:gray", paper_row="computed torque (true model)",
    row_gains={"kp": 100.0, "kd": 20.0}))
# iPDSMC with the held reaching boost (baselines.boost): no boost, i.e. the paper's iPDSMC bit for bit;
# the gate width is the residual's documented 0.05 m/s (docs/rl.md)
register_controller(ControllerSpec(
    "ipdsmc_boost", "baselines.boost:BoostedIPDSMC",
    {**_IPDSMC, "boost_x": 0.0, "boost_y": 0.0, "boost_yaw": 0.0, "boost_gate": 0.05},
    options=("observer", "boost_hz"), model_free=True, label="iPDSMC + boost", color="tab:orange",
    tuned_row="iPDSMC (tuned) + tuned constant", search_space="tuning.spaces:IPDSMC_BOOST_SPACE"))
