"""A trained agent's deterministic actor, rebuilt from plain weights and JSON: nothing executable is read.

An SB3 ``.zip`` holds pickled Python objects (its ``data`` entry) beside the network's state dict
(``policy.pth``). :func:`read_actor` reads only ``policy.pth``, through ``torch.load(weights_only=True)``
(torch's restricted unpickler: tensors and containers, no code), and rebuilds the actor from the
model's JSON sidecar (:func:`network_spec`: algorithm, hidden layers, activation, the vanishing
residual's zeroed features). ``data`` is never opened, so a shared model folder cannot run code.

The rebuilt :class:`Actor` runs in float64 with a fixed summation order: each layer is
``b + x[:, 0]·W[:, 0] + x[:, 1]·W[:, 1] + …`` accumulated in that order with elementwise numpy
operations (each an IEEE-754 correctly rounded multiply or add, never a BLAS kernel, whose blocking
and FMA use depend on the CPU), and ``tanh`` is computed from ``+ − × ÷`` and ``ldexp`` alone
(:func:`det_tanh`), not by a libm or SIMD routine that differs between machines. The same weights and
observations give the same bits on every IEEE-754 machine, so the benchmark's RL rows are
reproducible across CPUs. The float32 torch network SB3 runs differs from it by rounding only
(``tests/test_model_trust.py`` measures the difference on the shipped models).
"""

from __future__ import annotations

import io
import math
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["ACTIVATIONS", "MAX_WEIGHTS_BYTES", "Actor", "det_tanh", "network_record", "network_spec", "read_actor",
           "read_weights", "with_weights"]

#: Activations the actor can rebuild (SB3's defaults: tanh for PPO, ReLU for SAC and TD3).
ACTIVATIONS: tuple[str, ...] = ("tanh", "relu")


def __getattr__(name: str) -> Any:
    # DEFAULT_ACTIVATION: SB3's default activation of each algorithm's actor, from the algorithm table
    if name == "DEFAULT_ACTIVATION":
        from .algo_table import ALGOS

        return {algo: spec.activation for algo, spec in ALGOS.items()}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
#: The largest ``policy.pth`` read (the shipped ones are 52-412 kB): a larger one is refused unread.
MAX_WEIGHTS_BYTES = 256 * 2**20
#: The most hidden layers and units per layer a sidecar may name.
MAX_LAYERS, MAX_UNITS = 16, 4096

_LN2_HI = 6.93147180369123816490e-01  # fdlibm's split of ln 2: k·_LN2_HI is exact for |k| < 2^20
_LN2_LO = 1.90821492927058770002e-10
_INV_FACT = tuple(1.0 / math.factorial(n) for n in range(15))


def _expm1_nonneg(y: np.ndarray) -> np.ndarray:
    """exp(y) − 1 for y in [0, 40] from ``+ − ×`` and ``ldexp`` only (a few ulp; the same bits everywhere).

    y = k·ln 2 + r with |r| ≤ ln 2 / 2, e^r − 1 = p(r) by its Taylor polynomial to r¹⁴ (truncation
    < 1e-18 relative), and e^y − 1 = 2^k·p(r) + (2^k − 1), both terms exact-scaled, no cancellation.
    """
    k = np.rint(y * (1.0 / math.log(2.0)))
    r = (y - k * _LN2_HI) - k * _LN2_LO
    p = np.full_like(r, _INV_FACT[14])
    for n in range(13, 0, -1):
        p = p * r + _INV_FACT[n]
    p = p * r
    ki = np.where(np.isnan(k), 0.0, k).astype(np.int64)  # NaN stays NaN through p
    return np.ldexp(p, ki) + (np.ldexp(1.0, ki) - 1.0)


def det_tanh(x: np.ndarray) -> np.ndarray:
    """tanh of a float64 array, bit-identical on every IEEE-754 machine (within 4 ulp of the exact value).

    tanh|x| = e / (e + 2) with e = expm1(2|x|), which keeps the relative accuracy near 0; |x| ≥ 20
    gives 1 (1 − tanh 20 < 2⁻⁵⁶). NaN stays NaN.
    """
    x = np.asarray(x, dtype=np.float64)
    e = _expm1_nonneg(2.0 * np.minimum(np.abs(x), 20.0))
    return np.copysign(e / (e + 2.0), x)


def _relu(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0.0)


_ACT = {"tanh": det_tanh, "relu": _relu}


