"""The compiled step of a batch of robots, shared by the single and the vector environment.

One call advances every robot of the batch by one control period: clip the command to the actuator
limit, integrate (RK4, torque held), advance time, evaluate the reference, draw the sensor noise,
write the observation and the reward terms, and flag divergence. The single environment is the
batch of one, so both environments run exactly the same arithmetic.

Sensor noise is counter-based: sample ``k`` of channel ``c`` of a robot is a pure function of the
robot's noise key (drawn from the environment's ``np_random`` at reset), ``k`` and ``c``, so a batch
and N single environments see the same noise, whatever order they step in.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from .disturbances import dist_point
from .dynamics import N_COEFFS, Coeffs, accel_cs, coeffs
from .integrator import TAYLOR_MAX, has_disturbance, rk4_point, rk4_substep, rotate_taylor, stage_torques
from .observation import OBS_DIM
from .params import P
from .references import ref_eval

__all__ = ["OBS_DIM", "N_WEIGHTS", "batch_step", "batch_observe", "score_external", "gaussian"]

_TMAX = P.TMAX
#: Largest |state| that does not diverge: beyond it the float32 observation (state + bounded noise) overflows.
_OBS_LIMIT = 3.0e38
N_WEIGHTS = 7  # w_position, w_heading, w_effort, w_smoothness, torque_scale, max_pos_err, max_heading_err
_U64 = np.uint64


@nb.njit(inline="always", cache=True, nogil=True)
def _mix(z):
    z = (z ^ (z >> _U64(30))) * _U64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> _U64(27))) * _U64(0x94D049BB133111EB)
    return z ^ (z >> _U64(31))


@nb.njit(cache=True, nogil=True)
def gaussian(key: np.uint64, k: np.int64, ch: np.int64) -> float:
    """A standard-normal sample that is a pure function of (key, k, ch) (SplitMix64 + Box-Muller)."""
    base = _mix(key ^ _mix(_U64(k) * _U64(0x9E3779B97F4A7C15) + _U64(ch) * _U64(0xD1B54A32D192ED03)))
    u1 = (float(base >> _U64(11)) + 0.5) * (1.0 / 9007199254740992.0)
    u2 = float(_mix(base + _U64(0x9E3779B97F4A7C15)) >> _U64(11)) * (1.0 / 9007199254740992.0)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


@nb.njit(inline="always", cache=True, nogil=True)
def _wrap(a):
    if -math.pi <= a < math.pi:
        return a
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@nb.njit(inline="always", cache=True, nogil=True)
def _observe_block(idx, m, state, k, nstd, key, tau_prev, refblk, obs):
    """Write the observation of robots ``idx[:m]``, their references evaluated in ``refblk[:, :m]``."""
    for j in range(m):
        i = idx[j]
        for c in range(6):
            v = state[i, c]
            if nstd[i, c] != 0.0:
                v += nstd[i, c] * gaussian(key[i], k[i], c)
            obs[i, c] = v
        for c in range(9):
            obs[i, 6 + c] = refblk[c, j]
        for c in range(4):
            obs[i, 15 + c] = tau_prev[i, c]


@nb.njit(cache=True, nogil=True)
def batch_observe(idx, state, t, k, ref, nstd, key, tau_prev, obs):
    """Write the observation of robots ``idx`` (after a reset) into ``obs``."""
    refblk = np.empty((9, _BLOCK))
    for start in range(0, idx.shape[0], _BLOCK):
        part = idx[start:start + _BLOCK]
        m = part.shape[0]
        ref_eval(ref, part, m, t, refblk)
        _observe_block(part, m, state, k, nstd, key, tau_prev, refblk, obs)


# Rows of the structure-of-arrays block in which batch_step integrates _BLOCK robots at a time: one
# column per robot, so that the RK4 loop over robots vectorises. The row stride is a compile-time
# constant, which lets the compiler prove the rows independent without run-time alias checks.
_BLOCK = 64
_X = 0  # 0-5: state
_C, _S = 6, 7  # cos φ, sin φ
_TA, _TB, _TC = 8, 12, 16  # total wheel torques at the RK4 stage times t, t + h/2, t + h
_TAU = 20  # 20-23: held (clipped) torque
_TP = 24  # 24-27: torque of the previous period
_K = 28  # 28-38: the robot's Coeffs
_EFF, _SMO = 39, 40  # sums of squared scaled torques and torque changes
_QDD = 41  # 41-43: q̈ at the end of the period
_ROWS = 44


@nb.njit(inline="always", cache=True, nogil=True)
def _coeffs_at(blk: np.ndarray, j: int) -> Coeffs:
    return Coeffs(blk[_K, j], blk[_K + 1, j], blk[_K + 2, j], blk[_K + 3, j], blk[_K + 4, j], blk[_K + 5, j],
                  blk[_K + 6, j], blk[_K + 7, j], blk[_K + 8, j], blk[_K + 9, j], blk[_K + 10, j])


@nb.njit(inline="always", cache=True, nogil=True)
def _torque_at(blk: np.ndarray, row: int, j: int) -> tuple[float, float, float, float]:
    return blk[row, j], blk[row + 1, j], blk[row + 2, j], blk[row + 3, j]


@nb.njit(inline="always", cache=True, nogil=True)
def _gather(idx, m, action, state, plant, dist, tau_prev, w, trig, blk, hasd, big):
    """Load the robots ``idx[:m]`` into the block: state, cos/sin φ, clipped torque, coefficients.

    cos φ and sin φ come from ``trig`` (φ, cos φ, sin φ of the last step's end) when φ has not changed.
    """
    for j in range(m):
        i = idx[j]
        # the actuator limit of this episode, never beyond the action space's bound
        tmax = min(plant[i, _TMAX], w[4])
        for c in range(4):
            a = action[i, c]
            tq = tmax if a > tmax else (-tmax if a < -tmax else a)
            blk[_TAU + c, j] = tq
            blk[_TP + c, j] = tau_prev[i, c]
        for c in range(6):
            blk[_X + c, j] = state[i, c]
        phi = state[i, 2]
        if phi == trig[i, 0] and phi != 0.0:  # ±0 compare equal but have sines of different sign
            blk[_C, j], blk[_S, j] = trig[i, 1], trig[i, 2]
        else:
            c, s = math.cos(phi), math.sin(phi)
            blk[_C, j], blk[_S, j] = c, s
        k = coeffs(plant, i)
        for c in range(N_COEFFS):
            blk[_K + c, j] = k[c]
        hasd[j] = has_disturbance(dist, i)
        big[j] = False


@nb.njit(inline="always", cache=True, nogil=True)
def _rk4_block(m, h, last, blk, big, ra, rb, rc):
    """One RK4 substep of the robots of the block, vectorised across robots.

    The stage torques are in the rows from ``ra``, ``rb``, ``rc`` (compile-time constants at each call,
    so that the compiler can tell them apart from the rows written here).
    """
    for j in range(m):
        c0, s0 = blk[_C, j], blk[_S, j]
        x0, x1, x2, x3, x4, x5, dphi, bg = rk4_substep(
            blk[_X, j], blk[_X + 1, j], blk[_X + 2, j], blk[_X + 3, j], blk[_X + 4, j], blk[_X + 5, j],
            c0, s0, _torque_at(blk, ra, j), _torque_at(blk, rb, j), _torque_at(blk, rc, j),
            _coeffs_at(blk, j), h, True)
        if not last:
            c0, s0 = rotate_taylor(c0, s0, dphi)
            bg |= abs(dphi) > TAYLOR_MAX
        blk[_X, j], blk[_X + 1, j], blk[_X + 2, j] = x0, x1, x2
        blk[_X + 3, j], blk[_X + 4, j], blk[_X + 5, j] = x3, x4, x5
        blk[_C, j], blk[_S, j] = c0, s0
        big[j] |= bg


@nb.njit(inline="always", cache=True, nogil=True)
def _integrate(idx, m, state, t, plant, dist, dt, substeps, blk, hasd, big):
    """RK4 over one control period for the robots of the block, vectorised across robots.

    The vectorised loop takes every stage heading from the Taylor series; a robot for which that is
    not exact (a stage angle step beyond TAYLOR_MAX, i.e. |φ̇| > 20 rad/s at h = 1 ms) is integrated
    again by :func:`rk4_point`, so the result is always that of rk4_point. Returns whether a robot
    of the block has a disturbance (then its stage torques are in the rows _TA, _TB, _TC).
    """
    h = dt / substeps
    anydist = False
    for j in range(m):
        anydist |= hasd[j]
    if anydist:
        for j in range(m):
            if not hasd[j]:
                for c in range(4):
                    blk[_TA + c, j] = blk[_TB + c, j] = blk[_TC + c, j] = blk[_TAU + c, j]
    for sub in range(substeps):
        last = sub + 1 == substeps
        if anydist:
            for j in range(m):
                if hasd[j]:
                    i = idx[j]
                    ta, tb, tc = stage_torques(_torque_at(blk, _TAU, j), dist, i, t[i] + sub * h, h)
                    for c in range(4):
                        blk[_TA + c, j] = ta[c]
                        blk[_TB + c, j] = tb[c]
                        blk[_TC + c, j] = tc[c]
            _rk4_block(m, h, last, blk, big, _TA, _TB, _TC)
        else:
            _rk4_block(m, h, last, blk, big, _TAU, _TAU, _TAU)
    redo = False
    for j in range(m):
        redo |= big[j]
    if redo:
        for j in range(m):
            if big[j]:
                i = idx[j]
                rk4_point(state, i, _torque_at(blk, _TAU, j), plant, dist, t[i], dt, substeps, hasd[j])
                for c in range(6):
                    blk[_X + c, j] = state[i, c]
    return anydist


@nb.njit(inline="always", cache=True, nogil=True)
def _finish(idx, m, state, t, k, dist, dt, w, trig, blk, hasd, anydist, tau_dist):
    """Store the new state and time; q̈ at the end of the period and the effort terms into the block."""
    for j in range(m):
        i = idx[j]
        k[i] += 1
        ti = k[i] * dt
        t[i] = ti
        for c in range(6):
            state[i, c] = blk[_X + c, j]
        phi = blk[_X + 2, j]
        c, s = math.cos(phi), math.sin(phi)
        blk[_C, j], blk[_S, j] = c, s
        trig[i, 0], trig[i, 1], trig[i, 2] = phi, c, s
        for c in range(4):
            if hasd[j]:
                td = dist_point(dist, i, ti, c)
                tau_dist[i, c] = td
                blk[_TA + c, j] = blk[_TAU + c, j] + td
            else:
                tau_dist[i, c] = 0.0
                if anydist:
                    blk[_TA + c, j] = blk[_TAU + c, j]
    if anydist:
        _end_block(m, 1.0 / w[4], blk, _TA)
    else:
        _end_block(m, 1.0 / w[4], blk, _TAU)


@nb.njit(inline="always", cache=True, nogil=True)
def _end_block(m, inv_ts, blk, rq):
    """q̈ under the total torque in the rows from ``rq``, and the effort sums; vectorised across robots."""
    for j in range(m):
        a0, a1, a2 = accel_cs(blk[_C, j], blk[_S, j], blk[_X + 3, j], blk[_X + 4, j], blk[_X + 5, j],
                              blk[rq, j], blk[rq + 1, j], blk[rq + 2, j], blk[rq + 3, j], _coeffs_at(blk, j))
        blk[_QDD, j], blk[_QDD + 1, j], blk[_QDD + 2, j] = a0, a1, a2
        # reward terms: effort and smoothness on the applied torque
        blk[_EFF, j], blk[_SMO, j] = _effort_sums(_torque_at(blk, _TAU, j), _torque_at(blk, _TP, j), inv_ts)


@nb.njit(inline="always", cache=True, nogil=True)
def _effort_sums(tau, tau_prev, inv_ts):
    """Σ (τ/scale)² and Σ (Δτ/scale)² over the four wheels (of the applied and the previous torque)."""
    eff = 0.0
    smo = 0.0
    for c in range(4):
        u = tau[c] * inv_ts
        du = (tau[c] - tau_prev[c]) * inv_ts
        eff += u * u
        smo += du * du
    return eff, smo


@nb.njit(inline="always", cache=True, nogil=True)
def _score(ex, ey, ep, eff, smo, finite, w):
    """Reward terms (tracking, effort, smoothness), their sum and the divergence flag of one robot."""
    r_track = -(w[0] * (ex * ex + ey * ey) + w[1] * ep * ep)
    r_eff = -w[2] * eff / 4.0
    r_smo = -w[3] * smo / 4.0
    # summed from 0.0 and left to right, as numpy's terms.sum(axis=1) does
    total = 0.0 + r_track + r_eff + r_smo
    diverged = (not finite) or (ex * ex + ey * ey > w[5] * w[5]) or (abs(ep) > w[6])
    return r_track, r_eff, r_smo, total, diverged


@nb.njit(cache=True, nogil=True, error_model="numpy")
def batch_step(action, active, state, t, k, plant, ref, dist, nstd, key, tau_prev, dt, substeps, w,
               obs, terms, err, qdd, tau_dist, diverged, reward, trig):
    """Advance the robots with ``active[i]`` by one control period.

    ``trig`` (N, 3) caches φ, cos φ, sin φ of each robot's last step; it is only used where φ still
    equals the cached one, so it needs no invalidation (initialise φ to NaN).
    Returns -1, or the index of the first active robot whose action is not finite (then nothing
    has been changed).
    """
    n = state.shape[0]
    for i in range(n):
        if active[i]:
            for j in range(4):
                if not math.isfinite(action[i, j]):
                    return i
    blk = np.empty((_ROWS, _BLOCK))
    refblk = np.empty((9, _BLOCK))
    idx = np.empty(_BLOCK, np.int64)
    hasd = np.empty(_BLOCK, np.bool_)
    big = np.empty(_BLOCK, np.bool_)
    i0 = 0
    while i0 < n:
        m = 0
        while i0 < n and m < _BLOCK:
            if active[i0]:
                idx[m] = i0
                m += 1
            i0 += 1
        _gather(idx, m, action, state, plant, dist, tau_prev, w, trig, blk, hasd, big)
        anydist = _integrate(idx, m, state, t, plant, dist, dt, substeps, blk, hasd, big)
        _finish(idx, m, state, t, k, dist, dt, w, trig, blk, hasd, anydist, tau_dist)
        ref_eval(ref, idx, m, t, refblk)
        for j in range(m):
            i = idx[j]
            for c in range(3):
                qdd[i, c] = blk[_QDD + c, j]
            for c in range(4):
                tau_prev[i, c] = blk[_TAU + c, j]
            # reward terms: tracking on the true state, effort and smoothness on the applied torque
            ex = refblk[0, j] - blk[_X, j]
            ey = refblk[1, j] - blk[_X + 1, j]
            ep = _wrap(refblk[2, j] - blk[_X + 2, j])
            err[i, 0], err[i, 1], err[i, 2] = ex, ey, ep
            finite = True
            for c in range(6):
                if not abs(blk[_X + c, j]) <= _OBS_LIMIT:  # also NaN: the float32 observation must stay finite
                    finite = False
            r_track, r_eff, r_smo, reward[i], diverged[i] = _score(ex, ey, ep, blk[_EFF, j], blk[_SMO, j], finite, w)
            terms[i, 0], terms[i, 1], terms[i, 2] = r_track, r_eff, r_smo
        _observe_block(idx, m, state, k, nstd, key, tau_prev, refblk, obs)
    return -1


@nb.njit(cache=True, nogil=True, error_model="numpy")
def score_external(idx, tau, state, t, k, ref, nstd, key, tau_prev, w, obs, terms, err, diverged, reward):
    """The bookkeeping of :func:`batch_step` after a step integrated by another physics (e.g. MuJoCo).

    For the robots ``idx``, whose true ``state`` and time ``t`` (= ``k``·dt, ``k`` already advanced)
    are those at the end of the period and which were driven by the clipped torque ``tau`` (N, 4):
    evaluate the reference, write the reward ``terms``, their sum ``reward``, ``err``, ``diverged``,
    set ``tau_prev`` to ``tau`` and write the observation, with exactly :func:`batch_step`'s arithmetic.
    """
    refblk = np.empty((9, _BLOCK))
    inv_ts = 1.0 / w[4]
    for start in range(0, idx.shape[0], _BLOCK):
        part = idx[start:start + _BLOCK]
        m = part.shape[0]
        ref_eval(ref, part, m, t, refblk)
        for j in range(m):
            i = part[j]
            eff, smo = _effort_sums((tau[i, 0], tau[i, 1], tau[i, 2], tau[i, 3]),
                                    (tau_prev[i, 0], tau_prev[i, 1], tau_prev[i, 2], tau_prev[i, 3]), inv_ts)
            ex = refblk[0, j] - state[i, 0]
            ey = refblk[1, j] - state[i, 1]
            ep = _wrap(refblk[2, j] - state[i, 2])
            err[i, 0], err[i, 1], err[i, 2] = ex, ey, ep
            finite = True
            for c in range(6):
                if not math.isfinite(state[i, c]):
                    finite = False
            r_track, r_eff, r_smo, reward[i], diverged[i] = _score(ex, ey, ep, eff, smo, finite, w)
            terms[i, 0], terms[i, 1], terms[i, 2] = r_track, r_eff, r_smo
            for c in range(4):
                tau_prev[i, c] = tau[i, c]
        _observe_block(part, m, state, k, nstd, key, tau_prev, refblk, obs)
