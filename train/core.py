"""The batched agent core shared by training and the benchmark adapter, and its side of the decimation.

:class:`AgentCore` computes the base torque, the command and the agent observation for N robots;
:class:`CoreSide` puts it on :class:`mecanum_env.stepper.AgentStepper` (the one decimation loop), which
the single env (:class:`train.envs.AgentEnv`) and the batched env (:class:`train.vec_env.AgentVecEnv`)
both run, so that they and the benchmark adapter (:class:`train.policy.AgentPolicy`) agree bit for bit.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

import numpy as np

from baselines.boost import BODY_WHEEL_MAP, body_frame
from mecanum_env.batch import RobotBatch

from .config import HELD_GATE_MODES, AgentConfig
from .features import agent_observation

__all__ = ["LOG_SCALES", "WHEEL_MAP", "AgentCore", "CoreSide", "finite_rows", "log_tracking"]

#: Wheel torques of a body-frame three-axis correction (lateral, forward, lever·yaw) [N·m each]
#: (:data:`baselines.boost.BODY_WHEEL_MAP`; wheel order of eq. 1: 1 rear-right, 2 rear-left,
#: 3 front-left, 4 front-right).
WHEEL_MAP = BODY_WHEEL_MAP
#: Error scales of the logarithmic tracking term of the reward (:attr:`AgentConfig.log_weight`):
#: position [m], heading [rad].
LOG_SCALES: tuple[float, float] = (1e-3, 1e-3)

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
            return (self.config.boost_extra(a) * self.gate()) @ WHEEL_MAP.T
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


class CoreSide:
    """:class:`AgentCore` as the agent's side of :class:`mecanum_env.stepper.AgentStepper`.

    Per agent step: the decision's sample gives the first command; every later plant step of the hold
    advances iPDSMC on the new observation first. The reward is :meth:`AgentCore.reward` of the mean
    env reward (and of the mean :func:`log_tracking` where ``log_weight`` is set).

    Args:
        core: The agent core (its config gives the period and the sizes).
        record: Keep the last plant step's base torque, gate, residual and command for :meth:`info`
            (a single env's info; exact for one robot, whose loop stops at its episode's end).
    """

    def __init__(self, core: AgentCore, *, record: bool = False) -> None:
        self.core = core
        cfg = core.config
        self.config = cfg
        self.period = cfg.period
        self.action_dim = cfg.action_dim
        self.obs_dim = cfg.obs_dim
        self._record = record
        self._tau_base = np.zeros((0, 4))
        self._a = np.zeros((0, cfg.action_dim))
        self._logsum = np.zeros(0)
        self._last: dict[str, np.ndarray] = {}

    def reset(self, n: int) -> None:
        self.core.reset(n)

    def reset_rows(self, mask: np.ndarray) -> None:
        self.core.reset_rows(mask)

    def observe(self, obs: np.ndarray) -> np.ndarray:
        self._tau_base = self.core.base(obs)
        return self.core.observe(obs, self._tau_base)

    def final_observation(self, obs: np.ndarray) -> np.ndarray:
        obs_end = obs.copy()
        tau, f_hat = self.core.probe_base(finite_rows(obs_end))
        return self.core.observe(obs_end, tau, f_hat)

    def decide(self, action: np.ndarray) -> None:
        self.core.decide()
        self._a = action
        self._logsum = np.zeros(action.shape[0])

    def command(self, obs: np.ndarray, j: int) -> np.ndarray:
        core = self.core
        if j > 0:
            self._tau_base = core.base(finite_rows(obs))
        if self._record:
            gate = core.gate() if core.residual_mode else np.ones((self._a.shape[0], 3))
        cmd = core.command(self._tau_base, self._a)
        if self._record:
            self._last = {"tau_base": self._tau_base.copy() if core.residual_mode else np.zeros_like(self._tau_base),
                          "residual": self._a.copy(), "tau_residual": core.last_residual_torque.copy(),
                          "gate": gate, "tau_command": cmd.astype(np.float64)}
        return cmd.astype(np.float64)

    def on_plant_step(self, batch: RobotBatch, alive: np.ndarray) -> None:
        if self.config.log_weight:
            self._logsum[alive] += log_tracking(batch.err[alive])

    def reward(self, total: np.ndarray, count: np.ndarray, terminated: np.ndarray) -> np.ndarray:
        core = self.core
        core.last_action = self._a.copy()
        n = np.maximum(count, 1)
        return core.reward(total / n, self._a, terminated, self._logsum / n)

    def info(self) -> dict[str, np.ndarray]:
        return dict(self._last)
