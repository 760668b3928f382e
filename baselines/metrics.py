"""Tracking-control metrics of recorded rollouts (statistics across seeds: :mod:`baselines.statistics`).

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
:func:`bootstrap_ci`, :func:`cvar` and :func:`paired_difference` live in :mod:`baselines.statistics`
(importable from here as well).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from mecanum_env.jit import kernel
from mecanum_env.kinematics import wrap_angle

from .metric_passes import (N_WHEELS, base_mask, batch_of, components, cut_nonfinite, div, error_metrics, flat,
                            late_samples, mask_for, positive, prep_error, sq_diff_sums, torque_metrics)
from .statistics import ConfidenceInterval, PairedDifference, bootstrap_ci, cvar, paired_difference

__all__ = ["EPISODE_KEYS", "ERROR_COLUMNS", "N_WHEELS", "ConfidenceInterval", "PairedDifference",
           "bootstrap_ci", "chattering_index", "control_effort", "cvar", "episode_metrics", "iae", "itae",
           "late_rmse", "max_abs", "observer_error", "paired_difference", "rmse", "running_sums_step", "saturation_ratio",
           "wrap_angle"]

#: Columns of the error metrics: the three axes and the Euclidean position error.
ERROR_COLUMNS: tuple[str, ...] = ("x", "y", "phi", "pos")
_AXES = ("x", "y", "phi")

#: Keys of :func:`episode_metrics`, in order.
EPISODE_KEYS: tuple[str, ...] = (
    *(f"{m}_{c}" for m in ("rmse", "iae", "itae", "max", "late_rmse") for c in ERROR_COLUMNS),
    "effort", "chattering", "saturation", *(f"obs_err_{c}" for c in _AXES), "duration", "n_valid", "failed",
)

Float = NDArray[np.float64]
Bool = NDArray[np.bool_]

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
    a, m = prep_error(e, valid, length, axis)
    return error_metrics(a, m)["rmse"]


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
    dt = positive("dt", dt)
    a, m = prep_error(e, valid, length, axis)
    return error_metrics(a, m, dt=dt)["iae"]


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
    dt = positive("dt", dt)
    a, m = prep_error(e, valid, length, axis)
    return error_metrics(a, m, dt=dt)["itae"]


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
    a, m = prep_error(e, valid, length, axis)
    return error_metrics(a, m)["max"]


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
    dt = positive("dt", dt)
    a, m = prep_error(e, valid, length)
    return error_metrics(a, m, dt=dt, n_win=late_samples(dt, window))["late_rmse"]


# ----------------------------------------------------------------------------------------- torque metrics

def _prep_torque(tau: ArrayLike, valid: ArrayLike | None, length: ArrayLike | None) -> tuple[Float, Bool]:
    arr = components("tau", tau, N_WHEELS)
    return arr, mask_for(arr, valid, length)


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
    return torque_metrics(arr, m)["effort"]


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
    dt = positive("dt", dt)
    arr, m = _prep_torque(tau, valid, length)
    return torque_metrics(arr, m, dt=dt)["chattering"]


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
    return torque_metrics(arr, m, threshold=thr)["saturation"]


# ----------------------------------------------------------------------------------------- observer

def _observer_rms(fh: Float, ft: Float, mask: Bool) -> Float:
    """RMS of fh − ft (T, ..., 3) per axis over ``mask`` minus the samples from a non-finite one on."""
    m = cut_nonfinite(mask, fh, ft)
    batch = batch_of(m)
    sums, counts = sq_diff_sums(flat(fh, 3), flat(ft, 3), m.reshape(m.shape[0], -1))
    with np.errstate(over="ignore"):
        return np.sqrt(div(sums.reshape(batch + (3,)), counts.reshape(batch)[..., None]))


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
    fh, ft = components("F_hat", F_hat, 3), components("F_true", F_true, 3)
    if fh.shape != ft.shape:
        raise ValueError(f"F_hat and F_true must have the same shape, got {fh.shape} and {ft.shape}")
    return _observer_rms(fh, ft, base_mask(fh.shape[:-1], valid, length))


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
    dt = positive("dt", dt)
    ea = components("e", e, 3)
    ta = components("tau", tau, N_WHEELS)
    if ea.shape[:-1] != ta.shape[:-1]:
        raise ValueError(f"e and tau must share the shape (T, ...), got {ea.shape} and {ta.shape}")
    base = base_mask(ea.shape[:-1], valid, length)
    n_win = late_samples(dt, late_window)
    thr = _saturation_threshold(limit, tol, ea.shape[1:-1])
    if (F_hat is None) != (F_true is None):
        raise ValueError("pass both F_hat and F_true, or neither")
    fh = ft = None
    if F_hat is not None:
        fh = np.asarray(F_hat, dtype=np.float64)
        if fh.shape[:-1] != ea.shape[:-1]:
            raise ValueError(f"F_hat must have shape {ea.shape[:-1] + (3,)}, got {fh.shape}")
        ft = components("F_true", F_true, 3)
        fh = components("F_hat", fh, 3)
        if fh.shape != ft.shape:
            raise ValueError(f"F_hat and F_true must have the same shape, got {fh.shape} and {ft.shape}")
    m = cut_nonfinite(base, ea, ta)
    cut = np.any(base & ~m, axis=0)

    err = error_metrics(ea, m, dt=dt, n_win=n_win)
    out: dict[str, np.ndarray] = {}
    for name in ("rmse", "iae", "itae", "max", "late_rmse"):
        for i, c in enumerate(ERROR_COLUMNS):
            out[f"{name}_{c}"] = err[name][..., i]
    out.update(torque_metrics(ta, m, dt=dt, threshold=thr))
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
