"""Wheel-torque disturbances τ_d (eq. 12) as packed rows evaluated by a compiled function.

A row of length :data:`N_DIST` holds, per wheel, two sinusoids A sin(ω t + ψ) [N·m], a step load
(start time, four magnitudes) and a rectangular impulse (start time, duration, four magnitudes).
Model mismatch H_d of eq. (12) is not a signal here: it arises from randomising the true plant
parameters away from the nominal ones (see :mod:`mecanum_env.scenarios`).
"""

from __future__ import annotations

import math

import numpy as np

from .jit import LIGHT, STAGE, kernel
from .vmath import BLOCK, at_most_block, load_rows, sin_cos

__all__ = ["N_DIST", "N_ROT", "dist_point", "dist_pair_point", "dist_load", "dist_rot", "dist_eval_pair", "evaluate",
           "none", "paper", "sinusoidal", "step_load", "impulse",
           "set_sinusoids", "set_step_load", "set_impulse",
           "AMPLITUDE", "OMEGA", "PHASE", "STEP_TIME", "STEP_MAGNITUDE", "IMPULSE_TIME", "IMPULSE_DURATION",
           "IMPULSE_MAGNITUDE"]

N_DIST = 35
#: Layout of a packed row: the first slot of each field. Sinusoid n (0, 1) of wheel w (0-3) is at
#: ``AMPLITUDE + 2 w + n`` (likewise OMEGA, PHASE); the magnitudes of wheel w at ``STEP_MAGNITUDE + w``
#: and ``IMPULSE_MAGNITUDE + w``. A start time of +inf means "never".
AMPLITUDE, OMEGA, PHASE, STEP_TIME, STEP_MAGNITUDE = 0, 8, 16, 24, 25
IMPULSE_TIME, IMPULSE_DURATION, IMPULSE_MAGNITUDE = 29, 30, 31
_AMP, _OM, _PH, _ST, _SM, _IT, _ID, _IM = (AMPLITUDE, OMEGA, PHASE, STEP_TIME, STEP_MAGNITUDE, IMPULSE_TIME,
                                           IMPULSE_DURATION, IMPULSE_MAGNITUDE)
#: Rows of the rotation constants of :func:`dist_rot`: cos(ω·h/2) of sinusoid c at row c, sin(ω·h/2) at row 8 + c.
N_ROT = 16


@kernel(inline="always", cache=True, nogil=True)
def _events(v: float, t: float, st: float, sm: float, it: float, idur: float, im: float) -> float:
    """``v`` plus one wheel's step load (start st, magnitude sm) and impulse (start it, duration
    idur, magnitude im) at time ``t``: the one formula of the events (branch-free)."""
    v += sm if t >= st else 0.0
    return v + (im if (t >= it) & (t < it + idur) else 0.0)


@kernel(inline="always", cache=True, nogil=True)
def _back(s: float, c: float, cq: float, sq: float) -> float:
    """sin(θ - δ) from s, c = sin θ, cos θ and cq, sq = cos δ, sin δ (angle subtraction)."""
    return s * cq - c * sq


@kernel(inline="always", cache=True, nogil=True)
def _wheel(rows: np.ndarray, i: int, t: float, wheel: int) -> float:
    # The arithmetic of dist_eval_pair's end, branch-free. A zero amplitude adds a zero, so it does
    # not matter whether a sinusoid is evaluated or skipped (dist_eval_pair skips those unused in a block).
    v = 0.0
    for n in range(2):
        v += rows[i, _AMP + 2 * wheel + n] * sin_cos(rows[i, _OM + 2 * wheel + n] * t + rows[i, _PH + 2 * wheel + n])[0]
    return _events(v, t, rows[i, _ST], rows[i, _SM + wheel], rows[i, _IT], rows[i, _ID], rows[i, _IM + wheel])


