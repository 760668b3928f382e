"""The agent observation of the trained agents: :mod:`mecanum_env.features` with iPDSMC's F̂ and τ_base.

The table of features and scales is in :mod:`mecanum_env.features`; the residual mode adds both the
observer's F̂ and the base's wheel torques, the direct mode F̂ only (24 and 21 features).
"""

from __future__ import annotations

import numpy as np

from mecanum_env.features import OBS_CLIP, OBS_SCALES, PREVIEW_HORIZONS, feature_names, scaled_features

__all__ = ["ERROR_FEATURES", "OBS_CLIP", "OBS_SCALES", "PREVIEW_HORIZONS", "agent_observation", "observation_names"]

#: The error features of the agent observation (position, heading and velocity errors): with the
#: vanishing residual (:mod:`train.algos`) the residual is the actor's output minus its output with
#: these zeroed, so it is exactly zero at zero tracking error.
ERROR_FEATURES: tuple[int, ...] = (0, 1, 2, 3, 4, 5)


def observation_names(mode: str = "residual") -> list[str]:
    """Names of the agent observation's features, in order."""
    residual = mode == "residual"
    return feature_names(3 if residual else 4, f_hat=True, tau_base=residual)


def agent_observation(obs: np.ndarray, f_hat: np.ndarray, tau_base: np.ndarray | None,
                      last_action: np.ndarray) -> np.ndarray:
    """The agent observation (N, D) float32, from the env's observations (N, 19).

    Args:
        obs: MecanumTrack-v0 observations, (N, 19).
        f_hat: The observer's F̂ after this sample, (N, 3) (inertial axes).
        tau_base: iPDSMC's wheel torques for this sample (N, 4), or None (direct mode: no block).
        last_action: The agent's previous action, (N, k).
    """
    return scaled_features(obs, last_action, f_hat=f_hat, tau_base=tau_base)
