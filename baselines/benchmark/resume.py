"""Resuming an interrupted benchmark: each finished policy's results, keyed by everything they depend on.

A finished policy leaves ``<out>/.partial/<key>.json`` (its metrics rows) and ``<key>.npz`` (its
plot traces, plain arrays: ``numpy.load(allow_pickle=False)``); nothing executable is ever read back.
The key (:func:`entry_key`) hashes the policy's label and info, the suites, seeds and duration,
the code version (:func:`code_version`: a hash of the sources of ``mecanum_env``, ``baselines`` and
the package that defines the policy) and the SHA-256 of the policy's model file, so results of other
code or of another model file are never reused. A file that cannot be read back, or does not hold
what its key promises, is ignored with a warning and recomputed. One benchmark at a time may use an
output folder (:class:`OutputLock`).
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import importlib.util
import io
import json
import os
import warnings
import weakref
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import metrics as M
from ..io import atomic_write_bytes, atomic_write_text, file_sha256
from ..registry import PolicyEntry

__all__ = ["OutputLock", "PartialStore", "code_version", "entry_key"]

_ROOT_PACKAGES = ("mecanum_env", "baselines")


@functools.cache
def _package_hash(package: str) -> str:
    """SHA-256 over the relative paths and bytes of a package's ``.py`` files ('' if not importable)."""
    try:
        spec = importlib.util.find_spec(package)  # locates the sources without importing them
    except (ImportError, ValueError):
        return ""
    if spec is None or not spec.origin:
        return ""
    root = Path(spec.origin).parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def code_version(extra_packages: Sequence[str] = ()) -> str:
    """A hash of the sources of ``mecanum_env``, ``baselines`` and ``extra_packages`` (hex, 16 digits)."""
    names = list(dict.fromkeys([*_ROOT_PACKAGES, *extra_packages]))
    return hashlib.sha256("".join(f"{n}:{_package_hash(n)};" for n in names).encode()).hexdigest()[:16]


def entry_key(entry: PolicyEntry, *, suites: Sequence[str], n_seeds: int, duration: float) -> str:
    """Identifies one policy's results for one benchmark configuration and code version."""
    package = (getattr(entry.make, "__module__", "") or "").split(".")[0]
    model = entry.info.get("model")
    model_sha = file_sha256(model) if model is not None and Path(model).is_file() else None
    desc = json.dumps({"label": entry.label, "info": entry.info, "suites": list(suites), "seeds": n_seeds,
                       "duration": duration, "code": code_version([package] if package else []),
                       "model_sha256": model_sha}, sort_keys=True, default=str)
    return hashlib.sha256(desc.encode()).hexdigest()[:20]


def _traces_to_npz(traces: dict[str, dict[str, Any]]) -> bytes:
    arrays: dict[str, np.ndarray] = {}
    for i, (key, tr) in enumerate(traces.items()):
        arrays[f"{i}/key"] = np.array(key)
        for name, value in tr.items():
            if value is not None:
                arrays[f"{i}/{name}"] = np.asarray(value)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _traces_from_npz(data: bytes) -> dict[str, dict[str, Any]]:
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        flat = {k: z[k] for k in z.files}
    groups: dict[str, dict[str, Any]] = {}
    for k, v in flat.items():
        i, name = k.split("/", 1)
        groups.setdefault(i, {})[name] = v
    out: dict[str, dict[str, Any]] = {}
    for g in groups.values():
        key = str(g.pop("key"))
        tr: dict[str, Any] = {"F_hat": None, "F_true": None}
        for name, v in g.items():
            tr[name] = float(v) if name == "limit" else v
        out[key] = tr
    return out


