"""The no-learning ablation of a gated residual: the same agent interface with a constant action.

    python -m train.constant runs/train/residual_ppo_tuned.zip --action 1 1 1 --name const_tuned

With the signed or reaching gate (:attr:`train.residual.AgentConfig.gate_mode`) a constant action
a is a fixed extra reaching term budget·a·clip(s/gate, −1, 1) on the base's held sliding
variable: what the structure buys before any learning. This writes a copy of a trained PPO model
whose actor outputs exactly ``a`` whatever it observes (output layer zeroed, bias = a; only the
weights are read and rewritten, nothing is unpickled), with a sidecar of its own (label "<base> + constant gain"), so the benchmark runs it like any model
(``mecanum-bench --model``). Nothing is trained.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from baselines.cli_kit import Parser, number, path, usage_errors, write_errors

__all__ = ["constant_model", "main"]


def constant_model(model_path: str | Path, action: Sequence[float], *, name: str, out: str | Path) -> Path:
    """Write ``<out>/<name>.zip`` (+ sidecar): the PPO model at ``model_path`` with the constant action.

    Args:
        model_path: A PPO residual model saved by ``mecanum-train`` (its sidecar is read and checked).
        action: The constant action, one value in [-1, 1] per action dimension.
        name: File name of the new model (no folder).
        out: Folder to write into.

    Raises:
        ValueError: One line for a model that is not PPO in residual mode, or an action of the wrong
            length or outside [-1, 1].
    """
    import numpy as np
    import torch as th

    from .actor import read_weights, with_weights
    from .policy import load_policy, read_model_config
    from .run import write_model

    meta = read_model_config(model_path)
    if meta.get("algo") != "ppo" or meta["agent"]["mode"] != "residual":
        raise ValueError(f"model must be a PPO residual, got algo {meta.get('algo')!r}, mode {meta['agent']['mode']!r}")
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.any(np.abs(a) > 1):
        raise ValueError(f"action must be 3 numbers in [-1, 1], got {list(action)}")
    load_policy(model_path)  # hash-checked, and its weights fit the sidecar
    state = read_weights(model_path)  # weights only: the zip's pickled entries are copied unread
    state["action_net.weight"] = th.zeros_like(state["action_net.weight"])
    state["action_net.bias"] = th.as_tensor(a, dtype=state["action_net.bias"].dtype)
    base = meta["label"].split(" + ")[0]
    new: dict[str, Any] = {k: v for k, v in meta.items() if k != "sha256"}
    new.update(label=f"{base} + constant gain", eval={**meta["eval"], "history": []},
               constant={"action": a.tolist(), "from": str(model_path), "from_sha256": meta.get("sha256")})
    return write_model(with_weights(model_path, state), new, Path(out), name)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.constant MODEL.zip --action A0 A1 A2 --name NAME [--out DIR]``."""
    ap = Parser(prog="python -m train.constant", description=__doc__.split("\n\n")[0])
    ap.add_argument("model", type=Path, help="a PPO residual model saved by mecanum-train (.zip)")
    ap.add_argument("--action", type=number(float, -1, 1), nargs=3, required=True, help="the constant action, each in [-1, 1]")
    ap.add_argument("--name", required=True, help="file name of the new model")
    ap.add_argument("--out", type=path, default=Path("runs") / "train", help="folder to write into")
    args = ap.parse_args(argv)
    if not args.name or "/" in args.name or args.name.startswith("."):
        ap.error(f"argument --name: must be a plain file name, got {args.name!r}")
    with usage_errors(ap), write_errors(ap):
        written = constant_model(args.model, args.action, name=args.name, out=args.out)
    print(f"wrote {written}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
