"""The tuned-gains file: checked before a study runs, merged into atomically after it.

The format (``mecanum-track/tuned-gains/1``) is what :func:`baselines.gains.load_tuned_gains` reads:
``{"schema", "description", "controllers": {name: entry}}``, one entry per controller (gains,
held-out figures, seeds, the study, provenance; see docs/tuning.md).
"""

from __future__ import annotations

import contextlib
import fcntl
import math
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from baselines.io import atomic_write_json, read_json

from .config import TuneError, check_output_dir

__all__ = ["TUNED_SCHEMA", "check_output", "json_clean", "write_tuned_gains"]

TUNED_SCHEMA = "mecanum-track/tuned-gains/1"
_DESCRIPTION = ("Gains tuned by mecanum-tune (docs/tuning.md): per controller, the winner of the top trials "
                "re-evaluated on held-out seeds; the benchmark reads controllers.*.gains.")


def _read_existing(path: Path) -> dict[str, Any]:
    if not path.exists():
        return {}
    if not path.is_file():
        raise TuneError(f"--output {path} exists and is not a file")
    try:
        data = read_json(path, what="tuned-gains file")
    except ValueError as exc:
        raise TuneError(f"--output: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("controllers", {}), dict):
        raise TuneError(f"--output: tuned-gains file {path} must be a JSON object with a 'controllers' object; "
                        "fix or delete it")
    return data


def check_output(path: str | os.PathLike[str]) -> Path:
    """Check, before any work, that the tuned-gains file ``path`` can be merged into.

    Its folder (or, if missing, its nearest existing ancestor) must be writable; nothing is created; an existing file must be a tuned-gains
    file (JSON object with a ``controllers`` object).

    Raises:
        TuneError: One line naming ``--output`` and what is wrong.
    """
    path = Path(path)
    if path.exists() and path.is_dir():
        raise TuneError(f"--output must be a file path, got the folder {str(path)!r}")
    check_output_dir(path.parent, name="--output's folder")
    _read_existing(path)
    return path


@contextlib.contextmanager
def _locked(directory: Path) -> Iterator[None]:
    """An exclusive lock on ``directory`` (flock on the directory itself: no lock file left behind)."""
    fd = os.open(directory, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


def write_tuned_gains(path: str | os.PathLike[str], controller: str, entry: Mapping[str, Any]) -> dict[str, Any]:
    """Merge ``entry`` as ``controllers[controller]`` into the tuned-gains file ``path``.

    Read, update and replace (:func:`baselines.io.atomic_write_json`) happen under a lock on the
    file's folder, so concurrent writers for different controllers never lose each other's entries
    and a reader never sees a half-written file. The benchmark reads ``controllers[name]["gains"]``.

    Returns:
        The whole file's content after the merge.

    Raises:
        TuneError: The existing file is not a tuned-gains file, or ``entry`` holds no ``gains``.
    """
    path = Path(path)
    if not isinstance(entry, Mapping) or not isinstance(entry.get("gains"), Mapping):
        raise TuneError(f"the entry for {controller!r} must be a mapping with a 'gains' mapping")
    check_output(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _locked(path.parent):
        data = _read_existing(path)
        data["schema"] = TUNED_SCHEMA
        data["description"] = _DESCRIPTION
        controllers = dict(data.get("controllers", {}))
        controllers[str(controller)] = json_clean(entry)
        data["controllers"] = dict(sorted(controllers.items()))
        atomic_write_json(path, data)
    return data


def json_clean(x: Any) -> Any:
    """``x`` as plain JSON values: numpy scalars and arrays converted, non-finite floats as None."""
    if isinstance(x, Mapping):
        return {str(k): json_clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_clean(x.tolist())
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if isinstance(x, np.integer):
        return int(x)
    return x
