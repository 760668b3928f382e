"""SB3 algorithms set up for the residual: a zero residual at the start, and warm-up actions near it.

Residual mode starts *at* iPDSMC, not below it:

* the actor's last layer is zeroed (SAC/TD3 ``actor.mu``, PPO ``action_net``), so the
  deterministic residual is exactly 0 before the first update (tanh(0) = 0 for SAC and TD3);
* the exploration noise starts small: SAC's log-std head is zeroed with its bias at
  log(``init_std``), PPO's state-independent log-std is log(``init_std``), TD3 adds Gaussian
  action noise of std ``init_std``; with SAC's automatic entropy tuning (target −dim(A)) an
  initial std of 0.1 is already near the target entropy;
* the critic learns first: for ``actor_delay`` gradient steps the actor's learning rate is 0
  (SAC/TD3), so the actor does not chase the gradient of an untrained critic away from 0 (without
  it, a few hundred updates took the residual to its bounds and doubled the error);
* warm-up (the first ``learning_starts`` steps, before any update) samples the *policy*, i.e. a
  residual of about ±``init_std`` around 0, instead of SB3's uniform random actions over the
  whole budget, which would hand the replay buffer episodes of iPDSMC plus large random
  torques (the trap noted in docs/rl.md).

Direct (from-scratch) mode uses SB3's defaults: standard initialisation and uniform warm-up.

The *vanishing* residual (``vanishing=True``, SAC): the actor's mean is μ(o) − μ(o₀), o₀ the same
observation with the tracking-error features (:data:`train.residual.ERROR_FEATURES`) zeroed, so the
deterministic residual tanh(μ(o) − μ(o₀)) is exactly 0 whenever the tracking error is: zero error is an
equilibrium of base + residual, and the residual cannot hold the steady-state offset that an
unobserved bias leaves under the base's weak reaching term near the sliding surface (docs/rl.md).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.logger import HumanOutputFormat, Logger
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.common.vec_env import VecEnv
from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN, Actor, SACPolicy

from .algo_table import ALGOS, algo_names, algo_spec

__all__ = ["PolicyWarmupSAC", "PolicyWarmupTD3", "VanishingActor", "VanishingSACPolicy",
           "build_ppo", "build_sac", "build_td3", "make_model", "zero_init", "zero_init_ppo", "zero_init_sac",
           "zero_init_td3"]



def __getattr__(name: str) -> Any:
    # DEFAULT_HYPERPARAMS: the per-algorithm defaults of the table, read on each access
    if name == "DEFAULT_HYPERPARAMS":
        return {algo: dict(ALGOS[algo].hyperparams) for algo in algo_names()}
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class VanishingActor(Actor):
    """SAC's actor with the mean μ(o) − μ(o₀), o₀ = o with the features ``zero_features`` zeroed.

    The deterministic action tanh(μ(o) − μ(o₀)) is exactly 0 wherever those features are 0; the
    log-std head still reads o. Costs a second pass of the actor's layers.
    """

    def __init__(self, *args: Any, zero_features: Sequence[int] = (), **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        dim = int(np.prod(self.observation_space.shape))
        idx = [int(i) for i in zero_features]
        if not idx or any(not 0 <= i < dim for i in idx):
            raise ValueError(f"zero_features must be a non-empty list of indices in [0, {dim}), got {list(zero_features)}")
        keep = th.ones(dim)
        keep[idx] = 0.0
        self.zero_features = tuple(idx)
        self.register_buffer("keep", keep, persistent=False)

    def get_action_dist_params(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor, dict[str, th.Tensor]]:
        latent = self.latent_pi(self.extract_features(obs, self.features_extractor))
        latent0 = self.latent_pi(self.extract_features(obs * self.keep, self.features_extractor))
        mean = self.mu(latent) - self.mu(latent0)
        if self.use_sde:
            return mean, self.log_std, dict(latent_sde=latent)
        log_std = th.clamp(self.log_std(latent), LOG_STD_MIN, LOG_STD_MAX)  # type: ignore[operator]
        return mean, log_std, {}


class VanishingSACPolicy(SACPolicy):
    """SAC's policy with a :class:`VanishingActor` (``zero_features`` is saved with the model)."""

    def __init__(self, *args: Any, zero_features: Sequence[int] = (), **kwargs: Any) -> None:
        object.__setattr__(self, "_zero_features", tuple(int(i) for i in zero_features))
        super().__init__(*args, **kwargs)

    def make_actor(self, features_extractor: Any = None) -> Actor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        return VanishingActor(**actor_kwargs, zero_features=self._zero_features).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return {**super()._get_constructor_parameters(), "zero_features": list(self._zero_features)}


