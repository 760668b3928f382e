"""A plain Stable-Baselines3 zip as a benchmark row: ``mecanum-bench --model my_ppo.zip``, no sidecar needed.

A model trained with SB3 on a registered ``MecanumTrack*`` id (``PPO("MlpPolicy", gym.make("MecanumTrack-v0"))``,
then ``model.save``) is read without unpickling anything:

- the zip's ``data`` entry is JSON; SB3 writes each object it cannot express in JSON as a pickle
  under ``":serialized:"`` **and** as readable text beside it. Only the readable fields are used:
  the observation and action spaces (``_shape``, ``dtype``, ``low``, ``high``), the policy class's
  module and the ``policy_kwargs`` (``activation_fn`` as its class name);
- ``policy.pth`` goes through ``torch.load(weights_only=True)`` (:func:`train.actor.read_weights`),
  and the deterministic actor is rebuilt in float64 (:class:`train.actor.Actor`): PPO and A2C
  (``mlp_extractor.policy_net`` + ``action_net``, the mean clipped to the action space, as SB3's
  ``predict``), SAC (``actor.latent_pi`` + ``actor.mu``, tanh, rescaled) and TD3/DDPG (``actor.mu``);
- the id is found by the spaces: every registered id whose name starts with ``MecanumTrack`` is made
  once and its spaces compared with the zip's, so an id registered later is picked up by itself. The
  benchmark drives policies on MecanumTrack-v0's raw observation (19 numbers) with wheel torques at
  the env's 1 ms step; a model whose spaces are those of an id with another interface (scaled
  observations, actions held over several plant steps) is refused with a line naming that id;
- ``--vecnormalize PATH`` (SB3's ``VecNormalize.save``, itself a pickle) is read by a restricted
  unpickler (:func:`read_vecnormalize`): numpy arrays and dtypes are rebuilt, SB3's and Gymnasium's
  classes become inert records of their fields, and any other global refuses the file unread.

Every check runs when the row is made for ``mecanum-bench`` (before any episode): a file that is not
an SB3 zip, a policy this loader cannot rebuild, spaces no id has, or statistics of another shape is
one line naming the file.
"""

from __future__ import annotations

import io
import json
import math
import pickle
import re
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from baselines.io import read_file_bytes

__all__ = ["ID_PREFIX", "MAX_DATA_BYTES", "PlainSB3Policy", "VecNormStats", "is_sb3_zip", "match_env_ids",
           "plain_entry", "read_sb3_zip", "read_vecnormalize"]

#: Registered ids a plain zip is matched against.
ID_PREFIX = "MecanumTrack"
#: The largest ``data`` entry or VecNormalize file read [bytes] (SB3's are a few kB).
MAX_DATA_BYTES = 16 * 2**20
#: Policy classes (by module) whose actor :func:`read_sb3_zip` can rebuild.
_POLICY_MODULES = {"stable_baselines3.common.policies": "actor-critic", "stable_baselines3.sac.policies": "sac",
                   "stable_baselines3.td3.policies": "td3"}
#: ``policy_kwargs`` that do not change the deterministic actor as it is rebuilt here.
_HARMLESS_KWARGS = {"net_arch", "activation_fn", "log_std_init", "ortho_init", "n_critics", "use_expln",
                    "share_features_extractor", "full_std", "clip_mean", "optimizer_class", "optimizer_kwargs",
                    "normalize_images"}
#: ``policy_kwargs`` that are harmless when off (SAC records ``use_sde: false``).
_OFF_KWARGS = {"use_sde", "squash_output"}
_ACTIVATION_NAMES = {"Tanh": "tanh", "ReLU": "relu"}


def is_sb3_zip(path: str | Path) -> bool:
    """Whether ``path`` is a zip with SB3's ``data`` and ``policy.pth`` entries (nothing is read but the index)."""
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
    except (OSError, zipfile.BadZipFile):
        return False
    return {"data", "policy.pth"} <= names


def _readable(field: Any) -> Mapping[str, Any]:
    return field if isinstance(field, Mapping) else {}


