"""``python -m baselines.paper``: the same as ``mecanum-paper``."""

from .cli import main

raise SystemExit(main())
