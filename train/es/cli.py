"""``python -m train.es``: evolution strategies for the residual on the tuned constant.

    python -m train.es                                  # seed 0, into runs/train/residual_es.zip
    python -m train.es --seed 1 --name es_1 --iterations 150
    python -m train.es --help

Every argument is checked before any work (one line naming the flag and its range, exit 2). The
run's state is kept in ``<log-dir>/<name>/``: an interrupted run (Ctrl-C, a kill) started again with the
same command resumes exactly where it stopped. The model and its JSON sidecar go to ``--out`` (default
the git-ignored ``runs/train/``; the shipped model is written only by docs/rl.md's reproduction
command, which names ``--out train/models``). The search itself is :func:`train.es.run_es`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path

from baselines.cli_kit import Parser, usage_errors, write_errors

from ..config import is_gains_file
from .search import DEFAULT_OUT, ESSettings, run_es

__all__ = ["build_parser", "main", "settings_from_args"]

_D = ESSettings()
#: ESSettings field -> flag.
_FLAGS = {f.name: "--" + f.name.replace("_", "-") for f in fields(ESSettings)}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (defaults are :class:`~train.es.ESSettings`')."""
    ap = Parser(prog="python -m train.es", description=__doc__.split("\n\n")[0])
    a = ap.add_argument
    a("--base-gains", default=_D.base_gains, help="gains of the boosted base: tuned, paper or a tuned-gains file")
    a("--boost-range", type=float, default=_D.boost_range, help="factor on the fixed boost: max(floor, 1 + range·a), (0, 100]")
    a("--boost-floor", type=float, default=_D.boost_floor,
      help="lowest factor on the fixed boost, [0, 1] (1: the residual only adds to the tuned constant)")
    a("--agent-hz", type=float, default=_D.agent_hz, help="agent decision rate [Hz]; 1000/agent-hz an integer")
    a("--duration", type=float, default=_D.duration, help="training episode length [s], (0, 60]")
    a("--iterations", type=int, default=_D.iterations, help="ES iterations, 1..100000")
    a("--directions", type=int, default=_D.directions, help="directions per iteration (2x robots per batch), 1..500")
    a("--sigma", type=float, default=_D.sigma, help="exploration step in weight space, (0, 1]")
    a("--lr", type=float, default=_D.lr, help="Adam step size, (0, 1]")
    a("--net-arch", type=int, nargs="+", default=list(_D.net_arch), help="hidden units (tanh), 1-4 layers of 1..256")
    a("--seed", type=int, default=_D.seed, help="initial weights, directions and training episodes, 0..99")
    a("--eval-every", type=int, default=_D.eval_every, help="iterations between held-out evaluations")
    a("--eval-episodes", type=int, default=_D.eval_episodes, help="held-out train_eval episodes, 1..256")
    a("--eval-duration", type=float, default=_D.eval_duration, help="held-out episode length [s], (0, 60]")
    a("--name", default=_D.name, help="model file name (no folder)")
    a("--out", type=Path, default=DEFAULT_OUT, help="folder of <name>.zip and <name>.json")
    a("--log-dir", type=Path, default=DEFAULT_OUT, help="parent of the run folder <log-dir>/<name> (resume state)")
    a("--threads", type=int, default=1, help="torch threads (the run itself is numpy), 1..64")
    a("--no-progress", action="store_true", help="no progress bar (a line per held-out evaluation instead)")
    return ap


