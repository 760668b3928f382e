"""The agent's interface to MecanumTrack-v0: a residual on top of iPDSMC, or plain wheel torques.

Two modes share one implementation (:class:`train.core.AgentCore`), so that training (the single-env
:class:`train.envs.AgentEnv` and the batched :class:`train.vec_env.AgentVecEnv`, one decimation loop:
:class:`mecanum_env.stepper.AgentStepper`) and the benchmark adapter (:class:`train.policy.AgentPolicy`)
compute the same base torque, the same command and the same agent observation, bit for bit. The
pieces live in modules of one concern: :mod:`train.config` (:class:`AgentConfig`, the base's gains),
:mod:`train.features` (the observation), :mod:`train.core` (the core and its side of the stepper),
:mod:`train.envs` (the single env); this module names them for existing imports.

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

The agent observation is :func:`train.features.agent_observation` (the scaled tracking features of
:mod:`mecanum_env.features`, plus iPDSMC's F̂ and, in residual mode, τ_base: 24 features in residual
mode, 21 in direct mode).

Reward per agent step: ``max(reward_scale · r̄, reward_floor) − residual_penalty·mean(a²)``,
r̄ the mean of the env's reward over the held control steps, plus ``termination_penalty`` when the
episode ends by divergence (by default the floor forever, so diverging never pays).
"""

from __future__ import annotations

from .config import BASES, GATE_MODES, HELD_GATE_MODES, MODES, AgentConfig, base_gains
from .core import LOG_SCALES, WHEEL_MAP, AgentCore, CoreSide, finite_rows, log_tracking
from .envs import AgentEnv, PlainRLEnv, ResidualEnv
from .features import ERROR_FEATURES, OBS_CLIP, OBS_SCALES, PREVIEW_HORIZONS, agent_observation, observation_names

__all__ = [
    "BASES",
    "ERROR_FEATURES",
    "GATE_MODES",
    "HELD_GATE_MODES",
    "LOG_SCALES",
    "MODES",
    "OBS_CLIP",
    "OBS_SCALES",
    "PREVIEW_HORIZONS",
    "WHEEL_MAP",
    "AgentConfig",
    "AgentCore",
    "AgentEnv",
    "CoreSide",
    "PlainRLEnv",
    "ResidualEnv",
    "agent_observation",
    "base_gains",
    "finite_rows",
    "log_tracking",
    "observation_names",
]
