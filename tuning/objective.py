"""The tuning cost: gains → closed-loop episodes on the vector env → one robust number per trial.

Pure of Optuna: :func:`evaluate` takes a list of gain sets (one per trial) and runs *all* their
episodes as one batch of MecanumTrack-v0's native vector env, with per-robot gains (robot
``j·E + i`` is trial ``j`` on episode ``i``). Every trial sees the same ``E`` episodes (common
random numbers: seeds ``SEED_BASE[use] + i``, the same plant, disturbance, noise stream and
reference), so trials differ only by their gains. A caller that wants pruning passes
``on_checkpoint``, which gets the trials' running costs every ``report_every`` seconds of
simulated time and returns the trials to stop.

## Cost of one episode (:class:`CostSpec`)
    J = rmse_pos / 0.01 m + rmse_phi / 0.0175 rad + w_chat · chattering / 1000 N·m/s

- ``rmse_pos``: RMS of the true Euclidean position error ‖(e_x, e_y)‖ [m]; ``rmse_phi``: RMS of
  the wrapped heading error [rad] (:func:`baselines.metrics.rmse`); the *true* errors, not the
  noisy measurements.
- ``chattering``: Σ_k Σ_i |τ_i[k+1] − τ_i[k]| / ((P−1)·dt) [N·m/s] of the applied wheel torques
  (:func:`baselines.metrics.chattering_index`). With sensor noise, a larger ω0 (or Kd, λ, k2)
  feeds more noise into the torque; this term is what makes a large ω0 cost something.
- The scales say what is worth what: 1 cm of position RMS = 1° of heading RMS =
  1000 N·m/s of chattering (w_chat = 1); docs/tuning.md has what the paper's gains score and
  what a larger ω0 trades.
- A diverged episode (the env's divergence termination: position error > 1 m, heading error > 1.5
  rad or a non-finite state) and a non-finite control both count as *failed*: J = 1000·(2 − t_f/T),
  t_f the time of failure, T the horizon. That is above any episode that survives (at most
  100 + 86 + 160·w_chat, with errors within the bounds and |Δτ| ≤ 2·20 N·m per wheel and step)
  and ranks an early failure below a late one.

## Cost of a trial
The robust mean over its E episodes: ``(1 − ρ)·mean(J) + ρ·CVaR_α(J)`` with ρ = 0.5 and
CVaR_α the mean of the worst α·E episodes (:func:`baselines.metrics.cvar`; α = 0.25: the worst 4 of 16). The multi-objective
study uses the same aggregate of its two parts: tracking (J without the chattering term) and
chattering (the chattering term alone), each with the failure penalty.

Intermediate values (for pruning) are the same cost over the part of the horizon simulated so far.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import mecanum_env  # noqa: F401  (registers MecanumTrack-v0)
from baselines import metrics as M
from baselines.cost import CHATTER_SCALE, CHATTER_WEIGHT, HEADING_SCALE, POSITION_SCALE, cost_parts
from mecanum_env.validation import check_number
from mecanum_env import ENV_ID

__all__ = [
    "CostSpec",
    "EvalSpec",
    "TrialResult",
    "episode_costs",
    "evaluate",
    "holdout_seeds",
    "robust_mean",
    "train_seeds",
]


@dataclass(frozen=True)
class CostSpec:
    """Weights of the cost (see the module docstring)."""

    position_scale: float = POSITION_SCALE  #: m of position RMS worth one cost unit
    heading_scale: float = HEADING_SCALE  #: rad of heading RMS worth one cost unit
    chatter_scale: float = CHATTER_SCALE  #: N·m/s of chattering index worth one cost unit (times the weight)
    chatter_weight: float = CHATTER_WEIGHT  #: w_chat
    fail_penalty: float = 1000.0  #: J of a failed episode is fail_penalty·(2 − t_f/T)
    cvar_alpha: float = 0.25  #: CVaR over the worst α·E episodes (baselines.metrics.cvar)
    cvar_weight: float = 0.5  #: ρ

    def __post_init__(self) -> None:
        # mecanum_env.validation's numbers: a 30-digit int was an OverflowError, numpy numbers were refused
        ranges = {"position_scale": (0.0, math.inf, True), "heading_scale": (0.0, math.inf, True),
                  "chatter_scale": (0.0, math.inf, True), "fail_penalty": (0.0, math.inf, True),
                  "chatter_weight": (0.0, math.inf, False), "cvar_alpha": (0.0, 1.0, True),
                  "cvar_weight": (0.0, 1.0, False)}
        for name, (low, high, low_open) in ranges.items():
            object.__setattr__(self, name, check_number(name, getattr(self, name), low, high, low_open=low_open))

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def _train_options() -> dict[str, Any]:
    from baselines.suites import TRAIN_OPTIONS

    return dict(TRAIN_OPTIONS)


@dataclass(frozen=True)
class EvalSpec:
    """Which episodes a trial runs: ``episodes`` seeds from ``SEED_BASE[use]`` of ``options``."""

    episodes: int = 16
    duration: float = 30.0  #: s
    dt: float = 1e-3  #: control period [s] (1 kHz)
    use: str = "tune"  #: key of baselines.suites.SEED_BASE
    options: Mapping[str, Any] = field(default_factory=_train_options)  #: reset options (TRAIN_OPTIONS)
    report_every: float = 5.0  #: s of simulated time between intermediate values

    def __post_init__(self) -> None:
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int) or not 1 <= self.episodes <= 100_000:
            raise ValueError(f"episodes must be an integer in [1, 100000], got {self.episodes!r}")
        for name, high in (("duration", 86_400.0), ("dt", 0.1), ("report_every", 86_400.0)):
            object.__setattr__(self, name, check_number(name, getattr(self, name), 0.0, high, low_open=True, unit="s"))
        if self.dt > self.duration:
            raise ValueError(f"dt must be at most duration ({self.duration!r} s), got {self.dt!r}")
        if not isinstance(self.options, Mapping):
            raise ValueError(f"options must be a mapping of reset options, got {type(self.options).__name__}")  # noqa: TRY004
        from baselines.suites import SEED_BASE

        if not isinstance(self.use, str) or self.use not in SEED_BASE:
            raise ValueError(f"unknown seed use {self.use!r}; valid: {list(SEED_BASE)}")

    @property
    def seeds(self) -> list[int]:
        from baselines.suites import SEED_BASE

        return [SEED_BASE[self.use] + i for i in range(int(self.episodes))]

    @property
    def steps(self) -> int:
        return max(1, round(self.duration / self.dt))

    def to_dict(self) -> dict[str, Any]:
        return {"episodes": int(self.episodes), "duration": float(self.duration), "dt": float(self.dt),
                "use": self.use, "seeds": [self.seeds[0], self.seeds[-1]], "options": _jsonable(self.options),
                "report_every": float(self.report_every)}


def _jsonable(x: Any) -> Any:
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in sorted(x.items())}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return repr(x)


def train_seeds(episodes: int) -> list[int]:
    """The tuning seeds (``SEED_BASE["tune"] + i``)."""
    return EvalSpec(episodes=episodes, use="tune").seeds


def holdout_seeds(episodes: int) -> list[int]:
    """The held-out seeds (``SEED_BASE["tune_holdout"] + i``), never seen by the search."""
    return EvalSpec(episodes=episodes, use="tune_holdout").seeds


@dataclass
class TrialResult:
    """The outcome of one gain set.

    Attributes:
        cost: The trial's robust cost (lower is better); at a checkpoint if ``pruned_at``.
        tracking: Robust aggregate of the tracking part (multi-objective objective 1).
        chattering: Robust aggregate of the chattering part (objective 2).
        episode_cost: J of each episode, (E,).
        rmse_pos, rmse_phi, chattering_index: Per-episode metrics, (E,) [m, rad, N·m/s].
        failed: Per-episode failure flags, (E,).
        fail_time: Time of failure [s] (NaN where the episode did not fail), (E,).
        pruned_at: Simulated time [s] at which the caller stopped the trial, or None.
    """

    cost: float
    tracking: float
    chattering: float
    episode_cost: np.ndarray
    rmse_pos: np.ndarray
    rmse_phi: np.ndarray
    chattering_index: np.ndarray
    failed: np.ndarray
    fail_time: np.ndarray
    pruned_at: float | None = None

    def summary(self) -> dict[str, Any]:
        """Means across episodes, for trial attributes and the tuned-gains file."""
        ok = ~self.failed

        def mean_ok(x: np.ndarray) -> float | None:
            return float(np.mean(x[ok])) if ok.any() else None

        return {"cost": float(self.cost), "tracking": float(self.tracking), "chattering": float(self.chattering),
                "rmse_pos_m": mean_ok(self.rmse_pos), "rmse_phi_rad": mean_ok(self.rmse_phi),
                "chattering_Nm_per_s": mean_ok(self.chattering_index), "n_failed": int(self.failed.sum()),
                "n_episodes": int(self.failed.size), "pruned_at_s": self.pruned_at}


def robust_mean(x: np.ndarray, cost: CostSpec) -> np.ndarray:
    """(1 − ρ)·mean + ρ·CVaR_α over the last axis (episodes)."""
    x = np.asarray(x, dtype=np.float64)
    tail = M.cvar(x, alpha=cost.cvar_alpha, axis=-1)  # the one CVaR (baselines.metrics)
    return (1.0 - cost.cvar_weight) * x.mean(axis=-1) + cost.cvar_weight * tail


def episode_costs(rmse_pos: np.ndarray, rmse_phi: np.ndarray, chattering: np.ndarray, failed: np.ndarray,
                  fail_time: np.ndarray, horizon: float, cost: CostSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-episode (J, tracking part, chattering part), with the failure penalty applied to all three."""
    track, chat = cost_parts(rmse_pos, rmse_phi, chattering, position_scale=cost.position_scale,
                             heading_scale=cost.heading_scale, chatter_scale=cost.chatter_scale,
                             chatter_weight=cost.chatter_weight)
    total = track + chat
    bad = np.asarray(failed, dtype=bool) | ~np.isfinite(total)
    frac = np.clip(np.nan_to_num(np.asarray(fail_time, dtype=np.float64) / horizon, nan=0.0), 0.0, 1.0)
    penalty = cost.fail_penalty * (2.0 - frac)
    return (np.where(bad, penalty, total), np.where(bad, penalty, track), np.where(bad, penalty, chat))


