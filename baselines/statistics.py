"""Statistics across seeds for the benchmark's tables: bootstrap intervals, CVaR and paired differences.

:func:`bootstrap_ci`, :func:`cvar` and :func:`paired_difference` take 1-D samples (one value per
seed) and a ``nan_policy``: ``"propagate"`` (default: any NaN makes the result NaN), ``"omit"`` (drop
NaN values, or pairs with a NaN) or ``"raise"`` (``ValueError``). ±inf is a value, not missing: it
ranks worst in :func:`cvar` and in win rates and follows IEEE arithmetic in means.
"""

from __future__ import annotations

import math
import numbers
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["ConfidenceInterval", "NanPolicy", "PairedDifference", "bootstrap_ci", "cvar", "paired_difference"]

NanPolicy = Literal["propagate", "omit", "raise"]
Float = NDArray[np.float64]
Bool = NDArray[np.bool_]



class ConfidenceInterval(NamedTuple):
    """A mean and its bootstrap confidence interval."""

    mean: float
    low: float
    high: float


class PairedDifference(NamedTuple):
    """Paired comparison of a and b (lower is better)."""

    mean: float  #: mean of a − b
    low: float  #: bootstrap CI of the mean difference
    high: float
    win_rate: float  #: fraction of pairs with a < b, ties counting half
    n: int  #: number of pairs used


def _real_in(name: str, x: float, lo: float, hi: float, hi_closed: bool) -> float:
    ok = isinstance(x, numbers.Real) and not isinstance(x, bool) and lo < x and (x <= hi if hi_closed else x < hi)
    if not ok:
        raise ValueError(f"{name} must lie in ({lo}, {hi}{']' if hi_closed else ')'}, got {x!r}")
    return float(x)


def _sample(name: str, x: ArrayLike) -> Float:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty 1-D array, got shape {arr.shape}")
    return arr


def _nan_action(name: str, nan: Bool, nan_policy: NanPolicy) -> bool:
    """Whether the result is NaN (a NaN under "propagate"); raises under "raise"."""
    if nan_policy not in ("propagate", "omit", "raise"):
        raise ValueError(f"nan_policy must be 'propagate', 'omit' or 'raise', got {nan_policy!r}")
    if not nan.any():
        return False
    if nan_policy == "raise":
        raise ValueError(f"{name} contains NaN ({int(nan.sum())} of {nan.size})")
    return nan_policy == "propagate"


def _boot_options(n_boot: int, level: float, rng: np.random.Generator | int) -> np.random.Generator:
    if not (isinstance(n_boot, (int, np.integer)) and not isinstance(n_boot, bool) and n_boot >= 1):
        raise ValueError(f"n_boot must be an int >= 1, got {n_boot!r}")
    _real_in("level", level, 0.0, 1.0, hi_closed=False)
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        return np.random.default_rng(int(rng))
    raise ValueError(f"rng must be a numpy Generator or an int seed, got {rng!r}")


def _boot(x: Float, n_boot: int, level: float, gen: np.random.Generator) -> ConfidenceInterval:
    if x.size == 0:
        return ConfidenceInterval(math.nan, math.nan, math.nan)
    with np.errstate(invalid="ignore"):  # inf and -inf in one resample
        means = x[gen.integers(0, x.size, size=(int(n_boot), x.size))].mean(axis=1)
        lo, hi = np.quantile(means, [(1.0 - level) / 2.0, (1.0 + level) / 2.0])
        return ConfidenceInterval(float(x.mean()), float(lo), float(hi))


def bootstrap_ci(x: ArrayLike, *, n_boot: int = 2000, level: float = 0.95, rng: np.random.Generator | int,
                 nan_policy: NanPolicy = "propagate") -> ConfidenceInterval:
    """Percentile-bootstrap confidence interval of the mean.

    ``n_boot`` resamples of size n are drawn with replacement from ``rng``; the interval is the
    (1−level)/2 and (1+level)/2 quantiles of their means. The same seed gives the same interval.

    Args:
        x: Values (n,), one per seed.
        n_boot: Number of bootstrap resamples, >= 1.
        level: Confidence level in (0, 1).
        rng: A numpy Generator (advanced by the call) or an int seed.
        nan_policy: "propagate", "omit" or "raise" (see the module docstring).

    Returns:
        (mean, low, high) in x's units; all NaN under "propagate" with a NaN, or under "omit" with
        none left.
    """
    arr = _sample("x", x)
    gen = _boot_options(n_boot, level, rng)
    nan = np.isnan(arr)
    if _nan_action("x", nan, nan_policy):
        return ConfidenceInterval(math.nan, math.nan, math.nan)
    return _boot(arr[~nan], n_boot, level, gen)