class PartialStore:
    """The finished policies of one output folder, ``<out>/.partial/``.

    Args:
        folder: The ``.partial`` folder (created on the first save).
    """

    def __init__(self, folder: str | os.PathLike[str]) -> None:
        self.folder = Path(folder)

    def save(self, key: str, rows: Sequence[dict[str, Any]], traces: dict[str, dict[str, Any]]) -> None:
        """Keep one policy's results (traces first: the rows file marks a complete entry)."""
        atomic_write_bytes(self.folder / f"{key}.npz", _traces_to_npz(traces))
        atomic_write_text(self.folder / f"{key}.json", json.dumps({"key": key, "rows": list(rows)}))

    def load(self, key: str, *, n_rows: int, label: str) -> tuple[list[dict[str, Any]], dict[str, Any]] | None:
        """One policy's results, or None if absent; a damaged entry is ignored with a warning.

        Args:
            key: The entry's :func:`entry_key`.
            n_rows: The number of rows a complete entry holds.
            label: The policy's label (each row must carry it).
        """
        rows_file, npz_file = self.folder / f"{key}.json", self.folder / f"{key}.npz"
        if not rows_file.exists():
            return None
        try:
            doc = json.loads(rows_file.read_text(encoding="utf-8"))
            rows = doc["rows"]
            needed = {"policy", "suite", "scenario", "seed", *M.EPISODE_KEYS}
            if (doc.get("key") != key or not isinstance(rows, list) or len(rows) != n_rows
                    or not all(isinstance(r, dict) and needed <= set(r) and r["policy"] == label for r in rows)):
                raise ValueError(f"it does not hold the {n_rows} rows of {label!r}")
            traces = _traces_from_npz(npz_file.read_bytes())
        except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile, EOFError) as exc:
            warnings.warn(f"ignoring the damaged resume file {rows_file} ({exc}); recomputing {label!r}",
                          RuntimeWarning, stacklevel=2)
            return None
        return rows, traces

    def count(self) -> int:
        """How many finished policies the folder holds."""
        return len(list(self.folder.glob("*.json"))) if self.folder.is_dir() else 0

    def clear(self) -> None:
        """Remove the entries, and the folder if nothing else is in it (after a completed run)."""
        if not self.folder.is_dir():
            return
        for p in [*self.folder.glob("*.json"), *self.folder.glob("*.npz")]:
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
        with contextlib.suppress(OSError):
            self.folder.rmdir()


#: The locks this process holds; a forked child closes its copies of their files (:func:`_drop_in_child`).
_HELD: weakref.WeakSet[OutputLock] = weakref.WeakSet()


def _drop_in_child() -> None:
    """In a forked child: close the inherited lock files without unlocking them.

    ``flock`` belongs to the open file, which parent and child share: a child that kept its copy
    (a benchmark worker, a plotting process) would hold the lock after the parent died, and a
    rerun would find the folder "in use". Closing the child's descriptor leaves the parent's lock.
    """
    for lock in list(_HELD):
        lock._forget()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_drop_in_child)


class OutputLock:
    """An exclusive lock on an output folder (``<out>/.bench.lock``, released when the process ends).

    Held by this process alone: forked children do not inherit it (:func:`_drop_in_child`), so a
    worker that outlives its parent cannot keep the folder locked.

    Raises:
        ValueError: On entry, if another benchmark holds the folder (one line naming it).
    """

    def __init__(self, out: str | os.PathLike[str]) -> None:
        self.path = Path(out) / ".bench.lock"
        self._fh: Any = None

    def __enter__(self) -> OutputLock:  # noqa: PYI034 - not meant to be subclassed
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(self.path, "a+")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.close()
            raise ValueError(f"--out {self.path.parent} is in use by another running benchmark "
                             f"(lock {self.path}); wait for it or choose another --out") from None
        self._fh = fh
        _HELD.add(self)
        return self

    def __exit__(self, *exc: object) -> None:
        _HELD.discard(self)
        if self._fh is not None:
            fcntl.flock(self._fh.fileno(), fcntl.LOCK_UN)
            self._fh.close()
            self._fh = None

    def _forget(self) -> None:
        """Close this copy of the lock file without unlocking (a forked child's copy)."""
        _HELD.discard(self)
        if self._fh is not None:
            with contextlib.suppress(OSError):
                self._fh.close()
            self._fh = None
