"""Evaluation during training: the tracking metrics of the current agent on held-out seeds.

The agent runs through the benchmark's own adapter (:class:`train.policy.AgentPolicy`) and rollout
(:func:`baselines.rollout.rollout`) on the training distribution with the ``train_eval`` seeds
(:data:`baselines.suites.SEED_BASE`), which neither training nor the benchmark uses; plain iPDSMC is
scored once on the same episodes, so each evaluation also logs the paired difference.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from baselines import metrics as M

from .policy import AgentPolicy
from .config import AgentConfig

__all__ = ["TrackingEvalCallback", "evaluate_tracking"]


def evaluate_tracking(policy: Any, *, options: Mapping[str, Any], seeds: list[int], duration: float,
                      dt: float = 1e-3) -> dict[str, np.ndarray]:
    """Per-episode metrics (:func:`baselines.metrics.episode_metrics`) of ``policy`` on ``seeds``."""
    from baselines.rollout import rollout
    from mecanum_env.params import P

    data = rollout(policy, seeds=seeds, env_kwargs={"dt": dt}, options=dict(options), duration=duration,
                   record=("error", "tau"), record_components=False)
    limits = data.params[:, P.TMAX]
    return M.episode_metrics(data["error"], data["tau"], dt=data.dt, limit=limits, late_window=min(5.0, duration),
                             length=data.length, diverged=data.diverged)


class TrackingEvalCallback(BaseCallback):
    """Every ``eval_freq`` transitions: RMSE etc. of the deterministic agent on held-out episodes.

    Logs ``eval/rmse_pos_mm``, ``eval/rmse_phi_mrad``, ``eval/max_pos_mm``, ``eval/fail_rate``,
    ``eval/residual_rms`` and ``eval/d_rmse_pos_vs_ipdsmc_mm`` (paired, negative = better) to SB3's
    logger (stdout, TensorBoard), keeps them in :attr:`history` and saves the best model (lowest
    mean RMSE) to ``best_path`` if given.
    """

    def __init__(self, config: AgentConfig, *, options: Mapping[str, Any], seeds: list[int], duration: float,
                 eval_freq: int, label: str = "agent", best_path: Path | None = None,
                 log_fn: Callable[[str], None] | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.config = config
        self.options = dict(options)
        self.seeds = list(seeds)
        self.duration = float(duration)
        self.eval_freq = int(eval_freq)
        self.label = label
        self.best_path = best_path
        self.log_fn = log_fn
        self.history: list[dict[str, float]] = []
        self.base_rmse: np.ndarray | None = None
        self.eval_time = 0.0
        self._next = 0
        self.best = np.inf

    def _score(self, policy: Any) -> dict[str, np.ndarray]:
        return evaluate_tracking(policy, options=self.options, seeds=self.seeds, duration=self.duration,
                                 dt=self.config.dt)

    def _on_training_start(self) -> None:
        t0 = time.perf_counter()
        from baselines import make_policy

        base = make_policy(self.config.base_controller, dt=self.config.dt, max_torque=self.config.max_torque, **self.config.base_gains)
        self.base_rmse = self._score(base)["rmse_pos"]
        self.eval_time += time.perf_counter() - t0
        self._next = self.num_timesteps + self.eval_freq
        self.evaluate()

    def _on_step(self) -> bool:
        if self.eval_freq > 0 and self.num_timesteps >= self._next:
            self._next += self.eval_freq
            self.evaluate()
        return True

    def _on_training_end(self) -> None:
        if not self.history or self.history[-1]["timesteps"] != self.num_timesteps:
            self.evaluate()

    def evaluate(self) -> dict[str, float]:
        t0 = time.perf_counter()
        policy = AgentPolicy(self.model, self.config, label=self.label)
        m = self._score(policy)
        rp = m["rmse_pos"]
        row = {"timesteps": int(self.num_timesteps), "rmse_pos_mm": float(np.nanmean(rp) * 1e3),
               "rmse_phi_mrad": float(np.nanmean(m["rmse_phi"]) * 1e3),
               "max_pos_mm": float(np.nanmean(m["max_pos"]) * 1e3), "fail_rate": float(np.mean(m["failed"])),
               "residual_rms": policy.residual_rms,
               "d_rmse_pos_vs_ipdsmc_mm": float(np.nanmean(rp - self.base_rmse) * 1e3),
               "ipdsmc_rmse_pos_mm": float(np.nanmean(self.base_rmse) * 1e3)}
        self.history.append(row)
        for key, val in row.items():
            if key != "timesteps":
                self.logger.record(f"eval/{key}", val)
        self.logger.dump(self.num_timesteps)
        if self.best_path is not None and row["fail_rate"] == 0 and row["rmse_pos_mm"] < self.best:
            self.best = row["rmse_pos_mm"]
            self.best_path.parent.mkdir(parents=True, exist_ok=True)
            self.model.save(str(self.best_path))
        self.eval_time += time.perf_counter() - t0
        if self.log_fn is not None:
            self.log_fn(f"[eval {row['timesteps']:>8d} steps] RMSE pos {row['rmse_pos_mm']:.2f} mm "
                        f"(iPDSMC {row['ipdsmc_rmse_pos_mm']:.2f}, paired {row['d_rmse_pos_vs_ipdsmc_mm']:+.2f}), "
                        f"RMSE phi {row['rmse_phi_mrad']:.2f} mrad, fail {row['fail_rate']:.0%}, "
                        f"|a| rms {row['residual_rms']:.3f}")
        return row
