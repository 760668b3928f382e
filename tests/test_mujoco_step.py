"""MecanumTrackMuJoCo-v0's step: the arrays it reads and writes are the current episode's, and every
form of action a step accepts gives the step of that action as float64.

The step reaches its arrays (MuJoCo's and the batch's) through a table of their addresses written at
every reset (mecanum_env/mujoco/env.py); these tests would fail if a step used another episode's
plant or a table of arrays no longer held. Skipped where the ``mujoco`` extra is not installed.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from mecanum_env.mujoco import ENV_ID, available

pytestmark = pytest.mark.skipif(not available(), reason="needs the mujoco extra")


def _episode(env: gym.Env, seed: int, options: dict | None, n: int) -> np.ndarray:
    obs, _ = env.reset(seed=seed, options=options)
    rows = [obs.astype(np.float64)]
    act = np.array([1.5, -1.0, 2.0, 0.5], np.float32)
    for _ in range(n):
        obs, r, te, tr, info = env.step(act)
        rows.append(np.concatenate([obs, [r], info["state"], info["qdd"], info["tau_applied"],
                                    info["tau_disturbance"], info["error"]]))
        assert not (te or tr)
    return np.concatenate(rows)


def test_each_episode_steps_its_own_plant_whatever_ran_before():
    """Episodes on six plant geometries in turn (more than the env keeps compiled, so plants are also
    dropped and rebuilt), then again: each is bit for bit the episode of a fresh env, and the
    state it reports is MuJoCo's own chassis position of that episode's model."""
    variants = [None] + [{"mujoco": {"n_rollers": n}} for n in (8, 12, 14)] + [
        {"mujoco": {"roller_shape": "capsule"}}, {"mujoco": {"roller_radius": 0.3}}]
    env = gym.make(ENV_ID, preset="randomized")
    first = [_episode(env, 7 + i, v, 30) for i, v in enumerate(variants)]
    second = [_episode(env, 7 + i, v, 30) for i, v in reversed(list(enumerate(variants)))][::-1]
    for i, v in enumerate(variants):
        fresh = _episode(gym.make(ENV_ID, preset="randomized"), 7 + i, v, 30)
        np.testing.assert_array_equal(first[i], fresh, err_msg=f"variant {v}")
        np.testing.assert_array_equal(second[i], fresh, err_msg=f"variant {v}, again")
    u = env.unwrapped
    np.testing.assert_array_equal(u.state[:2], u.data.qpos[:2])
    env.close()


@pytest.mark.parametrize("form", ["float32", "float64", "big-endian", "strided", "list", "int", "read-only"])
def test_every_action_form_steps_as_its_float64_value(form):
    """A float32 or float64 array, a byte-swapped or strided one, a list, integers: the same step as the
    float64 action, and the action passed in is left as it was."""
    base = np.array([2.0, -1.0, 3.0, 0.0])
    action = {"float32": base.astype(np.float32), "float64": base.copy(), "big-endian": base.astype(">f8"),
              "strided": np.repeat(base, 2)[::2], "list": base.tolist(), "int": base.astype(np.int64),
              "read-only": base.copy()}[form]
    if form == "read-only":
        action.setflags(write=False)
    kept = np.array(action, copy=True)
    ref, env = gym.make(ENV_ID, preset="realistic"), gym.make(ENV_ID, preset="realistic")
    ref.reset(seed=4)
    env.reset(seed=4)
    for _ in range(5):
        r_ref, r = ref.step(base), env.step(action)
        np.testing.assert_array_equal(r[0], r_ref[0])
        assert r[1:4] == r_ref[1:4]
        for key in r_ref[4]:
            np.testing.assert_array_equal(r[4][key], r_ref[4][key])
    np.testing.assert_array_equal(np.asarray(action), kept)
    ref.close()
    env.close()


@pytest.mark.parametrize("action, match", [
    (np.zeros(5, np.float32), r"shape \(4,\)"), (np.zeros((1, 4)), r"shape \(4,\)"),
    (np.zeros(4, np.complex128), "real wheel torques"), (np.array([0.0, np.inf, 0.0, 0.0], np.float32), "finite"),
])
def test_a_bad_action_raises_and_changes_nothing(action, match):
    """A wrong shape, a complex or a non-finite action raises ValueError and the episode goes on as an
    untouched twin's."""
    a, b = gym.make(ENV_ID, preset="realistic"), gym.make(ENV_ID, preset="realistic")
    for e in (a, b):
        e.reset(seed=2)
    with pytest.raises(ValueError, match=match):
        a.step(action)
    ok = np.array([1.0, 0.5, -0.5, 0.25], np.float32)
    for _ in range(3):
        ra, rb = a.step(ok), b.step(ok)
        np.testing.assert_array_equal(ra[0], rb[0])
        assert ra[1:4] == rb[1:4]
    a.close()
    b.close()



@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copy_steps_its_own_arrays_like_the_original(how, copy_steps_like_original):
    """A deep copy or an unpickled env steps on as the original does, on arrays of its own (its MjData
    included): the original, stepped on and then dropped, changes nothing in the copy's episode."""
    def make() -> gym.Env:
        env = gym.make(ENV_ID, preset="realistic").unwrapped
        env.reset(seed=1)
        return env

    twin = copy_steps_like_original(make, np.array([1.0, 2.0, -1.0, 0.5], np.float32), how)
    np.testing.assert_array_equal(twin.state[:2], twin.data.qpos[:2])
