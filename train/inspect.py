"""What a learned residual does: its action against what it could depend on, on the benchmark's randomized suite.

    python -m train.inspect train/models/residual_ppo_boost.zip --out results/rl/learned_action.png

Runs the deterministic agent behind the benchmark adapter (:class:`train.policy.AgentPolicy`) on the
randomized suite's benchmark episodes and records every decision: the action a (per body axis), the
base's held sliding variable |s|, the observer's |F̂|, the position error |e| and the episode's true
mass and viscous friction. The figure has one panel per quantity (lateral and forward action against
it, with binned means); the printed table gives the binned mean action, so which dependence the agent
learned, and where, can be read off. For a residual on the tuned constant (gate mode ``"boost"``) the
quantity shown is what the action does, the total factor max(f, 1 + r·a) on the fixed boost (1: the
constant), since an action below the floor acts as the floor. Nothing is trained.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from baselines.cli_kit import Parser, number, usage_errors, write_errors
from baselines.cli_kit import path as path_arg

__all__ = ["decisions", "main", "plot_decisions"]

#: The quantities of the figure: key, axis label, scale to the plotted unit.
_QUANTITIES: tuple[tuple[str, str, float], ...] = (
    ("s", "|s| held, body xy [m/s]", 1.0), ("f_hat", "|F̂| xy [m/s²]", 1.0), ("error", "|e| position [mm]", 1e3),
    ("mass", "true mass [kg]", 1.0), ("friction", "true viscous friction [N·m·s]", 1.0))


def decisions(model_path: str | Path, *, n_episodes: int = 16, duration: float = 20.0) -> dict[str, np.ndarray]:
    """Every decision of the model on the first ``n_episodes`` randomized-suite benchmark episodes.

    Returns:
        Arrays over decisions: ``action`` (D, 3), ``s``, ``f_hat``, ``error`` (D,), ``mass``,
        ``friction`` (D,) and ``t`` [s] (D,); for gate mode ``"boost"`` also ``factor`` (D, 3), the
        total factor on the fixed boost.
    """
    import gymnasium as gym

    import mecanum_env  # noqa: F401
    from baselines.suites import SUITES
    from mecanum_env.observation import OBS_SLICES
    from mecanum_env.params import PARAM_FIELDS

    from .policy import load_policy

    spec = SUITES["randomized"][0]
    seeds = spec.seeds("benchmark", n_episodes)
    policy = load_policy(model_path)
    env = gym.make_vec("MecanumTrack-v0", num_envs=len(seeds), vectorization_mode="vector_entry_point",
                       duration=duration)
    obs, _ = env.reset(seed=seeds, options=dict(spec.options))
    plant = env.plant_rows
    mass, friction = plant[:, PARAM_FIELDS.index("mass")], plant[:, PARAM_FIELDS.index("viscous_friction")]
    period = policy.config.period
    rec: dict[str, list[np.ndarray]] = {k: [] for k in ("action", "s", "f_hat", "error", "mass", "friction", "t")}
    episode_start = np.ones(len(seeds), dtype=bool)
    for k in range(round(duration / policy.dt)):
        act, _ = policy.predict(obs, episode_start=episode_start)
        episode_start[:] = False
        if k % period == 0:
            comp = policy.controller.components
            s = comp.get("s_held", comp["s"])
            e = obs[:, OBS_SLICES["q_ref"]][:, :2] - obs[:, OBS_SLICES["q"]][:, :2]
            rec["action"].append(policy.core.last_action.copy())
            rec["s"].append(np.hypot(s[:, 0], s[:, 1]))
            rec["f_hat"].append(np.hypot(comp["F_hat"][:, 0], comp["F_hat"][:, 1]))
            rec["error"].append(np.hypot(e[:, 0], e[:, 1]))
            rec["mass"].append(mass)
            rec["friction"].append(friction)
            rec["t"].append(np.full(len(seeds), k * policy.dt))
        obs, _, term, trunc, _ = env.step(act)
        if np.all(term | trunc):
            break
    env.close()
    out = {k: np.concatenate(v, axis=0) for k, v in rec.items()}
    if policy.config.gate_mode == "boost":
        out["factor"] = 1.0 + policy.config.boost_extra(out["action"])
    return out


def _binned(x: np.ndarray, y: np.ndarray, bins: int = 8, *, log: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Bin centres (mean x) and mean y over bins of x (empty bins dropped): quantile bins, or with ``log``
    bins of equal width in log x (x > 0), so that the few decisions of a transient (large errors) get
    bins of their own instead of sharing one with the many near the path."""
    if log:
        edges = np.geomspace(x.min(), x.max(), bins + 1) if x.max() > x.min() else np.array([x.min(), x.max()])
    else:
        edges = np.unique(np.quantile(x, np.linspace(0, 1, bins + 1)))
    idx = np.digitize(x, edges[1:-1])
    keep = [i for i in range(len(edges) - 1) if np.any(idx == i)]
    return (np.array([x[idx == i].mean() for i in keep]), np.array([y[idx == i].mean() for i in keep]))


