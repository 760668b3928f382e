"""A population of actors with one parameter vector per robot: the evolution-strategies learner's batch.

The parameter vector θ (P,) is laid out exactly as SB3's PPO actor: the hidden layers
``mlp_extractor.policy_net.{0, 2, ...}`` (weight (units, inputs) row-major, then bias) followed by the
output layer ``action_net`` (weight (actions, units), bias), so a learned θ is written into a PPO zip and
read back by :func:`train.actor.read_actor` like any trained PPO actor.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..actor import Actor

__all__ = ["ActorLayout", "PopulationActor"]


class ActorLayout:
    """The shapes of an MLP actor obs_dim → net_arch → action_dim, and θ ↔ layers.

    Args:
        obs_dim: Observation features D.
        net_arch: Hidden units per layer.
        action_dim: Actions A.
    """

    def __init__(self, obs_dim: int, net_arch: Sequence[int], action_dim: int) -> None:
        sizes = [int(obs_dim), *[int(u) for u in net_arch], int(action_dim)]
        if any(s < 1 for s in sizes):
            raise ValueError(f"layer sizes must be >= 1, got {sizes}")
        self.sizes = sizes
        self.shapes: list[tuple[tuple[int, int], tuple[int]]] = [((o, i), (o,)) for i, o in zip(sizes[:-1], sizes[1:])]

    @property
    def n_params(self) -> int:
        """P, the length of θ."""
        return sum(o * i + o for (o, i), _ in self.shapes)

    @property
    def state_keys(self) -> list[tuple[str, str]]:
        """(weight key, bias key) of each layer in SB3's PPO state dict, in θ's order."""
        n = len(self.shapes) - 1
        keys = [(f"mlp_extractor.policy_net.{2 * k}.weight", f"mlp_extractor.policy_net.{2 * k}.bias") for k in range(n)]
        return [*keys, ("action_net.weight", "action_net.bias")]

    def split(self, theta: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """The (weight, bias) of each layer of θ (..., P): weights (..., out, in), biases (..., out); views."""
        theta = np.asarray(theta)
        if theta.shape[-1] != self.n_params:
            raise ValueError(f"theta must have {self.n_params} parameters, got {theta.shape[-1]}")
        lead, out, k = theta.shape[:-1], [], 0
        for (o, i), _ in self.shapes:
            w = theta[..., k:k + o * i].reshape(*lead, o, i)
            k += o * i
            out.append((w, theta[..., k:k + o]))
            k += o
        return out

    def flatten(self, layers: Sequence[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        """θ (P,) float64 of (weight, bias) pairs shaped as :attr:`shapes`."""
        parts = []
        for (w, b), (ws, bs) in zip(layers, self.shapes, strict=True):
            w, b = np.asarray(w, dtype=np.float64), np.asarray(b, dtype=np.float64)
            if w.shape != ws or b.shape != bs:
                raise ValueError(f"layer shapes {w.shape}, {b.shape} are not {ws}, {bs}")
            parts += [w.ravel(), b.ravel()]
        return np.concatenate(parts)

    def actor(self, theta: np.ndarray) -> Actor:
        """The deterministic tanh :class:`train.actor.Actor` of one θ (P,): what the saved model runs."""
        layers = [(w.copy(), b.copy()) for w, b in self.split(np.asarray(theta, dtype=np.float64))]
        return Actor(layers[:-1], layers[-1], activation="tanh", squash=False)


class PopulationActor:
    """``predict`` for N robots, robot n running the tanh actor of its own θ_n (float64, unclipped:
    :class:`train.policy.AgentPolicy` clips to [-1, 1]).

    Args:
        layout: The actor's :class:`ActorLayout`.
        thetas: Parameters (N, P), one row per robot of the batch it is called on.
    """

    def __init__(self, layout: ActorLayout, thetas: np.ndarray) -> None:
        thetas = np.asarray(thetas, dtype=np.float64)
        if thetas.ndim != 2 or thetas.shape[1] != layout.n_params:
            raise ValueError(f"thetas must be (N, {layout.n_params}), got {thetas.shape}")
        self.layers = layout.split(thetas)
        self.n = thetas.shape[0]

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """Actions (N, A) for agent observations (N, D); every robot decides at the same steps."""
        x = np.asarray(observation, dtype=np.float64)
        if x.ndim != 2 or x.shape[0] != self.n:
            raise ValueError(f"a population of {self.n} actors needs observations (N={self.n}, D), got {x.shape}")
        for w, b in self.layers[:-1]:
            x = np.tanh(np.einsum("noi,ni->no", w, x) + b)
        w, b = self.layers[-1]
        return np.einsum("noi,ni->no", w, x) + b, None
