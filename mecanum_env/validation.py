"""Checks of user input: one-line ``ValueError`` naming the parameter and its valid range.

The one home of the number, integer, range-pair and seed checks that the parameters, scenarios,
references and environments apply at construction and reset (never per step). Each returns the
value converted (``float``, ``int``, a tuple of floats), so that what is stored is what was checked.
Booleans, strings, complex numbers and arrays are not numbers here, whatever Python or numpy would
convert them to.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from collections.abc import Set as AbstractSet
from typing import Any

import numpy as np

__all__ = ["check_number", "check_int", "check_pair", "check_seed", "check_mapping", "interval", "is_ordered",
           "real_array", "show"]


def show(value: Any, limit: int = 60) -> str:
    """``repr(value)`` on one line, shortened to about ``limit`` characters (for error messages)."""
    try:
        text = repr(value.tolist()) if isinstance(value, np.ndarray) else repr(value)
    except Exception:  # noqa: BLE001 - a broken __repr__ must not hide the real error
        text = f"<{type(value).__name__}>"
    text = " ".join(text.split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


def interval(low: float, high: float, *, low_open: bool = False, high_open: bool = False) -> str:
    """The range as text, e.g. ``(0, 1e+04]``."""
    lo = "-inf" if low == -math.inf else f"{low:g}"
    hi = "inf" if high == math.inf else f"{high:g}"
    return f"{'(' if low_open or low == -math.inf else '['}{lo}, {hi}{')' if high_open or high == math.inf else ']'}"


def _real(value: Any) -> float | None:
    """``value`` as a float if it is a real number (not bool, str, complex or array), else None."""
    t = type(value)
    if t is float:  # fast paths: the checks run at every reset
        return value
    if t is int:
        try:
            return float(value)
        except OverflowError:
            return None
    if isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf":
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return None
    try:
        return float(value)
    except (OverflowError, ValueError, TypeError):
        return None


def check_number(name: str, value: Any, low: float = -math.inf, high: float = math.inf, *,
                 low_open: bool = False, high_open: bool = False, unit: str = "", allow_inf: bool = False) -> float:
    """``value`` as a finite float in the range, or ValueError naming ``name`` and the range.

    Args:
        name: The parameter's name, as the user spells it.
        value: What the user gave.
        low, high: Bounds [``unit``]; ``low_open``/``high_open`` exclude them.
        unit: Unit for the message (e.g. ``"m"``).
        allow_inf: Also accept +inf (e.g. "no limit").
    """
    if (type(value) is float and math.isfinite(value) and (value > low if low_open else value >= low)
            and (value < high if high_open else value <= high)):
        return value  # the common case, without the conversions below
    v = _real(value)
    ok = v is not None and (math.isfinite(v) or (allow_inf and v == math.inf))
    if ok and v != math.inf:
        ok = (v > low if low_open else v >= low) and (v < high if high_open else v <= high)
    if not ok:
        rng = interval(low, high, low_open=low_open, high_open=high_open)
        what = "a number" if allow_inf else "a finite number"
        if allow_inf and high == math.inf:
            rng = rng[:-1] + "]"
        extra = " or inf" if allow_inf and high < math.inf else ""
        raise ValueError(f"{name} must be {what} in {rng}{' ' + unit if unit else ''}{extra}, got {show(value)}")
    return v  # type: ignore[return-value]


def check_int(name: str, value: Any, low: int, high: int) -> int:
    """``value`` as an int in [low, high] (integral floats such as 5.0 pass), or ValueError naming ``name``."""
    v = _real(value)
    if v is None or not math.isfinite(v) or v != int(v) or not low <= v <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}], got {show(value)}")
    return int(v)


def is_ordered(value: Any) -> bool:
    """True for a sequence whose order means something (list, tuple, array, ...): not a str, bytes, mapping or
    set (a set's order is its hashes', so ``{0.1, 0.5}`` as a (low, high) pair or as one seed per row would
    depend on the values, not on what the user wrote)."""
    if isinstance(value, np.ndarray):
        return value.ndim > 0  # a 0-d array has __len__ but no length
    return hasattr(value, "__len__") and not isinstance(value, (str, bytes, Mapping, AbstractSet))


def real_array(name: str, value: Any, what: str) -> np.ndarray:
    """``value`` as a numpy array of real numbers (dtype float, int or uint), not converted; or ValueError.

    Complex, bool, string and object arrays are refused, never converted; so are ragged nested lists
    (numpy's own message names no parameter). The message is ``{name} must be {what}, got ...``.
    """
    if type(value) is np.ndarray:  # the common case (every step), without the conversion
        a = value
    else:
        try:
            a = np.asarray(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be {what}, got a ragged or non-numeric {show(value)}") from None
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be {what}, got dtype {a.dtype}")
    return a


def check_pair(name: str, value: Any, low: float = -math.inf, high: float = math.inf, *,
               low_open: bool = False, unit: str = "") -> tuple[float, float]:
    """A (low, high) range: two finite numbers with ``low <= high``, both in the bounds."""
    try:
        if not is_ordered(value) or len(value) != 2:
            raise ValueError
        lo, hi = (check_number(name, x, low, high, low_open=low_open) for x in value)
        if lo > hi:
            raise ValueError
    except (TypeError, ValueError):
        rng = interval(low, high, low_open=low_open)
        raise ValueError(f"{name} must be a pair (low, high) with low <= high, both in {rng}"
                         f"{' ' + unit if unit else ''}, got {show(value)}") from None
    return lo, hi


def check_seed(name: str, value: Any) -> int | None:
    """None, or an integer >= 0 (what ``numpy.random.default_rng`` and Gymnasium accept as a seed)."""
    if value is None:
        return None
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)) or value < 0:
        raise ValueError(f"{name} must be None or an integer >= 0, got {show(value)}")
    return int(value)


def check_mapping(name: str, value: Any, what: str = "a mapping") -> dict[str, Any]:
    """A dict copy of ``value`` (None gives {}), or ValueError if it is not a mapping with string keys."""
    if value is None:
        return {}
    if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
        raise ValueError(f"{name} must be {what} (or None), got {show(value)}")
    return dict(value)
