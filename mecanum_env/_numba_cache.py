"""Where numba caches the compiled kernels: a folder keyed by the source of every kernel.

numba keys a cached function on its own file only (its modification time and size). A kernel
that calls or inlines a compiled function of another file keeps its old machine code when only
that other file changes: after an upgrade or a ``git pull``, a warm cache could run yesterday's
physics. So the cache of this project lives in a folder named by a hash of the sources of the
packages that hold kernels (``mecanum_env`` and ``baselines``): any change to any of them starts a
new, cold folder. The base folder is ``NUMBA_CACHE_DIR`` where the user sets it, else the user's
cache folder (``$XDG_CACHE_HOME`` or ``~/.cache``) / ``mecanum-track/numba``.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

__all__ = ["KERNEL_PACKAGES", "source_digest", "cache_dir", "configure"]

#: The project's packages that define numba kernels (their sources key the cache folder).
KERNEL_PACKAGES: tuple[str, ...] = ("mecanum_env", "baselines")
_ROOT = Path(__file__).resolve().parent.parent


def source_digest(root: str | os.PathLike[str] = _ROOT, packages: tuple[str, ...] = KERNEL_PACKAGES) -> str:
    """A hash of the names and bytes of every ``.py`` file of ``packages`` under ``root`` (16 hex digits)."""
    h = hashlib.sha256()
    for pkg in packages:
        for path in sorted((Path(root) / pkg).rglob("*.py")):
            h.update(path.relative_to(root).as_posix().encode())
            h.update(b"\0")
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()[:16]


def cache_dir(base: str | os.PathLike[str] | None = None) -> Path:
    """The cache folder of the current sources under ``base`` (default: see the module docstring)."""
    if base is None or str(base) == "":
        xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        base = os.path.join(xdg, "mecanum-track", "numba")
    return Path(base) / f"src-{source_digest()}"


def configure() -> None:
    """Point numba's cache at :func:`cache_dir` of ``NUMBA_CACHE_DIR`` (for the kernels decorated after)."""
    import numba

    numba.config.CACHE_DIR = str(cache_dir(os.environ.get("NUMBA_CACHE_DIR") or None))
