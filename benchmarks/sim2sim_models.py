"""Sim-to-sim of the trained SB3 models (``train/models/``), beside the scripted rows.

    python benchmarks/sim2sim_models.py --out results/mujoco/sim2sim-models

``baselines`` never imports ``train`` (dependencies point one way), so the model rows are put
together here: each shipped model becomes a :class:`baselines.registry.PolicyEntry` loaded with
``train.policy.load_policy`` and runs through :func:`baselines.sim2sim.run_sim2sim` exactly like the
scripted controllers (same suites, seeds, options, worker processes and resume cache). Needs the
``rl`` and ``mujoco`` extras.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from baselines.registry import PolicyEntry
from baselines.sim2sim import run_sim2sim

MODELS = Path(__file__).resolve().parent.parent / "train" / "models"


def model_entries(folder: Path = MODELS) -> list[PolicyEntry]:
    """One entry per ``*.zip`` model (with its ``.json`` config) in ``folder``, labelled as the benchmark does."""
    from train.policy import load_policy

    entries = []
    for path in sorted(folder.glob("*.zip")):
        label = load_policy(path, dt=1e-3).label
        entries.append(PolicyEntry(label, lambda dt, overrides, p=path: load_policy(p, dt=dt), {"model": str(path)}))
    if not entries:
        raise ValueError(f"no *.zip models in {folder}")
    return entries


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=8, help="episodes per suite (default 8)")
    ap.add_argument("--duration", type=float, default=20.0, help="episode length [s] (default 20)")
    ap.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--models", type=Path, default=MODELS, help="folder of the models (default train/models)")
    ap.add_argument("--out", type=Path, default=Path("runs/sim2sim-models"), help="output folder")
    ap.add_argument("--cache", type=Path, default=Path("runs/sim2sim-jobs"), help="finished jobs, to resume")
    args = ap.parse_args(argv)
    try:
        run_sim2sim(model_entries(args.models), n_seeds=args.seeds, duration=args.duration, workers=args.workers,
                    out=args.out, cache=args.cache)
    except ValueError as exc:
        ap.error(str(exc))
    print(f"wrote {args.out / 'sim2sim.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
