"""mecanum-track: a four-Mecanum-wheel robot as a fast, faithful Gymnasium environment.

Importing this package registers ``MecanumTrack-v0`` (single env, and a native vector env as its
``vector_entry_point``) and ``MecanumTrackAgent-v0`` (the same plant with an agent acting every 20
plant steps, actions in [-1, 1], scaled observations: what RL code trains on as it is).
"""

from __future__ import annotations

import gymnasium as gym

from .observation import OBS_DIM, OBS_SLICES, Observation, unpack
from .params import RobotParams
from .scenarios import PRESETS, Scenario, ScenarioConfig, make_config, sample_scenario

__all__ = ["RobotParams", "ScenarioConfig", "Scenario", "PRESETS", "make_config", "sample_scenario",
           "OBS_DIM", "OBS_SLICES", "Observation", "unpack", "register_envs", "ENV_ID", "AGENT_ENV_ID"]
__version__ = "0.1.0"

ENV_ID = "MecanumTrack-v0"
AGENT_ENV_ID = "MecanumTrackAgent-v0"


def register_envs() -> None:
    """Register ``MecanumTrack-v0`` and ``MecanumTrackAgent-v0`` with Gymnasium (idempotent).

    Neither has a registered ``max_episode_steps``: their entry points wrap the env in a TimeLimit of
    its own episode length (:func:`mecanum_env.single.time_limited`), ``round(duration/dt)`` steps
    (30 000 by default) and ``ceil(round(duration/dt)/frame_skip)`` agent steps (1000), so that
    ``gym.make``'s TimeLimit, ``env.spec.max_episode_steps`` and the env's own end agree for any
    ``duration`` and ``dt``; see each env's docstring (Episode End).
    """
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="mecanum_env.env:make_env",
                     vector_entry_point="mecanum_env.vector_env:MecanumTrackVectorEnv")
    if AGENT_ENV_ID not in gym.registry:
        gym.register(id=AGENT_ENV_ID, entry_point="mecanum_env.agent_env:make_agent_env")
    from .mujoco import register_env as register_mujoco  # MecanumTrackMuJoCo-v0, where mujoco is installed
    register_mujoco()


register_envs()
