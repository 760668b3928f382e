"""Models load as weights plus JSON: a crafted zip runs nothing, and the rebuilt actor is SB3's network.

The loader (:func:`train.policy.load_policy`, the benchmark's ``--model`` loader and the shipped
models' entry point) reads a zip's ``policy.pth`` through ``torch.load(weights_only=True)`` and the
actor's structure from the sidecar; SB3's pickled ``data`` entry is never opened (:mod:`train.actor`).
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import pickle
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from train.actor import det_tanh, network_spec, read_actor  # noqa: E402
from train.policy import load_policy, model_entry, read_model_config, shipped_models  # noqa: E402
from train.residual import AgentConfig  # noqa: E402

SHIPPED_PPO = next(p for p in shipped_models() if read_model_config(p)["algo"] == "ppo")


class _Payload:
    """Unpickling it writes ``marker``: the code a shared model folder could run."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (exec, (f"open({self.marker!r}, 'w').write('ran')",))


def _rewrite_zip(src: Path, dst: Path, replace: dict[str, bytes]) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for info in zin.infolist():
            zout.writestr(info, replace.get(info.filename, zin.read(info)))


def _copy_with_sidecar(zip_bytes_path: Path, model: Path, name: str, **changes) -> Path:
    """``<name>.json`` next to ``zip_bytes_path``: the shipped sidecar with the sha256 recomputed."""
    meta = read_model_config(model)
    meta.update(label=name, sha256=hashlib.sha256(zip_bytes_path.read_bytes()).hexdigest())
    meta.update(changes)
    zip_bytes_path.with_suffix(".json").write_text(json.dumps(meta))
    return zip_bytes_path


def _evil_data(model: Path, marker: Path) -> bytes:
    """The zip's SB3 ``data`` JSON with a pickle payload in its ``policy_class`` entry."""
    with zipfile.ZipFile(model) as z:
        data = json.loads(z.read("data"))
    data["policy_class"][":serialized:"] = base64.b64encode(pickle.dumps(_Payload(marker))).decode()
    return json.dumps(data).encode()


def test_a_crafted_model_with_a_pickle_payload_runs_nothing(tmp_path):
    """Whoever shares a folder controls the zip and its sidecar: a payload in ``data`` never runs."""
    from stable_baselines3 import PPO

    from baselines.benchmark.cli import main as bench

    marker = tmp_path / "ran"
    evil = tmp_path / "evil.zip"
    _rewrite_zip(SHIPPED_PPO, evil, {"data": _evil_data(SHIPPED_PPO, marker)})
    _copy_with_sidecar(evil, SHIPPED_PPO, "evil")
    # the payload is live: SB3's own loader, which unpickles ``data``, runs it
    try:
        PPO.load(str(evil), device="cpu")
    except Exception:  # the payload replaced the policy class: SB3 fails after running it
        pass
    assert marker.read_text() == "ran"
    marker.unlink()

    pol = load_policy(evil)
    assert pol.label == "evil"
    entry = model_entry(evil)
    entry.make(1e-3, {})
    out = tmp_path / "bench"
    assert bench(["--model", str(evil), "--policies", "evil", "--suites", "paper", "--duration", "0.05",
                  "--no-plots", "--no-progress", "--jobs", "1", "--out", str(out)]) == 0
    assert (out / "benchmark.csv").read_text().count("evil") >= 1
    assert not marker.exists()
    # the weights are the shipped model's: the crafted copy acts like it
    obs = np.random.default_rng(0).normal(size=(8, pol.config.obs_dim))
    np.testing.assert_array_equal(pol.model.predict(obs)[0], load_policy(SHIPPED_PPO).model.predict(obs)[0])


def test_a_pickle_payload_in_the_weights_is_refused_unrun(tmp_path):
    """``policy.pth`` itself is read by torch's weights-only unpickler: a payload there is refused, one line."""
    marker = tmp_path / "ran"
    buf = io.BytesIO()
    import torch as th

    th.save({"x": _Payload(marker)}, buf)
    evil = tmp_path / "evil.zip"
    _rewrite_zip(SHIPPED_PPO, evil, {"policy.pth": buf.getvalue()})
    _copy_with_sidecar(evil, SHIPPED_PPO, "evil")
    with pytest.raises(ValueError, match="cannot read the weights of model") as exc:
        load_policy(evil)
    assert "\n" not in str(exc.value) and not marker.exists()


