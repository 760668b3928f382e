"""The single-robot agent env: :class:`mecanum_env.agent_env.AgentRateEnv` with :class:`train.core.CoreSide`.

One robot of the same stepper the batched training env runs (:class:`train.vec_env.AgentVecEnv`), as
:class:`~mecanum_env.single.SingleRobotEnv` is one robot of the plant's batch; :func:`ResidualEnv`
and :func:`PlainRLEnv` name its two modes (:mod:`train.residual`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from mecanum_env.agent_env import AgentRateEnv
from mecanum_env.env import check_env_arguments
from mecanum_env.scenarios import ScenarioConfig

from .config import AgentConfig
from .core import AgentCore, CoreSide

__all__ = ["AgentEnv", "PlainRLEnv", "ResidualEnv"]


class AgentEnv(AgentRateEnv):
    """A MecanumTrack-v0 robot seen by the agent (:mod:`train.residual`): agent actions at ``agent_hz``.

    Args:
        config: The :class:`AgentConfig` (its ``dt`` and ``max_torque`` are the plant's).
        preset, reward_weights, max_position_error, max_heading_error, substeps, render_mode, **overrides:
            As for ``gym.make("MecanumTrack-v0", ...)`` (``overrides``: ScenarioConfig fields, e.g. ``duration``).

    Attributes:
        agent_config: The configuration (``config`` is the episode's ScenarioConfig, as in every env).
        core: The :class:`AgentCore` (iPDSMC and the agent's memory).

    ``info`` (of the last control step of the agent step) adds: ``tau_base`` (iPDSMC's torques;
    zeros in direct mode), ``residual`` (the agent's action a, clipped to [-1, 1]), ``gate`` (the
    per-axis scale of the gate, ones without one), ``tau_residual`` (the residual's wheel torques
    J δb [N·m]; direct mode: the commanded torques), ``tau_command`` (the command
    sent, after the clip at ``max_torque``), ``tau_applied`` (the env's: after the actuator limit),
    ``r_env`` (mean env reward over the agent step) and ``substeps`` (control steps run).
    """

    def __init__(self, config: AgentConfig | None = None, *, preset: str | ScenarioConfig = "ideal",
                 reward_weights: Mapping[str, float] | None = None, max_position_error: float = 1.0,
                 max_heading_error: float = 1.5, substeps: int | None = None, render_mode: str | None = None,
                 **overrides: Any) -> None:
        config = config or AgentConfig()
        substeps = check_env_arguments(dt=config.dt, substeps=substeps, max_torque=config.max_torque,
                                       reward_weights=reward_weights, max_position_error=max_position_error,
                                       max_heading_error=max_heading_error)
        self._setup(preset=preset, overrides=overrides, dt=config.dt, substeps=substeps,
                    max_torque=config.max_torque, reward_weights=reward_weights,
                    max_position_error=max_position_error, max_heading_error=max_heading_error,
                    render_mode=render_mode)
        self.agent_config = config
        self.core = AgentCore(config)
        self._setup_agent(CoreSide(self.core, record=True))


def ResidualEnv(config: AgentConfig | None = None, **env_kwargs: Any) -> AgentEnv:
    """iPDSMC + a residual agent (:class:`AgentEnv` in residual mode)."""
    config = config or AgentConfig()
    if config.mode != "residual":
        config = config.replace(mode="residual")
    return AgentEnv(config, **env_kwargs)


def PlainRLEnv(config: AgentConfig | None = None, **env_kwargs: Any) -> AgentEnv:
    """Plain RL on wheel torques, same rate and observation (:class:`AgentEnv` in direct mode)."""
    config = config or AgentConfig(mode="direct")
    if config.mode != "direct":
        config = config.replace(mode="direct")
    return AgentEnv(config, **env_kwargs)
