"""Reference trajectories with analytic first and second derivatives.

Every reference is one packed float64 row of length :data:`N_REF` (so that a batch of robots can
each follow its own), evaluated by the compiled :func:`ref_eval`. A row is the sum of:

* a piecewise-linear part: offset c, rate v and up to two kinks (time t_k, change of rate Δv_k);
* up to four sinusoids per axis: A sin(ω t + ψ);
* a Bernoulli lemniscate in (x, y) of half-width a and angular rate ω (a = 0 disables it).

The builders return rows for the paper's step (eq. 57) and circle (eq. 58), a figure-eight, a
lemniscate and a random smooth trajectory drawn from a ``numpy.random.Generator``.
The step's second derivative is a Dirac impulse at the kink; it is reported as 0 (almost everywhere).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .jit import LIGHT, STAGE_OPTIMISED, kernel
from .validation import check_int, check_mapping, check_number, show
from .vmath import BLOCK, at_most_block, load_rows, sin_cos

__all__ = ["N_REF", "REFERENCES", "REFERENCE_PARAMS", "ref_load", "ref_eval", "evaluate", "step", "circle", "figure_eight",
           "lemniscate", "random_smooth", "make_reference", "build_reference", "check_reference_kwargs"]

N_REF = 52
_C, _V, _KT, _KV, _AMP, _OM, _PH, _LA, _LW = 0, 3, 6, 8, 14, 26, 38, 50, 51
_NS = 4  # sinusoids per axis


@kernel(inline="always", cache=True, nogil=True)
def ref_load(rows: np.ndarray, idx: np.ndarray, m: int, par: np.ndarray) -> None:
    """Copy the reference rows ``idx[:m]`` into the flat structure-of-arrays ``par`` (N_REF rows of BLOCK),
    column c of robot j at ``par[c * BLOCK + j]`` (:func:`~mecanum_env.vmath.load_rows`): the layout
    :func:`ref_eval` reads."""
    load_rows(rows, idx, m, par)


@kernel(**STAGE_OPTIMISED)
def ref_eval(par: np.ndarray, m: int, tt: np.ndarray, out: np.ndarray) -> None:
    """For j < m, write q_ref, q̇_ref, q̈_ref of the reference loaded in column j of ``par`` (:func:`ref_load`)
    at time ``tt[j]`` [s] into ``out``.

    ``out`` is flat, 9 rows of BLOCK: component c of robot j at ``out[c * BLOCK + j]``; ``m <= BLOCK``.
    One call evaluates a whole block (a compiled helper that takes arrays and is
    called once per robot pays atomic reference-count updates on every call), each term in a loop
    over the robots that vectorises.
    """
    # Branch-free per term, and vectorised across robots: a kink not yet reached and a sinusoid of zero
    # amplitude add zeros, so a term unused by every robot of the call can be skipped.
    m = at_most_block(m)
    kinks = False
    for jj in range(m):
        t_i = tt[jj]
        kinks |= (t_i >= par[_KT * BLOCK + jj]) | (t_i >= par[(_KT + 1) * BLOCK + jj])
        for j in range(3):
            v = par[(_V + j) * BLOCK + jj]
            # + 0.0 is what the two kinks not yet reached add (x + 0.0 is x, but for -0.0)
            out[j * BLOCK + jj] = (par[(_C + j) * BLOCK + jj] + v * t_i) + 0.0
            out[(3 + j) * BLOCK + jj] = v + 0.0
            out[(6 + j) * BLOCK + jj] = 0.0
    if kinks:
        for jj in range(m):
            t_i = tt[jj]
            for j in range(3):
                pos = par[(_C + j) * BLOCK + jj] + par[(_V + j) * BLOCK + jj] * t_i
                vel = par[(_V + j) * BLOCK + jj]
                for kk in range(2):
                    tk = par[(_KT + kk) * BLOCK + jj]
                    dv = par[(_KV + 3 * kk + j) * BLOCK + jj]
                    on = t_i >= tk
                    pos += dv * (t_i - tk) if on else 0.0
                    vel += dv if on else 0.0
                out[j * BLOCK + jj] = pos
                out[(3 + j) * BLOCK + jj] = vel
    for j in range(3):
        for n in range(_NS):
            col = _AMP + _NS * j + n
            used = False
            for jj in range(m):
                used |= par[col * BLOCK + jj] != 0.0
            if not used:
                continue
            om = (_OM + _NS * j + n) * BLOCK
            ph = (_PH + _NS * j + n) * BLOCK
            for jj in range(m):
                a = par[col * BLOCK + jj]
                w = par[om + jj]
                sa, ca = sin_cos(w * tt[jj] + par[ph + jj])
                out[j * BLOCK + jj] += a * sa
                out[(3 + j) * BLOCK + jj] += a * w * ca
                out[(6 + j) * BLOCK + jj] -= a * w * w * sa
    used = False
    for jj in range(m):
        used |= par[_LA * BLOCK + jj] != 0.0
    if used:
        # a full block with the count as a constant: with a run-time count (at_most_block is not
        # enough here) this loop is several times slower (docs/speed.md)
        if m == BLOCK:
            _lemniscate(par, BLOCK, tt, out)
        else:
            _lemniscate(par, m, tt, out)


@kernel(inline="always", cache=True, nogil=True)
def _lemniscate(par: np.ndarray, m: int, tt: np.ndarray, out: np.ndarray) -> None:
    """Add the lemniscate terms of the robots ``j < m`` of ``par`` at times ``tt`` to ``out`` (ref_eval's layout)."""
    for jj in range(m):
        la = par[_LA * BLOCK + jj]
        w = par[_LW * BLOCK + jj]
        s, c = sin_cos(w * tt[jj])
        d = 1.0 + s * s
        d1 = 2.0 * s * c
        d2 = 2.0 * (c * c - s * s)
        # x = a cos u / D, y = a sin u cos u / D; quotient rule in u, then d/dt = ω d/du
        for j in range(2):
            if j == 0:
                n0, n1, n2 = c, -s, -c
            else:
                n0, n1, n2 = s * c, c * c - s * s, -4.0 * s * c
            f0 = n0 / d
            f1 = (n1 * d - n0 * d1) / (d * d)
            f2 = (n2 * d - n0 * d2) / (d * d) - 2.0 * d1 * (n1 * d - n0 * d1) / (d * d * d)
            out[j * BLOCK + jj] += la * f0
            out[(3 + j) * BLOCK + jj] += la * w * f1
            out[(6 + j) * BLOCK + jj] += la * w * w * f2


@kernel(**LIGHT)
def _eval_rows(rows: np.ndarray, t: np.ndarray, out: np.ndarray, idx: np.ndarray, buf: np.ndarray,
               par: np.ndarray) -> None:
    # idx = arange(n) and the scratch come from numpy: an allocation here costs compile time
    n = t.shape[0]
    for start in range(0, n, BLOCK):
        m = n - start if n - start < BLOCK else BLOCK  # noqa: FURB136 (min() compiles an overload)
        ref_load(rows, idx[start:start + m], m, par)
        ref_eval(par, m, t[start:start + m], buf)
        for j in range(m):
            for c in range(9):
                out[start + j, c] = buf[c * BLOCK + j]


def evaluate(row: np.ndarray, t: np.ndarray | float) -> np.ndarray:
    """Evaluate a reference at times ``t`` [s].

    Args:
        row: A packed reference, shape (N_REF,), or one per time, shape (..., N_REF).
        t: Times [s], shape (...).

    Returns:
        Array of shape (..., 3, 3): ``[..., 0, :]`` is q_ref, ``[..., 1, :]`` q̇_ref, ``[..., 2, :]`` q̈_ref.
    """
    t = np.asarray(t, dtype=np.float64)
    row = np.asarray(row, dtype=np.float64)
    if row.shape[-1:] != (N_REF,):
        raise ValueError(f"reference row must have shape (..., {N_REF}), got {row.shape}")
    if row.ndim == 1 and t.ndim == 0:  # one row at one time (every reset): the same call, fewer steps
        out = np.empty((1, 9))
        _eval_rows(row.reshape(1, N_REF).copy(), t.reshape(1).copy(), out, np.zeros(1, dtype=np.int64),
                   np.empty(9 * BLOCK), np.empty(N_REF * BLOCK))
        return out.reshape(3, 3)
    lead = np.broadcast_shapes(t.shape, row.shape[:-1])
    n = int(np.prod(lead)) if lead else 1
    # writable contiguous copies: ref_eval is compiled once, for the batch's array types
    rows = np.broadcast_to(row, lead + (N_REF,)).reshape(n, N_REF).copy()
    out = np.empty((n, 9))
    _eval_rows(rows, np.broadcast_to(t, lead).reshape(n).copy(), out, np.arange(n, dtype=np.int64),
               np.empty(9 * BLOCK), np.empty(N_REF * BLOCK))
    return out.reshape(lead + (3, 3))


def _row() -> np.ndarray:
    r = np.zeros(N_REF)
    r[_KT:_KT + 2] = np.inf
    return r


def _set_sine(r: np.ndarray, axis: int, slot: int, amp: float, omega: float, phase: float) -> None:
    r[_AMP + _NS * axis + slot] = amp
    r[_OM + _NS * axis + slot] = omega
    r[_PH + _NS * axis + slot] = phase


def step(*, speed: float = 0.1, switch_time: float = 10.0) -> np.ndarray:
    """Eq. (57): along +y at ``speed`` [m/s] until ``switch_time`` [s], then along +x; φ_ref = 0."""
    check_reference_kwargs("step", {"speed": speed, "switch_time": switch_time})
    return _step_row(None, speed=speed, switch_time=switch_time)


def _step_row(rng: np.random.Generator | None, *, speed: float = 0.1, switch_time: float = 10.0) -> np.ndarray:
    r = _row()
    r[_V + 1] = speed
    r[_KT] = switch_time
    r[_KV + 0] = speed
    r[_KV + 1] = -speed
    return r


def circle(*, radius: float = 0.6, omega: float = 0.2, heading_amplitude: float = 0.6) -> np.ndarray:
    """Eq. (58): x = ρ sin(ωt), y = ρ cos(ωt), φ = A_φ sin(ωt) [m, m, rad]."""
    check_reference_kwargs("circle", {"radius": radius, "omega": omega, "heading_amplitude": heading_amplitude})
    return _circle_row(None, radius=radius, omega=omega, heading_amplitude=heading_amplitude)


def _circle_row(rng: np.random.Generator | None, *, radius: float = 0.6, omega: float = 0.2,
                heading_amplitude: float = 0.6) -> np.ndarray:
    r = _row()
    _set_sine(r, 0, 0, radius, omega, 0.0)
    _set_sine(r, 1, 0, radius, omega, math.pi / 2)
    _set_sine(r, 2, 0, heading_amplitude, omega, 0.0)
    return r


def figure_eight(*, size: float = 0.6, omega: float = 0.2, heading_amplitude: float = 0.3) -> np.ndarray:
    """Gerono figure-eight: x = s sin(ωt), y = (s/2) sin(2ωt), φ = A_φ sin(ωt)."""
    check_reference_kwargs("figure_eight", {"size": size, "omega": omega, "heading_amplitude": heading_amplitude})
    return _figure_eight_row(None, size=size, omega=omega, heading_amplitude=heading_amplitude)


def _figure_eight_row(rng: np.random.Generator | None, *, size: float = 0.6, omega: float = 0.2,
                      heading_amplitude: float = 0.3) -> np.ndarray:
    r = _row()
    _set_sine(r, 0, 0, size, omega, 0.0)
    _set_sine(r, 1, 0, size / 2, 2 * omega, 0.0)
    _set_sine(r, 2, 0, heading_amplitude, omega, 0.0)
    return r


def lemniscate(*, size: float = 0.8, omega: float = 0.2, heading_amplitude: float = 0.3) -> np.ndarray:
    """Bernoulli lemniscate: x = s cos u/(1+sin²u), y = s sin u cos u/(1+sin²u), u = ωt; starts at (0,0)."""
    check_reference_kwargs("lemniscate", {"size": size, "omega": omega, "heading_amplitude": heading_amplitude})
    return _lemniscate_row(None, size=size, omega=omega, heading_amplitude=heading_amplitude)


def _lemniscate_row(rng: np.random.Generator | None, *, size: float = 0.8, omega: float = 0.2,
                    heading_amplitude: float = 0.3) -> np.ndarray:
    r = _row()
    r[_LA] = size
    r[_LW] = omega
    r[_C + 0] = -size  # shift so that the path starts at the origin
    _set_sine(r, 2, 0, heading_amplitude, omega, 0.0)
    return r


def random_smooth(rng: np.random.Generator, *, amplitude: float = 0.5, max_omega: float = 0.5,
                  heading_amplitude: float = 0.5, components: int = 3) -> np.ndarray:
    """A sum of ``components`` random sinusoids per axis, starting at the origin.

    Amplitudes are drawn in [0, amplitude]/components per term (heading: heading_amplitude), angular
    frequencies in [0.05, max_omega] rad/s and phases in [0, 2π), all from ``rng``.
    """
    # checked, then built from the values as given (the checks convert; a builder's arithmetic
    # on the caller's own number types is what it has always done)
    components = check_reference_kwargs("random", {"amplitude": amplitude, "max_omega": max_omega,
                                                   "heading_amplitude": heading_amplitude,
                                                   "components": components})["components"]
    return _random_row(rng, amplitude=amplitude, max_omega=max_omega, heading_amplitude=heading_amplitude,
                       components=components)


def _random_row(rng: np.random.Generator, *, amplitude: float = 0.5, max_omega: float = 0.5,
                heading_amplitude: float = 0.5, components: int = 3) -> np.ndarray:
    r = _row()
    for axis, amp in ((0, amplitude), (1, amplitude), (2, heading_amplitude)):
        a = rng.uniform(0.0, amp / components, size=components)
        w = rng.uniform(0.05, max_omega, size=components)
        ph = rng.uniform(0.0, 2 * math.pi, size=components)
        for n in range(components):
            _set_sine(r, axis, n, a[n], w[n], ph[n])
        r[_C + axis] = -float(np.sum(a * np.sin(ph)))
    return r


REFERENCES = ("step", "circle", "figure_eight", "lemniscate", "random")

_OMEGA = (-100.0, 100.0, False, "rad/s")
_HEADING = (-math.pi, math.pi, False, "rad")
_SIZE = (0.0, 100.0, True, "m")
#: The keyword arguments of each reference builder and their valid ranges (low, high, low excluded,
#: unit); ``components`` is an integer. Bounded so that the reference and its derivatives stay finite.
REFERENCE_PARAMS: dict[str, dict[str, tuple[float, float, bool, str]]] = {
    "step": {"speed": (-10.0, 10.0, False, "m/s"), "switch_time": (0.0, 1e6, False, "s")},
    "circle": {"radius": _SIZE, "omega": _OMEGA, "heading_amplitude": _HEADING},
    "figure_eight": {"size": _SIZE, "omega": _OMEGA, "heading_amplitude": _HEADING},
    "lemniscate": {"size": _SIZE, "omega": _OMEGA, "heading_amplitude": _HEADING},
    "random": {"amplitude": (0.0, 100.0, False, "m"), "max_omega": (0.05, 100.0, True, "rad/s"),
               "heading_amplitude": (0.0, math.pi, False, "rad"), "components": (1, _NS, False, "")},
}


def check_reference_kwargs(names: str | tuple[str, ...], kwargs: Any) -> dict[str, float]:
    """Validate the keyword arguments of the references ``names`` (every one of them may be drawn).

    Each key must be a parameter of *every* reference in ``names`` and its value in that parameter's
    range of :data:`REFERENCE_PARAMS` for each of them, so that no draw can fail later.

    Returns:
        The kwargs with the values converted (float, or int for ``components``).

    Raises:
        ValueError: Not a mapping, an unknown name or key, or a value out of range (one line naming it).
    """
    names = (names,) if isinstance(names, str) else tuple(names)
    kw = check_mapping("reference_kwargs", kwargs, "a mapping of parameter names to numbers")
    for n in names:
        if n not in REFERENCE_PARAMS:
            raise ValueError(f"unknown reference {n!r}; valid: {list(REFERENCES)}")
    out: dict[str, float] = {}
    for key, value in kw.items():
        lacking = [n for n in names if key not in REFERENCE_PARAMS[n]]
        if lacking:
            common = sorted(set.intersection(*(set(REFERENCE_PARAMS[n]) for n in names)))
            if len(names) == 1:
                raise ValueError(f"unknown reference_kwargs key {key!r} for reference {names[0]!r}; valid: {common}")
            raise ValueError(f"reference_kwargs key {key!r} is not a parameter of {lacking}, which reference "
                             f"{list(names)} can draw; valid for all of them: {common}")
        for n in names:
            lo, hi, lo_open, unit = REFERENCE_PARAMS[n][key]
            what = f"reference_kwargs[{key!r}] (reference {n!r})"
            if key == "components":
                out[key] = check_int(what, value, int(lo), int(hi))
            else:
                out[key] = check_number(what, value, lo, hi, low_open=lo_open, unit=unit)
    return out


def make_reference(name: str, rng: np.random.Generator | None = None, **kwargs: float) -> np.ndarray:
    """Build a reference row by name (one of :data:`REFERENCES`); ``random`` draws from ``rng``.

    The kwargs are checked against :data:`REFERENCE_PARAMS` (see :func:`check_reference_kwargs`).
    """
    if not isinstance(name, str) or name not in REFERENCE_PARAMS:
        raise ValueError(f"unknown reference {show(name)}; valid: {list(REFERENCES)}")
    kwargs = check_reference_kwargs(name, kwargs)
    if name == "random" and rng is None:
        raise ValueError("reference 'random' needs an rng")
    return build_reference(name, rng, kwargs)


def build_reference(name: str, rng: np.random.Generator | None, kwargs: Mapping[str, float]) -> np.ndarray:
    """:func:`make_reference` for a name and kwargs already checked (:func:`check_reference_kwargs`,
    as a :class:`~mecanum_env.scenarios.ScenarioConfig` does once): a scenario's draw checks nothing again."""
    return _BUILDERS[name](rng, **kwargs)


_BUILDERS = {"step": _step_row, "circle": _circle_row, "figure_eight": _figure_eight_row,
             "lemniscate": _lemniscate_row, "random": _random_row}