@pytest.mark.parametrize("change, match", [
    ({"network": {"activation": "gelu", "net_arch": [64, 64]}}, "network.activation"),
    ({"network": {"activation": "tanh", "net_arch": [64]}}, "net_arch"),
    ({"network": {"activation": "tanh", "net_arch": [64, 65]}}, "net_arch"),
    ({"network": {"activation": "tanh", "net_arch": "64"}}, "net_arch"),
    ({"network": {"activation": "tanh", "net_arch": [10**400 // 10**399]}}, "net_arch"),
    ({"network": {"activation": "tanh", "net_arch": [64, 64], "zero_features": [0]}}, "zero_features"),
    ({"network": [1]}, "'network' must be an object"),
    ({"algo": "dqn"}, "'algo'"),
    ({"agent": "oops"}, "key 'agent' must be an object"),
    ({"agent": {"mode": "residual", "bogus": 1}}, "key 'agent': unknown AgentConfig field"),
    ({"agent": {"mode": "residual", "agent_hz": 1e-300}}, "key 'agent': 1/\\(agent_hz·dt\\) must be an integer in"),
    # 'must be real number, not str' or an OverflowError named no field
    ({"agent": {"mode": "residual", "gate": "x"}}, "key 'agent': gate must be a finite number"),
    ({"agent": {"mode": "residual", "log_weight": [1]}}, "key 'agent': log_weight must be a finite number"),
    ({"agent": {"mode": "residual", "base_gains": {"lam": None}}}, "key 'agent': base_gains.lam must be a finite number"),
    ({"label": "two\nlines"}, "key 'label'"),
])
def test_a_sidecar_that_does_not_fit_its_weights_is_one_line_naming_the_key(tmp_path, change, match):
    model = tmp_path / "m.zip"
    shutil.copyfile(SHIPPED_PPO, model)
    _copy_with_sidecar(model, SHIPPED_PPO, "m", **change)
    with pytest.raises(ValueError, match=match) as exc:
        load_policy(model)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("text, match", [
    ('{"agent": {"agent_hz": %s}}' % ("9" * 401), "integer of 401 digits"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
])
def test_a_tampered_sidecar_is_one_line_naming_it(tmp_path, text, match):
    """A 401-digit integer or 100 000 nested brackets in a model's sidecar: one line naming the sidecar."""
    model = tmp_path / "m.zip"
    shutil.copyfile(SHIPPED_PPO, model)
    (tmp_path / "m.json").write_text(text)
    with pytest.raises(ValueError, match=match) as exc:
        load_policy(model)
    assert "\n" not in str(exc.value) and str(tmp_path / "m.json") in str(exc.value)


def _agent_observations(path: Path, n: int = 64) -> np.ndarray:
    """Agent observations from a short real rollout of the model's base, plus wide random ones."""
    from baselines.suites import TRAIN_OPTIONS
    from train.vec_env import AgentVecEnv

    config = AgentConfig.from_dict(read_model_config(path)["agent"])
    venv = AgentVecEnv(4, config, {**TRAIN_OPTIONS, "duration": 1.0}, seed=0)
    rows = [venv.reset()]
    rng = np.random.default_rng(1)
    for _ in range(n // 4 - 1):
        obs, *_ = venv.step(rng.uniform(-1, 1, size=(4, config.action_dim)).astype(np.float32))
        rows.append(obs)
    rows.append(rng.normal(scale=3.0, size=(n, config.obs_dim)))
    return np.concatenate(rows).astype(np.float32)


@pytest.mark.parametrize("path", shipped_models(), ids=lambda p: p.stem)
def test_the_rebuilt_actor_is_sb3s_network_on_the_shipped_models(path):
    """SB3's float32 torch network (loaded here from a shipped, trusted file) and the float64 rebuild
    from weights + JSON agree to float32 rounding: measured at most 2.3e-6 (SAC) and 2.3e-7 (PPO)."""
    meta = read_model_config(path)
    from stable_baselines3 import PPO, SAC, TD3

    # an ES model is a PPO zip (train.actor.PPO_LAYOUT): the same network, searched by train.es
    sb3 = {"ppo": PPO, "es": PPO, "sac": SAC, "td3": TD3}[meta["algo"]].load(str(path), device="cpu")
    actor = load_policy(path).model
    obs = _agent_observations(path)
    want, _ = sb3.predict(obs, deterministic=True)
    got, _ = actor.predict(obs)
    assert got.dtype == np.float64 and got.shape == want.shape
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    assert np.abs(got).max() > 0.05  # a live network, not the zero residual


def test_the_actor_sums_in_a_fixed_order_in_float64():
    """The same bits whatever the batch size or the row's neighbours (no BLAS blocking), and each layer is
    b + Σ_k x_k·W_k summed left to right."""
    meta = read_model_config(SHIPPED_PPO)
    config = AgentConfig.from_dict(meta["agent"])
    actor = read_actor(SHIPPED_PPO, network_spec(meta), obs_dim=config.obs_dim, action_dim=config.action_dim)
    obs = np.random.default_rng(2).normal(size=(257, config.obs_dim))
    full = actor(obs)
    for i in (0, 100, 256):
        np.testing.assert_array_equal(actor(obs[i : i + 1])[0], full[i])
    layer = actor.layers[0]
    x = obs[:3]
    want = np.tile(layer.b, (3, 1))
    for k in range(x.shape[1]):
        want = want + x[:, k : k + 1] * layer.wt[k]
    np.testing.assert_array_equal(layer(x), want)


def test_det_tanh_is_tanh_to_a_few_ulp():
    x = np.concatenate([np.linspace(-25, 25, 200_001), [0.0, -0.0, 1e-300, -1e-300, 5e-324, 1e-8, 700, -1e308]])
    want = np.tanh(x)
    got = det_tanh(x)
    assert np.all(np.abs(got - want) <= 4 * np.spacing(np.abs(want)) + 1e-300)
    assert np.signbit(det_tanh(np.array([-0.0])))[0] and np.isnan(det_tanh(np.array([np.nan])))[0]
    assert np.all(np.abs(got) <= 1.0)


@pytest.mark.parametrize("algo, vanishing", [("ppo", False), ("sac", False), ("sac", True), ("td3", False)])
def test_every_algorithm_is_rebuilt_from_its_recorded_network(tmp_path, algo, vanishing):
    """A fresh model of each algorithm, its actor far from the zero init: the sidecar's ``network``
    entry (:func:`train.actor.network_record`) and the weights rebuild SB3's deterministic action."""
    import torch as th

    from baselines.suites import TRAIN_OPTIONS
    from train.actor import network_record
    from train.algos import make_model
    from train.vec_env import AgentVecEnv

    config = AgentConfig()
    venv = AgentVecEnv(2, config, {**TRAIN_OPTIONS, "duration": 1.0}, seed=0)
    hp = {"n_steps": 32, "batch_size": 32} if algo == "ppo" else {"buffer_size": 100}
    model = make_model(algo, venv, seed=0, residual=True, net_arch=(16, 8), vanishing=vanishing, overrides=hp)
    gen = th.Generator().manual_seed(0)
    with th.no_grad():
        for p in model.policy.parameters():
            p.copy_(0.5 * th.randn(p.shape, generator=gen))
    record = network_record(model)
    assert record == {"activation": "tanh" if algo == "ppo" else "relu", "net_arch": [16, 8],
                      "zero_features": [0, 1, 2, 3, 4, 5] if vanishing else None}
    model.save(tmp_path / "m.zip")
    spec = network_spec({"algo": algo, "network": record})
    actor = read_actor(tmp_path / "m.zip", spec, obs_dim=config.obs_dim, action_dim=config.action_dim)
    obs = np.random.default_rng(3).normal(size=(32, config.obs_dim)).astype(np.float32)
    np.testing.assert_allclose(actor.predict(obs)[0], model.predict(obs, deterministic=True)[0], rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="do not chain|net_arch"):
        read_actor(tmp_path / "m.zip", {**spec, "net_arch": [16, 9]}, obs_dim=config.obs_dim,
                   action_dim=config.action_dim)
