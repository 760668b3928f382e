"""Trained agents as policies on the raw MecanumTrack-v0 observation: what the benchmark loads.

:func:`load_policy` reads a model saved by ``mecanum-train`` (``<name>.zip`` plus its config
``<name>.json``) and returns an :class:`AgentPolicy`: SB3's ``predict`` on the env's observation
batch (N, 19) → wheel torques (N, 4). Inside, it runs exactly what the training wrapper runs
(:class:`train.residual.AgentCore`): iPDSMC on every call (1 kHz) and the agent every ``period``
calls, on the agent observation of :func:`train.residual.agent_observation`, the action held in
between.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mecanum_env.observation import OBS_DIM

from .residual import AgentConfig, AgentCore

__all__ = ["ALGOS", "AgentPolicy", "algo_class", "config_path", "default_label", "load_policy"]

ALGOS: tuple[str, ...] = ("sac", "td3", "ppo")


def algo_class(name: str) -> type:
    """The SB3 class of an algorithm name."""
    from stable_baselines3 import PPO, SAC, TD3

    classes = {"sac": SAC, "td3": TD3, "ppo": PPO}
    if name not in classes:
        raise ValueError(f"unknown algorithm {name!r}; valid: {list(classes)}")
    return classes[name]


def default_label(config: AgentConfig, algo: str, gains_source: str = "paper") -> str:
    """The benchmark label of a model: "iPDSMC + residual SAC" or "SAC (from scratch)"."""
    name = algo.upper()
    if config.mode == "direct":
        return f"{name} (from scratch)"
    base = "iPDSMC" if gains_source == "paper" else "iPDSMC (tuned)"
    return f"{base} + residual {name}"


def config_path(model_path: str | Path) -> Path:
    """``<name>.json`` next to ``<name>.zip``."""
    p = Path(model_path)
    return p.with_name(p.name[:-4] + ".json") if p.name.endswith(".zip") else p.with_suffix(".json")


class AgentPolicy:
    """A trained agent (residual on iPDSMC, or plain) behind SB3's ``predict``, batched over N robots.

    Args:
        model: The SB3 model (anything with ``predict(obs, deterministic=...)`` on agent observations).
        config: Its :class:`~train.residual.AgentConfig`.
        label: Benchmark label.
        meta: The saved config (for reports).

    Attributes:
        controller: iPDSMC (its ``components`` hold F̂ for the benchmark's observer metrics).
        residual_rms: RMS of the agent actions taken so far (a ∈ [-1, 1]; a diagnostic).
    """

    def __init__(self, model: Any, config: AgentConfig, *, label: str, meta: Mapping[str, Any] | None = None) -> None:
        self.model = model
        self.config = config
        self.label = label
        self.meta = dict(meta or {})
        self.core = AgentCore(config)
        self.controller = self.core.controller
        self._n: int | None = None
        self._phase = np.zeros(0, dtype=np.int64)
        self._held = np.zeros((0, config.action_dim))
        self._sq = 0.0
        self._count = 0

    @property
    def dt(self) -> float:
        return self.config.dt

    @property
    def residual_rms(self) -> float:
        return float(np.sqrt(self._sq / self._count)) if self._count else 0.0

    def reset(self, batch_size: int | None = None) -> None:
        """Forget everything; the next call (or ``batch_size``) fixes the batch size."""
        self._n = None
        if batch_size is not None:
            self._allocate(int(batch_size))

    def _allocate(self, n: int) -> None:
        self._n = n
        self.core.reset(n)
        self._phase = np.zeros(n, dtype=np.int64)
        self._held = np.zeros((n, self.config.action_dim))

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """Wheel torques (N, 4) float32 [N·m] for raw MecanumTrack-v0 observations (N, 19) (or (19,))."""
        obs = np.asarray(observation)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        if batch.ndim != 2 or batch.shape[1] != OBS_DIM:
            raise ValueError(f"observation must have shape ({OBS_DIM},) or (N, {OBS_DIM}), got {obs.shape}")
        n = batch.shape[0]
        if self._n is None:
            self._allocate(n)
        elif n != self._n:
            raise ValueError(f"the batch size is fixed at {self._n}, got {n} observations (call reset())")
        if episode_start is not None:
            mask = np.asarray(episode_start, dtype=bool).reshape(-1)
            if mask.shape != (n,):
                raise ValueError(f"episode_start must have one flag per observation ({n}), got {mask.shape}")
            if mask.any():
                self.core.reset_rows(mask)
                self._phase[mask] = 0
                self._held[mask] = 0.0
        core = self.core
        tau_base = core.base(batch)
        due = self._phase % self.config.period == 0
        if due.any():
            agent_obs = core.observe(batch, tau_base)[due]
            act, _ = self.model.predict(agent_obs, deterministic=deterministic)
            act = np.clip(np.asarray(act, dtype=np.float64).reshape(agent_obs.shape[0], -1), -1.0, 1.0)
            self._held[due] = act
            core.last_action[due] = act
            self._sq += float(np.sum(act * act)) / act.shape[1]
            self._count += act.shape[0]
        self._phase += 1
        tau = core.command(tau_base, self._held)
        return (tau[0] if single else tau), None

    def __repr__(self) -> str:
        return f"AgentPolicy({self.label!r}, mode={self.config.mode!r}, agent_hz={self.config.agent_hz})"


def load_policy(path: str | Path, dt: float = 1e-3, *, device: str = "cpu") -> AgentPolicy:
    """Load a model saved by ``mecanum-train`` as a benchmark policy.

    Args:
        path: ``<name>.zip``; its config ``<name>.json`` must sit next to it.
        dt: The env's control period [s]; the agent keeps its decision rate (``agent_hz``), so
            ``1/(agent_hz·dt)`` must be an integer.
        device: Torch device of the model.

    Raises:
        ValueError: Missing files, or a config this version cannot read.
    """
    path = Path(path)
    cfg_file = config_path(path)
    if not path.is_file():
        raise ValueError(f"model file {path} does not exist")
    if not cfg_file.is_file():
        raise ValueError(f"model config {cfg_file} does not exist (mecanum-train writes it next to the .zip)")
    meta = json.loads(cfg_file.read_text())
    if meta.get("format") != "mecanum-train/1":
        raise ValueError(f"{cfg_file} is not a mecanum-train config (format {meta.get('format')!r})")
    config = AgentConfig.from_dict(meta["agent"])
    if abs(dt - config.dt) > 1e-15:
        config = config.replace(dt=float(dt))
    model = algo_class(meta["algo"]).load(str(path), device=device)
    label = meta.get("label") or default_label(config, meta["algo"], meta.get("base_gains_source", "paper"))
    return AgentPolicy(model, config, label=label, meta=meta)
