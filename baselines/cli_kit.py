"""The command lines' kit: one-line errors, bounded argument types, usage errors as exit status 2.

Every console script of the project (``mecanum-bench``, ``mecanum-paper``, ``mecanum-render``,
``mecanum-tune``, ``mecanum-train`` and the ``python -m`` tools) builds its parser here, so that they
agree on what a refused command line looks like:

- :class:`Parser`: argparse whose errors are one line, ``PROG: error: MESSAGE (see PROG --help)``,
  exit status 2 (argparse prints the whole usage first); a message of several lines is joined.
- :func:`number`, :func:`number_list`, :func:`text`, :func:`path`: argparse types that check a
  range (the message names it) before the value reaches any code; a huge integer is refused on its
  length, never parsed.
- :func:`usage_errors`: a ``ValueError`` raised by the checks a command runs before any work (a
  library's one-line message) becomes the same one-line error, exit 2.
- :func:`write_errors`: an ``OSError`` while a command writes (a full disk, a folder removed or made
  read-only under the run) becomes one line naming the path, exit 1.
- :meth:`Parser.forward` / :meth:`Parser.argv_for`: the options a parent passes on to child
  processes of the same command (``mecanum-tune``'s local workers), written from the parser's own
  declarations, each value checked to parse back to itself.

Output folders are checked with :func:`baselines.io.check_writable_dir`, which creates nothing: a
refused run leaves no folder behind.
"""

from __future__ import annotations

import argparse
import contextlib
import math
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any, NoReturn

__all__ = ["Parser", "number", "number_list", "path", "text", "usage_errors", "write_errors"]

#: Characters of a number's text that are parsed at all (a float needs ~25; 400 digits are refused unread).
_MAX_NUMBER_CHARS = 40


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """argparse's defaults formatter, less the noise: no ``(default: ...)`` where the help states its
    default already (``(default: ...)`` or ``[default: ...]`` in the text), or where the default is None,
    False or empty (a flag, an optional input)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        stated = "(default" in text or "[default" in text
        if stated or action.default is None or action.default is False or action.default == []:
            return text
        return super()._get_help_string(action) or text


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (the usage is one ``--help`` away) and forwarded options.

    Keyword arguments are argparse's; ``formatter_class`` defaults to :class:`DefaultsHelpFormatter`.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", DefaultsHelpFormatter)
        super().__init__(*args, **kwargs)
        self._forwarded: list[argparse.Action] = []

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE (see PROG --help)`` on one line and exit with status 2."""
        line = " ".join(str(message).split())
        self.exit(2, f"{self.prog}: error: {line} (see {self.prog} --help)\n")

    def forward(self, action: argparse.Action) -> argparse.Action:
        """Mark an option (what ``add_argument`` returned) as one that :meth:`argv_for` writes."""
        if not action.option_strings:
            raise ValueError(f"only options can be forwarded, got the positional {action.dest!r}")
        self._forwarded.append(action)
        return action

    @property
    def forwarded(self) -> tuple[str, ...]:
        """The destinations of the forwarded options, in declaration order."""
        return tuple(a.dest for a in self._forwarded)

    def argv_for(self, values: Mapping[str, Any]) -> list[str]:
        """The command-line arguments that make this parser produce ``values`` for the forwarded options.

        A flag (``store_true``) is written when its value is true; an option with a value is written
        as ``--flag TEXT``, where TEXT is ``repr`` of a float (exact round trip), ``none`` for None
        and ``str`` otherwise, and must parse back, through the option's own type, to the value.

        Raises:
            ValueError: ``values`` lacks a forwarded option or names one that is not forwarded, or a
                value does not parse back to itself.
        """
        missing = [d for d in self.forwarded if d not in values]
        extra = [d for d in values if d not in self.forwarded]
        if missing or extra:
            raise ValueError(f"argv_for needs exactly the forwarded options; missing {missing}, not forwarded {extra}")
        out: list[str] = []
        for action in self._forwarded:
            v = values[action.dest]
            flag = action.option_strings[-1]
            if action.nargs == 0:  # store_true
                if v:
                    out.append(flag)
                continue
            shown = "none" if v is None else repr(v) if isinstance(v, float) else str(v)
            try:
                back = action.type(shown) if callable(action.type) else shown
            except argparse.ArgumentTypeError as exc:
                raise ValueError(f"{flag} {shown!r} does not parse back to {v!r}: {exc}") from None
            if back != v or (action.choices is not None and back not in action.choices):
                raise ValueError(f"{flag} {shown!r} does not parse back to {v!r}")
            out += [flag, shown]
        return out


