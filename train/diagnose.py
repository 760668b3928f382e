"""Where a base controller's tracking error is, and what an extra reaching gain on its sliding variable does.

    python -m train.diagnose --base-gains tuned
    python -m train.diagnose --base-gains paper --gains 0 10

The figures of docs/rl.md's "Where the tuned base's error is": robots of the training distribution
(:data:`baselines.suites.TRAIN_OPTIONS`, the rows of :class:`train.vec_env.AgentVecEnv` with
``seed``) run iPDSMC plus the residual k·s, s the base's body-frame sliding variable taken at each
50 Hz agent decision and held (clipped at 1 N·m per axis; k = 0 is the base itself), and the true
position error is split by time window. Scripted, nothing learned.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from baselines.cli_kit import Parser, number, usage_errors

__all__ = ["WINDOWS", "error_by_window", "main"]

#: Time windows of the split [s].
WINDOWS: tuple[tuple[float, float], ...] = ((0, 1), (1, 3), (3, 10), (10, 15), (15, 20))


def error_by_window(base_gains: str = "tuned", *, gain: float = 0.0, yaw_factor: float = 0.2, n: int = 32,
                    duration: float = 20.0, seed: int = 7) -> dict[str, Any]:
    """Position error of iPDSMC plus the held term k·s, overall and by time window.

    Args:
        base_gains: The base's gains (a :func:`train.residual.base_gains` source).
        gain: k [N·m per m/s] on the lateral and forward axes (negative allowed); 0 is the base.
        yaw_factor: The yaw axis' k as a share of ``gain``.
        n: Robots (episodes), >= 1.
        duration: Episode length [s], a whole number of 20 ms agent steps.
        seed: Seed of the rows (0-99).

    Returns:
        ``rmse_mm`` (RMS over all robots and samples), ``episode_rmse_mm`` (mean of the episodes' RMSE),
        ``windows``: (start [s], end [s], RMS [mm], share of the squared error) per window of :data:`WINDOWS`
        that starts inside the episode.
    """
    from baselines.suites import TRAIN_OPTIONS

    from .config import AgentConfig
    from .config import base_gains as gains_of
    from .vec_env import AgentVecEnv

    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    g, _ = gains_of(base_gains)
    # a fading gate this narrow is 1 wherever s != 0: it only makes the core keep s
    cfg = AgentConfig(base_gains=g, gate=1e-12, budget_xy=1.0, budget_yaw=1.0)
    env = AgentVecEnv(n, cfg, dict(TRAIN_OPTIONS, duration=duration), seed=seed)
    env.reset()
    steps = round(duration * cfg.agent_hz)
    k = np.array([gain, gain, gain * yaw_factor])
    err = np.zeros((steps, n))
    for i in range(steps):
        err[i] = np.hypot(env.error[:, 0], env.error[:, 1])
        env.step(np.clip(k * env.core.s, -1.0, 1.0))
    t = np.arange(steps) / cfg.agent_hz
    sq = err**2
    total = float(sq.sum())
    windows = [(a, b, 1e3 * float(np.sqrt(sq[(t >= a) & (t < b)].mean())), float(sq[(t >= a) & (t < b)].sum()) / total)
               for a, b in WINDOWS if a < duration]
    return {"rmse_mm": 1e3 * float(np.sqrt(sq.mean())), "episode_rmse_mm": 1e3 * float(np.sqrt(sq.mean(0)).mean()),
            "windows": windows}


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.diagnose [--base-gains tuned] [--gains K ...] [--robots N]``."""
    ap = Parser(prog="python -m train.diagnose", description=__doc__.split("\n\n")[0])
    ap.add_argument("--base-gains", default="tuned", help="paper, tuned or a tuned-gains file")
    ap.add_argument("--gains", type=number(float, -1e6, 1e6), nargs="+", default=[0.0, 2.0, 5.0, 10.0, 20.0, -5.0],
                    help="k values [N·m per m/s]; 0 is the base")
    ap.add_argument("--robots", type=number(int, 1, 100_000), default=32, help="episodes")
    args = ap.parse_args(argv)
    for gain in args.gains:
        with usage_errors(ap):
            r = error_by_window(args.base_gains, gain=gain, n=args.robots)
        late = r["windows"][-1]
        print(f"k = {gain:g}: episode RMSE {r['episode_rmse_mm']:.2f} mm, late ({late[0]:g}-{late[1]:g} s) "
              f"{late[2]:.2f} mm; by window: " + ", ".join(f"{a:g}-{b:g} s {rms:.2f} mm ({share:.0%})"
                                                         for a, b, rms, share in r["windows"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
