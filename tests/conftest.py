import os
import subprocess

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
def still_running():
    """``f(pids) -> list[int]``: those of ``pids`` that still run, neither gone nor zombies (reads /proc: Linux)."""
    from pathlib import Path

    def alive(pids: list[int]) -> list[int]:
        running = []
        for pid in pids:
            try:
                state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
            except OSError:
                continue
            if state != "Z":
                running.append(pid)
        return running

    return alive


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


@pytest.fixture
def vec_rows_match_single_wrappers():
    """``f(cfg, opts, check_info=None)``: steps an AgentVecEnv of 2 rows and two single ResidualEnvs seeded as its
    rows with the same random actions for 12 steps (past a 0.2 s episode's end), and asserts that each row's reward
    and observation are the single wrapper's (across the autoreset); ``check_info(info)`` sees each single step's info."""
    from baselines.suites import SEED_BASE
    from train.residual import ResidualEnv
    from train.vec_env import AgentVecEnv

    def check(cfg, opts: dict, check_info=None) -> None:
        venv = AgentVecEnv(2, cfg, opts, seed=4)
        venv.reset()
        singles = [ResidualEnv(config=cfg, **opts) for _ in range(2)]
        for i, s in enumerate(singles):
            s.reset(seed=SEED_BASE["train"] + 4000 + i)
        rng = np.random.default_rng(0)
        for _ in range(12):
            a = rng.uniform(-1, 1, (2, 3)).astype(np.float32)
            vo, vr, _, _ = venv.step(a)
            for i, s in enumerate(singles):
                o, r, term, trunc, info = s.step(a[i])
                assert vr[i] == pytest.approx(r, rel=1e-6)
                if check_info is not None:
                    check_info(info)
                if term or trunc:
                    o, _ = s.reset()
                np.testing.assert_array_equal(vo[i], o)

    return check


@pytest.fixture
def copy_steps_like_original():
    """``f(make_env, action, how)``: steps the env ``make_env()`` returns (reset; nothing else holds it) 3 times,
    copies it (``how``: "deepcopy" or "pickle"), steps the original 4 times with ``action`` and 4 more with
    ``-action``, drops it, and asserts that the copy's next 4 steps with ``action`` are the original's first 4
    (observation, reward, flags, info arrays) bit for bit. Returns the copy."""
    import copy
    import gc
    import pickle

    def check(make_env, action: np.ndarray, how: str):
        env = make_env()
        for _ in range(3):
            env.step(action)
        twin = copy.deepcopy(env) if how == "deepcopy" else pickle.loads(pickle.dumps(env))
        ahead = [env.step(action) for _ in range(4)]
        for _ in range(4):
            env.step(-action)
        del env
        gc.collect()
        for ra in ahead:
            r = twin.step(action)
            np.testing.assert_array_equal(r[0], ra[0])
            assert r[1:4] == ra[1:4]
            for key in ("state", "qdd", "tau_applied", "tau_disturbance", "error"):
                np.testing.assert_array_equal(r[4][key], ra[4][key])
        return twin

    return check


@pytest.fixture
def full_disk(tmp_path):
    """A real 256 kB tmpfs (needs root and mount; skipped elsewhere), unmounted afterwards."""
    mnt = tmp_path / "full"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(mnt)], capture_output=True,
                         check=False)
    if res.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True, check=False)
