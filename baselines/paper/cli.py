"""``mecanum-paper``: the paper reproduction's command line.

    mecanum-paper                         # everything, 30 s episodes, into runs/paper
    mecanum-paper --out results/paper     # the documented reproduction (make paper)
    mecanum-paper --duration 20 --no-sensitivity --omega0 20,50,100,200

Arguments and the output folder are checked before any run; a bad one is a one-line error naming
it (exit status 2).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from ..cli_kit import Parser, number, number_list, path, usage_errors, write_errors
from ..io import check_writable_dir, provenance
from ..policies import MAX_GAIN
from .experiments import DEFAULT_OMEGA0, MAX_DURATION, reproduce
from .report import write_results

__all__ = ["DEFAULT_OUT", "build_parser", "main"]

#: Where a plain ``mecanum-paper`` writes (git-ignored); ``make paper`` names ``results/paper``.
DEFAULT_OUT = Path("runs/paper")


def build_parser() -> Parser:
    """The argument parser of ``mecanum-paper``."""
    ap = Parser(prog="mecanum-paper", description=(__doc__ or "").split("\n\n")[0],
                formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=number(float, 15, MAX_DURATION, what="a number of seconds (the step turns "
                                                                        "at 10 s)"),
                    default=30.0, help="episode length [s] (>= 15; default 30)")
    ap.add_argument("--out", type=path, default=DEFAULT_OUT, help=f"output directory (default {DEFAULT_OUT})")
    ap.add_argument("--omega0", type=number_list(float, 0, MAX_GAIN, low_open=True),
                    default=list(DEFAULT_OMEGA0), help="comma-separated ω0 values of the sweep [rad/s] "
                    f"(default {','.join(f'{w:g}' for w in DEFAULT_OMEGA0)})")
    ap.add_argument("--no-sweep", action="store_true", help="skip the ω0 sweep")
    ap.add_argument("--no-sensitivity", action="store_true", help="skip the sensitivity experiments")
    ap.add_argument("--no-figures", action="store_true", help="write the tables only")
    ap.add_argument("--quiet", action="store_true", help="no progress output")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``mecanum-paper``; returns the exit status."""
    ap = build_parser()
    args = ap.parse_args(argv)
    w0s = list(args.omega0)
    with usage_errors(ap):  # nothing is created by these checks
        out = check_writable_dir(args.out, name="--out")
    origin = provenance(["mecanum-paper", *(sys.argv[1:] if argv is None else argv)])
    say = None if args.quiet else (lambda msg: print(msg, flush=True))
    try:
        with usage_errors(ap):
            res = reproduce(duration=args.duration, out_dir=None, sweep=not args.no_sweep,
                            sensitivity=not args.no_sensitivity, omega0_values=w0s, log=say)
    except KeyboardInterrupt:
        print("mecanum-paper: interrupted; nothing was written", file=sys.stderr)
        return 130
    with write_errors(ap):  # a full disk: one line naming the file; the previous results stay whole
        write_results(res, out, figures=not args.no_figures, origin=origin)
    if say is not None:
        say(f"wrote {out}/")
    for c in res.claims:
        print(f"claim {c['claim']}: {'reproduced' if c['reproduced'] else 'NOT reproduced'} — {c['evidence']}")
    return 0
