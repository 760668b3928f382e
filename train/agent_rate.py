"""A model trained on ``MecanumTrackAgent-v0`` as a policy on the raw 1 kHz observation (what the benchmark runs).

:class:`AgentRatePolicy` does at the plant's rate what the agent-rate env does around the model:
every ``frame_skip`` calls it computes the id's scaled features (:func:`mecanum_env.features.scaled_features`
with the previous action) from the raw observation (N, 19), asks the model for an action in [-1, 1]⁴,
turns it into wheel torques as the env does (``RescaleAction``'s map, :func:`mecanum_env.stepper.unit_torques`)
and holds them. On MecanumTrack-v0 with the id's ``max_torque`` its episodes are the id's, bit for bit
(tests/test_scratch.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mecanum_env.agent_env import DEFAULT_AGENT_MAX_TORQUE, DEFAULT_FRAME_SKIP
from mecanum_env.features import scaled_features
from mecanum_env.stepper import unit_torques

__all__ = ["AgentRatePolicy"]


class AgentRatePolicy:
    """An agent-rate model (``predict(obs) -> (action, state)`` on the id's observations) at 1 kHz, batched.

    Args:
        model: SB3 model or anything with ``predict(observation, deterministic=...)``.
        label: Benchmark label.
        frame_skip: Plant steps per decision (the id's ``frame_skip``).
        max_torque: Torque of a = ±1 [N·m] (the id's ``max_torque``).
    """

    def __init__(self, model: Any, *, label: str, frame_skip: int = DEFAULT_FRAME_SKIP,
                 max_torque: float = DEFAULT_AGENT_MAX_TORQUE) -> None:
        if not (isinstance(frame_skip, int) and 1 <= frame_skip <= 1000):
            raise ValueError(f"frame_skip must be an integer in [1, 1000], got {frame_skip!r}")
        self.model = model
        self.label = label
        self.frame_skip = frame_skip
        self._to_torque = unit_torques(max_torque)
        self._n: int | None = None
        self._phase = np.zeros(0, dtype=np.int64)
        self._last = np.zeros((0, 4))
        self._tau = np.zeros((0, 4), dtype=np.float32)

    def reset(self, batch_size: int | None = None) -> None:
        """Forget everything; the next call (or ``batch_size``) fixes the batch size."""
        self._n = None
        if batch_size is not None:
            self._allocate(int(batch_size))

    def _allocate(self, n: int) -> None:
        self._n = n
        self._phase = np.zeros(n, dtype=np.int64)
        self._last = np.zeros((n, 4))
        self._tau = np.zeros((n, 4), dtype=np.float32)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """Wheel torques (N, 4) float32 [N·m] for raw MecanumTrack-v0 observations (N, 19) (or (19,))."""
        from .policy import checked_call

        batch, single, mask = checked_call(observation, episode_start, self._n)
        if self._n is None:
            self._allocate(batch.shape[0])
        if mask is not None and mask.any():
            self._phase[mask] = 0
            self._last[mask] = 0.0
        due = self._phase % self.frame_skip == 0
        if due.any():
            feats = scaled_features(batch[due], self._last[due])
            act, _ = self.model.predict(feats, deterministic=deterministic)
            act = np.clip(np.asarray(act, dtype=np.float32).reshape(feats.shape[0], 4), -1.0, 1.0)
            self._last[due] = act
            self._tau[due] = self._to_torque(act)
        self._phase += 1
        tau = self._tau.copy()
        return (tau[0] if single else tau), None

    def __repr__(self) -> str:
        return f"AgentRatePolicy({self.label!r}, frame_skip={self.frame_skip})"
