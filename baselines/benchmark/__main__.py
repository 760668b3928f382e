"""``python -m baselines.benchmark``: the same as ``mecanum-bench``."""

from .cli import main

raise SystemExit(main())