def _array_text(text: Any, where: str) -> np.ndarray:
    """A numpy array from the text SB3 writes beside a pickled space (``"[-20. -20.]"``, ``"[inf inf]"``)."""
    if not isinstance(text, str) or "..." in text or len(text) > 200_000:
        raise ValueError(f"{where} is not a readable array, got {str(text)[:60]!r}")
    body = text.strip()
    if not (body.startswith("[") and body.endswith("]")):
        body = f"[{body}]"
    tokens = body.replace("[", " ").replace("]", " ").split()
    try:
        return np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        raise ValueError(f"{where} is not a readable array, got {text[:60]!r}") from None


def _space(data: Mapping[str, Any], key: str, where: str) -> dict[str, Any]:
    """``{"shape", "dtype", "low", "high"}`` of a Box space from its readable fields."""
    box = _readable(data.get(key))
    kind = str(box.get(":type:", ""))
    if "gymnasium.spaces.box.Box" not in kind and "gym.spaces.box.Box" not in kind:
        raise ValueError(f"{where}: its {key} is {kind or 'missing'}, not a Box (only Box observations and actions "
                         "are supported)")
    try:
        shape = tuple(int(x) for x in json.loads(str(box.get("_shape"))))
    except (ValueError, TypeError):
        raise ValueError(f"{where}: its {key} has no readable shape") from None
    low = _array_text(box.get("low"), f"{where}: {key}.low")
    high = _array_text(box.get("high"), f"{where}: {key}.high")
    n = int(np.prod(shape)) if shape else 1
    if low.size == 1 and n > 1:
        low, high = np.full(n, low[0]), np.full(n, high[0])
    if low.size != n or high.size != n:
        raise ValueError(f"{where}: its {key} bounds do not fit its shape {shape}")
    return {"shape": shape, "dtype": str(box.get("dtype")), "low": low, "high": high}


def read_sb3_zip(path: str | Path) -> dict[str, Any]:
    """What a plain SB3 zip records, read without unpickling: spaces, policy kind, activation and the actor.

    Returns:
        ``{"observation_space", "action_space", "kind" ("actor-critic", "sac" or "td3"), "activation",
        "actor" (:class:`train.actor.Actor`), "algo" (PPO, A2C, SAC, TD3 or DDPG), "num_timesteps"}``.

    Raises:
        ValueError: One line naming the file and what does not fit.
    """
    from .actor import Actor, read_weights

    path = Path(path)
    where = f"model {path}"
    try:
        with zipfile.ZipFile(path) as z:
            info = z.getinfo("data")
            if info.file_size > MAX_DATA_BYTES:
                raise ValueError(f"{where}: its data entry is {info.file_size} bytes, more than {MAX_DATA_BYTES}")
            data = json.loads(z.read(info).decode("utf-8"))
    except (KeyError, zipfile.BadZipFile, OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"{where} is not a readable SB3 zip ({type(exc).__name__}: "
                         f"{str(exc).splitlines()[0][:100] if str(exc) else ''})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{where} is not an SB3 zip: its data entry is not a JSON object")
    policy = _readable(data.get("policy_class"))
    module = policy.get("__module__")
    kind = _POLICY_MODULES.get(str(module))
    init = str(policy.get("__init__", ""))
    if kind is None or "MultiInput" in init or "Cnn" in init:
        name = re.search(r"function (\w+)\.__init__", init)
        raise ValueError(f"{where}: policy {name.group(1) if name else module!r} is not one this loader rebuilds "
                         "(SB3's MlpPolicy of PPO, A2C, SAC, TD3 or DDPG); wrap it with --policy module:attr")
    kwargs = _readable(data.get("policy_kwargs"))
    unknown = sorted(k for k in kwargs if not k.startswith(":") and k not in _HARMLESS_KWARGS
                     and not (k in _OFF_KWARGS and kwargs[k] in (False, "False")))
    if unknown:
        raise ValueError(f"{where}: policy_kwargs {unknown} change the actor in ways this loader does not rebuild; "
                         "wrap the model with --policy module:attr")
    if kind == "actor-critic" and str(kwargs.get("squash_output", "False")) == "True":
        raise ValueError(f"{where}: policy_kwargs squash_output is not supported; wrap it with --policy module:attr")
    act_text = str(kwargs.get("activation_fn", ""))
    found = re.search(r"\.(\w+)'>$", act_text)
    if act_text and (found is None or found.group(1) not in _ACTIVATION_NAMES):
        raise ValueError(f"{where}: activation {act_text!r} is not one of {sorted(_ACTIVATION_NAMES)}")
    activation = _ACTIVATION_NAMES[found.group(1)] if act_text and found else ("tanh" if kind == "actor-critic"
                                                                                else "relu")
    obs_space = _space(data, "observation_space", where)
    act_space = _space(data, "action_space", where)
    if len(obs_space["shape"]) != 1 or len(act_space["shape"]) != 1:
        raise ValueError(f"{where}: observations {obs_space['shape']} and actions {act_space['shape']} must be "
                         "vectors")
    if not (np.all(np.isfinite(act_space["low"])) and np.all(np.isfinite(act_space["high"]))):
        raise ValueError(f"{where}: its action space is unbounded")
    state = {k: v.detach().cpu().double().numpy() for k, v in read_weights(path).items()}
    actor = Actor(*_layers(state, kind, where), activation=activation, squash=kind != "actor-critic")
    if (actor.obs_dim, actor.action_dim) != (obs_space["shape"][0], act_space["shape"][0]):
        raise ValueError(f"{where}: the network maps {actor.obs_dim} observations to {actor.action_dim} actions, "
                         f"its spaces {obs_space['shape'][0]} to {act_space['shape'][0]}")
    steps = data.get("num_timesteps")
    return {"observation_space": obs_space, "action_space": act_space, "kind": kind, "activation": activation,
            "actor": actor, "algo": _algo_name(kind, data),
            "num_timesteps": steps if type(steps) is int and steps >= 0 else None}