@kernel(inline="always", cache=True, nogil=True)
def _wheel_pair(rows: np.ndarray, i: int, te: float, tm: float, hh: float, wheel: int) -> tuple[float, float]:
    # The arithmetic of dist_eval_pair: each sinusoid at the end te, and at the midpoint rotated
    # back from there by ω·hh; the events at their own times.
    ve = 0.0
    vm = 0.0
    for n in range(2):
        c = 2 * wheel + n
        a = rows[i, _AMP + c]
        om = rows[i, _OM + c]
        s, co = sin_cos(om * te + rows[i, _PH + c])
        sq, cq = sin_cos(om * hh)
        ve += a * s
        vm += a * _back(s, co, cq, sq)
    st, sm, it, idur, im = rows[i, _ST], rows[i, _SM + wheel], rows[i, _IT], rows[i, _ID], rows[i, _IM + wheel]
    return _events(ve, te, st, sm, it, idur, im), _events(vm, tm, st, sm, it, idur, im)


@kernel(cache=True, nogil=True)
def dist_point(rows: np.ndarray, i: int, t: float) -> tuple[float, float, float, float]:
    """τ_d of the four wheels of disturbance ``rows[i]`` at time ``t`` [s], [N·m].

    Takes the rows and an index rather than a row view: a view made per robot in a compiled loop
    costs two atomic reference-count updates. The same arithmetic as the end of :func:`dist_eval_pair`.
    """
    return _wheel(rows, i, t, 0), _wheel(rows, i, t, 1), _wheel(rows, i, t, 2), _wheel(rows, i, t, 3)


@kernel(cache=True, nogil=True)
def dist_pair_point(rows: np.ndarray, i: int, te: float, tm: float, hh: float
                    ) -> tuple[tuple[float, float, float, float], tuple[float, float, float, float]]:
    """τ_d [N·m] of the four wheels of ``rows[i]`` at the two later stage times of an RK4 step of
    length h = 2·``hh``: (at its end ``te``, at its midpoint ``tm``) [s].

    The end is :func:`dist_point` at ``te``. At the midpoint, each sinusoid is the one at ``te``
    rotated back by ω·hh (sin(θ - δ) = sin θ cos δ - cos θ sin δ), which saves evaluating it
    afresh; the step load and the impulse are evaluated at ``tm``. The same arithmetic as
    :func:`dist_eval_pair`.
    """
    w0, w1 = _wheel_pair(rows, i, te, tm, hh, 0), _wheel_pair(rows, i, te, tm, hh, 1)
    w2, w3 = _wheel_pair(rows, i, te, tm, hh, 2), _wheel_pair(rows, i, te, tm, hh, 3)
    return (w0[0], w1[0], w2[0], w3[0]), (w0[1], w1[1], w2[1], w3[1])


@kernel(inline="always", cache=True, nogil=True)
def dist_load(rows: np.ndarray, idx: np.ndarray, m: int, par: np.ndarray) -> None:
    """Copy the disturbance rows ``idx[:m]`` into the flat structure-of-arrays ``par`` (N_DIST rows of BLOCK).

    Column c of robot j goes to ``par[c * BLOCK + j]`` (:func:`~mecanum_env.vmath.load_rows`).
    """
    load_rows(rows, idx, m, par)


@kernel(**STAGE)
def _events_block(par: np.ndarray, m: int, tt: np.ndarray, out: np.ndarray) -> None:
    """Add the four wheels' events at times ``tt[:m]`` to ``out[w * BLOCK + j]`` (:func:`_events`).

    A step load not yet started and an impulse not on add +0.0, which leaves a sum that is not
    -0.0 as it is (these sums start at +0.0): where no robot has one on, it is not added. A stage
    of its own (:data:`~mecanum_env.jit.STAGE`): inlined at its call sites, its loops would be
    compiled once for each.
    """
    m = at_most_block(m)
    on = False
    for j in range(m):
        t = tt[j]
        it = par[_IT * BLOCK + j]
        on |= (t >= par[_ST * BLOCK + j]) | ((t >= it) & (t < it + par[_ID * BLOCK + j]))
    if on:
        for w in range(4):
            for j in range(m):
                out[w * BLOCK + j] = _events(out[w * BLOCK + j], tt[j], par[_ST * BLOCK + j], par[(_SM + w) * BLOCK + j],
                                             par[_IT * BLOCK + j], par[_ID * BLOCK + j], par[(_IM + w) * BLOCK + j])


