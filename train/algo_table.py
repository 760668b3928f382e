"""The algorithm table: one :class:`AlgoSpec` per SB3 algorithm ``mecanum-train`` trains (after rl-zoo3's ``ALGOS``).

``make_model`` builds a model with its spec's builder and hyperparameters, zero-initialises it with its
spec's ``zero_init``, the CLI offers the names it can build and passes each its own hyperparameters, and
the model loader (:mod:`train.actor`) reads the actor's layout from it (``es`` too, whose models
:mod:`train.es` writes). A new algorithm is its builder and
zero-init functions plus one :func:`register_algo` call. Builders and zero-init functions are named as
``"module:attribute"`` and resolved on first use, so reading the table imports neither torch nor SB3.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from baselines.controller_registry import resolve

__all__ = ["ALGOS", "AlgoSpec", "algo_names", "algo_spec", "register_algo", "unregister_algo"]


@dataclass(frozen=True)
class AlgoSpec:
    """How ``mecanum-train`` builds, initialises and reloads one algorithm.

    Args:
        name: ``--algo`` and the sidecar's ``algo``.
        sb3_class: The SB3 class (``"module:attribute"``) its models are instances of.
        build: ``(env, *, arch, residual, init_std, vanishing, common, hyperparams) -> model``
            (``"module:attribute"``); ``common`` holds seed, device, verbose, tensorboard_log. None:
            ``mecanum-train`` does not train it, another trainer writes its models (``es``:
            :mod:`train.es`) and the loader reads them.
        zero_init: ``(model, log_std) -> None``: zero the actor's output layer, set the initial
            exploration log-std (``"module:attribute"``; None without ``build``).
        hyperparams: Its defaults (``mecanum-train`` flags override those it has; it is passed no other).
        off_policy: It learns from a replay buffer: warm-up actions and the actor delay apply.
        activation: SB3's default activation of its actor (``"tanh"``, ``"relu"``).
        hidden_prefix: Where SB3's policy state dict keeps the actor's hidden layers (an
            ``nn.Sequential`` of (Linear, activation)).
        output_layer: Where it keeps the actor's output layer; None: it is the Linear after the
            hidden layers in the same ``nn.Sequential`` (TD3's ``actor.mu``).
        squash: Its deterministic action is tanh-squashed.
    """

    name: str
    sb3_class: str
    build: Callable[..., Any] | str | None
    zero_init: Callable[[Any, float], None] | str | None
    hyperparams: Mapping[str, Any]
    off_policy: bool
    activation: str
    hidden_prefix: str
    output_layer: str | None
    squash: bool
    _resolved: dict[str, Any] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "hyperparams", MappingProxyType(dict(self.hyperparams)))

    def resolved(self, what: str) -> Any:
        """The attribute ``what`` (``"sb3_class"``, ``"build"``, ``"zero_init"``), its reference resolved."""
        if what not in self._resolved:
            self._resolved[what] = resolve(getattr(self, what))
        return self._resolved[what]


#: The registered algorithms by name (registration order is ``--algo``'s).
ALGOS: dict[str, AlgoSpec] = {}


def register_algo(spec: AlgoSpec) -> AlgoSpec:
    """Add ``spec`` to :data:`ALGOS`.

    Raises:
        ValueError: It is not an :class:`AlgoSpec`, or its name is already registered.
    """
    if not isinstance(spec, AlgoSpec):
        raise ValueError(f"spec must be an AlgoSpec, got {type(spec).__name__}")
    if spec.name in ALGOS:
        raise ValueError(f"algorithm {spec.name!r} is already registered")
    ALGOS[spec.name] = spec
    return spec


def unregister_algo(name: str) -> AlgoSpec:
    """Remove and return the spec registered as ``name``.

    Raises:
        ValueError: No algorithm of that name is registered.
    """
    return ALGOS.pop(algo_spec(name).name)


def algo_spec(name: Any) -> AlgoSpec:
    """The spec of ``name``, or a one-line error naming the registered algorithms."""
    if not isinstance(name, str) or name not in ALGOS:
        raise ValueError(f"unknown algorithm {str(name)[:60]!r}; valid: {list(ALGOS)}")
    return ALGOS[name]


def algo_names() -> tuple[str, ...]:
    """The algorithms ``mecanum-train`` trains (those with a ``build``), in registration order."""
    return tuple(name for name, spec in ALGOS.items() if spec.build is not None)


_OFF_POLICY = dict(learning_rate=3e-4, buffer_size=300_000, batch_size=256, gamma=0.98, tau=0.005, train_freq=1,
                   gradient_steps=2, learning_starts=2_000)
register_algo(AlgoSpec("sac", "stable_baselines3:SAC", "train.algos:build_sac", "train.algos:zero_init_sac",
                       dict(_OFF_POLICY, ent_coef="auto"), off_policy=True, activation="relu",
                       hidden_prefix="actor.latent_pi", output_layer="actor.mu", squash=True))
register_algo(AlgoSpec("td3", "stable_baselines3:TD3", "train.algos:build_td3", "train.algos:zero_init_td3",
                       _OFF_POLICY, off_policy=True, activation="relu", hidden_prefix="actor.mu", output_layer=None, squash=True))
register_algo(AlgoSpec("ppo", "stable_baselines3:PPO", "train.algos:build_ppo", "train.algos:zero_init_ppo",
                       dict(learning_rate=3e-4, n_steps=256, batch_size=256, n_epochs=10, gamma=0.98,
                            gae_lambda=0.95, clip_range=0.2, ent_coef=0.0),
                       off_policy=False, activation="tanh", hidden_prefix="mlp_extractor.policy_net",
                       output_layer="action_net", squash=False))
# evolution strategies (train.es) write their weights into a PPO model: read like PPO's, not trained here
register_algo(AlgoSpec("es", "stable_baselines3:PPO", None, None, {}, off_policy=False, activation="tanh",
                       hidden_prefix="mlp_extractor.policy_net", output_layer="action_net", squash=False))
