"""Residual RL on top of iPDSMC (and plain RL) for MecanumTrack-v0, with Stable-Baselines3.

- :mod:`train.residual`: the agent's interface (residual on iPDSMC, or plain wheel torques), the
  Gymnasium wrappers :func:`~train.residual.ResidualEnv` / :func:`~train.residual.PlainRLEnv`
  and the one agent-observation function;
- :mod:`train.vec_env`: the batched training env (SB3 ``VecEnv``);
- :mod:`train.algos`: SAC / TD3 / PPO with a zero-initialised residual and policy warm-up, and the
  vanishing residual (zero at zero tracking error);
- :mod:`train.run`: one training run, saved with its hash and provenance;
- :mod:`train.policy`: :func:`~train.policy.load_policy` (hash-checked), the benchmark adapter and
  the entry points through which the benchmark finds the models;
- :mod:`train.cli`: ``mecanum-train``;
- :mod:`train.compare`, :mod:`train.curves`: paired tables against the base, learning curves;
- :mod:`train.constant`, :mod:`train.diagnose`: the constant-action ablation of a gated residual, and
  a base's error by time window with a scripted reaching term.

See docs/rl.md. Needs the ``rl`` extra (stable-baselines3, torch).
"""

from __future__ import annotations

from .config import AgentConfig
from .envs import AgentEnv, PlainRLEnv, ResidualEnv
from .features import agent_observation, observation_names

__all__ = [
    "AgentConfig",
    "AgentEnv",
    "PlainRLEnv",
    "ResidualEnv",
    "agent_observation",
    "load_policy",
    "observation_names",
]


def load_policy(path, dt: float = 1e-3, **kwargs):
    """See :func:`train.policy.load_policy` (imported lazily: it needs stable-baselines3)."""
    from .policy import load_policy as _load

    return _load(path, dt=dt, **kwargs)
