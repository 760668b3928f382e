"""mecanum-track: a four-Mecanum-wheel robot as a fast, faithful Gymnasium environment.

Importing this package registers ``MecanumTrack-v0`` (single env, and a native vector env as its
``vector_entry_point``).
"""

from __future__ import annotations

import gymnasium as gym

from .observation import OBS_DIM, OBS_SLICES, Observation, unpack
from .params import RobotParams
from .scenarios import PRESETS, Scenario, ScenarioConfig, make_config, sample_scenario

__all__ = ["RobotParams", "ScenarioConfig", "Scenario", "PRESETS", "make_config", "sample_scenario",
           "OBS_DIM", "OBS_SLICES", "Observation", "unpack", "register_envs", "ENV_ID"]
__version__ = "0.1.0"

ENV_ID = "MecanumTrack-v0"


def register_envs() -> None:
    """Register ``MecanumTrack-v0`` with Gymnasium (idempotent).

    Its ``max_episode_steps`` is the default episode's length, ``round(30 s / 1 ms)`` = 30 000 steps,
    which the env also truncates at; see the env's docstring (Episode End) for other durations and ``dt``.
    """
    if ENV_ID in gym.registry:
        return
    from .env import DEFAULT_DT, episode_steps

    gym.register(id=ENV_ID, entry_point="mecanum_env.env:MecanumTrackEnv",
                 vector_entry_point="mecanum_env.vector_env:MecanumTrackVectorEnv",
                 max_episode_steps=episode_steps(ScenarioConfig().duration, DEFAULT_DT))
    from .mujoco import register_env as register_mujoco  # MecanumTrackMuJoCo-v0, where mujoco is installed
    register_mujoco()


register_envs()