class _Dense:
    """y = b + Σ_k x[:, k]·W[:, k], accumulated in the order k = 0, 1, … (float64)."""

    def __init__(self, weight: np.ndarray, bias: np.ndarray) -> None:
        self.wt = np.ascontiguousarray(np.asarray(weight, dtype=np.float64).T)  # (in, out)
        self.b = np.asarray(bias, dtype=np.float64).copy()

    @property
    def shape(self) -> tuple[int, int]:
        """(inputs, outputs)."""
        return self.wt.shape[0], self.wt.shape[1]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        out = np.empty((x.shape[0], self.wt.shape[1]))
        out[:] = self.b
        tmp = np.empty_like(out)
        for k in range(self.wt.shape[0]):
            np.multiply(x[:, k : k + 1], self.wt[k], out=tmp)
            np.add(out, tmp, out=out)
        return out


class Actor:
    """The deterministic action of a trained SB3 actor, in float64 (module docstring).

    Args:
        hidden: The hidden layers, as (weight (out, in), bias (out,)) pairs.
        output: The output layer (weight (k, h), bias (k,)).
        activation: ``"tanh"`` or ``"relu"`` after each hidden layer.
        squash: tanh on the output (SAC's and TD3's bounded actions); without it (PPO) :meth:`predict`
            clips the mean to the action space [-1, 1], as SB3's ``predict`` does.
        zero_features: The vanishing residual's features: the output is computed as
            head(o) − head(o with these zeroed) before the squash (``train.algos.VanishingActor``).

    Attributes:
        obs_dim: Observation size it reads.
        action_dim: Action size k.
    """

    def __init__(self, hidden: Sequence[tuple[np.ndarray, np.ndarray]], output: tuple[np.ndarray, np.ndarray], *,
                 activation: str, squash: bool, zero_features: Sequence[int] | None = None) -> None:
        if activation not in _ACT:
            raise ValueError(f"activation must be one of {list(ACTIVATIONS)}, got {activation!r}")
        self.layers = [_Dense(w, b) for w, b in hidden]
        self.head = _Dense(*output)
        sizes = [layer.shape for layer in (*self.layers, self.head)]
        for (_, n_out), (n_in, _) in zip(sizes, sizes[1:]):
            if n_out != n_in:
                raise ValueError(f"layer sizes do not chain: {sizes}")
        self.activation = activation
        self.squash = bool(squash)
        self.obs_dim = sizes[0][0]
        self.action_dim = sizes[-1][1]
        self.keep: np.ndarray | None = None
        if zero_features:
            idx = [int(i) for i in zero_features]
            if any(not 0 <= i < self.obs_dim for i in idx):
                raise ValueError(f"zero_features must be indices in [0, {self.obs_dim}), got {list(zero_features)}")
            self.keep = np.ones(self.obs_dim)
            self.keep[idx] = 0.0

    def _mean(self, x: np.ndarray) -> np.ndarray:
        act = _ACT[self.activation]
        for layer in self.layers:
            x = act(layer(x))
        return self.head(x)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Actions (N, k) float64 for observations (N, obs_dim) (converted to float64)."""
        x = np.asarray(obs, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.obs_dim:
            raise ValueError(f"observation must have shape (N, {self.obs_dim}), got {x.shape}")
        mean = self._mean(x)
        if self.keep is not None:
            mean = mean - self._mean(x * self.keep)
        return det_tanh(mean) if self.squash else mean

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """SB3's ``predict``: actions (N, k) in [-1, 1] for observations (N, obs_dim), or (k,) for (obs_dim,)."""
        if deterministic is not True:
            raise ValueError("deterministic must be True: the rebuilt actor has no exploration noise")
        obs = np.asarray(observation)
        act = self(obs[None] if obs.ndim == 1 else obs)
        act = act if self.squash else np.clip(act, -1.0, 1.0)
        return (act[0] if obs.ndim == 1 else act), None

    def __repr__(self) -> str:
        sizes = [layer.shape[1] for layer in self.layers]
        return (f"Actor(obs_dim={self.obs_dim}, hidden={sizes}, action_dim={self.action_dim}, "
                f"activation={self.activation!r}, squash={self.squash}, vanishing={self.keep is not None})")


