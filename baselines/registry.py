"""The policy registry: benchmark rows, and how packages above ``baselines`` add theirs.

A :class:`PolicyEntry` is a label and a factory. ``baselines`` defines the scripted controllers'
entries itself; packages that depend on ``baselines`` (``train`` for its shipped SB3 models) add
entries through the entry-point group :data:`ENTRY_POINT_GROUP` in their ``pyproject.toml``::

    [project.entry-points."mecanum_track.policies"]
    shipped_models = "train.policy:shipped_policies"

Each entry point names a callable ``() -> list[PolicyEntry]``. It must be cheap: load nothing heavy
(an SB3 model, say) until the entry's ``make`` is called, so that a benchmark of other rows never
opens that file. ``baselines`` never imports those packages: dependencies point one way.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

__all__ = ["PolicyEntry", "ENTRY_POINT_GROUP", "discovered_policies"]

ENTRY_POINT_GROUP = "mecanum_track.policies"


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