def plot_decisions(d: dict[str, np.ndarray], path: str | Path, *, title: str) -> tuple[Path, str]:
    """The figure (PNG at ``path``) and the binned-mean table (Markdown) of :func:`decisions`' output."""
    from baselines.plots import new_figure, save_figure

    fig = new_figure(figsize=(3.2 * len(_QUANTITIES), 3.8), dpi=110, layout="constrained")
    axes = fig.subplots(1, len(_QUANTITIES), sharey=True)
    boost = "factor" in d
    what = "factor" if boost else "a"
    lines = [f"| quantity | bin centre | mean {what} lateral | mean {what} forward | mean {what} yaw |",
             "|---|---:|---:|---:|---:|"]
    a = d["factor"] if boost else d["action"]
    for ax, (key, label, scale) in zip(axes, _QUANTITIES):
        x = d[key] * scale
        log = key in ("s", "error")  # a log axis and log-width bins
        unit = label[label.rfind("[") + 1:-1]
        if log:
            x = np.maximum(x, 1e-4)  # exact zeros (a decision on the surface) at the axis' left edge
        ax.scatter(x, a[:, 0], s=2, alpha=0.15, color="tab:blue", rasterized=True)
        ax.scatter(x, a[:, 1], s=2, alpha=0.15, color="tab:orange", rasterized=True)
        for i, (name, colour) in enumerate((("lateral", "tab:blue"), ("forward", "tab:orange"), ("yaw", "tab:green"))):
            c, m = _binned(x, a[:, i], log=log)
            ax.plot(c, m, "-o", ms=3, color=colour, label=f"{what} {name} (binned mean)")
            if i == 0:
                for cc, m0, m1, m2 in zip(c, m, _binned(x, a[:, 1], log=log)[1], _binned(x, a[:, 2], log=log)[1]):
                    lines.append(f"| {key} [{unit}] | {cc:.3g} | {m0:+.3f} | {m1:+.3f} | {m2:+.3f} |")
        ax.set_xlabel(label)
        ax.axhline(1.0 if boost else 0.0, color="k", lw=0.6)
        if log:
            ax.set_xscale("log")
    axes[0].set_ylabel("factor on the fixed boost (1: the tuned constant)" if boost else "action a")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(title, fontsize=10)
    return save_figure(fig, path), "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.inspect MODEL.zip --out PNG [--episodes N] [--duration S]``."""
    ap = Parser(prog="python -m train.inspect", description=__doc__.split("\n\n")[0])
    ap.add_argument("model", type=Path, help="a model saved by mecanum-train (.zip with its sidecar)")
    ap.add_argument("--out", type=path_arg, default=Path("runs") / "inspect" / "learned_action.png", help="the PNG")
    ap.add_argument("--episodes", type=number(int, 1, 64), default=16,
                    help="randomized-suite benchmark episodes")
    ap.add_argument("--duration", type=number(float, 0, 60, low_open=True), default=20.0,
                    help="episode length [s]")
    args = ap.parse_args(argv)
    with usage_errors(ap):
        from .policy import read_model_config

        meta: dict[str, Any] = read_model_config(args.model)
        from baselines.io import check_writable_dir

        check_writable_dir(args.out.parent, name="--out's folder")
        d = decisions(args.model, n_episodes=args.episodes, duration=args.duration)
    with write_errors(ap):
        path, table = plot_decisions(d, args.out, title=f"{meta.get('label', args.model.name)}: decisions on the "
                                                        f"randomized suite ({args.episodes} episodes)")
    print(table)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