def _algo_name(kind: str, data: Mapping[str, Any]) -> str:
    """The algorithm, from the hyperparameters SB3 records as plain JSON (for the report's budget table)."""
    if kind == "actor-critic":
        return "PPO" if "clip_range" in data else "A2C"
    if kind == "sac":
        return "SAC"
    return "DDPG" if data.get("policy_delay") == 1 else "TD3"


def _layers(state: Mapping[str, np.ndarray], kind: str, where: str
            ) -> tuple[list[tuple[np.ndarray, np.ndarray]], tuple[np.ndarray, np.ndarray]]:
    """The actor's hidden layers and output layer from SB3's state dict (any number of hidden layers)."""
    prefix = {"actor-critic": "mlp_extractor.policy_net", "sac": "actor.latent_pi", "td3": "actor.mu"}[kind]
    linear = []
    i = 0
    while f"{prefix}.{i}.weight" in state:
        linear.append((state[f"{prefix}.{i}.weight"], state.get(f"{prefix}.{i}.bias")))
        i += 2
    if kind == "actor-critic":
        out = (state.get("action_net.weight"), state.get("action_net.bias"))
    elif kind == "sac":
        out = (state.get("actor.mu.weight"), state.get("actor.mu.bias"))
    else:  # td3: actor.mu = (Linear, activation) * n, Linear, Tanh
        out = linear.pop() if linear else (None, None)
    if out[0] is None or out[1] is None or any(b is None for _, b in linear):
        raise ValueError(f"{where}: policy.pth lacks the layers of an SB3 {kind} actor ({prefix}.*)")
    return linear, out


class VecNormStats:
    """Observation statistics of SB3's ``VecNormalize``: ``clip((obs − mean)/√(var + ε), ±clip_obs)``.

    Attributes:
        mean, var: (obs_dim,) float64.
        clip_obs: The clip bound.
        epsilon: ε.
    """

    def __init__(self, mean: np.ndarray, var: np.ndarray, *, clip_obs: float, epsilon: float) -> None:
        self.mean = np.asarray(mean, dtype=np.float64).reshape(-1)
        self.var = np.asarray(var, dtype=np.float64).reshape(-1)
        self.clip_obs = float(clip_obs)
        self.epsilon = float(epsilon)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip_obs, self.clip_obs)


