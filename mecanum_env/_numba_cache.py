"""Where the project's compiled functions are cached, keyed on their own sources.

numba keys a cached function on the file that defines it. A kernel that calls a compiled function of
another file, or reads one of its constants (numba freezes it into the machine code), keeps its old
code when only that other file changes: after an upgrade or a ``git pull`` a warm cache could run
yesterday's physics. So each function compiled through :mod:`mecanum_env.jit` is cached under a key
of its own sources (:func:`sources`: its file and every file of the project that one imports at module
level, transitively), the Python, numba, llvmlite and LLVM versions and the pipeline variant: an edit
of any other file (a report, a CLI) keeps the cache.

The folder is :func:`base_dir` (``NUMBA_CACHE_DIR`` where the user sets it, else ``$XDG_CACHE_HOME``
or ``~/.cache``, then ``mecanum-track/numba``), one subfolder per module and key. numba's own
configuration is left alone: a user's ``cache=True`` functions are cached where numba puts them.

The placement is made with numba's cache-locator classes (``numba.core.caching``): used only where the
installed numba is a tested one and these classes have the shape expected (:data:`UNAVAILABLE` is
None); elsewhere the project's functions are compiled uncached (every process compiles them again),
not cached where a change of another file would go unseen.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import os
import platform
from pathlib import Path
from typing import Any

from ._numba_compat import untested

__all__ = ["UNAVAILABLE", "sources", "source_digest", "base_dir", "cache_path", "enable"]


def _package_root(path: Path) -> tuple[Path, list[str]]:
    """The folder above the file's top-level package and the file's package as parts (``mecanum_env/x.py``
    -> its parent folder, ``["mecanum_env"]``)."""
    parts: list[str] = []
    folder = path.parent
    while (folder / "__init__.py").is_file():
        parts.insert(0, folder.name)
        folder = folder.parent
    return folder, parts


def _module_file(root: Path, dotted: str) -> Path | None:
    base = root.joinpath(*dotted.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _module_level(tree: ast.AST) -> list[ast.AST]:
    """The nodes that run when the module is imported: all but the bodies of functions."""
    out: list[ast.AST] = []
    todo = [tree]
    while todo:
        node = todo.pop()
        out.append(node)
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            todo.extend(ast.iter_child_nodes(node))
    return out


@functools.lru_cache(maxsize=None)
def _imported(path: Path, packages: frozenset[str]) -> tuple[Path, ...]:
    """The files of the top-level ``packages`` (under ``path``'s root) that ``path`` imports at module level
    (``from pkg import name`` imports the submodule ``pkg.name`` where that is a file, else ``pkg``)."""
    root, package = _package_root(path)
    found: set[Path | None] = set()
    for node in _module_level(ast.parse(path.read_bytes(), filename=str(path))):
        names: list[tuple[str, str | None]] = []  # (module, name imported from it)
        if isinstance(node, ast.Import):
            names = [(a.name, None) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1] + ([base] if base else []))
            names = [(base, a.name) for a in node.names]
        for module, name in names:
            if module.split(".")[0] in packages:
                sub = _module_file(root, f"{module}.{name}") if name else None
                found.add(sub or _module_file(root, module))
    return tuple(sorted(f for f in found if f is not None and f != path))


def sources(path: str | os.PathLike[str]) -> tuple[Path, ...]:
    """The file ``path`` and every file of its own top-level package or of this compiler layer's
    (``mecanum_env``) that it imports at module level, transitively (sorted)."""
    start = Path(path).resolve()
    _, package = _package_root(start)
    packages = frozenset({package[0] if package else start.stem, __name__.split(".")[0]})
    seen = {start}
    todo = [start]
    while todo:
        for dep in _imported(todo.pop(), packages):
            if dep not in seen:
                seen.add(dep)
                todo.append(dep)
    return tuple(sorted(seen))


def _versions() -> str:
    import llvmlite
    import llvmlite.binding as llvm
    import numba

    return (f"{platform.python_implementation()} {platform.python_version()}; numba {numba.__version__}; "
            f"llvmlite {llvmlite.__version__}; LLVM {'.'.join(map(str, llvm.llvm_version_info))}")


def source_digest(path: str | os.PathLike[str], *, variant: str) -> str:
    """A hash (16 hex digits) of the :func:`sources` of ``path`` (names relative to their root, and bytes),
    the versions of Python, numba, llvmlite and LLVM, and the pipeline ``variant``."""
    files = sources(path)
    root, _ = _package_root(Path(path).resolve())
    h = hashlib.sha256(f"{variant}\0{_versions()}\0".encode())
    for f in files:
        h.update(f.relative_to(root).as_posix().encode() + b"\0")
        h.update(f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def base_dir() -> Path:
    """The cache's base folder: ``NUMBA_CACHE_DIR`` where set, else the user's cache folder / mecanum-track/numba."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user:
        return Path(user)
    xdg = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(xdg) / "mecanum-track" / "numba"


def cache_path(path: str | os.PathLike[str], *, variant: str) -> Path:
    """The folder that holds the cached functions of the module file ``path`` for its current sources."""
    root, package = _package_root(Path(path).resolve())
    stem = Path(path).stem
    module = ".".join(package if stem == "__init__" else package + [stem])
    return base_dir() / f"{module}-{source_digest(path, variant=variant)}"


@functools.lru_cache(maxsize=None)
def _module_cache_path(path: str, variant: str) -> Path:
    return cache_path(path, variant=variant)  # once per module: its functions are decorated at its import


def _unavailable() -> str | None:
    reason = untested()
    if reason:
        return reason
    try:
        from numba.core.caching import CompileResultCacheImpl, FunctionCache, NullCache, _CacheLocator  # noqa: F401
    except ImportError as e:
        return f"numba's cache classes are missing ({e})"
    needed = {"get_cache_path", "get_source_stamp", "get_disambiguator"}
    if not needed <= set(getattr(_CacheLocator, "__abstractmethods__", ())):
        return "numba's _CacheLocator lacks the methods this project implements"
    if not isinstance(getattr(CompileResultCacheImpl, "_locator_classes", None), list):
        return "numba's CompileResultCacheImpl has no _locator_classes list"
    if getattr(FunctionCache, "_impl_class", None) is not CompileResultCacheImpl:
        return "numba's FunctionCache is not built on CompileResultCacheImpl"
    return None


#: Why the project's functions are compiled uncached in this install (one line), or None: cached.
UNAVAILABLE: str | None = _unavailable()


@functools.lru_cache(maxsize=None)
def _cache_class(variant: str) -> type:
    """numba's ``FunctionCache`` with :func:`cache_path` as the folder and the digest as the source stamp."""
    from numba.core.caching import CompileResultCacheImpl, FunctionCache, _CacheLocator

    class SourcesLocator(_CacheLocator):
        def __init__(self, py_func: Any, py_file: str) -> None:
            self._lineno = py_func.__code__.co_firstlineno
            self._path = _module_cache_path(str(Path(py_file).resolve()), variant)
            self._stamp = self._path.name

        def get_cache_path(self) -> str:
            return str(self._path)

        def get_source_stamp(self) -> str:
            return self._stamp

        def get_disambiguator(self) -> str:
            return str(self._lineno)

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> SourcesLocator | None:
            if not os.path.isfile(py_file):
                return None
            self = cls(py_func, py_file)
            try:
                self.ensure_cache_path()
            except OSError:
                return None
            return self

    class SourcesCacheImpl(CompileResultCacheImpl):
        _locator_classes = [SourcesLocator]

    class SourcesCache(FunctionCache):
        _impl_class = SourcesCacheImpl

    return SourcesCache


def enable(dispatcher: Any, *, variant: str) -> bool:
    """Cache ``dispatcher`` (a numba dispatcher compiled uncached) in :func:`cache_path` of its file;
    False where it stays uncached (:data:`UNAVAILABLE`, or no writable folder)."""
    if UNAVAILABLE is not None:
        return False
    from numba.core.caching import NullCache

    if not isinstance(getattr(dispatcher, "_cache", None), NullCache):
        return False
    try:
        dispatcher._cache = _cache_class(variant)(dispatcher.py_func)
    except (OSError, RuntimeError):
        return False
    return True