@kernel(inline="always", cache=True, nogil=True)
def dist_rot(par: np.ndarray, m: int, hh: float, rot: np.ndarray) -> None:
    """The rotation constants of :func:`dist_eval_pair` for the robots loaded in ``par``
    (:func:`dist_load`) and a half RK4 step ``hh`` [s]: cos(ω·hh) of sinusoid c of robot j at
    ``rot[c * BLOCK + j]``, sin(ω·hh) at ``rot[(8 + c) * BLOCK + j]`` (:data:`N_ROT` rows)."""
    for c in range(8):
        for j in range(m):
            sq, cq = sin_cos(par[(_OM + c) * BLOCK + j] * hh)
            rot[c * BLOCK + j] = cq
            rot[(8 + c) * BLOCK + j] = sq


@kernel(**STAGE)
def dist_eval_pair(par: np.ndarray, rot: np.ndarray, m: int, te: np.ndarray, tm: np.ndarray, oute: np.ndarray,
                   outm: np.ndarray) -> None:
    """τ_d [N·m] of the robots loaded by :func:`dist_load` at the end ``te[:m]`` and the midpoint
    ``tm[:m]`` of an RK4 step [s], with the rotation constants ``rot`` of :func:`dist_rot` for its
    half step: wheel w of robot j at ``oute[w * BLOCK + j]`` and ``outm[w * BLOCK + j]``.

    Bit for bit :func:`dist_pair_point` for each robot, so the end is :func:`dist_point` at ``te``
    (called with ``tm`` = ``te``, the disturbance at one time): each sinusoid is evaluated once, at
    the end, and rotated back to the midpoint, in loops over the robots that vectorise (a sinusoid slot
    whose amplitude is zero for every robot is skipped, which adds the same zeros).
    """
    m = at_most_block(m)
    for w in range(4):
        for j in range(m):
            oute[w * BLOCK + j] = 0.0
            outm[w * BLOCK + j] = 0.0
        for n in range(2):
            c = 2 * w + n
            used = False
            for j in range(m):
                used |= par[(_AMP + c) * BLOCK + j] != 0.0
            if used:
                for j in range(m):
                    a = par[(_AMP + c) * BLOCK + j]
                    s, co = sin_cos(par[(_OM + c) * BLOCK + j] * te[j] + par[(_PH + c) * BLOCK + j])
                    oute[w * BLOCK + j] += a * s
                    outm[w * BLOCK + j] += a * _back(s, co, rot[c * BLOCK + j], rot[(8 + c) * BLOCK + j])
    _events_block(par, m, te, oute)
    _events_block(par, m, tm, outm)


@kernel(**LIGHT)
def _eval_rows(rows: np.ndarray, t: np.ndarray, out: np.ndarray, idx: np.ndarray, buf: np.ndarray,
               par: np.ndarray, rot: np.ndarray, mid: np.ndarray) -> None:
    # idx = arange(n) and the scratch come from numpy: an allocation here costs compile time. The
    # pair's end is the disturbance at t (its midpoint, from the zero rot, is not used).
    n = t.shape[0]
    for start in range(0, n, BLOCK):
        m = n - start if n - start < BLOCK else BLOCK  # noqa: FURB136 (min() compiles an overload)
        dist_load(rows, idx[start:start + m], m, par)
        dist_eval_pair(par, rot, m, t[start:start + m], t[start:start + m], buf, mid)
        for j in range(m):
            for w in range(4):
                out[start + j, w] = buf[w * BLOCK + j]