class _Record:
    """What an allowed class of a VecNormalize pickle becomes: its fields, no behaviour."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.fields: dict[str, Any] = {}

    def __setstate__(self, state: Any) -> None:
        if isinstance(state, tuple) and len(state) == 2 and isinstance(state[1], dict):  # (dict, slots)
            state = {**(state[0] or {}), **state[1]}
        self.fields = dict(state) if isinstance(state, dict) else {}


def _inert(*args: Any, **kwargs: Any) -> _Record:
    return _Record()


class _StatsUnpickler(pickle.Unpickler):
    """Rebuilds numpy arrays; SB3's and Gymnasium's classes (and numpy's generators) as inert records."""

    _NUMPY = {("numpy", "dtype"), ("numpy", "ndarray"), ("numpy.core.multiarray", "_reconstruct"),
              ("numpy._core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "scalar"),
              ("numpy._core.multiarray", "scalar")}
    _RECORDS = {("stable_baselines3.common.vec_env.vec_normalize", "VecNormalize"),
                ("stable_baselines3.common.running_mean_std", "RunningMeanStd"),
                ("gymnasium.spaces.box", "Box"), ("numpy.random._pcg64", "PCG64"),
                ("numpy.random.bit_generator", "SeedSequence")}
    _INERT = {("numpy.random._pickle", "__generator_ctor"), ("numpy.random._pickle", "__bit_generator_ctor"),
              ("numpy.random.bit_generator", "__pyx_unpickle_SeedSequence")}

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in self._NUMPY:
            import importlib

            return getattr(importlib.import_module(module), name)
        if (module, name) in self._RECORDS:
            return _Record
        if (module, name) in self._INERT:
            return _inert
        raise pickle.UnpicklingError(f"{module}.{name}")


def read_vecnormalize(path: str | Path, *, obs_dim: int) -> VecNormStats:
    """The observation statistics of a ``VecNormalize.save`` file, read by a restricted unpickler.

    Raises:
        ValueError: One line naming the file: not a VecNormalize file, a global a statistics file
            does not need (refused before anything of it runs), or statistics of another size.
    """
    path = Path(path)
    where = f"--vecnormalize {path}"
    data = read_file_bytes(path, what="--vecnormalize", limit=MAX_DATA_BYTES)  # a FIFO or /dev/zero: refused
    try:
        obj = _StatsUnpickler(io.BytesIO(data)).load()
    except pickle.UnpicklingError as exc:
        raise ValueError(f"{where} holds {exc}, which VecNormalize statistics do not need: refused unread "
                         "(if you trust the file, load it with SB3's VecNormalize.load and wrap the model with "
                         "--policy module:attr)") from None
    except ValueError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged pickle of any kind is one line
        raise ValueError(f"{where} is not a VecNormalize file ({type(exc).__name__})") from None
    fields = obj.fields if isinstance(obj, _Record) else {}
    rms = fields.get("obs_rms")
    if not isinstance(rms, _Record):
        raise ValueError(f"{where} is not a VecNormalize file with observation statistics (obs_rms)")
    if fields.get("norm_obs") is False:
        raise ValueError(f"{where} does not normalise observations (norm_obs=False): leave --vecnormalize out")
    mean, var = rms.fields.get("mean"), rms.fields.get("var")
    clip, eps = fields.get("clip_obs", 10.0), fields.get("epsilon", 1e-8)
    if not (isinstance(mean, np.ndarray) and isinstance(var, np.ndarray) and mean.shape == var.shape == (obs_dim,)):
        shape = getattr(mean, "shape", None)
        raise ValueError(f"{where}: observation statistics of shape {shape}, the model reads {obs_dim} observations")
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(var)) and np.all(var >= 0)):
        raise ValueError(f"{where}: observation statistics must be finite with variances >= 0")
    if not all(isinstance(v, (int, float)) and math.isfinite(v) and v > 0 for v in (clip, eps)):
        raise ValueError(f"{where}: clip_obs and epsilon must be numbers > 0, got {clip!r}, {eps!r}")
    return VecNormStats(mean, var, clip_obs=clip, epsilon=eps)


def _box_equal(space: Any, rec: Mapping[str, Any]) -> bool:
    import gymnasium as gym

    return (isinstance(space, gym.spaces.Box) and tuple(space.shape) == rec["shape"]
            and str(space.dtype) == rec["dtype"]
            and np.array_equal(np.asarray(space.low, dtype=np.float64).reshape(-1), rec["low"])
            and np.array_equal(np.asarray(space.high, dtype=np.float64).reshape(-1), rec["high"]))


