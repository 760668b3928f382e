"""The compiled passes over the samples behind :mod:`baselines.metrics`, and the checks of their arguments.

One pass over the samples per family of metrics (the error columns, the torques, the observer): a
time-major loop that adds in the order of numpy's reductions over the time axis (sample 0, 1, ...),
so the sums are those of the array expressions in the metric docstrings, to the last bit. Arrays
follow :mod:`baselines.metrics`' conventions: time first, then the batch axes, then the components.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mecanum_env.jit import kernel

from .control_laws import wrap_heading

__all__ = ["base_mask", "batch_of", "components", "cut_nonfinite", "div", "error_metrics", "error_sums", "flat", "late_samples", "mask_for", "positive", "prep_error", "sq_diff_sums", "time_axis_first", "torque_metrics", "torque_sums"]

N_WHEELS = 4
Float = NDArray[np.float64]
Bool = NDArray[np.bool_]


def components(name: str, x: ArrayLike, n: int) -> Float:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim < 2 or arr.shape[-1] != n:
        raise ValueError(f"{name} must have shape (T, ..., {n}), got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} must hold at least one sample (T >= 1), got shape {arr.shape}")
    return arr


def positive(name: str, x: float) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number > 0, got {x!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {x!r}")
    return v


def time_axis_first(name: str, x: ArrayLike, n: int, valid: ArrayLike | None,
                     axis: int) -> tuple[Float, ArrayLike | None]:
    """``x`` (components last) and ``valid`` with their time axis ``axis`` moved to the front."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim < 2 or arr.shape[-1] != n:
        raise ValueError(f"{name} must have shape (T, ..., {n}), got {arr.shape}")
    if (not isinstance(axis, (int, np.integer)) or isinstance(axis, bool) or not -arr.ndim <= axis < arr.ndim
            or axis % arr.ndim == arr.ndim - 1):
        raise ValueError(f"axis must index a non-component axis of {name} (ndim {arr.ndim}), got {axis!r}")
    ax = int(axis) % arr.ndim
    if ax and valid is not None and np.ndim(valid) == arr.ndim - 1:
        valid = np.moveaxis(np.asarray(valid), ax, 0)
    return components(name, np.moveaxis(arr, ax, 0), n), valid


def base_mask(shape: tuple[int, ...], valid: ArrayLike | None, length: ArrayLike | None) -> Bool:
    """The user's mask (T, ...) from ``valid`` or ``length``, for samples of ``shape`` (T, ...)."""
    if valid is not None and length is not None:
        raise ValueError("pass at most one of valid and length")
    if valid is not None:
        m = np.asarray(valid)
        if m.dtype != np.bool_:
            raise ValueError(f"valid must be a bool array, got dtype {m.dtype}")
        if m.shape != shape:
            raise ValueError(f"valid must have shape {shape} (T, ...), got {np.shape(valid)}")
        return m
    if length is not None:
        n = np.asarray(length)
        if not (np.issubdtype(n.dtype, np.integer) and not np.issubdtype(n.dtype, np.bool_)):
            raise ValueError(f"length must be integers, got dtype {n.dtype}")
        try:
            n = np.broadcast_to(n, shape[1:])
        except ValueError:
            raise ValueError(f"length must have the batch shape {shape[1:]}, got {n.shape}") from None
        if np.any(n < 0) or np.any(n > shape[0]):
            raise ValueError(f"length must lie in [0, T={shape[0]}], got {np.unique(n).tolist()}")
        k = np.arange(shape[0]).reshape((-1,) + (1,) * (len(shape) - 1))
        return k < n
    return np.ones(shape, dtype=bool)


def flat(x: Float, width: int) -> Float:
    """``x`` (T, ..., width) as (T, B, width), B the product of the batch axes (a view where possible)."""
    return np.ascontiguousarray(x).reshape(x.shape[0], -1, width)


def batch_of(mask: Bool) -> tuple[int, ...]:
    return mask.shape[1:]