def cvar(x: ArrayLike, *, alpha: float = 0.2, nan_policy: NanPolicy = "propagate",
         axis: int | None = None) -> float | Float:
    """Conditional value at risk: the mean of the worst (largest) ``alpha`` fraction of the values.

    With n values sorted from the worst, m = alpha·n of them are averaged: the first floor(m) with
    weight 1 and the next with weight m − floor(m), divided by m. So alpha = 0.2 of 10 values is the
    mean of the 2 largest, alpha = 1 the plain mean, and the result is continuous in alpha. Where
    alpha·n is a whole number this is the mean of the worst ⌈alpha·n⌉ values.

    Args:
        x: Values (n,), larger is worse; with ``axis``, any shape.
        alpha: Tail fraction in (0, 1].
        nan_policy: "propagate", "omit" or "raise" (see the module docstring).
        axis: None for 1-D ``x``; else the axis of the values (e.g. episodes), the others are a batch.

    Returns:
        The CVaR, in x's units (a float; with ``axis``, an array of the batch shape); NaN under
        "propagate" with a NaN, or under "omit" with none left.
    """
    if axis is not None:
        arr = np.asarray(x, dtype=np.float64)
        if arr.ndim == 0 or not isinstance(axis, (int, np.integer)) or not -arr.ndim <= axis < arr.ndim:
            raise ValueError(f"axis must index an axis of x (ndim {arr.ndim}), got {axis!r}")
        moved = np.moveaxis(arr, axis, -1)
        flat = moved.reshape(-1, moved.shape[-1])
        vals = [cvar(row, alpha=alpha, nan_policy=nan_policy) for row in flat]
        return np.asarray(vals, dtype=np.float64).reshape(moved.shape[:-1])
    arr = _sample("x", x)
    alpha = _real_in("alpha", alpha, 0.0, 1.0, hi_closed=True)
    nan = np.isnan(arr)
    if _nan_action("x", nan, nan_policy) or nan.all():
        return math.nan
    s = np.sort(arr[~nan])[::-1]
    m = alpha * s.size
    if abs(m - round(m)) < 1e-9:  # 0.3 * 10 is 3.0000000000000004
        m = float(round(m))
    k = math.floor(m)
    tail = s[:k].sum()
    if m > k:  # only then: 0·inf would be NaN
        tail = tail + (m - k) * s[k]
    return float(tail / m)


def paired_difference(a: ArrayLike, b: ArrayLike, *, n_boot: int = 2000, level: float = 0.95,
                      rng: np.random.Generator | int, nan_policy: NanPolicy = "propagate") -> PairedDifference:
    """Paired comparison of two methods on the same seeds: mean of a − b, its bootstrap CI, win rate.

    Lower is better: a negative mean difference and a win rate above 0.5 favour a. The win rate is
    the fraction of pairs with a < b, ties (inf against inf included) counting half.

    Args:
        a: Values of method a (n,), one per seed.
        b: Values of method b (n,), paired with ``a``.
        n_boot: Number of bootstrap resamples of the differences, >= 1.
        level: Confidence level in (0, 1).
        rng: A numpy Generator (advanced by the call) or an int seed.
        nan_policy: "propagate", "omit" (drop pairs with a NaN in either) or "raise".

    Returns:
        (mean, low, high, win_rate, n): the difference statistics in a's units, the win rate in
        [0, 1] and the number of pairs used; NaN (n all pairs) under "propagate" with a NaN.
    """
    aa, bb = _sample("a", a), _sample("b", b)
    if aa.shape != bb.shape:
        raise ValueError(f"a and b must have the same shape, got {aa.shape} and {bb.shape}")
    gen = _boot_options(n_boot, level, rng)
    nan_a, nan_b = np.isnan(aa), np.isnan(bb)
    if _nan_action("a", nan_a, nan_policy) | _nan_action("b", nan_b, nan_policy):
        return PairedDifference(math.nan, math.nan, math.nan, math.nan, int(aa.size))
    keep = ~(nan_a | nan_b)
    aa, bb = aa[keep], bb[keep]
    if aa.size == 0:
        return PairedDifference(math.nan, math.nan, math.nan, math.nan, 0)
    with np.errstate(invalid="ignore"):  # inf − inf
        ci = _boot(aa - bb, n_boot, level, gen)
    win = float(np.mean(np.where(aa < bb, 1.0, np.where(aa == bb, 0.5, 0.0))))
    return PairedDifference(ci.mean, ci.low, ci.high, win, int(aa.size))