def evaluate(row: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """τ_d [N·m] at times ``t``: row shape (..., N_DIST), t shape (...) → shape (..., 4)."""
    t = np.asarray(t, dtype=np.float64)
    row = np.asarray(row, dtype=np.float64)
    if row.shape[-1:] != (N_DIST,):
        raise ValueError(f"disturbance row must have shape (..., {N_DIST}), got {row.shape}")
    lead = np.broadcast_shapes(t.shape, row.shape[:-1])
    n = int(np.prod(lead)) if lead else 1
    # writable contiguous copies: the compiled function is compiled for one array type
    rows = np.broadcast_to(row, lead + (N_DIST,)).reshape(n, N_DIST).copy()
    out = np.empty((n, 4))
    _eval_rows(rows, np.broadcast_to(t, lead).reshape(n).copy(), out, np.arange(n, dtype=np.int64),
               np.empty(4 * BLOCK), np.empty(N_DIST * BLOCK), np.zeros(N_ROT * BLOCK), np.empty(4 * BLOCK))
    return out.reshape(lead + (4,))


def none() -> np.ndarray:
    """No disturbance."""
    d = np.zeros(N_DIST)
    d[_ST] = np.inf
    d[_IT] = np.inf
    return d


def _check4(name: str, v: object) -> np.ndarray:
    a = np.broadcast_to(np.asarray(v, float), (4,)).copy()
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite, got {a}")
    return a


def sinusoidal(amplitude: object, omega: object, phase: object, *, slot: int = 0,
               base: np.ndarray | None = None) -> np.ndarray:
    """Per-wheel A sin(ωt + ψ) [N·m, rad/s, rad]; each argument a scalar or four values."""
    if slot not in (0, 1):
        raise ValueError(f"slot must be 0 or 1, got {slot}")
    d = none() if base is None else base.copy()
    set_sinusoids(d, _check4("amplitude", amplitude), _check4("omega", omega), _check4("phase", phase), slot)
    return d


def set_sinusoids(d: np.ndarray, amplitude: np.ndarray, omega: np.ndarray, phase: np.ndarray, slot: int) -> None:
    """Write sinusoid ``slot`` (0, 1) of each wheel into row ``d`` in place: four finite values each,
    unchecked (:func:`sinusoidal` checks them; a scenario's draw is valid by its config's ranges)."""
    for wheel in range(4):
        d[_AMP + 2 * wheel + slot] = amplitude[wheel]
        d[_OM + 2 * wheel + slot] = omega[wheel]
        d[_PH + 2 * wheel + slot] = phase[wheel]


def paper(*, amplitude: float = 0.5, omega: float = 2.0) -> np.ndarray:
    """Eq. (59): τ_d = A [sin ωt, cos ωt, sin ωt, cos ωt] with A = 0.5 N·m, ω = 2 rad/s."""
    h = math.pi / 2
    return sinusoidal(amplitude, omega, [0.0, h, 0.0, h])


def step_load(magnitude: object, *, start: float, base: np.ndarray | None = None) -> np.ndarray:
    """A constant wheel-torque load [N·m] from ``start`` [s] on (added to ``base``)."""
    d = none() if base is None else base.copy()
    set_step_load(d, _check4("magnitude", magnitude), float(start))
    return d


def set_step_load(d: np.ndarray, magnitude: np.ndarray, start: float) -> None:
    """Write the step load of :func:`step_load` into row ``d`` in place, unchecked (as :func:`set_sinusoids`)."""
    d[_ST] = start
    d[_SM:_SM + 4] = magnitude


def impulse(magnitude: object, *, start: float, duration: float = 0.05,
            base: np.ndarray | None = None) -> np.ndarray:
    """A rectangular wheel-torque pulse [N·m] over [start, start + duration) [s]."""
    if not duration > 0:
        raise ValueError(f"duration must be > 0 s, got {duration}")
    d = none() if base is None else base.copy()
    set_impulse(d, _check4("magnitude", magnitude), float(start), float(duration))
    return d


def set_impulse(d: np.ndarray, magnitude: np.ndarray, start: float, duration: float) -> None:
    """Write the impulse of :func:`impulse` into row ``d`` in place, unchecked (as :func:`set_sinusoids`)."""
    d[_IT] = start
    d[_ID] = duration
    d[_IM:_IM + 4] = magnitude
