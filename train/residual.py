"""The agent's interface to MecanumTrack-v0: a residual on top of iPDSMC, or plain wheel torques.

Two modes share one implementation (:class:`AgentCore`), so that training (the single-env
:class:`AgentEnv` and the batched :class:`train.vec_env.AgentVecEnv`) and the benchmark adapter
(:class:`train.policy.AgentPolicy`) compute the same base torque, the same command and the same
agent observation (:func:`agent_observation`), bit for bit.

``mode="residual"`` (:func:`ResidualEnv`)
    iPDSMC (:func:`baselines.make_policy`) runs inside at the control rate (1 kHz). The agent acts
    every ``period`` control steps (``agent_hz``, 50 Hz by default) and its action
    a ∈ [-1, 1]³ is held in between. The action is a correction of the *three-axis control* u in
    the **body frame**, in per-wheel torque units: δb = (budget_xy·a₀, budget_xy·a₁, budget_yaw·a₂)
    [N·m] (lateral, forward, yaw·lever), allocated to the wheels by the same kinematic map as
    iPDSMC's (τ = ζ(φ) u; in the body frame ζ(φ) R(φ) = J is constant, :data:`WHEEL_MAP`). The wheel
    command is ``clip(τ_base + J δb, ±max_torque)``, rounded to float32 as every policy's action is;
    the plant then clips the sum to its actuator limit. With a = 0 the command *is* iPDSMC's.
    iPDSMC's observer reads the applied torque from the next observation's ``tau_prev`` (base +
    residual, after saturation), so F̂ never absorbs the residual.

``mode="direct"`` (:func:`PlainRLEnv`)
    No base controller acts: the command is ``clip(torque_scale·a, ±max_torque)`` with a ∈ [-1, 1]⁴
    (wheel torques), held the same way. iPDSMC's observer still runs, fed the applied torque, only
    to provide the same F̂ feature; the base-torque block is dropped from the observation.

The agent observation (float32, each feature divided by a fixed scale and clipped to ±10; no
running normalisation, so nothing needs saving besides the model):

=========  ==========================================================  ==================
index      feature                                                     scale
=========  ==========================================================  ==================
0-1        position error R(φ)ᵀ (q_ref − q)_xy, body frame             0.02 m
2          heading error e_φ (wrapped)                                 0.02 rad
3-4        velocity error R(φ)ᵀ (q̇_ref − q̇)_xy, body frame             0.05 m/s
5          yaw-rate error                                              0.05 rad/s
6-7        sin φ, cos φ (measured heading)                             1
8-10       observer's F̂: R(φ)ᵀ F̂_xy, F̂_φ                               2 m/s², 2 rad/s²
11-14      iPDSMC's wheel torques τ_base (residual mode only)          5 N·m
next 6     reference preview, h = 0.1 s and 0.3 s: the reference's     0.2 m/s, 0.2 rad/s
           displacement over h, R(φ)ᵀ(q̇_ref h + ½ q̈_ref h²)_xy and
           φ̇_ref h + ½ φ̈_ref h², divided by h (a mean rate)
last k     the agent's previous action (k = 3 residual, 4 direct)      1
=========  ==========================================================  ==================

(q, q̇ are the measured pose and velocity, φ the measured heading; 24 features in residual mode,
21 in direct mode.) The preview is a second-order extrapolation: MecanumTrack-v0's observation
carries the reference and its two derivatives at the current time only, and the benchmark adapter
sees nothing else.

Reward per agent step: ``max(reward_scale · r̄, reward_floor) − residual_penalty·mean(a²)``,
r̄ the mean of the env's reward over the held control steps, plus ``termination_penalty`` when the
episode ends by divergence (by default the floor forever, so diverging never pays).
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from baselines.boost import BODY_WHEEL_MAP, body_frame
from baselines.controllers import check_hold
from mecanum_env.dynamics import wrap_angle
from mecanum_env.observation import OBS_DIM, unpack

__all__ = [
    "BASES",
    "ERROR_FEATURES",
    "GATE_MODES",
    "HELD_GATE_MODES",
    "LOG_SCALES",
    "MODES",
    "OBS_CLIP",
    "OBS_SCALES",
    "WHEEL_MAP",
    "AgentConfig",
    "AgentCore",
    "AgentEnv",
    "PlainRLEnv",
    "ResidualEnv",
    "agent_observation",
    "base_gains",
    "finite_rows",
    "log_tracking",
    "observation_names",
]

MODES = ("residual", "direct")
#: The base controllers a residual sits on (:attr:`AgentConfig.base`, names of :func:`baselines.make_policy`).
BASES = ("ipdsmc", "ipdsmc_boost")
#: How the gate acts (:attr:`AgentConfig.gate_mode`).
GATE_MODES = ("fade", "signed", "reaching", "boost")
#: The gate modes in which the agent core holds the sliding variable of the agent's decision with its
#: action (``"boost"`` holds it too, in the base controller, on the same calls).
HELD_GATE_MODES = ("signed", "reaching")

#: Wheel torques of a body-frame three-axis correction (lateral, forward, lever·yaw) [N·m each]
#: (:data:`baselines.boost.BODY_WHEEL_MAP`; wheel order of eq. 1: 1 rear-right, 2 rear-left,
#: 3 front-left, 4 front-right).
WHEEL_MAP = BODY_WHEEL_MAP
#: The error features of the agent observation (position, heading and velocity errors): with the
#: vanishing residual (:mod:`train.algos`) the residual is the actor's output minus its output with
#: these zeroed, so it is exactly zero at zero tracking error.
ERROR_FEATURES: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
#: Error scales of the logarithmic tracking term of the reward (:attr:`AgentConfig.log_weight`):
#: position [m], heading [rad].
LOG_SCALES: tuple[float, float] = (1e-3, 1e-3)

#: Divisors of the agent observation's features (see the module docstring).
OBS_SCALES: dict[str, float] = {"e_pos": 0.02, "e_phi": 0.02, "ed_pos": 0.05, "ed_phi": 0.05, "F_hat": 2.0,
                                "tau_base": 5.0, "preview_v": 0.2, "preview_w": 0.2}
#: Preview horizons [s].
PREVIEW_HORIZONS: tuple[float, ...] = (0.1, 0.3)
#: Every normalised feature is clipped to ±this.
OBS_CLIP = 10.0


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
            ``"boost"`` (base ``"ipdsmc_boost"``): the residual scales the base's own boost, per axis
            boost_i·a_i·clip(s_i/boost_gate, −1, 1) on the sliding variable the base holds (the same
            samples), so the total reaching term is (1 + a_i)·boost_i·gate_i with a ∈ [−1, 1]: between
            zero and twice the fixed row's, never negative, and exactly the fixed row at a = 0. The
            budgets and ``gate`` are unused (the base's boost gains set the scale).
        boost_range: Gate mode ``"boost"``: the total factor is max(0, 1 + boost_range·a), so the action
            spans the factors 0 … 1 + boost_range (1: 0 … 2; 3: 0 … 4, the fixed row at a = 0 either way).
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

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        for name in ("dt", "agent_hz", "budget_xy", "budget_yaw", "torque_scale", "max_torque", "reward_scale"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (math.isfinite(self.gate) and self.gate >= 0):
            raise ValueError(f"gate must be a finite number >= 0, got {self.gate!r}")
        if self.gate_mode not in GATE_MODES:
            raise ValueError(f"gate_mode must be one of {GATE_MODES}, got {self.gate_mode!r}")
        if not (isinstance(self.boost_range, (int, float)) and math.isfinite(self.boost_range)
                and 0 < self.boost_range <= 100):
            raise ValueError(f"boost_range must be a number in (0, 100], got {self.boost_range!r}")
        if self.base not in BASES:
            raise ValueError(f"base must be one of {BASES}, got {self.base!r}")
        if (self.gate_mode == "boost") != (self.base == "ipdsmc_boost" and self.mode == "residual"):
            raise ValueError(f"gate_mode 'boost' goes with residual mode on base 'ipdsmc_boost' and only with it; "
                             f"got mode={self.mode!r}, base={self.base!r}, gate_mode={self.gate_mode!r}")
        if self.gate_mode in HELD_GATE_MODES and not (self.mode == "residual" and self.gate > 0):
            raise ValueError(f"gate_mode {self.gate_mode!r} needs residual mode and a gate > 0, got "
                             f"mode={self.mode!r}, gate={self.gate!r}")
        for name in ("reward_floor", "termination_penalty", "residual_penalty"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
        if not (math.isfinite(self.log_weight) and self.log_weight >= 0):
            raise ValueError(f"log_weight must be a finite number >= 0, got {self.log_weight!r}")
        check_hold("agent_hz", self.agent_hz, self.dt, per="decision")
        object.__setattr__(self, "base_gains", {k: float(v) for k, v in dict(self.base_gains).items()})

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
        return len(observation_names(self.mode))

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


def observation_names(mode: str = "residual") -> list[str]:
    """Names of the agent observation's features, in order."""
    names = ["e_x_body", "e_y_body", "e_phi", "ed_x_body", "ed_y_body", "ed_phi", "sin_phi", "cos_phi",
             "F_hat_x_body", "F_hat_y_body", "F_hat_phi"]
    if mode == "residual":
        names += [f"tau_base_{i}" for i in range(1, 5)]
    for h in PREVIEW_HORIZONS:
        names += [f"preview_vx_body_{h:g}s", f"preview_vy_body_{h:g}s", f"preview_w_{h:g}s"]
    names += [f"last_action_{i}" for i in range(3 if mode == "residual" else 4)]
    return names


