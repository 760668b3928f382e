"""The policy registry: benchmark rows, and how packages above ``baselines`` add theirs.

A :class:`PolicyEntry` is a label and a factory. ``baselines`` defines the scripted controllers'
entries itself; packages that depend on ``baselines`` (``train`` for its shipped SB3 models) add
entries through the entry-point group :data:`ENTRY_POINT_GROUP` in their ``pyproject.toml``::

    [project.entry-points."mecanum_track.policies"]
    shipped_models = "train.policy:shipped_policies"

Each entry point names a callable ``() -> list[PolicyEntry]``. It must be cheap: load nothing heavy
(an SB3 model, say) until the entry's ``make`` is called, so that a benchmark of other rows never
opens that file. Files a user names (``mecanum-bench --model PATH``) go through the group
:data:`LOADER_GROUP`: callables ``(path) -> PolicyEntry | None`` that return None for a file they do
not recognise. ``baselines`` never imports those packages: dependencies point one way.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = ["PolicyEntry", "ENTRY_POINT_GROUP", "LOADER_GROUP", "MAX_LABEL", "check_label", "discovered_policies",
           "entry_for_file"]

ENTRY_POINT_GROUP = "mecanum_track.policies"
LOADER_GROUP = "mecanum_track.model_loaders"
#: The longest benchmark label [characters].
MAX_LABEL = 100


def check_label(label: Any, *, where: str = "label") -> str:
    """``label`` if it can head a row of the benchmark's CSV and Markdown tables, else a one-line error.

    A label is a string of 1 to :data:`MAX_LABEL` printable characters without ``|``: a newline
    would inject lines into benchmark.md, a ``|`` a column.

    Raises:
        ValueError: Naming ``where`` (e.g. a model sidecar and its key).
    """
    if not isinstance(label, str) or not 1 <= len(label) <= MAX_LABEL or not label.isprintable() or "|" in label:
        shown = repr(label) if not isinstance(label, str) else repr(label[:MAX_LABEL + 1])
        raise ValueError(f"{where} must be 1 to {MAX_LABEL} printable characters without '|', got {shown}")
    return label


@dataclass
class PolicyEntry:
    """A row of the benchmark: a label and a factory ``make(dt, overrides) -> policy``.

    ``overrides`` map a gain name to per-robot values (N, 3), from the scenarios'
    :attr:`~baselines.suites.ScenarioSpec.policy_overrides`; a factory applies those its policy has
    (an RL row passes them to its base controller) and ignores the others.
    """

    label: str
    make: Callable[[float, Mapping[str, Any]], Any]
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_label(self.label)


def discovered_policies(group: str = ENTRY_POINT_GROUP) -> list[PolicyEntry]:
    """The entries that installed packages register under ``group``, in entry-point name order.

    Raises:
        ValueError: One line naming the entry point whose provider failed or returned something
            other than a list of :class:`PolicyEntry`.
    """
    entries: list[PolicyEntry] = []
    for ep in sorted(metadata.entry_points(group=group), key=lambda e: e.name):
        try:
            provided = ep.load()()
        except ImportError:
            continue  # the provider's optional dependencies (e.g. the rl extra) are not installed
        except Exception as exc:  # noqa: BLE001 - any provider failure becomes one clear line
            raise ValueError(f"policy provider {ep.name!r} ({ep.value}) failed: {exc}") from exc
        if not isinstance(provided, list) or not all(isinstance(e, PolicyEntry) for e in provided):
            raise ValueError(f"policy provider {ep.name!r} ({ep.value}) must return a list of PolicyEntry")
        entries.extend(provided)
    return entries


def entry_for_file(path: str | os.PathLike[str], group: str = LOADER_GROUP, *,
                   vecnormalize: str | os.PathLike[str] | None = None) -> PolicyEntry:
    """The benchmark row for a model file the user named, from the first loader that recognises it.

    A loader is called as ``loader(path)``, or ``loader(path, vecnormalize=PATH)`` when observation
    statistics are given (``mecanum-bench --vecnormalize``).

    Raises:
        ValueError: One line if the file does not exist or no installed loader recognises it (the
            message says which extra provides the loaders when none is installed).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model file {path} {'is not a regular file' if path.exists() else 'does not exist'}")
    loaders = sorted(metadata.entry_points(group=group), key=lambda e: e.name)
    for ep in loaders:
        try:
            loader = ep.load()
        except ImportError:
            continue
        entry = loader(path) if vecnormalize is None else loader(path, vecnormalize=Path(vecnormalize))
        if entry is not None:
            return entry
    hint = (" (no model loaders are installed: the 'rl' extra provides them)" if not loaders else
            " (the installed loaders read mecanum-train models and plain Stable-Baselines3 zips; for anything "
            "else pass --policy module:attr, an object with predict(obs))")
    raise ValueError(f"no installed model loader recognises {path}{hint}")
