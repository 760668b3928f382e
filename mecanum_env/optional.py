"""Optional dependencies, imported in one place (after Optuna's ``optuna._imports.try_import``).

Usage::

    from mecanum_env.optional import try_import

    with try_import("mujoco", extra="mujoco") as _mujoco:
        import mujoco

    def simulate(...):
        _mujoco.check()   # ImportError naming the extra to install, only when the feature is used
"""

from __future__ import annotations

import types

__all__ = ["try_import", "OptionalImport"]


class OptionalImport:
    """Context manager that swallows the ImportError of an optional dependency and reports it on use.

    Args:
        what: The package(s) the block imports, for the message.
        extra: The ``mecanum-track`` extra that installs them (``pip install mecanum-track[extra]``).
    """

    def __init__(self, what: str, *, extra: str) -> None:
        self._what = what
        self._extra = extra
        self._error: ImportError | None = None

    def __enter__(self) -> OptionalImport:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: types.TracebackType | None) -> bool | None:
        if isinstance(exc, ImportError):
            self._error = exc
            return True
        return None

    def is_successful(self) -> bool:
        """Whether the block imported everything."""
        return self._error is None

    def check(self) -> None:
        """Raise an ImportError that names the extra to install, if the block's import failed."""
        if self._error is not None:
            raise ImportError(
                f"{self._what} is needed here but could not be imported ({self._error}); "
                f"install it with `pip install 'mecanum-track[{self._extra}]'`") from self._error


def try_import(what: str, *, extra: str) -> OptionalImport:
    """A context manager for an optional import; see :class:`OptionalImport`."""
    return OptionalImport(what, extra=extra)
