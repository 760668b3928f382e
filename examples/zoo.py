"""rl-zoo3's scripts with mecanum_env's ids registered (``record_video`` has no ``--gym-packages``).

    PYTHONPATH=. python examples/zoo.py record_video --algo ppo --env MecanumTrackAgent-v0 -f runs/zoo -n 500

The first argument names the rl-zoo3 script (``train``, ``enjoy``, ``record_video``); the rest are its own.
"""

from __future__ import annotations

import runpy
import sys

import mecanum_env  # noqa: F401  (registers the ids before rl-zoo3 looks them up)

SCRIPTS = ("train", "enjoy", "record_video")

if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] not in SCRIPTS:
        sys.exit(f"usage: python examples/zoo.py {{{','.join(SCRIPTS)}}} [rl-zoo3 arguments]")
    name = sys.argv[1]
    sys.argv = [f"rl_zoo3.{name}", *sys.argv[2:]]
    runpy.run_module(f"rl_zoo3.{name}", run_name="__main__", alter_sys=True)
