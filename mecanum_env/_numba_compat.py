"""The numba and llvmlite releases this project is tested with, and whether the installed ones are those.

The compiler layer (:mod:`mecanum_env.jit`, :mod:`mecanum_env._numba_cache`) uses a few of numba's
internal classes, whose shape changes between numba's minor releases. It uses them only where
:func:`untested` finds the installed numba and llvmlite inside :data:`TESTED` (the ranges that
pyproject.toml declares); elsewhere it falls back on numba's public API.
"""

from __future__ import annotations

import re

__all__ = ["TESTED", "version_tuple", "untested"]

#: ``package -> (lowest tested release, first release not tested)``, as pyproject.toml declares them.
TESTED: dict[str, tuple[tuple[int, ...], tuple[int, ...]]] = {
    "numba": ((0, 68, 1), (0, 69)),
    "llvmlite": ((0, 50, 0), (0, 51)),
}


def version_tuple(version: str) -> tuple[int, ...]:
    """The leading numeric components of a version string: ``"0.68.1rc1"`` -> ``(0, 68, 1)``."""
    parts = []
    for part in version.split("."):
        m = re.match(r"\d+", part)
        if m is None:
            break
        parts.append(int(m.group()))
        if m.end() != len(part):
            break
    return tuple(parts)


def untested() -> str | None:
    """Why the installed numba or llvmlite is outside :data:`TESTED` (one line), or None if both are inside."""
    import llvmlite
    import numba

    for name, module in (("numba", numba), ("llvmlite", llvmlite)):
        low, high = TESTED[name]
        v = version_tuple(module.__version__)
        if not low <= v < high:
            return (f"{name} {module.__version__} is outside the tested range "
                    f">={'.'.join(map(str, low))},<{'.'.join(map(str, high))}")
    return None
