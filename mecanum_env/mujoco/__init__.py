"""A second, independent physics for the Mecanum robot: MuJoCo with passive rollers (docs/mujoco.md).

Needs the ``mujoco`` extra (``pip install 'mecanum-track[mujoco]'``). Importing this package does not
import MuJoCo; :func:`register_env` registers ``MecanumTrackMuJoCo-v0`` only where it is installed,
and building a model or an environment without it raises an ImportError naming the extra.
"""

from __future__ import annotations

import importlib.util

import gymnasium as gym

__all__ = ["ENV_ID", "available", "register_env"]

ENV_ID = "MecanumTrackMuJoCo-v0"


def available() -> bool:
    """Whether MuJoCo is installed (without importing it)."""
    return importlib.util.find_spec("mujoco") is not None


def register_env() -> None:
    """Register ``MecanumTrackMuJoCo-v0`` with Gymnasium if MuJoCo is installed (idempotent)."""
    if available() and ENV_ID not in gym.registry:
        from ..env import DEFAULT_DT, episode_steps
        from ..scenarios import ScenarioConfig

        # the same time limit as MecanumTrack-v0: the default episode
        gym.register(id=ENV_ID, entry_point="mecanum_env.mujoco.env:MecanumTrackMuJoCoEnv",
                     max_episode_steps=episode_steps(ScenarioConfig().duration, DEFAULT_DT))
