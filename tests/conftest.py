import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")

# after the thread settings: numpy's BLAS reads them when it loads
import numpy as np
import pytest

try:
    import torch

    torch.set_num_threads(1)
except ImportError:  # the rl extra is optional
    pass



@pytest.fixture
def on_reference_observations():
    """``f(opts) -> (obs, exact)``: the reset observations (4, 19) of a seed-0 native vector env with the scenario
    options ``opts``, and a copy with q = q_ref and q̇ = q̇_ref (zero tracking error)."""
    import gymnasium as gym

    from mecanum_env.observation import OBS_SLICES as S

    def make(opts: dict) -> tuple[np.ndarray, np.ndarray]:
        envs = gym.make_vec("MecanumTrack-v0", num_envs=4, vectorization_mode="vector_entry_point", **opts)
        obs, _ = envs.reset(seed=0)
        exact = obs.copy()
        exact[:, S["q"]] = exact[:, S["q_ref"]]
        exact[:, S["qd"]] = exact[:, S["qd_ref"]]
        return obs, exact

    return make