def network_record(model: Any) -> dict[str, Any]:
    """What :func:`network_spec` needs of a live SB3 model, for its sidecar's ``network`` entry.

    Returns:
        ``{"activation": name, "net_arch": [units...], "zero_features": [indices] or None}``.
    """
    import torch as th

    from .algo_table import ALGOS

    spec = next((a for a in ALGOS.values() if a.build is not None and isinstance(model, a.resolved("sb3_class"))), None)
    if spec is None:
        raise ValueError(f"network_record does not know {type(model).__name__}")
    net = list(model.policy.get_submodule(spec.hidden_prefix))
    linear = [i for i, m in enumerate(net) if isinstance(m, th.nn.Linear)]
    at = linear if spec.output_layer is not None else linear[:-1]  # else the last Linear is the output
    acts = {type(net[i + 1]).__name__.lower() for i in at}
    if len(acts) > 1 or not acts <= set(ACTIVATIONS):
        raise ValueError(f"cannot record the activation(s) {sorted(acts)}; valid: {list(ACTIVATIONS)}")
    zero = getattr(getattr(model, "actor", None), "zero_features", None)
    return {"activation": acts.pop() if acts else spec.activation,
            "net_arch": [int(net[i].out_features) for i in at],
            "zero_features": [int(i) for i in zero] if zero else None}


def network_spec(meta: Mapping[str, Any], *, where: str = "model config") -> dict[str, Any]:
    """The actor's structure from a sidecar: ``{"algo", "activation", "net_arch", "zero_features"}``.

    Read from the sidecar's ``network`` entry (``mecanum-train`` writes it, :func:`network_record`);
    a sidecar written before it existed gets what ``train.algos.make_model`` built then: SB3's default
    activation of the algorithm, ``training.net_arch``, and :data:`train.residual.ERROR_FEATURES` if
    ``training.vanishing``. The weights' shapes are checked against it by :func:`read_actor`.

    Raises:
        ValueError: One line naming ``where`` and the key, for a missing or malformed entry.
    """
    from .features import ERROR_FEATURES

    from .algo_table import ALGOS

    algo = meta.get("algo")
    if not isinstance(algo, str) or algo not in ALGOS:
        raise ValueError(f"{where}: key 'algo' must be one of {list(ALGOS)}, got {_short(algo)}")
    training = meta.get("training", {})
    if not isinstance(training, Mapping):
        raise ValueError(f"{where}: key 'training' must be an object, got {_short(training)}")
    net = meta.get("network")
    if net is None:
        vanishing = training.get("vanishing", False)
        if not isinstance(vanishing, bool) and vanishing is not None:
            raise ValueError(f"{where}: key 'training.vanishing' must be true or false, got {_short(vanishing)}")
        net = {"activation": ALGOS[algo].activation, "net_arch": training.get("net_arch"),
               "zero_features": list(ERROR_FEATURES) if vanishing else None}
    elif not isinstance(net, Mapping):
        raise ValueError(f"{where}: key 'network' must be an object, got {_short(net)}")
    act = net.get("activation")
    if act not in ACTIVATIONS:
        raise ValueError(f"{where}: key 'network.activation' must be one of {list(ACTIVATIONS)}, got {_short(act)}")
    arch = net.get("net_arch")
    if (not isinstance(arch, list) or len(arch) > MAX_LAYERS
            or not all(type(u) is int and 1 <= u <= MAX_UNITS for u in arch)):
        raise ValueError(f"{where}: key 'net_arch' must be a list of at most {MAX_LAYERS} integers in "
                         f"[1, {MAX_UNITS}], got {_short(arch)}")
    zero = net.get("zero_features")
    if zero is not None and (not isinstance(zero, list) or not zero or len(zero) > MAX_UNITS
                             or not all(type(i) is int and 0 <= i < MAX_UNITS for i in zero)):
        raise ValueError(f"{where}: key 'network.zero_features' must be null or a non-empty list of "
                         f"feature indices, got {_short(zero)}")
    if zero is not None and algo != "sac":
        raise ValueError(f"{where}: key 'network.zero_features' is for algo 'sac' only, got algo {algo!r}")
    return {"algo": algo, "activation": act, "net_arch": list(arch), "zero_features": zero}


def _short(value: Any, limit: int = 60) -> str:
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def read_weights(path: str | Path) -> dict[str, Any]:
    """``policy.pth`` of an SB3 zip: {name: torch tensor}, through torch's weights-only unpickler.

    Raises:
        ValueError: One line naming the file, for a damaged zip or entry, or one over
            :data:`MAX_WEIGHTS_BYTES`.
    """
    import torch as th

    path = Path(path)
    try:
        with zipfile.ZipFile(path) as z:
            info = z.getinfo("policy.pth")
            if info.file_size > MAX_WEIGHTS_BYTES:
                raise ValueError(f"its policy.pth is {info.file_size} bytes, more than {MAX_WEIGHTS_BYTES}")
            raw = z.read(info)
        state = th.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except ValueError as exc:
        raise ValueError(f"cannot read the weights of model {path}: {exc}") from None
    except Exception as exc:  # a damaged zip or state dict is one line, not a traceback
        msg = str(exc).splitlines()[0] if str(exc) else ""
        raise ValueError(f"cannot read the weights of model {path}: {type(exc).__name__}: {msg}") from None
    if not isinstance(state, Mapping) or not all(isinstance(k, str) and isinstance(v, th.Tensor)
                                                 for k, v in state.items()):
        raise ValueError(f"cannot read the weights of model {path}: policy.pth is not a state dict of tensors")
    return dict(state)