def settings_from_args(ap: argparse.ArgumentParser, args: argparse.Namespace) -> ESSettings:
    """:class:`~train.es.ESSettings` of parsed arguments (``ap.error`` naming the flag if out of range)."""
    try:
        return ESSettings(base_gains=args.base_gains, boost_range=args.boost_range,
                          boost_floor=args.boost_floor, agent_hz=args.agent_hz,
                          duration=args.duration, iterations=args.iterations, directions=args.directions,
                          sigma=args.sigma, lr=args.lr, net_arch=tuple(args.net_arch), seed=args.seed,
                          eval_every=args.eval_every, eval_episodes=args.eval_episodes,
                          eval_duration=args.eval_duration, name=args.name, out=args.out, log_dir=args.log_dir)
    except ValueError as exc:
        key = str(exc).split(" ", 1)[0]
        ap.error(f"argument {_FLAGS.get(key, key)}: {str(exc).split(' ', 1)[1]}")


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m train.es [options]``."""
    ap = build_parser()
    args = ap.parse_args(argv)
    if not 1 <= args.threads <= 64:
        ap.error(f"argument --threads: must be an integer in [1, 64], got {args.threads}")
    s = settings_from_args(ap, args)
    if args.base_gains not in ("paper", "tuned") and not is_gains_file(args.base_gains):
        ap.error(f"argument --base-gains: must be paper, tuned or an existing file, got {args.base_gains[:120]!r}")
    from baselines.io import check_writable_dir

    with usage_errors(ap):  # before torch is imported and the run folder is read
        check_writable_dir(s.out, name="--out")
        check_writable_dir(Path(s.log_dir) / s.name, name="--log-dir")
    import torch as th

    th.set_num_threads(args.threads)
    from baselines.io import mask_secrets, shell_words

    words = [mask_secrets(a) for a in (sys.argv[1:] if argv is None else argv)]
    command = ("python -m train.es " + shell_words(words)).rstrip()
    bar = None
    if not args.no_progress:
        from mecanum_env.optional import try_import

        with try_import("tqdm", extra="rl") as tq:
            from tqdm import tqdm
        bar = tqdm(total=s.iterations, unit="it", desc="ES") if tq.is_successful() else None

    def progress(it: int, total: int, row: dict | None) -> None:
        if bar is not None:
            bar.n = it
            if row is not None:
                bar.set_postfix(J=f"{row['J']:.4f}", dJ=f"{row['d_J']:+.4f}", dRMSE=f"{row['d_rmse_pos_vs_ipdsmc_mm']:+.3f}mm")
            bar.refresh()
        elif row is not None:
            print(f"[iteration {it}/{total}] held-out J {row['J']:.4f} (paired {row['d_J']:+.4f}), "
                  f"RMSE pos {row['rmse_pos_mm']:.3f} mm (paired {row['d_rmse_pos_vs_ipdsmc_mm']:+.3f})", flush=True)

    def resumed(run_dir: Path, iteration: int) -> None:
        message = f"resuming the run in {run_dir} after iteration {iteration} of {s.iterations}"
        if bar is not None:
            bar.write(message, file=sys.stderr)
            bar.n = iteration
            bar.refresh()
        else:
            print(message, file=sys.stderr, flush=True)

    try:
        path, meta = run_es(s, command=command, progress=progress, on_resume=resumed)
    except (ValueError, OSError) as exc:
        if bar is not None:  # cleared first: the error is a line of its own, with no bar drawn again under it
            bar.leave = False
            bar.close()
            bar = None
        if isinstance(exc, ValueError):
            ap.error(str(exc))
        with write_errors(ap):  # a full disk: one line; the run state written so far resumes the run
            raise
    finally:
        if bar is not None:
            bar.close()
    c, t = meta["cost"], meta["training"]
    best = next(h for h in meta["eval"]["history"] if h["iteration"] == t["best_iteration"])
    from ..policy import benchmark_label

    print(f"saved {path} (+ {path.with_suffix('.json').name}); its row in mecanum-bench --model {path}: "
          f"{benchmark_label(path)!r}")
    print(f"{t['iterations']} iterations, {t['episodes']} episodes in {c['wall_s']:.0f} s; best held-out at "
          f"iteration {t['best_iteration']}: J {best['J']:.4f} (paired {best['d_J']:+.4f}), RMSE pos "
          f"{best['rmse_pos_mm']:.3f} mm (paired {best['d_rmse_pos_vs_ipdsmc_mm']:+.3f})")
    return 0