@kernel(cache=True)
def _cut_kernel(mask: Bool, x: Float) -> Bool:  # pragma: no cover - compiled
    """``mask`` (T, B) minus everything from the first masked sample of x (T, B, C) with a non-finite component on."""
    T, B = mask.shape
    out = mask.copy()
    dead = np.zeros(B, dtype=np.bool_)
    for k in range(T):
        for b in range(B):
            if dead[b]:
                out[k, b] = False
            elif mask[k, b]:
                for c in range(x.shape[2]):
                    if not math.isfinite(x[k, b, c]):
                        dead[b] = True
                        out[k, b] = False
                        break
    return out


def cut_nonfinite(mask: Bool, *arrays: Float) -> Bool:
    """``mask`` minus everything from the first masked non-finite sample of any of ``arrays`` on."""
    out = mask.reshape(mask.shape[0], -1)
    for a in arrays:  # cutting at each array's first bad sample in turn = cutting at the earliest
        out = _cut_kernel(out, flat(a, a.shape[-1]))
    return out.reshape(mask.shape)


def mask_for(x: Float, valid: ArrayLike | None, length: ArrayLike | None) -> Bool:
    return cut_nonfinite(base_mask(x.shape[:-1], valid, length), x)


def div(num: ArrayLike, den: ArrayLike) -> Float:
    """num / den, NaN where den == 0 (no warning)."""
    num, den = np.broadcast_arrays(np.asarray(num, dtype=np.float64), np.asarray(den, dtype=np.float64))
    out = np.full(num.shape, np.nan)
    np.divide(num, den, out=out, where=den > 0)
    return out


@kernel(cache=True)
def error_sums(e: Float, mask: Bool, dt: float, n_win: int) -> tuple[Float, NDArray[np.int64]]:  # pragma: no cover
    """Sums of the error columns |e_x|, |e_y|, |wrap(e_φ)|, ‖(e_x, e_y)‖ over the masked samples.

    Args:
        e: (T, B, 3) errors; mask: (T, B) valid samples; dt: sample period [s]; n_win: samples of the
            late window (those after the episode's last valid sample minus ``n_win``).

    Returns:
        ``sums`` (B, 5, 4): Σa², Σa, Σ t_k·a (t_k = (k+1)·dt), max a (−inf without samples), Σa² over
        the late window; ``counts`` (B, 3): valid samples, late samples, index of the last valid sample (−1).
    """
    T, B = mask.shape
    counts = np.zeros((B, 3), dtype=np.int64)
    counts[:, 2] = -1
    for k in range(T):
        for b in range(B):
            if mask[k, b]:
                counts[b, 2] = k
    sums = np.zeros((B, 5, 4))
    sums[:, 3, :] = -np.inf
    a = np.empty(4)
    for k in range(T):
        t = (k + 1.0) * dt
        for b in range(B):
            if not mask[k, b]:
                continue
            ex, ey = e[k, b, 0], e[k, b, 1]
            a[0], a[1], a[2], a[3] = abs(ex), abs(ey), abs(wrap_heading(e[k, b, 2])), math.hypot(ex, ey)
            late = k > counts[b, 2] - n_win
            counts[b, 0] += 1
            if late:
                counts[b, 1] += 1
            for c in range(4):
                v = a[c]
                sums[b, 0, c] += v * v
                sums[b, 1, c] += v
                sums[b, 2, c] += v * t
                sums[b, 3, c] = max(sums[b, 3, c], v)
                if late:
                    sums[b, 4, c] += v * v
    return sums, counts


@kernel(cache=True)
def torque_sums(tau: Float, mask: Bool, threshold: Float) -> tuple[Float, NDArray[np.int64]]:  # pragma: no cover
    """Sums over the masked samples of Σ_i τ_i², of Σ_i |τ_i[k] − τ_i[k−1]| (both samples valid) and of
    the wheels with |τ_i| >= threshold[b].

    Returns:
        ``sums`` (B, 3) in that order; ``counts`` (B, 2): valid samples, valid consecutive pairs.
    """
    T, B = mask.shape
    W = tau.shape[2]
    sums = np.zeros((B, 3))
    counts = np.zeros((B, 2), dtype=np.int64)
    for k in range(T):
        for b in range(B):
            if not mask[k, b]:
                continue
            counts[b, 0] += 1
            sq = tau[k, b, 0] * tau[k, b, 0]
            sat = 1.0 if abs(tau[k, b, 0]) >= threshold[b] else 0.0
            for i in range(1, W):
                sq += tau[k, b, i] * tau[k, b, i]
                if abs(tau[k, b, i]) >= threshold[b]:
                    sat += 1.0
            sums[b, 0] += sq
            sums[b, 2] += sat
            if k > 0 and mask[k - 1, b]:
                counts[b, 1] += 1
                tv = abs(tau[k, b, 0] - tau[k - 1, b, 0])
                for i in range(1, W):
                    tv += abs(tau[k, b, i] - tau[k - 1, b, i])
                sums[b, 1] += tv
    return sums, counts