def match_env_ids(obs_space: Mapping[str, Any], act_space: Mapping[str, Any], *,
                  prefix: str = ID_PREFIX) -> list[tuple[str, float]]:
    """The registered ids named ``prefix*`` whose default env has these spaces, with its control period [s].

    Each id is made once with its defaults (one that cannot be made here, e.g. without its optional
    dependency, is skipped).
    """
    import warnings

    import gymnasium as gym

    import mecanum_env  # noqa: F401  (registers the ids)

    out = []
    for env_id in sorted(k for k in gym.registry if k.startswith(prefix)):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                env = gym.make(env_id)
        except Exception:  # noqa: BLE001 - an id that cannot be made here cannot have trained the model either
            continue
        try:
            if _box_equal(env.observation_space, obs_space) and _box_equal(env.action_space, act_space):
                out.append((env_id, float(getattr(env.unwrapped, "dt", math.nan))))
        finally:
            env.close()
    return out


class PlainSB3Policy:
    """A plain SB3 zip's deterministic actor on raw MecanumTrack-v0 observations (N, 19) → torques (N, 4).

    Args:
        actor: The rebuilt actor.
        kind: ``"actor-critic"`` (the mean clipped to [low, high]) or ``"sac"``/``"td3"`` (tanh, then
            rescaled from [-1, 1] to [low, high]), as SB3's ``predict`` does.
        low, high: The action space's bounds.
        normalize: The VecNormalize statistics, or None.
    """

    def __init__(self, actor: Any, *, kind: str, low: np.ndarray, high: np.ndarray,
                 normalize: VecNormStats | None = None) -> None:
        self.actor = actor
        self.kind = kind
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        self.normalize = normalize

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """SB3's ``predict``: actions (N, k) for observations (N, obs_dim), or (k,) for (obs_dim,)."""
        obs = np.asarray(observation, dtype=np.float64)
        batch = obs[None] if obs.ndim == 1 else obs
        if self.normalize is not None:
            batch = self.normalize(batch)
        a = self.actor(batch)
        if self.kind == "actor-critic":
            a = np.clip(a, self.low, self.high)
        else:
            a = self.low + 0.5 * (a + 1.0) * (self.high - self.low)
        return (a[0] if obs.ndim == 1 else a), None


def plain_entry(path: str | Path, *, vecnormalize: str | Path | None = None) -> Any:
    """The benchmark row of a plain SB3 zip (module docstring), every check done now.

    Raises:
        ValueError: One line naming the file.
    """
    from baselines.registry import PolicyEntry, check_label
    from mecanum_env import ENV_ID

    path = Path(path)
    rec = read_sb3_zip(path)
    obs, act = rec["observation_space"], rec["action_space"]
    matched = match_env_ids(obs, act)
    if not matched:
        raise ValueError(f"model {path}: no registered {ID_PREFIX}* id has its spaces (observations {obs['shape']} "
                         f"{obs['dtype']}, actions {act['shape']} in [{act['low'].min():g}, {act['high'].max():g}]); "
                         "train it on a registered id, or wrap it with --policy module:attr")
    ids = [m[0] for m in matched]
    if ENV_ID not in ids:
        raise ValueError(f"model {path} was trained on {', '.join(ids)} (matched by its spaces); the benchmark runs "
                         f"policies with {ENV_ID}'s spaces (its raw observations, wheel torques within its default "
                         "bound, every plant step): wrap it with --policy module:attr")
    trained_dt = dict(matched)[ENV_ID]
    stats = read_vecnormalize(vecnormalize, obs_dim=obs["shape"][0]) if vecnormalize is not None else None
    label = check_label(path.name, where=f"model {path}: its file name (the row's label)")

    def make(dt: float, overrides: Mapping[str, Any]) -> PlainSB3Policy:
        if abs(dt - trained_dt) > 1e-15:
            raise ValueError(f"model {path} acts every {trained_dt:g} s ({ENV_ID}'s step); the benchmark runs "
                             f"dt = {dt:g} s")
        return PlainSB3Policy(rec["actor"], kind=rec["kind"], low=act["low"], high=act["high"], normalize=stats)

    steps = rec["num_timesteps"]
    budget = {"method": f"{rec['algo']} (a plain SB3 zip)",
              "evaluations": f"{steps:,} agent steps" if steps is not None else "–",
              "robot_s": steps * trained_dt if steps is not None else None, "wall_s": None}
    info: dict[str, Any] = {"model": str(path), "env_id": ENV_ID, "sb3_policy": rec["kind"],
                            "activation": rec["activation"], "budget": budget}
    if vecnormalize is not None:
        from baselines.io import file_sha256

        info.update(vecnormalize=str(vecnormalize), vecnormalize_sha256=file_sha256(vecnormalize))
    return PolicyEntry(label, make, info)