class _PolicyWarmup:
    """Warm-up actions from the policy (plus its noise) instead of uniform random ones, and a
    critic burn-in: the actor's learning rate is 0 for the first ``actor_delay`` gradient steps."""

    warmup = "uniform"
    actor_delay = 0

    def _update_learning_rate(self, optimizers: Any) -> None:
        super()._update_learning_rate(optimizers)  # type: ignore[misc]
        if self._n_updates < self.actor_delay:  # type: ignore[attr-defined]
            for group in self.actor.optimizer.param_groups:  # type: ignore[attr-defined]
                group["lr"] = 0.0

    def _sample_action(self, learning_starts: int, action_noise: Any = None, n_envs: int = 1):
        if self.warmup == "policy":
            learning_starts = 0  # the policy acts from the first step; updates still wait for learning_starts
        return super()._sample_action(learning_starts, action_noise, n_envs)  # type: ignore[misc]

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "warmup", "actor_delay"]  # type: ignore[misc]


class PolicyWarmupSAC(_PolicyWarmup, SAC):
    """SAC whose warm-up may sample the policy (saved and loaded as a plain SAC)."""


class PolicyWarmupTD3(_PolicyWarmup, TD3):
    """TD3 whose warm-up may sample the policy (saved and loaded as a plain TD3)."""


def zero_init(model: Any, init_std: float) -> None:
    """Zero the actor's output layer (deterministic action 0) and set the initial exploration std."""
    for spec in ALGOS.values():
        if spec.zero_init is not None and isinstance(model, spec.resolved("sb3_class")):
            with th.no_grad():
                spec.resolved("zero_init")(model, math.log(init_std))
            return
    raise ValueError(f"zero_init does not know {type(model).__name__}")


def zero_init_sac(model: SAC, log_std: float) -> None:
    """SAC: ``actor.mu`` zeroed, the log-std head zeroed with its bias at ``log_std``."""
    model.actor.mu.weight.zero_()
    model.actor.mu.bias.zero_()
    model.actor.log_std.weight.zero_()
    model.actor.log_std.bias.fill_(log_std)


def zero_init_td3(model: TD3, log_std: float) -> None:
    """TD3: the last layer of ``actor.mu`` zeroed (its noise is the action noise of :func:`build_td3`)."""
    del log_std
    last = [m for m in model.actor.mu if isinstance(m, th.nn.Linear)][-1]
    last.weight.zero_()
    last.bias.zero_()
    model.actor_target.load_state_dict(model.actor.state_dict())


def zero_init_ppo(model: PPO, log_std: float) -> None:
    """PPO: ``action_net`` zeroed, the state-independent log-std at ``log_std``."""
    model.policy.action_net.weight.zero_()
    model.policy.action_net.bias.zero_()
    model.policy.log_std.fill_(log_std)


def build_sac(env: VecEnv, *, arch: list[int], residual: bool, init_std: float, vanishing: bool,
              common: Mapping[str, Any], hyperparams: Mapping[str, Any]) -> PolicyWarmupSAC:
    """SAC with policy warm-up; with ``vanishing``, the :class:`VanishingSACPolicy`."""
    del residual, init_std
    if vanishing:
        from .features import ERROR_FEATURES

        return PolicyWarmupSAC(VanishingSACPolicy, env, **common, **hyperparams,
                               policy_kwargs=dict(net_arch=arch, zero_features=list(ERROR_FEATURES)))
    return PolicyWarmupSAC("MlpPolicy", env, policy_kwargs=dict(net_arch=arch), **common, **hyperparams)