def _gain_arrays(gains_list: Sequence[Mapping[str, float]], episodes: int) -> dict[str, np.ndarray]:
    names = list(gains_list[0])
    for g in gains_list[1:]:
        if list(g) != names and set(g) != set(names):
            raise ValueError(f"every gain set must name the same gains; got {sorted(names)} and {sorted(g)}")
    out = {}
    for name in names:
        vals = np.repeat(np.array([float(g[name]) for g in gains_list]), episodes)
        out[name] = np.repeat(vals[:, None], 3, axis=1)  # (N, 3): per robot, the same on x, y, φ
    return out



class _Batch:
    """Running per-robot sums of one evaluation batch, from which the metrics of any prefix follow.

    Robot ``j·E + i`` is trial ``j`` on episode ``i``. A robot accumulates while it is *alive*: not
    failed, not ended, and its trial not stopped by the caller.
    """

    def __init__(self, n_trials: int, n_episodes: int, dt: float, cost: CostSpec) -> None:
        n = n_trials * n_episodes
        self.n_trials, self.n_episodes, self.dt, self.cost = n_trials, n_episodes, dt, cost
        self.e2_pos = np.zeros(n)
        self.e2_phi = np.zeros(n)
        self.dtau = np.zeros(n)
        self.count = np.zeros(n)
        self.failed = np.zeros(n, dtype=bool)
        self.fail_time = np.full(n, np.nan)
        self.alive = np.ones(n, dtype=bool)
        self._alive_f = np.ones(n)
        self._tau_last: np.ndarray | None = None
        self.stopped = np.zeros(n_trials, dtype=bool)
        self.pruned_at: list[float | None] = [None] * n_trials
        self.frozen: dict[int, tuple[Any, ...]] = {}

    def _set_alive(self, alive: np.ndarray) -> None:
        self.alive = alive
        self._alive_f = alive.astype(np.float64)

    def fail(self, rows: np.ndarray, t: float) -> None:
        """Mark the alive robots among ``rows`` (bool, (N,)) failed at time ``t`` [s]."""
        newly = rows & self.alive
        if newly.any():
            self.failed[newly] = True
            self.fail_time[newly] = t
            self._set_alive(self.alive & ~newly)

    def accumulate(self, info: Mapping[str, np.ndarray]) -> None:
        """Add one control step's squared errors and torque increments (the vector env's ``info``)."""
        err = np.ascontiguousarray(info["error"], dtype=np.float64)
        tau = np.ascontiguousarray(info["tau_applied"], dtype=np.float64)
        last = tau if self._tau_last is None else self._tau_last
        M.running_sums_step(err, tau, last, self._tau_last is not None, self._alive_f, self.e2_pos, self.e2_phi,
                            self.dtau, self.count)
        self._tau_last = tau

    def end(self, term: np.ndarray, trunc: np.ndarray, t: float) -> None:
        """Robots that terminated (diverged: failed at ``t``) or were truncated stop accumulating."""
        ended = self.alive & (term | trunc)
        if ended.any():
            div = ended & term
            self.failed[div] = True
            self.fail_time[div] = t
            self._set_alive(self.alive & ~ended)

    def metrics(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per robot: RMS position error [m], RMS heading error [rad], chattering index [N·m/s]."""
        with np.errstate(all="ignore"):
            c = np.maximum(self.count, 1.0)
            rmse_pos = np.sqrt(self.e2_pos / c)
            rmse_phi = np.sqrt(self.e2_phi / c)
            chat = np.where(self.count > 1, self.dtau / (np.maximum(self.count - 1.0, 1.0) * self.dt), 0.0)
        return rmse_pos, rmse_phi, chat

    def trial_costs(self, horizon: float) -> list[float | None]:
        """The robust cost of each trial so far (None for stopped trials)."""
        rp, rf, ci = self.metrics()
        J, _, _ = episode_costs(rp, rf, ci, self.failed, self.fail_time, horizon, self.cost)
        agg = robust_mean(J.reshape(self.n_trials, self.n_episodes), self.cost)
        return [None if self.stopped[j] else float(v) for j, v in enumerate(agg)]

    def snapshot(self, j: int, horizon: float) -> tuple[Any, ...]:
        """Trial ``j``'s (cost, tracking, chattering, J, rmse_pos, rmse_phi, chattering, failed, fail_time)."""
        sl = slice(j * self.n_episodes, (j + 1) * self.n_episodes)
        rp, rf, ci = (a[sl].copy() for a in self.metrics())
        ft = self.fail_time[sl].copy()
        fl = self.failed[sl] | ~np.isfinite(rp + rf + ci)
        J, tr, ch = episode_costs(rp, rf, ci, fl, ft, horizon, self.cost)
        return (float(robust_mean(J, self.cost)), float(robust_mean(tr, self.cost)), float(robust_mean(ch, self.cost)),
                J, rp, rf, ci, fl, ft)

    def stop(self, trials: Sequence[int], t: float) -> None:
        """Stop (prune) ``trials`` at time ``t``: freeze their result, stop their robots."""
        alive = self.alive.copy()
        for j in trials:
            j = int(j)
            if 0 <= j < self.n_trials and not self.stopped[j]:
                self.frozen[j] = self.snapshot(j, t)
                self.stopped[j] = True
                self.pruned_at[j] = t
                alive[j * self.n_episodes:(j + 1) * self.n_episodes] = False
        self._set_alive(alive)

    def results(self, horizon: float) -> list[TrialResult]:
        out = []
        for j in range(self.n_trials):
            c, tr, ch, J, rp, rf, ci, fl, ft = self.frozen.get(j) or self.snapshot(j, horizon)
            out.append(TrialResult(cost=c, tracking=tr, chattering=ch, episode_cost=J, rmse_pos=rp, rmse_phi=rf,
                                   chattering_index=ci, failed=fl, fail_time=ft, pruned_at=self.pruned_at[j]))
        return out


def evaluate(controller: str, gains_list: Sequence[Mapping[str, float]], *, spec: EvalSpec | None = None,
             cost: CostSpec | None = None, seeds: Sequence[int] | None = None,
             on_checkpoint: Callable[[float, list[float | None]], Sequence[int]] | None = None,
             max_torque: float = 20.0) -> list[TrialResult]:
    """Run every gain set on the same episodes, all in one vector-env batch; return one result each.

    Args:
        controller: ``"ipdsmc"``, ``"ipd"``, ``"smc"`` (any name of :func:`baselines.make_policy`).
        gains_list: One dict of gains per trial (keywords of ``make_policy``; the same names each).
        spec: The episodes (default :class:`EvalSpec`: 16 training episodes of 30 s at 1 kHz).
        cost: The cost's weights (default :class:`CostSpec`).
        seeds: Override ``spec.seeds`` (e.g. the held-out seeds).
        on_checkpoint: Called every ``spec.report_every`` s of simulated time (not at the end) with the
            time and the running cost of each trial still running (``None`` for stopped ones);
            returns the indices of the trials to stop (their result is the cost at that time).
        max_torque: The controller's output limit [N·m] (as the benchmark builds the policies; the
            scenario's actuator limit clips further).

    Returns:
        One :class:`TrialResult` per gain set, in order.
    """
    from baselines import make_policy

    spec = spec or EvalSpec()
    cost = cost or CostSpec()
    if not gains_list:
        raise ValueError("gains_list must hold at least one gain set")
    seeds = list(spec.seeds if seeds is None else seeds)
    if not seeds:
        raise ValueError("seeds must hold at least one seed")
    batch = _Batch(len(gains_list), len(seeds), spec.dt, cost)
    policy = make_policy(controller, dt=spec.dt, max_torque=max_torque, **_gain_arrays(gains_list, len(seeds)))
    env = gym.make_vec(ENV_ID, num_envs=len(seeds) * len(gains_list), vectorization_mode="vector_entry_point",
                       dt=spec.dt, duration=spec.steps * spec.dt)
    try:
        obs, _ = env.reset(seed=[int(s) for s in seeds] * len(gains_list), options=dict(spec.options))
        _run_steps(env, policy, obs, batch, spec, on_checkpoint)
    finally:
        env.close()
    return batch.results(spec.steps * spec.dt)


def _run_steps(env: Any, policy: Any, obs: np.ndarray, batch: _Batch, spec: EvalSpec,
               on_checkpoint: Callable[[float, list[float | None]], Sequence[int]] | None) -> None:
    """The closed loop: controller, env step, running sums; checkpoints; stops when no robot is alive."""
    dt, steps = spec.dt, spec.steps
    report = max(1, round(spec.report_every / dt))
    episode_start = np.ones(len(obs), dtype=bool)
    with np.errstate(all="ignore"):
        for k in range(steps):
            if not np.isfinite(obs).all():  # rows that failed last step; their control is ignored
                obs = np.nan_to_num(obs, nan=0.0, posinf=0.0, neginf=0.0)
            act, _ = policy.predict(obs, episode_start=episode_start)
            episode_start[:] = False
            bad_act = ~np.isfinite(act).all(axis=1)
            if bad_act.any():
                act = np.where(bad_act[:, None], 0.0, act)
                batch.fail(bad_act, k * dt)
            obs, _, term, trunc, info = env.step(act)
            batch.accumulate(info)
            batch.end(term, trunc, (k + 1) * dt)
            if on_checkpoint is not None and (k + 1) % report == 0 and k + 1 < steps:
                t = (k + 1) * dt
                batch.stop(on_checkpoint(t, batch.trial_costs(t)), t)
            if not batch.alive.any():
                break
