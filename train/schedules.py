"""What a state-dependent action on the tuned constant can buy: scripted schedules, nothing learned.

    python -m train.schedules

The residual on the tuned constant (gate mode ``"boost"``, docs/rl.md) commands (1 + a) times the fixed
boost; a = 0 everywhere is the fixed row. Before any learning, this runs a few hand-written schedules
of a (constants, and functions of the position error |e|) behind the benchmark adapter on the
learner's own held-out episodes (the 16 ``train_eval`` episodes of the training distribution, 10 s,
as the evaluation during training) and prints each one's paired difference to the fixed row in
position RMSE and in J. A schedule that wins shows that the action space holds something a constant
cannot do; whether a learner finds it is the separate question the trained models answer.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from baselines.cli_kit import Parser, number, usage_errors

__all__ = ["SCHEDULES", "evaluate_schedules", "main"]


def _error(obs: np.ndarray) -> np.ndarray:
    """|e| [m] from the agent observation (its first two features are the body-frame error / 0.02 m)."""
    from .features import OBS_SCALES

    return np.hypot(obs[:, 0], obs[:, 1]) * OBS_SCALES["e_pos"]


def _where_error(low: float, high: float, value: float) -> Callable[[np.ndarray], np.ndarray]:
    return lambda o: np.where((_error(o) > low) & (_error(o) <= high), value, 0.0)[:, None] * np.ones((1, 3))


#: name -> action (N, 3) of agent observations (N, D).
SCHEDULES: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "a = 0 (the fixed row)": lambda o: np.zeros((o.shape[0], 3)),
    "a = +0.3": lambda o: np.full((o.shape[0], 3), 0.3),
    "a = -0.3": lambda o: np.full((o.shape[0], 3), -0.3),
    "a = +1 where |e| > 5 mm": _where_error(5e-3, np.inf, 1.0),
    "a = +1 where |e| > 2 mm": _where_error(2e-3, np.inf, 1.0),
    "a = +0.33 where |e| > 5 mm": _where_error(5e-3, np.inf, 1.0 / 3.0),
    "a = -0.5 where |e| < 1 mm": _where_error(-1.0, 1e-3, -0.5),
    "a = +0.5 where |e| < 1 mm": _where_error(-1.0, 1e-3, 0.5),
}


class _Scripted:
    """A stand-in for a model: a scripted action of the agent observation."""

    def __init__(self, fn: Callable[[np.ndarray], np.ndarray]) -> None:
        self.fn = fn

    def predict(self, obs: np.ndarray, state: object = None, episode_start: object = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        return np.clip(self.fn(obs), -1.0, 1.0).astype(np.float32), None


def evaluate_schedules(base_gains: str = "tuned", *, episodes: int = 16, duration: float = 10.0,
                       boost_range: float = 1.0,
                       schedules: dict[str, Callable[[np.ndarray], np.ndarray]] | None = None
                       ) -> dict[str, dict[str, float]]:
    """Mean position RMSE [mm] and J of each schedule and their paired differences to a = 0.

    Args:
        base_gains: Where the boosted base's gains come from (:func:`train.residual.base_gains`).
        episodes: ``train_eval`` episodes of the training distribution, >= 1.
        duration: Episode length [s].
        boost_range: :attr:`train.residual.AgentConfig.boost_range` (the factor is max(0, 1 + range·a)).
        schedules: name -> action function (default :data:`SCHEDULES`; the first is the reference).
    """
    from baselines.cost import episode_cost
    from baselines.suites import SEED_BASE, TRAIN_OPTIONS

    from .callbacks import evaluate_tracking
    from .policy import AgentPolicy
    from .config import AgentConfig
    from .config import base_gains as gains_of

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    gains, _ = gains_of(base_gains, "ipdsmc_boost")
    cfg = AgentConfig(base="ipdsmc_boost", gate_mode="boost", base_gains=gains, boost_range=boost_range)
    seeds = [SEED_BASE["train_eval"] + i for i in range(episodes)]
    out: dict[str, dict[str, float]] = {}
    ref: tuple[np.ndarray, np.ndarray] | None = None
    for name, fn in (schedules or SCHEDULES).items():
        m = evaluate_tracking(AgentPolicy(_Scripted(fn), cfg, label=name), options=TRAIN_OPTIONS, seeds=seeds,
                              duration=duration)
        r, j = m["rmse_pos"] * 1e3, episode_cost(m["rmse_pos"], m["rmse_phi"], m["chattering"])
        ref = ref or (r, j)
        out[name] = {"rmse_mm": float(r.mean()), "J": float(j.mean()), "d_rmse_mm": float(np.mean(r - ref[0])),
                     "d_J": float(np.mean(j - ref[1]))}
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.schedules [--base-gains tuned] [--episodes N] [--duration S]``."""
    ap = Parser(prog="python -m train.schedules", description=__doc__.split("\n\n")[0])
    ap.add_argument("--base-gains", default="tuned", help="paper, tuned or a tuned-gains file (its ipdsmc_boost)")
    ap.add_argument("--episodes", type=number(int, 1, 256), default=16)
    ap.add_argument("--duration", type=number(float, 0, 60, low_open=True), default=10.0, help="episode length [s]")
    ap.add_argument("--boost-range", type=number(float, 0, 100, low_open=True), default=1.0,
                    help="the factor's range: max(0, 1 + range·a)")
    args = ap.parse_args(argv)
    with usage_errors(ap):
        res = evaluate_schedules(args.base_gains, episodes=args.episodes, duration=args.duration,
                                 boost_range=args.boost_range)
    print("| schedule | RMSE pos [mm] | paired Δ [mm] | J | paired Δ J |\n|---|---:|---:|---:|---:|")
    for name, r in res.items():
        print(f"| {name} | {r['rmse_mm']:.3f} | {r['d_rmse_mm']:+.3f} | {r['J']:.4f} | {r['d_J']:+.4f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
