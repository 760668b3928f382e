"""How a trained agent meets the plant: :class:`AgentConfig` (saved with every model) and the base's gains.

The modes, base controllers and gate modes are described in :mod:`train.residual`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from baselines.controllers import check_hold
from mecanum_env.validation import check_mapping, check_number

__all__ = ["BASES", "GATE_MODES", "HELD_GATE_MODES", "MODES", "AgentConfig", "base_gains", "is_gains_file"]

MODES = ("residual", "direct")
#: The base controllers a residual sits on (:attr:`AgentConfig.base`, names of :func:`baselines.make_policy`).
BASES = ("ipdsmc", "ipdsmc_boost")
#: How the gate acts (:attr:`AgentConfig.gate_mode`).
GATE_MODES = ("fade", "signed", "reaching", "boost")
#: The gate modes in which the agent core holds the sliding variable of the agent's decision with its
#: action (``"boost"`` holds it too, in the base controller, on the same calls).
HELD_GATE_MODES = ("signed", "reaching")

def is_gains_file(source: str) -> bool:
    """Whether ``source`` (a ``--base-gains`` value other than a keyword) names an existing file: False,
    not an ``OSError``, for a path no file system can hold (``Path.is_file`` raises on a name too long)."""
    from baselines.io import path_too_long

    return bool(source) and path_too_long(source) is None and Path(source).is_file()


def base_gains(source: str | None = "auto", base: str = "ipdsmc") -> tuple[dict[str, float], str]:
    """The gains of the base controller ``base`` (:data:`BASES`), and where they came from.

    Args:
        source: ``"paper"`` (:data:`baselines.PAPER_GAINS`), ``"tuned"`` (the shipped
            :data:`baselines.gains.SHIPPED_TUNED_GAINS`, error if it has no gains of ``base``), ``"auto"``
            (tuned if the shipped file has gains of ``base``, else paper) or a path to a tuned-gains JSON file.
        base: ``"ipdsmc"`` or ``"ipdsmc_boost"``.

    Raises:
        ValueError: One line if the file named is missing or invalid, or holds no gains of ``base``.
    """
    from baselines.gains import PAPER_GAINS, SHIPPED_TUNED_GAINS
    from baselines.policies import load_checked_gains

    if base not in BASES:
        raise ValueError(f"base must be one of {BASES}, got {base!r}")
    paper = dict(PAPER_GAINS[base])
    if source in (None, "paper"):
        return paper, "paper"
    path = SHIPPED_TUNED_GAINS if source in ("auto", "tuned") else Path(source)
    if source == "auto" and not path.is_file():
        return paper, "paper"
    gains = load_checked_gains(path).get(base)
    if gains is None:
        if source == "auto":
            return paper, "paper"
        raise ValueError(f"no {base} gains in {path} (expected controllers.{base}.gains)")
    label = "tuned" if path == SHIPPED_TUNED_GAINS else f"tuned ({path})"
    return {**paper, **gains}, label


@dataclass(frozen=True)
class AgentConfig:
    """How the agent meets the plant (saved with every model; see the module docstring).

    Attributes:
        mode: ``"residual"`` (on top of iPDSMC) or ``"direct"`` (wheel torques, no base).
        base: The base controller of residual mode: ``"ipdsmc"``, or ``"ipdsmc_boost"`` (iPDSMC with
            the held reaching boost of :mod:`baselines.boost`, whose gains ``base_gains`` then holds).
        dt: The plant's control period [s] (the base controller's sample time).
        agent_hz: Decision rate [Hz]; ``1/(agent_hz·dt)`` must be an integer (:attr:`period`).
        budget_xy: Residual budget of the lateral and forward body-frame axes [N·m per wheel].
        budget_yaw: Residual budget of the yaw axis (lever·u_φ) [N·m per wheel].
        torque_scale: Direct mode: wheel torque of a = ±1 [N·m].
        max_torque: The command is clipped to ±this (the env's action bound) [N·m].
        base_gains: iPDSMC's gains (residual mode; direct mode uses its observer only).
        reward_scale: Multiplies the mean env reward of an agent step.
        reward_floor: Lower bound of the scaled reward.
        termination_penalty: Added when the episode ends by divergence.
        residual_penalty: Weight of mean(a²) in the reward.
        log_weight: Weight of the logarithmic tracking term −mean_k[log(1 + |e_xy|/1 mm) +
            log(1 + |e_φ|/1 mrad)] over the held control steps (true error): it resolves sub-millimetre
            differences that the quadratic env reward (≈ 0.01 per step at 1 mm) loses in the critic's noise.
        gate: Residual mode: if > 0, each body axis' residual is scaled by the gate g_i of the base's
            sliding variable s = ė + λe rotated into the body frame [m/s, m/s, rad/s] (0: no gate).
        gate_mode: ``"fade"``: g_i = min(1, |s_i|/gate) with s recomputed at every control step (the
            residual fades out on the sliding surface, so it cannot hold a steady-state offset).
            ``"signed"``: g_i = clip(s_i/gate, −1, 1) with s taken at the agent's decision and held
            with its action, so the action is a gain on the sliding variable, an extra saturated-linear
            reaching term the agent schedules: zero tracking error at a decision gives zero residual
            over its hold, whatever the action; s is held rather than recomputed at 1 kHz because
            feeding the sensor noise of ė through that gain at every control step chatters.
            ``"reaching"``: the signed gate with the action clipped to [0, 1] (a < 0 acts as 0), so the
            residual is a *nonnegative* gain on the held s: each axis' residual has the sign of s_i (or
            is 0), an extra saturated-linear reaching term that can only push toward the sliding
            surface, never against the base's own reaching law.
            ``"boost"`` (base ``"ipdsmc_boost"``): the residual scales the base's own boost on the
            sliding variable the base holds (the same samples): the total reaching term is
            factor_i·boost_i·clip(s_i/boost_gate, −1, 1), factor_i = max(boost_floor, 1 + boost_range·a_i)
            with a ∈ [−1, 1] (:meth:`boost_extra` is factor − 1): never negative, and exactly the fixed
            row at a = 0. The budgets and ``gate`` are unused (the base's boost gains set the scale).
        boost_range: Gate mode ``"boost"``: the total factor is max(boost_floor, 1 + boost_range·a), so
            the action spans the factors boost_floor … 1 + boost_range (1: 0 … 2; 3: 0 … 4 at the default
            floor, the fixed row at a = 0 either way).
        boost_floor: Gate mode ``"boost"``: the lowest total factor on the fixed boost, in [0, 1]. 0 lets
            the action remove the fixed boost; 1 makes the tuned constant a floor that the residual can
            only add to (a ≤ 0 is then the fixed row), so a state the training plant never showed cannot
            take away the reaching effort the constant was tuned to (docs/rl.md, design P).
    """

    mode: str = "residual"
    base: str = "ipdsmc"
    dt: float = 1e-3
    agent_hz: float = 50.0
    budget_xy: float = 0.5
    budget_yaw: float = 0.5
    torque_scale: float = 5.0
    max_torque: float = 20.0
    base_gains: Mapping[str, float] = field(default_factory=lambda: base_gains("paper")[0])
    reward_scale: float = 100.0
    reward_floor: float = -100.0
    termination_penalty: float = -5000.0
    residual_penalty: float = 0.0
    log_weight: float = 0.0
    gate: float = 0.0
    gate_mode: str = "fade"
    boost_range: float = 1.0
    boost_floor: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        # mecanum_env.validation's numbers (a sidecar's "gate": "x" was 'must be real number, not str',
        # naming no field); what passes is stored as a float
        ranges = {**dict.fromkeys(("dt", "agent_hz", "budget_xy", "budget_yaw", "torque_scale", "max_torque",
                                   "reward_scale"), (0.0, math.inf, True)),
                  "gate": (0.0, math.inf, False), "boost_range": (0.0, 100.0, True),
                  "boost_floor": (0.0, 1.0, False), "log_weight": (0.0, math.inf, False),
                  **dict.fromkeys(("reward_floor", "termination_penalty", "residual_penalty"), (-math.inf, math.inf, False))}
        for name, (low, high, low_open) in ranges.items():
            object.__setattr__(self, name, check_number(name, getattr(self, name), low, high, low_open=low_open))
        if self.gate_mode not in GATE_MODES:
            raise ValueError(f"gate_mode must be one of {GATE_MODES}, got {self.gate_mode!r}")
        if self.base not in BASES:
            raise ValueError(f"base must be one of {BASES}, got {self.base!r}")
        if (self.gate_mode == "boost") != (self.base == "ipdsmc_boost" and self.mode == "residual"):
            raise ValueError(f"gate_mode 'boost' goes with residual mode on base 'ipdsmc_boost' and only with it; "
                             f"got mode={self.mode!r}, base={self.base!r}, gate_mode={self.gate_mode!r}")
        if self.gate_mode in HELD_GATE_MODES and not (self.mode == "residual" and self.gate > 0):
            raise ValueError(f"gate_mode {self.gate_mode!r} needs residual mode and a gate > 0, got "
                             f"mode={self.mode!r}, gate={self.gate!r}")
        check_hold("agent_hz", self.agent_hz, self.dt, per="decision")
        gains = check_mapping("base_gains", self.base_gains, "a mapping of gain names to numbers")
        object.__setattr__(self, "base_gains", {k: check_number(f"base_gains.{k}", v) for k, v in gains.items()})

    @property
    def base_controller(self) -> str:
        """The :func:`baselines.make_policy` name of the base (direct mode runs iPDSMC's observer only)."""
        return self.base if self.mode == "residual" else "ipdsmc"

    @property
    def period(self) -> int:
        """Control steps per agent decision."""
        return round(1.0 / (self.agent_hz * self.dt))

    @property
    def action_dim(self) -> int:
        return 3 if self.mode == "residual" else 4

    @property
    def obs_dim(self) -> int:
        from .features import observation_names

        return len(observation_names(self.mode))

    def boost_extra(self, action: Any) -> Any:
        """Gate mode ``"boost"``: the total factor on the fixed boost minus one, max(r·a, f − 1), of
        actions (..., 3) in [-1, 1] (r = :attr:`boost_range`, f = :attr:`boost_floor`); 0 at a = 0."""
        import numpy as np

        return np.maximum(self.boost_range * np.asarray(action, dtype=np.float64), self.boost_floor - 1.0)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: (dict(getattr(self, f.name)) if f.name == "base_gains" else getattr(self, f.name))
                for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> AgentConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown AgentConfig field(s) {sorted(unknown)}")
        return cls(**dict(d))

    def replace(self, **changes: Any) -> AgentConfig:
        return dataclasses.replace(self, **changes)
