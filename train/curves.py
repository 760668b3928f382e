"""Learning curves: held-out position RMSE against training steps, from the models' JSON sidecars.

    python -m train.curves train/models/*.zip --out results/rl/learning_curves.png

Every ``mecanum-train`` run evaluates the deterministic agent on held-out episodes of the training
distribution (``train_eval`` seeds) every ``--eval-freq`` steps and keeps the curve in its sidecar
(``eval.history``), with the RMSE of its base on the same episodes; this draws one line per model
and a dashed line per distinct base. Nothing is unpickled.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from baselines.cli_kit import Parser, usage_errors, write_errors
from baselines.cli_kit import path as path_arg

__all__ = ["main", "plot_learning_curves"]


def plot_learning_curves(sidecars: Sequence[dict[str, Any]], path: str | Path, *, title: str | None = None) -> Path:
    """Draw the evaluation curves of model sidecars (``read_model_config``) into a PNG at ``path``.

    Args:
        sidecars: The models' JSON configs, each with ``label`` and ``eval.history``.
        path: The PNG to write (atomically).
        title: Figure title.

    Raises:
        ValueError: A sidecar without an evaluation history.
    """
    from baselines.plots import new_figure, save_figure

    fig = new_figure(figsize=(7.5, 4.5), dpi=120)
    ax = fig.subplots()
    bases: dict[str, float] = {}
    for meta in sidecars:
        hist = meta.get("eval", {}).get("history") or []
        if not hist:
            raise ValueError(f"model {meta.get('label')!r} has no evaluation history")
        steps = [h["timesteps"] / 1e3 for h in hist]
        ax.plot(steps, [h["rmse_pos_mm"] for h in hist], marker="o", ms=3,
                        label=f"{meta['label']} ({meta['training']['steps'] // 1000}k steps)")
        base = "iPDSMC (paper)" if meta.get("base_gains_source", "paper") == "paper" else "iPDSMC (tuned)"
        if meta["agent"]["mode"] == "residual":
            bases.setdefault(base, hist[0]["ipdsmc_rmse_pos_mm"])
    for i, (label, value) in enumerate(sorted(bases.items())):
        ax.axhline(value, ls="--", lw=1, color=f"C{len(sidecars) + i}", label=f"{label} (base, same episodes)")
    ax.set_xlabel("training steps [thousands of agent transitions]")
    ax.set_ylabel("held-out position RMSE [mm]")
    ax.set_yscale("log")
    # SAC runs of 80k steps and PPO runs of millions in one figure: linear up to 10k, logarithmic above
    ax.set_xscale("symlog", linthresh=10.0)
    ax.set_xlim(left=0.0)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or "Held-out evaluation during training (train_eval seeds, realistic preset)", fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path, dpi=120)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.curves MODEL.zip ... --out PNG``."""
    from .policy import read_model_config

    ap = Parser(prog="python -m train.curves", description=__doc__.split("\n\n")[0])
    ap.add_argument("models", nargs="+", type=Path, help="model .zip files (their .json sidecars are read)")
    ap.add_argument("--out", type=path_arg, default=Path("runs") / "train" / "learning_curves.png", help="PNG to write")
    args = ap.parse_args(argv)
    from baselines.io import check_writable_dir

    with usage_errors(ap):
        metas = [read_model_config(p) for p in args.models]
        check_writable_dir(args.out.parent, name="--out's folder")
    with write_errors(ap):
        written = plot_learning_curves(metas, args.out)
    print(f"wrote {written}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