def _body(c: np.ndarray, s: np.ndarray, vx: np.ndarray, vy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R(φ)ᵀ (vx, vy)."""
    return c * vx + s * vy, -s * vx + c * vy


def agent_observation(obs: np.ndarray, f_hat: np.ndarray, tau_base: np.ndarray | None,
                      last_action: np.ndarray) -> np.ndarray:
    """The agent observation (N, D) float32 (module docstring), from the env's observations (N, 19).

    Args:
        obs: MecanumTrack-v0 observations, (N, 19).
        f_hat: The observer's F̂ after this sample, (N, 3) (inertial axes).
        tau_base: iPDSMC's wheel torques for this sample (N, 4), or None (direct mode: no block).
        last_action: The agent's previous action, (N, k).
    """
    o = unpack(np.asarray(obs).reshape(-1, OBS_DIM))
    phi = o.q[:, 2]
    c, s = np.cos(phi), np.sin(phi)
    e = o.q_ref - o.q
    e_phi = wrap_angle(e[:, 2])
    ed = o.qd_ref - o.qd
    ex, ey = _body(c, s, e[:, 0], e[:, 1])
    edx, edy = _body(c, s, ed[:, 0], ed[:, 1])
    f = np.asarray(f_hat, dtype=np.float64)
    fx, fy = _body(c, s, f[:, 0], f[:, 1])
    sc = OBS_SCALES
    cols = [ex / sc["e_pos"], ey / sc["e_pos"], e_phi / sc["e_phi"], edx / sc["ed_pos"], edy / sc["ed_pos"],
            ed[:, 2] / sc["ed_phi"], s, c, fx / sc["F_hat"], fy / sc["F_hat"], f[:, 2] / sc["F_hat"]]
    if tau_base is not None:
        tb = np.asarray(tau_base, dtype=np.float64) / sc["tau_base"]
        cols += [tb[:, i] for i in range(4)]
    for h in PREVIEW_HORIZONS:
        d = o.qd_ref * h + 0.5 * o.qdd_ref * h * h
        dx, dy = _body(c, s, d[:, 0], d[:, 1])
        cols += [dx / (h * sc["preview_v"]), dy / (h * sc["preview_v"]), d[:, 2] / (h * sc["preview_w"])]
    la = np.asarray(last_action, dtype=np.float64)
    cols += [la[:, i] for i in range(la.shape[1])]
    out = np.stack(cols, axis=-1)
    np.clip(out, -OBS_CLIP, OBS_CLIP, out=out)
    return out.astype(np.float32)


class AgentCore:
    """The batched part shared by the wrappers and the benchmark adapter.

    Holds iPDSMC (``.policy``, ``.controller``) and the agent's previous action; a batch of N robots.
    ``base_overrides`` replace some of the base's gains (scalars, or per-robot rows (N, 3) as the
    benchmark passes a scenario's ω0 = 50 rad/s); the agent's observation and action are unchanged.
    Sequence per control step: ``tau_base = core.base(obs)`` (one controller call per observation,
    exactly as :class:`baselines.ControllerPolicy` makes it), then ``core.command(tau_base, a)``.
    """

    def __init__(self, config: AgentConfig, *, base_overrides: Mapping[str, Any] | None = None) -> None:
        from baselines import make_policy

        self.config = config
        gains = {**config.base_gains, **dict(base_overrides or {})}
        unknown = set(gains) - set(config.base_gains)
        if unknown:
            raise ValueError(f"base_overrides must be gains of the base controller {sorted(config.base_gains)}, "
                             f"got {sorted(unknown)}")
        self.policy = make_policy(config.base_controller, dt=config.dt, max_torque=config.max_torque, **gains)
        self.controller = self.policy.controller
        self.last_action = np.zeros((0, config.action_dim))
        self.s = np.zeros((0, 3))
        self.s_held = np.zeros((0, 3))
        self.last_residual_torque = np.zeros((0, 4))
        self._res_scale = np.array([config.budget_xy, config.budget_xy, config.budget_yaw])

    @property
    def residual_mode(self) -> bool:
        return self.config.mode == "residual"

    def reset(self, n: int) -> None:
        """Start N fresh episodes."""
        self.controller.reset(batch_size=n)
        self.last_action = np.zeros((n, self.config.action_dim))
        self.s_held = np.zeros((n, 3))

    def reset_rows(self, mask: np.ndarray) -> None:
        """Start fresh episodes in the rows flagged (the others keep their memory)."""
        self.controller.reset(rows=mask)
        self.last_action[mask] = 0.0
        self.s_held[mask] = 0.0

    def base(self, obs: np.ndarray) -> np.ndarray:
        """iPDSMC's wheel torques (N, 4) float64 for observations (N, 19); advances its observer.

        Also keeps the base's sliding variable in the body frame (:attr:`s`, for the gate)."""
        tau = self.controller(obs)
        if self.config.gate_mode == "boost":
            self.s = self.controller.components["s_held"]
        elif self.config.gate > 0:
            self.s = body_frame(obs, self.controller.components["s"])
        return tau

    def decide(self, rows: np.ndarray | None = None) -> None:
        """Mark an agent decision on the last :meth:`base` call's sample (all rows, or the rows flagged).

        Call it when the rows take a new action: the signed gate holds the sliding variable of this
        sample with the action (a no-op for the other gate modes; the boost gate reads the base's own
        held sample, taken on the same calls)."""
        if self.config.gate_mode in HELD_GATE_MODES:
            if rows is None:
                self.s_held = self.s.copy()
            else:
                self.s_held[rows] = self.s[rows]

    def gate(self) -> np.ndarray:
        """The residual's per-axis scale (N, 3) for the last :meth:`base` call (ones without a gate).

        In [0, 1] for the fading gate; in [-1, 1] for the signed gate (of the sliding variable held
        at the last :meth:`decide`; for the boost gate, the base's boost_i·clip(s_i/boost_gate, −1, 1)
        in N·m per unit action)."""
        cfg = self.config
        if cfg.gate_mode == "boost":
            return self.controller.components["gate"] * self.controller.magnitude
        if cfg.gate > 0 and cfg.gate_mode in HELD_GATE_MODES:
            return np.clip(self.s_held / cfg.gate, -1.0, 1.0)
        if cfg.gate > 0:
            return np.minimum(1.0, np.abs(self.s) / cfg.gate)
        return np.ones((self.last_action.shape[0], 3))

    def probe_base(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(τ_base, F̂) that :meth:`base` would return, without advancing the controller."""
        ctrl = copy.deepcopy(self.controller)
        tau = ctrl(obs)
        return tau, ctrl.components["F_hat"]

    def residual_torque(self, action: np.ndarray) -> np.ndarray:
        """Wheel torques (N, 4) [N·m] of residual actions (N, 3) in [-1, 1] (gated, if configured)."""
        a = np.asarray(action, dtype=np.float64)
        if self.config.gate_mode == "boost":
            extra = np.maximum(self.config.boost_range * a, -1.0)  # the total factor 1 + extra stays >= 0
            return (extra * self.gate()) @ WHEEL_MAP.T
        if self.config.gate_mode == "reaching":
            a = np.maximum(a, 0.0)
        b = a * self._res_scale
        if self.config.gate > 0:
            b = b * self.gate()
        return b @ WHEEL_MAP.T

    def command(self, tau_base: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The wheel command (N, 4) float32 for the env: base + residual (or scaled torques), clipped."""
        m = self.config.max_torque
        if self.residual_mode:
            self.last_residual_torque = self.residual_torque(action)
            tau = tau_base + self.last_residual_torque
        else:
            tau = np.asarray(action, dtype=np.float64) * self.config.torque_scale
            self.last_residual_torque = tau.copy()
        np.clip(tau, -m, m, out=tau)
        return tau.astype(np.float32)

    def observe(self, obs: np.ndarray, tau_base: np.ndarray, f_hat: np.ndarray | None = None) -> np.ndarray:
        """The agent observation (N, D) for this sample (after :meth:`base` on ``obs``)."""
        if f_hat is None:
            f_hat = self.controller.components["F_hat"]
        return agent_observation(obs, f_hat, tau_base if self.residual_mode else None, self.last_action)

    def reward(self, mean_env_reward: np.ndarray, action: np.ndarray, terminated: np.ndarray,
               mean_log_error: np.ndarray | float = 0.0) -> np.ndarray:
        """The agent's reward (N,) of one agent step (module docstring).

        Args:
            mean_env_reward: The env's reward averaged over the held control steps, (N,).
            action: The agent's actions, (N, k).
            terminated: Divergence flags, (N,).
            mean_log_error: :func:`log_tracking` averaged over the held control steps, (N,).
        """
        cfg = self.config
        r = np.maximum(cfg.reward_scale * np.asarray(mean_env_reward, dtype=np.float64), cfg.reward_floor)
        if cfg.log_weight:
            r = r - cfg.log_weight * np.asarray(mean_log_error, dtype=np.float64)
        if cfg.residual_penalty:
            r = r - cfg.residual_penalty * np.mean(np.square(action), axis=-1)
        return r + np.where(terminated, cfg.termination_penalty, 0.0)


def log_tracking(error: np.ndarray) -> np.ndarray:
    """log(1 + |e_xy|/1 mm) + log(1 + |e_φ|/1 mrad) (N,) of true errors (N, 3) [m, m, rad] (:data:`LOG_SCALES`).

    Non-finite errors (a diverged row) count as 0: the termination penalty prices those."""
    e = np.asarray(error, dtype=np.float64).reshape(-1, 3)
    with np.errstate(invalid="ignore"):
        v = np.log1p(np.hypot(e[:, 0], e[:, 1]) / LOG_SCALES[0]) + np.log1p(np.abs(e[:, 2]) / LOG_SCALES[1])
    return np.where(np.isfinite(v), v, 0.0)


def finite_rows(obs: np.ndarray) -> np.ndarray:
    """obs with non-finite rows zeroed (the controller refuses non-finite input; such a row has ended)."""
    if np.all(np.isfinite(obs)):
        return obs
    out = np.array(obs, copy=True)
    out[~np.all(np.isfinite(out), axis=-1)] = 0.0
    return out


_finite_rows = finite_rows  # the former name, which train.vec_env still imports


class AgentEnv(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """A MecanumTrack-v0 env seen by the agent (module docstring): agent actions at ``agent_hz``.

    Args:
        env: A ``MecanumTrack-v0`` env (``gym.make(...)``) with ``dt == config.dt``.
        config: The :class:`AgentConfig`; its ``max_torque`` must equal the env's action bound.

    ``info`` (of the last control step of the agent step) adds: ``tau_base`` (iPDSMC's torques;
    zeros in direct mode), ``residual`` (the agent's action a, clipped to [-1, 1]), ``gate`` (the
    per-axis scale of the gate, ones without one), ``tau_residual`` (the residual's wheel torques
    J δb [N·m]; direct mode: the commanded torques), ``tau_command`` (the command
    sent, after the clip at ``max_torque``), ``tau_applied`` (the env's: after the actuator limit),
    ``r_env`` (mean env reward over the agent step) and ``substeps`` (control steps run).
    """

    def __init__(self, env: gym.Env, config: AgentConfig | None = None) -> None:
        config = config or AgentConfig()
        gym.utils.RecordConstructorArgs.__init__(self, config=config)
        gym.Wrapper.__init__(self, env)
        base = env.unwrapped
        if abs(float(base.dt) - config.dt) > 1e-12:
            raise ValueError(f"the env's dt ({base.dt}) must equal the config's dt ({config.dt})")
        if abs(float(base.max_torque) - config.max_torque) > 1e-9:
            raise ValueError(f"the env's max_torque ({base.max_torque}) must equal the config's ({config.max_torque})")
        self.config = config
        self.core = AgentCore(config)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(config.action_dim,), dtype=np.float32)
        self.observation_space = spaces.Box(-OBS_CLIP, OBS_CLIP, shape=(config.obs_dim,), dtype=np.float32)
        self._obs = np.zeros((1, OBS_DIM), dtype=np.float32)
        self._tau_base = np.zeros((1, 4))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self.core.reset(1)
        self._obs = obs[None]
        self._tau_base = self.core.base(self._obs)
        info = dict(info, tau_base=self._tau_base[0].copy())
        return self.core.observe(self._obs, self._tau_base)[0], info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        cfg, core = self.config, self.core
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (cfg.action_dim,):
            raise ValueError(f"action must have shape ({cfg.action_dim},), got {np.shape(action)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite, got {a.tolist()}")
        a = np.clip(a, -1.0, 1.0)[None]
        core.decide()
        total, logsum, n = 0.0, 0.0, 0
        terminated = truncated = False
        info: dict[str, Any] = {}
        for _ in range(cfg.period):
            tau_base = self._tau_base
            gate = core.gate()[0] if core.residual_mode else np.ones(3)
            cmd = core.command(tau_base, a)
            res_torque = core.last_residual_torque[0].copy()
            obs, r, terminated, truncated, info = self.env.step(cmd[0])
            total += float(r)
            if cfg.log_weight:
                logsum += float(log_tracking(info["error"])[0])
            n += 1
            self._obs = obs[None]
            self._tau_base = core.base(finite_rows(self._obs))
            if terminated or truncated:
                break
        core.last_action = a.copy()
        rew = float(core.reward(np.array([total / n]), a, np.array([terminated]), np.array([logsum / n]))[0])
        info = dict(info)
        info.update(tau_base=tau_base[0].copy() if core.residual_mode else np.zeros(4),
                    residual=a[0].copy(), tau_residual=res_torque, gate=gate,
                    tau_command=cmd[0].astype(np.float64), r_env=total / n, substeps=n)
        return core.observe(self._obs, self._tau_base)[0], rew, bool(terminated), bool(truncated), info


def ResidualEnv(env: gym.Env | None = None, config: AgentConfig | None = None, **env_kwargs: Any) -> AgentEnv:
    """iPDSMC + a residual agent (:class:`AgentEnv` in residual mode).

    ``env`` defaults to ``gym.make("MecanumTrack-v0", dt=config.dt, max_torque=config.max_torque,
    **env_kwargs)``.
    """
    config = config or AgentConfig()
    if config.mode != "residual":
        config = config.replace(mode="residual")
    return AgentEnv(env if env is not None else _make_env(config, env_kwargs), config)


def PlainRLEnv(env: gym.Env | None = None, config: AgentConfig | None = None, **env_kwargs: Any) -> AgentEnv:
    """Plain RL on wheel torques, same rate and observation (:class:`AgentEnv` in direct mode)."""
    config = config or AgentConfig(mode="direct")
    if config.mode != "direct":
        config = config.replace(mode="direct")
    return AgentEnv(env if env is not None else _make_env(config, env_kwargs), config)


def _make_env(config: AgentConfig, env_kwargs: Mapping[str, Any]) -> gym.Env:
    import mecanum_env  # noqa: F401  (registers MecanumTrack-v0)

    return gym.make("MecanumTrack-v0", dt=config.dt, max_torque=config.max_torque, **dict(env_kwargs))
