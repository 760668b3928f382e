"""``mecanum-bench``: the benchmark's command line.

    mecanum-bench                         # all policies, all suites, 40 seeds, 20 s, into runs/bench
    mecanum-bench --policies ipdsmc ipd --suites paper randomized --seeds 8 --duration 10
    mecanum-bench --out results           # the documented reproduction (make bench)
    mecanum-bench --sweep                 # the one-factor-at-a-time robustness sweeps as well

Every argument is checked, and the output folder tried for writing, before any episode runs; a bad
one is a one-line error naming it (exit status 2). Ctrl-C keeps the finished policies: the same
command resumes (exit status 130); SIGTERM and SIGHUP do the same (143, 129). The workers die with
the process even when it is killed (SIGKILL), and the rerun resumes. A worker that is killed on its
own (the OOM killer) loses its policy only: the others finish, then one line says so (exit status 1)
and the rerun resumes.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..cli_kit import Parser, number, path, usage_errors
from ..gains import SHIPPED_TUNED_GAINS
from ..io import check_writable_dir, os_error_line, provenance
from ..lifeline import stop_signals_interrupt
from ..pool import WorkersGone
from ..registry import PolicyEntry
from ..suites import SUITES
from .policies import default_policies, select_policies
from .resume import PartialStore
from .run import MAX_DURATION, MAX_JOBS, MAX_SEEDS, run_benchmark
from .sweeps import run_sweeps

__all__ = ["DEFAULT_OUT", "build_parser", "main"]

#: Where a plain ``mecanum-bench`` writes (git-ignored); ``make bench`` names ``results/``.
DEFAULT_OUT = Path("runs/bench")
_SEEDS = number(int, 1, MAX_SEEDS)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``mecanum-bench``."""
    ap = Parser(prog="mecanum-bench", description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--policies", nargs="+", default=None,
                    help="labels or controller names to run (default: all available)")
    ap.add_argument("--suites", nargs="+", default=list(SUITES), choices=list(SUITES), help="scenario suites")
    ap.add_argument("--seeds", type=_SEEDS, default=40,
                    help="episodes per randomised suite (split across its scenarios)")
    ap.add_argument("--duration", type=number(float, 0, MAX_DURATION, low_open=True, what="a number of seconds"), default=20.0, help="episode length [s]")
    ap.add_argument("--out", type=path, default=DEFAULT_OUT, help="output folder")
    ap.add_argument("--tuned", type=path, default=SHIPPED_TUNED_GAINS,
                    help="tuned-gains file written by mecanum-tune (default: the shipped one)")
    ap.add_argument("--no-tuned", action="store_true", help="no tuned-gain rows")
    ap.add_argument("--model", type=path, nargs="*", default=None,
                    help="model files: saved by mecanum-train, or plain Stable-Baselines3 zips trained on a "
                         "registered MecanumTrack id, as rows beside the models installed packages register "
                         "(--model with no file: no models at all)")
    ap.add_argument("--vecnormalize", type=path, default=None,
                    help="SB3 VecNormalize statistics (VecNormalize.save) of the plain SB3 zips given with --model")
    ap.add_argument("--policy", action="append", default=[], metavar="MODULE:ATTR",
                    help="a Python object with predict(obs) (or a factory of one), e.g. mypkg.ctrl:MyPolicy or "
                         "./my_policy.py:policy; repeatable")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    ap.add_argument("--sweep", action="store_true", help="also run the one-factor-at-a-time robustness sweeps")
    ap.add_argument("--sweep-seeds", type=_SEEDS, default=8, help="episodes per sweep point")
    ap.add_argument("--jobs", type=number(int, 1, MAX_JOBS), default=min(2, os.cpu_count() or 1),
                    help="worker processes (one policy each; results do not depend on it)")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``mecanum-bench``; returns the exit status."""
    ap = build_parser()
    args = ap.parse_args(argv)
    with usage_errors(ap):  # nothing is created by these checks
        entries = default_policies(tuned_file=None if args.no_tuned else args.tuned, models=args.model or (),
                                   discover=args.model != [], vecnormalize=args.vecnormalize,
                                   user_policies=args.policy)
        entries = select_policies(entries, args.policies)
        out = check_writable_dir(args.out, name="--out")
    origin = provenance(["mecanum-bench", *(sys.argv[1:] if argv is None else argv)])
    with stop_signals_interrupt() as stopped:
        return _run(args, ap, entries, out, origin, stopped)


def _run(args: argparse.Namespace, ap: argparse.ArgumentParser, entries: list[PolicyEntry], out: Path,
         origin: dict[str, Any], stopped: list[int]) -> int:
    """The run of a checked command line; ``stopped`` receives a SIGTERM's or SIGHUP's number."""
    try:
        with usage_errors(ap):
            _, text = run_benchmark(entries, suites=args.suites, n_seeds=args.seeds, duration=args.duration,
                                    out=out, plots=not args.no_plots, show_progress=not args.no_progress,
                                    jobs=args.jobs, origin=origin)
            print(text)
            if args.sweep:
                run_sweeps(entries, n_seeds=args.sweep_seeds, duration=args.duration, out=out,
                           plots=not args.no_plots, origin=origin)
    except OSError as exc:  # a full disk, a folder removed or made read-only under a running benchmark
        print(f"mecanum-bench: error: {os_error_line(exc)}", file=sys.stderr)
        return 1
    except WorkersGone as exc:  # a worker killed (the OOM killer, say): the finished policies are kept
        print(f"mecanum-bench: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        kept = PartialStore(out / ".partial").count()
        print(f"mecanum-bench: interrupted; {kept} of {len(entries)} policies finished and are kept in "
              f"{out / '.partial'}; rerun the same command to resume", file=sys.stderr)
        return 128 + int(stopped[0] if stopped else signal.SIGINT)
    print(f"\nwrote {out / 'benchmark.md'} and {out / 'benchmark.csv'}", file=sys.stderr)
    return 0