def with_weights(path: str | Path, state: Mapping[str, Any]) -> bytes:
    """The bytes of SB3 zip ``path`` with its ``policy.pth`` replaced by ``state`` (``torch.save``).

    Every other entry (``data`` included) is copied as bytes, unread, so the result is still a
    zip SB3 can load, and nothing in it was unpickled here.
    """
    import torch as th

    pth = io.BytesIO()
    th.save(dict(state), pth)
    out = io.BytesIO()
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            dst.writestr(info, pth.getvalue() if info.filename == "policy.pth" else src.read(info))
    return out.getvalue()


def _sequential(state: Mapping[str, np.ndarray], prefix: str, n: int, path: Path) -> list[tuple[np.ndarray, np.ndarray]]:
    """The first ``n`` Linear layers of an ``nn.Sequential`` of (Linear, activation) pairs under ``prefix``."""
    layers = []
    for i in range(n):
        w, b = state.get(f"{prefix}.{2 * i}.weight"), state.get(f"{prefix}.{2 * i}.bias")
        if w is None or b is None or w.ndim != 2 or b.shape != (w.shape[0],):
            raise ValueError(f"model {path}: policy.pth has no layer {prefix}.{2 * i} of the sidecar's net_arch")
        layers.append((w, b))
    return layers


def hidden_prefix(algo: str) -> str:
    """Where SB3's state dict keeps the actor's hidden layers (an ``nn.Sequential`` of (Linear, activation))."""
    from .algo_table import algo_spec

    return algo_spec(algo).hidden_prefix


def read_actor(path: str | Path, spec: Mapping[str, Any], *, obs_dim: int, action_dim: int) -> Actor:
    """The deterministic actor of the SB3 zip ``path`` with the structure ``spec`` (:func:`network_spec`).

    Reads only ``policy.pth`` (weights-only); the sizes must match ``spec``, ``obs_dim`` and ``action_dim``.

    Raises:
        ValueError: One line naming the file, for a damaged zip, a missing layer or a size mismatch.
    """
    from .algo_table import algo_spec

    path = Path(path)
    state = {k: v.detach().cpu().double().numpy() for k, v in read_weights(path).items()}
    algo, arch = spec["algo"], spec["net_arch"]
    n = len(arch)
    layout = algo_spec(algo)
    hidden = _sequential(state, layout.hidden_prefix, n, path)
    # the output layer, and the key a layer beyond the sidecar's net_arch would have
    if layout.output_layer is not None:
        out = (f"{layout.output_layer}.weight", f"{layout.output_layer}.bias")
        extra = f"{layout.hidden_prefix}.{2 * n}.weight"
    else:  # (Linear, act)*n + Linear + Tanh in one nn.Sequential
        out = (f"{layout.hidden_prefix}.{2 * n}.weight", f"{layout.hidden_prefix}.{2 * n}.bias")
        extra = f"{layout.hidden_prefix}.{2 * n + 2}.weight"
    if extra in state:
        raise ValueError(f"model {path}: policy.pth has more hidden layers than the sidecar's net_arch {list(arch)}")
    if out[0] not in state or out[1] not in state:
        raise ValueError(f"model {path}: policy.pth has no output layer {out[0].rsplit('.', 1)[0]}")
    if [w.shape[0] for w, _ in hidden] != list(arch):
        raise ValueError(f"model {path}: hidden layers {[w.shape[0] for w, _ in hidden]} are not the sidecar's "
                         f"net_arch {list(arch)}")
    try:
        actor = Actor(hidden, (state[out[0]], state[out[1]]), activation=spec["activation"],
                      squash=layout.squash, zero_features=spec.get("zero_features"))
    except ValueError as exc:
        raise ValueError(f"model {path}: {exc}") from None
    if (actor.obs_dim, actor.action_dim) != (obs_dim, action_dim):
        raise ValueError(f"model {path}: the network maps {actor.obs_dim} observations to {actor.action_dim} "
                         f"actions, its agent config {obs_dim} to {action_dim}")
    return actor