@kernel(cache=True)
def sq_diff_sums(x: Float, y: Float, mask: Bool) -> tuple[Float, NDArray[np.int64]]:  # pragma: no cover
    """Σ (x − y)² per component (B, C) and the number of samples (B,), over the masked samples."""
    T, B = mask.shape
    sums = np.zeros((B, x.shape[2]))
    counts = np.zeros(B, dtype=np.int64)
    for k in range(T):
        for b in range(B):
            if mask[k, b]:
                counts[b] += 1
                for c in range(x.shape[2]):
                    d = x[k, b, c] - y[k, b, c]
                    sums[b, c] += d * d
    return sums, counts


def late_samples(dt: float, window: float) -> int:
    """Samples in the last ``window`` s (at least one, else a ValueError)."""
    window = positive("window", window)
    n_win = math.floor(window / dt + 1e-9)
    if n_win < 1:
        raise ValueError(f"window must cover at least one sample period dt={dt} s, got {window} s")
    return n_win


def error_metrics(e: Float, mask: Bool, *, dt: float = 1.0, n_win: int = 1) -> dict[str, Float]:
    """rmse, iae, itae, max, late_rmse (each (..., 4)) of ``e`` (T, ..., 3) over ``mask`` (T, ...), and
    ``n``, ``k_last`` (...,): the number of valid samples and the index of the last one (−1 if none)."""
    batch = batch_of(mask)
    sums, counts = error_sums(flat(e, 3), mask.reshape(mask.shape[0], -1), float(dt), int(n_win))
    sums = sums.reshape(batch + (5, 4))
    counts = counts.reshape(batch + (3,))
    n, n_late = counts[..., 0], counts[..., 1]
    some = (n > 0)[..., None]
    with np.errstate(over="ignore"):
        return {"rmse": np.sqrt(div(sums[..., 0, :], n[..., None])),
                "iae": np.where(some, sums[..., 1, :] * dt, np.nan),
                "itae": np.where(some, sums[..., 2, :] * dt, np.nan),
                "max": np.where(some, sums[..., 3, :], np.nan),
                "late_rmse": np.sqrt(div(sums[..., 4, :], n_late[..., None])),
                "n": n, "k_last": counts[..., 2]}


def torque_metrics(tau: Float, mask: Bool, *, dt: float = 1.0, threshold: ArrayLike = np.inf) -> dict[str, Float]:
    """effort, chattering, saturation (each (...,)) of ``tau`` (T, ..., 4) over ``mask`` (T, ...)."""
    batch = batch_of(mask)
    thr = np.ascontiguousarray(np.broadcast_to(np.asarray(threshold, dtype=np.float64), batch)).reshape(-1)
    sums, counts = torque_sums(flat(tau, N_WHEELS), mask.reshape(mask.shape[0], -1), thr)
    sums, counts = sums.reshape(batch + (3,)), counts.reshape(batch + (2,))
    return {"effort": div(sums[..., 0], counts[..., 0]),
            "chattering": div(sums[..., 1], counts[..., 1] * dt),
            "saturation": div(sums[..., 2], counts[..., 0] * N_WHEELS)}


def prep_error(e: ArrayLike, valid: ArrayLike | None, length: ArrayLike | None,
                axis: int = 0) -> tuple[Float, Bool]:
    arr, valid = time_axis_first("e", e, 3, valid, axis)
    return arr, mask_for(arr, valid, length)
