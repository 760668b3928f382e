"""Tracking-control metrics of recorded rollouts, and statistics across seeds for the benchmark table.

numpy, with one compiled (numba) pass over the samples per family of metrics; no Gymnasium, no I/O.

## Array conventions
Time is the first axis, then any batch axes (episodes, seeds, ...), then the components:

- ``e`` (T, ..., 3): tracking error q_ref − q, columns (e_x [m], e_y [m], e_φ [rad]). e_φ is wrapped
  to [-π, π) here (:func:`wrap_angle`), so raw differences of unwrapped headings may be passed.
- ``tau`` (T, ..., 4): applied wheel torques [N·m].
- ``F_hat``, ``F_true`` (T, ..., 3): estimate and truth of the observer's lumped term, per axis
  (x, y, φ), in the observer's units.
- ``dt`` [s]: uniform sample period. Sample k (0-based) is the one after control step k, at
  t_k = (k+1)·dt, and stands for the period (k·dt, (k+1)·dt]; integrals are the matching right
  Riemann sums, ∫ f dt := Σ_k f_k·dt. A constant |e| = c over N samples (duration D = N·dt) gives
  IAE = c·D and ITAE = c·dt²·N(N+1)/2 = c·D·(D+dt)/2 exactly (→ c·D²/2 as dt → 0).

Error metrics (:func:`rmse`, :func:`iae`, :func:`itae`, :func:`max_abs`, :func:`late_rmse`) return
shape (..., 4) with the columns of :data:`ERROR_COLUMNS`: x, y, φ and pos, the Euclidean position
error ‖(e_x, e_y)‖ [m]. The first four also take ``axis``, the time axis of ``e`` (then ``valid`` has
the layout of ``e[..., 0]``).

## Valid part, early ends and NaN/inf
An episode may end early (diverged). Pass either ``valid``, a bool mask (T, ...), or ``length``, an
integer (...,) per episode (samples 0 … length−1 are valid), never both; without them every sample is
valid. On top of that, the valid part of an episode stops just before its first non-finite sample
(NaN/inf in any component, inside the mask): a blown-up simulation is garbage from there on, so it is
cut off rather than allowed to turn every metric into NaN. Each function applies this cut to its own
inputs; :func:`episode_metrics` applies the union of the cuts of ``e`` and ``tau`` to both, flags the
episode ``failed`` and computes its metrics over what is left. An episode with no valid sample (or,
for :func:`chattering_index`, no valid pair of consecutive samples) gets NaN.

Integral metrics (IAE, ITAE) of an episode that failed early cover less time and so look better:
read them with ``failed`` and ``duration``.

## Keys of :func:`episode_metrics`
Every key is always present; each value has the batch shape (...,).

| Key                                   | Metric                                                        | Unit        |
|---------------------------------------|---------------------------------------------------------------|-------------|
| ``rmse_x``, ``rmse_y``                | RMS of e_x, e_y over the valid part                           | m           |
| ``rmse_phi``                          | RMS of the wrapped e_φ                                        | rad         |
| ``rmse_pos``                          | RMS of ‖(e_x, e_y)‖                                           | m           |
| ``iae_x``, ``iae_y``, ``iae_pos``     | Σ_k \\|e\\|·dt                                                | m·s         |
| ``iae_phi``                           | Σ_k \\|e_φ\\|·dt                                              | rad·s       |
| ``itae_x``, ``itae_y``, ``itae_pos``  | Σ_k t_k·\\|e\\|·dt                                            | m·s²        |
| ``itae_phi``                          | Σ_k t_k·\\|e_φ\\|·dt                                          | rad·s²      |
| ``max_x``, ``max_y``, ``max_pos``     | max_k \\|e\\|                                                 | m           |
| ``max_phi``                           | max_k \\|e_φ\\|                                               | rad         |
| ``late_rmse_x``, ``_y``, ``_pos``     | RMS over the last ``late_window`` s of the valid part         | m           |
| ``late_rmse_phi``                     | same, of e_φ                                                  | rad         |
| ``effort``                            | mean over samples of Σ_i τ_i² (:func:`control_effort`)         | (N·m)²      |
| ``chattering``                        | Σ_k Σ_i \\|τ_i[k+1] − τ_i[k]\\| / ((P−1)·dt), P valid samples | N·m/s       |
| ``saturation``                        | fraction of samples×wheels with \\|τ\\| ≥ limit − tol          | 1           |
| ``obs_err_x``, ``_y``, ``_phi``       | RMS of F_hat − F_true per axis (NaN without an observer)      | F's units   |
| ``duration``                          | t of the last valid sample, (k_last+1)·dt (0 if none)          | s           |
| ``n_valid``                           | number of valid samples                                       | 1           |
| ``failed``                            | diverged (given, or inferred; see :func:`episode_metrics`)    | bool        |

## Statistics across seeds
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

from mecanum_env.jit import kernel
from mecanum_env.kinematics import wrap_angle

from .controllers import wrap_heading

__all__ = ["EPISODE_KEYS", "ERROR_COLUMNS", "N_WHEELS", "ConfidenceInterval", "PairedDifference",
           "bootstrap_ci", "chattering_index", "control_effort", "cvar", "episode_metrics", "iae", "itae",
           "late_rmse", "max_abs", "observer_error", "paired_difference", "rmse", "running_sums_step", "saturation_ratio",
           "wrap_angle"]

#: Columns of the error metrics: the three axes and the Euclidean position error.
ERROR_COLUMNS: tuple[str, ...] = ("x", "y", "phi", "pos")
N_WHEELS = 4
_AXES = ("x", "y", "phi")

#: Keys of :func:`episode_metrics`, in order.
EPISODE_KEYS: tuple[str, ...] = (
    *(f"{m}_{c}" for m in ("rmse", "iae", "itae", "max", "late_rmse") for c in ERROR_COLUMNS),
    "effort", "chattering", "saturation", *(f"obs_err_{c}" for c in _AXES), "duration", "n_valid", "failed",
)

NanPolicy = Literal["propagate", "omit", "raise"]
Float = NDArray[np.float64]
Bool = NDArray[np.bool_]


# ----------------------------------------------------------------------------------------- validation

def _components(name: str, x: ArrayLike, n: int) -> Float:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim < 2 or arr.shape[-1] != n:
        raise ValueError(f"{name} must have shape (T, ..., {n}), got {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} must hold at least one sample (T >= 1), got shape {arr.shape}")
    return arr


def _positive(name: str, x: float) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number > 0, got {x!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {x!r}")
    return v


def _time_axis_first(name: str, x: ArrayLike, n: int, valid: ArrayLike | None,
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
    return _components(name, np.moveaxis(arr, ax, 0), n), valid


def _base_mask(shape: tuple[int, ...], valid: ArrayLike | None, length: ArrayLike | None) -> Bool:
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


def _flat(x: Float, width: int) -> Float:
    """``x`` (T, ..., width) as (T, B, width), B the product of the batch axes (a view where possible)."""
    return np.ascontiguousarray(x).reshape(x.shape[0], -1, width)


def _batch_of(mask: Bool) -> tuple[int, ...]:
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


def _cut_nonfinite(mask: Bool, *arrays: Float) -> Bool:
    """``mask`` minus everything from the first masked non-finite sample of any of ``arrays`` on."""
    flat = mask.reshape(mask.shape[0], -1)
    for a in arrays:  # cutting at each array's first bad sample in turn = cutting at the earliest
        flat = _cut_kernel(flat, _flat(a, a.shape[-1]))
    return flat.reshape(mask.shape)


def _mask_for(x: Float, valid: ArrayLike | None, length: ArrayLike | None) -> Bool:
    return _cut_nonfinite(_base_mask(x.shape[:-1], valid, length), x)


def _div(num: ArrayLike, den: ArrayLike) -> Float:
    """num / den, NaN where den == 0 (no warning)."""
    num, den = np.broadcast_arrays(np.asarray(num, dtype=np.float64), np.asarray(den, dtype=np.float64))
    out = np.full(num.shape, np.nan)
    np.divide(num, den, out=out, where=den > 0)
    return out


# One pass over the samples per family of metrics (the error columns, the torques, the observer):
# a time-major loop that adds in the order of numpy's reductions over the time axis (sample 0, 1, ...),
# so the sums are those of the array expressions in the metric docstrings, to the last bit.

@kernel(cache=True)
def _error_sums(e: Float, mask: Bool, dt: float, n_win: int) -> tuple[Float, NDArray[np.int64]]:  # pragma: no cover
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
def _torque_sums(tau: Float, mask: Bool, threshold: Float) -> tuple[Float, NDArray[np.int64]]:  # pragma: no cover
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
def _sq_diff_sums(x: Float, y: Float, mask: Bool) -> tuple[Float, NDArray[np.int64]]:  # pragma: no cover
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


def _late_samples(dt: float, window: float) -> int:
    """Samples in the last ``window`` s (at least one, else a ValueError)."""
    window = _positive("window", window)
    n_win = math.floor(window / dt + 1e-9)
    if n_win < 1:
        raise ValueError(f"window must cover at least one sample period dt={dt} s, got {window} s")
    return n_win


def _error_metrics(e: Float, mask: Bool, *, dt: float = 1.0, n_win: int = 1) -> dict[str, Float]:
    """rmse, iae, itae, max, late_rmse (each (..., 4)) of ``e`` (T, ..., 3) over ``mask`` (T, ...), and
    ``n``, ``k_last`` (...,): the number of valid samples and the index of the last one (−1 if none)."""
    batch = _batch_of(mask)
    sums, counts = _error_sums(_flat(e, 3), mask.reshape(mask.shape[0], -1), float(dt), int(n_win))
    sums = sums.reshape(batch + (5, 4))
    counts = counts.reshape(batch + (3,))
    n, n_late = counts[..., 0], counts[..., 1]
    some = (n > 0)[..., None]
    with np.errstate(over="ignore"):
        return {"rmse": np.sqrt(_div(sums[..., 0, :], n[..., None])),
                "iae": np.where(some, sums[..., 1, :] * dt, np.nan),
                "itae": np.where(some, sums[..., 2, :] * dt, np.nan),
                "max": np.where(some, sums[..., 3, :], np.nan),
                "late_rmse": np.sqrt(_div(sums[..., 4, :], n_late[..., None])),
                "n": n, "k_last": counts[..., 2]}


def _torque_metrics(tau: Float, mask: Bool, *, dt: float = 1.0, threshold: ArrayLike = np.inf) -> dict[str, Float]:
    """effort, chattering, saturation (each (...,)) of ``tau`` (T, ..., 4) over ``mask`` (T, ...)."""
    batch = _batch_of(mask)
    thr = np.ascontiguousarray(np.broadcast_to(np.asarray(threshold, dtype=np.float64), batch)).reshape(-1)
    sums, counts = _torque_sums(_flat(tau, N_WHEELS), mask.reshape(mask.shape[0], -1), thr)
    sums, counts = sums.reshape(batch + (3,)), counts.reshape(batch + (2,))
    return {"effort": _div(sums[..., 0], counts[..., 0]),
            "chattering": _div(sums[..., 1], counts[..., 1] * dt),
            "saturation": _div(sums[..., 2], counts[..., 0] * N_WHEELS)}


def _prep_error(e: ArrayLike, valid: ArrayLike | None, length: ArrayLike | None,
                axis: int = 0) -> tuple[Float, Bool]:
    arr, valid = _time_axis_first("e", e, 3, valid, axis)
    return arr, _mask_for(arr, valid, length)


# ----------------------------------------------------------------------------------------- error metrics

def rmse(e: ArrayLike, *, valid: ArrayLike | None = None, length: ArrayLike | None = None,
         axis: int = 0) -> Float:
    """Root-mean-square tracking error over the valid part of each episode.

    Args:
        e: Tracking error (T, ..., 3): e_x [m], e_y [m], e_φ [rad] (wrapped here).
        valid: Optional mask (T, ...) of the samples to use (same layout as ``e[..., 0]``).
        length: Optional number of valid samples per episode (...,); exclusive with ``valid``.
        axis: The time axis of ``e`` (any but the last).

    Returns:
        (..., 4): RMS of e_x, e_y [m], e_φ [rad] and of ‖(e_x, e_y)‖ [m]; NaN without valid samples.
    """
    a, m = _prep_error(e, valid, length, axis)
    return _error_metrics(a, m)["rmse"]


def iae(e: ArrayLike, *, dt: float, valid: ArrayLike | None = None, length: ArrayLike | None = None,
        axis: int = 0) -> Float:
    """Integral of the absolute error, Σ_k |e_k|·dt over the valid samples.

    Args:
        e: Tracking error (T, ..., 3): e_x [m], e_y [m], e_φ [rad] (wrapped here).
        dt: Sample period [s].
        valid: Optional mask (T, ...) of the samples to use.
        length: Optional number of valid samples per episode (...,); exclusive with ``valid``.
        axis: The time axis of ``e`` (any but the last).

    Returns:
        (..., 4): IAE of e_x, e_y [m·s], e_φ [rad·s] and ‖(e_x, e_y)‖ [m·s]; NaN without valid samples.
    """
    dt = _positive("dt", dt)
    a, m = _prep_error(e, valid, length, axis)
    return _error_metrics(a, m, dt=dt)["iae"]


def itae(e: ArrayLike, *, dt: float, valid: ArrayLike | None = None, length: ArrayLike | None = None,
         axis: int = 0) -> Float:
    """Integral of time-weighted absolute error, Σ_k t_k·|e_k|·dt with t_k = (k+1)·dt.

    t_k counts from the episode start (sample 0), whatever the mask.

    Args:
        e: Tracking error (T, ..., 3): e_x [m], e_y [m], e_φ [rad] (wrapped here).
        dt: Sample period [s].
        valid: Optional mask (T, ...) of the samples to use.
        length: Optional number of valid samples per episode (...,); exclusive with ``valid``.
        axis: The time axis of ``e`` (any but the last).

    Returns:
        (..., 4): ITAE of e_x, e_y [m·s²], e_φ [rad·s²] and ‖(e_x, e_y)‖ [m·s²]; NaN without valid samples.
    """
    dt = _positive("dt", dt)
    a, m = _prep_error(e, valid, length, axis)
    return _error_metrics(a, m, dt=dt)["itae"]


def max_abs(e: ArrayLike, *, valid: ArrayLike | None = None, length: ArrayLike | None = None,
            axis: int = 0) -> Float:
    """Largest absolute error over the valid part of each episode.

    Args:
        e: Tracking error (T, ..., 3): e_x [m], e_y [m], e_φ [rad] (wrapped here).
        valid: Optional mask (T, ...) of the samples to use.
        length: Optional number of valid samples per episode (...,); exclusive with ``valid``.
        axis: The time axis of ``e`` (any but the last).

    Returns:
        (..., 4): max |e_x|, |e_y| [m], |e_φ| [rad] and ‖(e_x, e_y)‖ [m]; NaN without valid samples.
    """
    a, m = _prep_error(e, valid, length, axis)
    return _error_metrics(a, m)["max"]


def late_rmse(e: ArrayLike, *, dt: float, window: float, valid: ArrayLike | None = None,
              length: ArrayLike | None = None) -> Float:
    """Steady-state RMSE: RMS error over the last ``window`` seconds of each episode's valid part.

    The window is the last floor(window/dt) samples up to the last valid one (the whole valid part
    if that is shorter); masked-out samples inside it are skipped.

    Args:
        e: Tracking error (T, ..., 3): e_x [m], e_y [m], e_φ [rad] (wrapped here).
        dt: Sample period [s].
        window: Length of the final window [s], at least ``dt``.
        valid: Optional mask (T, ...) of the samples to use.
        length: Optional number of valid samples per episode (...,); exclusive with ``valid``.

    Returns:
        (..., 4): RMS of e_x, e_y [m], e_φ [rad] and ‖(e_x, e_y)‖ [m] over the window.
    """
    dt = _positive("dt", dt)
    a, m = _prep_error(e, valid, length)
    return _error_metrics(a, m, dt=dt, n_win=_late_samples(dt, window))["late_rmse"]


# ----------------------------------------------------------------------------------------- torque metrics

def _prep_torque(tau: ArrayLike, valid: ArrayLike | None, length: ArrayLike | None) -> tuple[Float, Bool]:
    arr = _components("tau", tau, N_WHEELS)
    return arr, _mask_for(arr, valid, length)


def control_effort(tau: ArrayLike, *, valid: ArrayLike | None = None,
                   length: ArrayLike | None = None) -> Float:
    """Control effort: the mean over valid samples of Σ_i τ_i², the summed squared wheel torque.

    Equal to (1/D)·∫ Σ_i τ_i² dt over the valid duration D, so it does not depend on ``dt`` (none is
    taken) and is comparable across episode lengths; the RMS torque per wheel is sqrt(effort / 4).

    Args:
        tau: Wheel torques (T, ..., 4) [N·m].
        valid: Optional mask (T, ...) of the samples to use.
        length: Optional number of valid samples per episode (...,); exclusive with ``valid``.

    Returns:
        (...,) effort [(N·m)²]; NaN without valid samples.
    """
    arr, m = _prep_torque(tau, valid, length)
    return _torque_metrics(arr, m)["effort"]


def chattering_index(tau: ArrayLike, *, dt: float, valid: ArrayLike | None = None,
                     length: ArrayLike | None = None) -> Float:
    """Chattering: total variation of the wheel torques per second.

    Σ_k Σ_i |τ_i[k+1] − τ_i[k]| / ((P−1)·dt) over the P−1 pairs of consecutive valid samples, so a
    ramp of slope r_i on each wheel scores exactly Σ_i |r_i|. The step from the torque before the
    first sample is not counted.

    Args:
        tau: Wheel torques (T, ..., 4) [N·m].
        dt: Sample period [s].
        valid: Optional mask (T, ...) of the samples to use; a difference counts when both of its
            samples are valid.
        length: Optional number of valid samples per episode (...,); exclusive with ``valid``.

    Returns:
        (...,) chattering index [N·m/s]; NaN with fewer than two consecutive valid samples.
    """
    dt = _positive("dt", dt)
    arr, m = _prep_torque(tau, valid, length)
    return _torque_metrics(arr, m, dt=dt)["chattering"]


def _saturation_threshold(limit: ArrayLike, tol: float, batch: tuple[int, ...]) -> Float:
    """limit − tol, checked, of the batch shape."""
    lim = np.asarray(limit, dtype=np.float64)
    if not np.all(np.isfinite(lim) & (lim > 0)):
        raise ValueError(f"limit must be finite and > 0 N·m, got {lim.tolist()}")
    try:
        lim = np.broadcast_to(lim, batch)
    except ValueError:
        raise ValueError(f"limit must broadcast to the batch shape {batch}, got {lim.shape}") from None
    tol = float(tol)
    if not (math.isfinite(tol) and tol >= 0):
        raise ValueError(f"tol must be a finite number >= 0, got {tol!r}")
    return lim - tol


def saturation_ratio(tau: ArrayLike, *, limit: ArrayLike, tol: float = 1e-9, valid: ArrayLike | None = None,
                     length: ArrayLike | None = None) -> Float:
    """Fraction of valid samples × wheels at the actuator limit, |τ| >= limit − tol.

    Args:
        tau: Wheel torques (T, ..., 4) [N·m].
        limit: Actuator limit [N·m], > 0: a scalar or an array broadcastable to the batch shape (...,).
        tol: Tolerance [N·m], >= 0, for torques clipped to the limit.
        valid: Optional mask (T, ...) of the samples to use.
        length: Optional number of valid samples per episode (...,); exclusive with ``valid``.

    Returns:
        (...,) ratio in [0, 1]; NaN without valid samples.
    """
    arr, m = _prep_torque(tau, valid, length)
    thr = _saturation_threshold(limit, tol, arr.shape[1:-1])
    return _torque_metrics(arr, m, threshold=thr)["saturation"]


# ----------------------------------------------------------------------------------------- observer

def _observer_rms(fh: Float, ft: Float, mask: Bool) -> Float:
    """RMS of fh − ft (T, ..., 3) per axis over ``mask`` minus the samples from a non-finite one on."""
    m = _cut_nonfinite(mask, fh, ft)
    batch = _batch_of(m)
    sums, counts = _sq_diff_sums(_flat(fh, 3), _flat(ft, 3), m.reshape(m.shape[0], -1))
    with np.errstate(over="ignore"):
        return np.sqrt(_div(sums.reshape(batch + (3,)), counts.reshape(batch)[..., None]))


def observer_error(F_hat: ArrayLike, F_true: ArrayLike, *, valid: ArrayLike | None = None,
                   length: ArrayLike | None = None) -> Float:
    """RMS error of the lumped-term estimate per axis, over the valid samples.

    No angle wrapping: the lumped term is a force-like quantity, not an angle.

    Args:
        F_hat: Estimate (T, ..., 3), axes (x, y, φ).
        F_true: Truth, same shape as ``F_hat``.
        valid: Optional mask (T, ...) of the samples to use.
        length: Optional number of valid samples per episode (...,); exclusive with ``valid``.

    Returns:
        (..., 3) RMS of F_hat − F_true per axis, in F's units; NaN without valid samples.
    """
    fh, ft = _components("F_hat", F_hat, 3), _components("F_true", F_true, 3)
    if fh.shape != ft.shape:
        raise ValueError(f"F_hat and F_true must have the same shape, got {fh.shape} and {ft.shape}")
    return _observer_rms(fh, ft, _base_mask(fh.shape[:-1], valid, length))


# ----------------------------------------------------------------------------------------- per episode

def episode_metrics(e: ArrayLike, tau: ArrayLike, *, dt: float, limit: ArrayLike, late_window: float,
                    valid: ArrayLike | None = None, length: ArrayLike | None = None,
                    F_hat: ArrayLike | None = None, F_true: ArrayLike | None = None,
                    diverged: ArrayLike | None = None, tol: float = 1e-9) -> dict[str, np.ndarray]:
    """Every metric of this module for each episode of a batch of rollouts.

    The valid part is the user's ``valid``/``length`` minus everything from the first non-finite
    sample of ``e`` or ``tau`` on; tracking and torque metrics use the same samples. The observer
    error uses them too, minus the samples after a non-finite estimate.

    ``failed`` is ``diverged | cut`` when ``diverged`` is given, where ``cut`` means a non-finite
    sample was found; without it, an episode is also flagged when its valid part ends before the
    last sample T−1 (an early end) or is empty.

    Args:
        e: Tracking error (T, ..., 3): e_x [m], e_y [m], e_φ [rad] (wrapped here).
        tau: Wheel torques (T, ..., 4) [N·m], same leading shape as ``e``.
        dt: Sample period [s].
        limit: Actuator limit [N·m] for the saturation ratio (scalar or broadcastable to (...,)).
        late_window: Window of the steady-state RMSE [s].
        valid: Optional mask (T, ...) of the samples to use.
        length: Optional number of valid samples per episode (...,); exclusive with ``valid``.
        F_hat: Optional lumped-term estimate (T, ..., 3); give it with ``F_true`` or not at all.
        F_true: Optional lumped-term truth (T, ..., 3).
        diverged: Optional bool (...,): the episode terminated by divergence.
        tol: Saturation tolerance [N·m].

    Returns:
        A dict with the keys of :data:`EPISODE_KEYS` (table in the module docstring), each of the
        batch shape (...,): float arrays, but ``n_valid`` int and ``failed`` bool.
    """
    dt = _positive("dt", dt)
    ea = _components("e", e, 3)
    ta = _components("tau", tau, N_WHEELS)
    if ea.shape[:-1] != ta.shape[:-1]:
        raise ValueError(f"e and tau must share the shape (T, ...), got {ea.shape} and {ta.shape}")
    base = _base_mask(ea.shape[:-1], valid, length)
    n_win = _late_samples(dt, late_window)
    thr = _saturation_threshold(limit, tol, ea.shape[1:-1])
    if (F_hat is None) != (F_true is None):
        raise ValueError("pass both F_hat and F_true, or neither")
    fh = ft = None
    if F_hat is not None:
        fh = np.asarray(F_hat, dtype=np.float64)
        if fh.shape[:-1] != ea.shape[:-1]:
            raise ValueError(f"F_hat must have shape {ea.shape[:-1] + (3,)}, got {fh.shape}")
        ft = _components("F_true", F_true, 3)
        fh = _components("F_hat", fh, 3)
        if fh.shape != ft.shape:
            raise ValueError(f"F_hat and F_true must have the same shape, got {fh.shape} and {ft.shape}")
    m = _cut_nonfinite(base, ea, ta)
    cut = np.any(base & ~m, axis=0)

    err = _error_metrics(ea, m, dt=dt, n_win=n_win)
    out: dict[str, np.ndarray] = {}
    for name in ("rmse", "iae", "itae", "max", "late_rmse"):
        for i, c in enumerate(ERROR_COLUMNS):
            out[f"{name}_{c}"] = err[name][..., i]
    out.update(_torque_metrics(ta, m, dt=dt, threshold=thr))
    obs = _observer_rms(fh, ft, m) if fh is not None else np.full(ea.shape[1:-1] + (3,), np.nan)
    for i, c in enumerate(_AXES):
        out[f"obs_err_{c}"] = obs[..., i]

    T = ea.shape[0]
    k_last = err["k_last"]
    out["duration"] = (k_last + 1).astype(np.float64) * dt
    out["n_valid"] = err["n"]
    if diverged is not None:
        dv = np.asarray(diverged)
        if dv.dtype != np.bool_:
            raise ValueError(f"diverged must be a bool array, got dtype {dv.dtype}")
        try:
            dv = np.broadcast_to(dv, ea.shape[1:-1])
        except ValueError:
            raise ValueError(f"diverged must have the batch shape {ea.shape[1:-1]}, got {dv.shape}") from None
        failed = dv | cut
    else:
        failed = cut | (k_last < T - 1)
    out["failed"] = np.array(failed, dtype=bool)
    return {key: out[key] for key in EPISODE_KEYS}


# ----------------------------------------------------------------------------------------- running sums

@kernel(cache=True)
def running_sums_step(err: np.ndarray, tau: np.ndarray, tau_last: np.ndarray, increments: bool,
                      alive: np.ndarray, e2_pos: np.ndarray, e2_phi: np.ndarray, dtau: np.ndarray,
                      count: np.ndarray) -> None:  # pragma: no cover - compiled
    """One control step of running sums, in place, from which the RMSE and the chattering of a run in
    progress follow (the tuner's cost, :mod:`tuning.objective`): e_x² + e_y², e_φ², Σ_i |τ_i − τ_i,last|
    (if ``increments``) and the sample count, each times ``alive`` (1.0 or 0.0) per robot.

    The arithmetic of the array expressions ``(e_x·e_x + e_y·e_y)·alive`` and
    ``|τ − τ_last|.sum(axis=1)·alive`` (wheels summed in order), element by element.

    Args:
        err: Tracking errors (N, 3) of this step; tau, tau_last: wheel torques (N, 4) of this step and
            the last [N·m]; alive: (N,) 1.0 or 0.0; e2_pos, e2_phi, dtau, count: the sums (N,), updated.
    """
    for i in range(err.shape[0]):
        a = alive[i]
        e2_pos[i] += (err[i, 0] * err[i, 0] + err[i, 1] * err[i, 1]) * a
        e2_phi[i] += (err[i, 2] * err[i, 2]) * a
        if increments:
            d = abs(tau[i, 0] - tau_last[i, 0])
            for w in range(1, tau.shape[1]):
                d += abs(tau[i, w] - tau_last[i, w])
            dtau[i] += d * a
        count[i] += a


# ----------------------------------------------------------------------------------------- statistics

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