def _exact(x: float) -> str:
    """``x`` short (``1e+08``) where that is exact, else in full (``4294967295``, not ``4.29497e+09``)."""
    short = f"{x:g}"
    if not math.isfinite(x) or float(short) == x:
        return short
    return str(int(x)) if float(x).is_integer() else repr(float(x))


def number(kind: type, low: float, high: float, *, low_open: bool = False, high_open: bool = False,
           what: str | None = None, none: bool = False) -> Callable[[str], Any]:
    """An argparse type: a finite ``kind`` (int or float) in the interval given (the message names it).

    Args:
        kind: ``int`` or ``float``.
        low, high: The interval's ends (``math.inf`` for no upper end).
        low_open, high_open: Whether the ends are excluded.
        what: The value's name in the message (default "an integer" / "a number").
        none: Also accept ``none`` (any case), parsed as None.
    """
    lo, hi = ("(" if low_open else "["), (")" if high_open else "]")
    rng = f"{lo}{_exact(low)}, {_exact(high)}{hi}"
    rule = f"must be {what or ('an integer' if kind is int else 'a number')} in {rng}" + (" or 'none'" if none else "")

    def parse(text: str) -> Any:
        if none and text.strip().lower() == "none":
            return None
        try:
            if len(text) > _MAX_NUMBER_CHARS:
                raise ValueError(text)
            v = kind(text)
            fv = float(v)
        except (ValueError, OverflowError):
            raise argparse.ArgumentTypeError(f"{rule}, got {text[:_MAX_NUMBER_CHARS]!r}") from None
        ok = math.isfinite(fv) and (fv > low if low_open else fv >= low) and (fv < high if high_open else fv <= high)
        if not ok:
            raise argparse.ArgumentTypeError(f"{rule}, got {text!r}")
        return v

    parse.__name__ = f"{kind.__name__} in {rng}"  # argparse names the type in some messages
    return parse


def number_list(kind: type, low: float, high: float, *, low_open: bool = False, high_open: bool = False,
                max_items: int = 100) -> Callable[[str], list[Any]]:
    """An argparse type: comma-separated numbers, each as :func:`number` checks it (1 to ``max_items``)."""
    one = number(kind, low, high, low_open=low_open, high_open=high_open)

    def parse(text: str) -> list[Any]:
        items = [t.strip() for t in text.split(",") if t.strip()]
        if not 1 <= len(items) <= max_items:
            raise argparse.ArgumentTypeError(f"must be 1 to {max_items} comma-separated numbers, got {text[:80]!r}")
        try:
            return [one(t) for t in items]
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentTypeError(f"each of the comma-separated values {exc}") from None

    return parse


def text(*, max_chars: int = 500, what: str = "text") -> Callable[[str], str]:
    """An argparse type: 1 to ``max_chars`` printable characters without surrounding spaces."""

    def parse(value: str) -> str:
        if not value or value.strip() != value or len(value) > max_chars or not value.isprintable():
            raise argparse.ArgumentTypeError(f"must be {what} of 1 to {max_chars} printable characters without "
                                             f"surrounding spaces, got {value[:120]!r}")
        return value

    return parse


def path(value: str) -> Path:
    """An argparse type: a non-empty path without NUL (``--out ""`` used to mean the current folder) that the
    file system can hold (:func:`baselines.io.path_too_long`: a longer one gave ``OSError: File name too
    long`` tracebacks, some after the work)."""
    from .io import path_too_long

    if not value.strip() or "\x00" in value:
        raise argparse.ArgumentTypeError(f"must be a non-empty path, got {value!r}")
    why = path_too_long(value)
    if why is not None:
        raise argparse.ArgumentTypeError(why)
    return Path(value)


@contextlib.contextmanager
def usage_errors(ap: argparse.ArgumentParser, *, prefix: str = "") -> Iterator[None]:
    """Turn a ``ValueError`` of the block into ``ap.error`` (one line, exit status 2).

    Use it around the checks a command runs before any work; ``prefix`` is put before the message.
    """
    try:
        yield
    except ValueError as exc:
        ap.error(prefix + str(exc))


@contextlib.contextmanager
def write_errors(ap: argparse.ArgumentParser) -> Iterator[None]:
    """Turn an ``OSError`` of the block into one line naming the path, exit status 1.

    ``PROG: error: No space left on device: <path>`` (:func:`baselines.io.os_error_line`), for the
    writes of a command whose arguments were accepted: a full disk is not a usage error.
    """
    from .io import os_error_line

    try:
        yield
    except OSError as exc:
        ap.exit(1, f"{ap.prog}: error: {os_error_line(exc)}\n")