def build_td3(env: VecEnv, *, arch: list[int], residual: bool, init_std: float, vanishing: bool,
              common: Mapping[str, Any], hyperparams: Mapping[str, Any]) -> PolicyWarmupTD3:
    """TD3 with policy warm-up and Gaussian action noise of std ``init_std`` (0.1 outside residual mode)."""
    del vanishing
    k = env.action_space.shape[0]
    noise = NormalActionNoise(np.zeros(k), np.full(k, init_std if residual else 0.1))
    return PolicyWarmupTD3("MlpPolicy", env, policy_kwargs=dict(net_arch=arch), action_noise=noise,
                           **common, **hyperparams)


def build_ppo(env: VecEnv, *, arch: list[int], residual: bool, init_std: float, vanishing: bool,
              common: Mapping[str, Any], hyperparams: Mapping[str, Any]) -> PPO:
    """PPO with separate actor and critic layers; in residual mode its log-std starts at log(``init_std``)."""
    del vanishing
    pk: dict[str, Any] = dict(net_arch=dict(pi=arch, vf=arch))
    if residual:
        pk["log_std_init"] = math.log(init_std)
    return PPO("MlpPolicy", env, policy_kwargs=pk, **common, **hyperparams)


def make_model(algo: str, env: VecEnv, *, seed: int, residual: bool, net_arch: Sequence[int] = (128, 128),
               init_std: float = 0.1, warmup: str | None = None, actor_delay: int | None = None,
               vanishing: bool = False, tensorboard_log: str | None = None,
               device: str = "cpu", verbose: int = 0, overrides: Mapping[str, Any] | None = None) -> Any:
    """An SB3 model for the agent env.

    Args:
        algo: A name in :data:`train.algo_table.ALGOS` (``"sac"``, ``"td3"``, ``"ppo"``).
        env: The training VecEnv (actions in [-1, 1]^k).
        seed: Seeds torch, numpy, the action space and the env (SB3's ``seed``).
        residual: Zero-initialise the actor and start with ``init_std`` noise (see the module docstring).
        net_arch: Hidden layers of actor and critic.
        init_std: Initial exploration std (in the [-1, 1] action units) in residual mode.
        warmup: ``"policy"`` or ``"uniform"`` warm-up actions (SAC/TD3); default policy iff residual.
        actor_delay: Gradient steps before the actor learns (SAC/TD3); default 3000 if residual, else 0.
        vanishing: SAC residual only: the :class:`VanishingSACPolicy` (zero residual at zero error).
        tensorboard_log: TensorBoard folder, or None: then nothing is written (SB3's stdout log with
            ``verbose`` >= 1), and no empty log folder is made in the system temp folder.
        overrides: Hyperparameters over :data:`DEFAULT_HYPERPARAMS`.
    """
    spec = algo_spec(algo)
    if spec.build is None:
        raise ValueError(f"algorithm {algo!r} is not built by make_model; valid: {list(algo_names())}")
    if not init_std > 0:
        raise ValueError(f"init_std must be > 0, got {init_std}")
    warmup = warmup or ("policy" if residual else "uniform")
    if warmup not in ("policy", "uniform"):
        raise ValueError(f"warmup must be 'policy' or 'uniform', got {warmup!r}")
    hp = dict(spec.hyperparams)
    hp.update(dict(overrides or {}))
    arch = list(int(x) for x in net_arch)
    common = dict(seed=seed, device=device, verbose=verbose, tensorboard_log=tensorboard_log)
    if vanishing and not (algo == "sac" and residual):
        raise ValueError(f"vanishing needs algo 'sac' in residual mode, got algo {algo!r}, residual={residual}")
    model = spec.resolved("build")(env, arch=arch, residual=residual, init_std=init_std, vanishing=vanishing,
                                   common=common, hyperparams=hp)
    if spec.off_policy:
        model.warmup = warmup
        model.actor_delay = int((3000 if residual else 0) if actor_delay is None else actor_delay)
    if residual:
        zero_init(model, init_std)
    if tensorboard_log is None:
        # SB3's own logger without a log folder makes an empty one in the system temp folder at every
        # learn() (its configure(None)); the caller chose no folder, so none is made
        model.set_logger(Logger(folder=None, output_formats=[HumanOutputFormat(sys.stdout)] if verbose >= 1 else []))
    return model
