"""``python -m train`` = ``mecanum-train``."""

from .cli import main

raise SystemExit(main())
