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

from ._jit import STAGE
from .disturbances import N_DIST, dist_eval, dist_load
from .dynamics import N_COEFFS, Coeffs, accel_cs, coeffs
from .integrator import TAYLOR_MAX, has_disturbance, rk4_point, rk4_substep, rotate_taylor
from .observation import OBS_DIM
from .params import P
from .references import ref_eval
from .vmath import BLOCK as _B
from .vmath import log_pos, sin_cos

__all__ = ["OBS_DIM", "N_WEIGHTS", "N_TRIG", "batch_step", "batch_step_exact", "score_external", "gaussian",
           "workspace"]

_TMAX = P.TMAX
#: Largest |state| that does not diverge: beyond it the float32 observation (state + bounded noise) overflows.
_OBS_LIMIT = 3.0e38
# The stages of batch_step are compiled as functions of their own, each called once per block of
# robots: inlining all of them into one function made numba's compilation of the step take ~45 s.
_BLK = STAGE  # the stages, compiled apart (see above) and only called by the kernels
N_WEIGHTS = 7  # w_position, w_heading, w_effort, w_smoothness, torque_scale, max_pos_err, max_heading_err
_U64 = np.uint64
#: Columns of the per-robot cache ``trig`` of batch_step (the end of the robot's last step): φ, cos φ,
#: sin φ, the time and τ_d (4 columns) at that time. It is only used where φ (the time) still equals
#: the cached one; RobotBatch sets the time to NaN where a robot's disturbance changes.
N_TRIG, _TG_T, _TG_D = 8, 3, 4


@nb.njit(inline="always", cache=True, nogil=True)
def _mix(z):
    z = (z ^ (z >> _U64(30))) * _U64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> _U64(27))) * _U64(0x94D049BB133111EB)
    return z ^ (z >> _U64(31))


@nb.njit(inline="always", cache=True, nogil=True)
def _gaussian_pair(key, k, pair):
    """Two independent standard-normal samples, those of channels 2 pair and 2 pair + 1 (Box-Muller)."""
    base = _mix(key ^ _mix(_U64(k) * _U64(0x9E3779B97F4A7C15) + _U64(pair) * _U64(0xD1B54A32D192ED03)))
    u1 = (float(base >> _U64(11)) + 0.5) * (1.0 / 9007199254740992.0)
    u2 = float(_mix(base + _U64(0x9E3779B97F4A7C15)) >> _U64(11)) * (1.0 / 9007199254740992.0)
    r = math.sqrt(-2.0 * log_pos(u1))
    s, c = sin_cos(2.0 * math.pi * u2)
    return r * c, r * s


@nb.njit(cache=True, nogil=True)
def gaussian(key: np.uint64, k: np.int64, ch: np.int64) -> float:
    """A standard-normal sample that is a pure function of (key, k, ch) (SplitMix64 + Box-Muller).

    Channels 2p and 2p + 1 are the cosine and sine halves of one Box-Muller draw (independent
    samples). The same arithmetic as the noise of :func:`batch_step`.
    """
    z0, z1 = _gaussian_pair(key, k, ch >> 1)
    return z1 if ch & 1 else z0


@nb.njit(inline="always", cache=True, nogil=True)
def _wrap(a):
    if -math.pi <= a < math.pi:
        return a
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@nb.njit(**_BLK)
def _observe_block(idx, m, state, k, nstd, key, tau_prev, refblk, obs, g0, g1, kk, ky):
    """Write the observation of robots ``idx[:m]``, their references evaluated in ``refblk`` (rows of BLOCK).

    The noise of a channel is drawn in a loop over the robots that vectorises, and skipped where no
    robot of the block has noise on it (a zero standard deviation adds a zero). ``g0``, ``g1``,
    ``kk``, ``ky`` are scratch (BLOCK each).
    """
    for j in range(m):
        kk[j] = k[idx[j]]
        ky[j] = key[idx[j]]
    for p in range(3):
        noisy = False
        for j in range(m):
            i = idx[j]
            noisy |= (nstd[i, 2 * p] != 0.0) | (nstd[i, 2 * p + 1] != 0.0)
        if noisy:
            for j in range(m):
                g0[j], g1[j] = _gaussian_pair(ky[j], kk[j], p)
            for j in range(m):
                i = idx[j]
                obs[i, 2 * p] = state[i, 2 * p] + nstd[i, 2 * p] * g0[j]
                obs[i, 2 * p + 1] = state[i, 2 * p + 1] + nstd[i, 2 * p + 1] * g1[j]
        else:
            for j in range(m):
                i = idx[j]
                obs[i, 2 * p] = state[i, 2 * p]
                obs[i, 2 * p + 1] = state[i, 2 * p + 1]
    for j in range(m):
        i = idx[j]
        for c in range(9):
            obs[i, 6 + c] = refblk[c * _B + j]
        for c in range(4):
            obs[i, 15 + c] = tau_prev[i, c]


# Rows of the structure-of-arrays block in which batch_step integrates _B robots at a time: a flat
# array, row r at r * _B, one column per robot, so that the loops over robots vectorise. The row
# offsets are compile-time constants, which lets the compiler prove the rows independent without
# run-time alias checks (a 2-d argument's row stride is known only at run time).
_X = 0  # 0-5: state
_C, _S = 6, 7  # cos φ, sin φ
_TA, _TB, _TC = 8, 12, 16  # total wheel torques τ + τ_d at the RK4 stage times t, t + h/2, t + h
_TAU = 20  # 20-23: held (clipped) torque
_TP = 24  # 24-27: torque of the previous period
_K = 28  # 28-38: the robot's Coeffs
_EFF, _SMO = 39, 40  # sums of squared scaled torques and torque changes
_QDD = 41  # 41-43: q̈ at the end of the period
_ROWS = 44
# The flat float64 workspace of batch_step, in rows of _B (allocated once per batch, see workspace()).
_W_BLK = 0
_W_REF = _W_BLK + _ROWS  # 9 rows: the references of the block
_W_TD = _W_REF + 9  # 4: τ_d at one time
_W_DPAR = _W_TD + 4  # N_DIST: the block's disturbance rows
_W_TTC, _W_TDC = _W_DPAR + N_DIST, _W_DPAR + N_DIST + 1  # 1 + 4: the last stage's times and τ_d
_W_TT = _W_TDC + 4  # 1: times
_W_G0, _W_G1 = _W_TT + 1, _W_TT + 2  # noise scratch
_W_SCR = _W_TT + 3  # 4: ref_eval's scratch
_W_ROWS = _W_SCR + 4


def workspace() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Scratch arrays of :func:`batch_step` (float64, int64, uint64, bool), allocated once per batch
    so that a step allocates nothing (by numpy: an allocation in a kernel costs compile time)."""
    return (np.empty(_W_ROWS * _B), np.empty(2 * _B, np.int64), np.empty(_B, np.uint64),
            np.empty(_B, np.bool_))


@nb.njit(inline="always", cache=True, nogil=True)
def _scratch(fw, iw):
    """The named views of the workspace (:func:`workspace`): the block, its references, τ_d, the
    disturbance rows, the last stage's times and τ_d, times, noise and reference scratch, the robot
    indices and their step counts."""
    return (fw[_W_BLK * _B:(_W_BLK + _ROWS) * _B], fw[_W_REF * _B:(_W_REF + 9) * _B],
            fw[_W_TD * _B:(_W_TD + 4) * _B], fw[_W_DPAR * _B:(_W_DPAR + N_DIST) * _B],
            fw[_W_TTC * _B:(_W_TTC + 1) * _B], fw[_W_TDC * _B:(_W_TDC + 4) * _B], fw[_W_TT * _B:(_W_TT + 1) * _B],
            fw[_W_G0 * _B:(_W_G0 + 1) * _B], fw[_W_G1 * _B:(_W_G1 + 1) * _B], fw[_W_SCR * _B:(_W_SCR + 4) * _B],
            iw[:_B], iw[_B:2 * _B])


@nb.njit(inline="always", cache=True, nogil=True)
def _no_times(tt):
    """Set the cached stage times ``tt`` to NaN: no time equals them (see :func:`_stage_torques`)."""
    for j in range(tt.shape[0]):
        tt[j] = np.nan


@nb.njit(inline="always", cache=True, nogil=True)
def _next_block(active, order, i0, idx):
    """The next up to _B active robots from position ``i0`` of ``order`` into ``idx``: (position to
    continue from, count)."""
    n = order.shape[0]
    m = 0
    while i0 < n and m < _B:
        i = order[i0]
        if active[i]:
            idx[m] = i
            m += 1
        i0 += 1
    return i0, m


@nb.njit(inline="always", cache=True, nogil=True)
def _coeffs_at(blk: np.ndarray, j: int) -> Coeffs:
    return Coeffs(blk[_K * _B + j], blk[(_K + 1) * _B + j], blk[(_K + 2) * _B + j], blk[(_K + 3) * _B + j], blk[(_K + 4) * _B + j], blk[(_K + 5) * _B + j],
                  blk[(_K + 6) * _B + j], blk[(_K + 7) * _B + j], blk[(_K + 8) * _B + j], blk[(_K + 9) * _B + j], blk[(_K + 10) * _B + j])


@nb.njit(**_BLK)
def _gather(idx, m, action, state, plant, dist, tau_prev, w, trig, blk, dpar):
    """Load the robots ``idx[:m]`` into the block: state, cos/sin φ, clipped torque, coefficients.

    cos φ and sin φ come from ``trig`` (φ, cos φ, sin φ of the last step's end) when φ has not changed.
    Returns whether a robot of the block has a disturbance; then their disturbance rows are loaded
    into ``dpar`` (:func:`~mecanum_env.disturbances.dist_load`).
    """
    anydist = False
    for j in range(m):
        i = idx[j]
        # the actuator limit of this episode, never beyond the action space's bound
        tmax = w[4] if w[4] < plant[i, _TMAX] else plant[i, _TMAX]  # noqa: FURB136 (min(), without its overload)
        for c in range(4):
            a = action[i, c]
            tq = tmax if a > tmax else (-tmax if a < -tmax else a)
            blk[(_TAU + c) * _B + j] = tq
            blk[(_TP + c) * _B + j] = tau_prev[i, c]
        for c in range(6):
            blk[(_X + c) * _B + j] = state[i, c]
        phi = state[i, 2]
        if phi == trig[i, 0] and phi != 0.0:  # ±0 compare equal but have sines of different sign
            blk[_C * _B + j], blk[_S * _B + j] = trig[i, 1], trig[i, 2]
        else:
            s, c = sin_cos(phi)
            blk[_C * _B + j], blk[_S * _B + j] = c, s
        kc = coeffs(plant, i)
        for c in range(N_COEFFS):
            blk[(_K + c) * _B + j] = kc[c]
        anydist |= has_disturbance(dist, i)
    if anydist:
        dist_load(dist, idx, m, dpar)
    return anydist


@nb.njit(inline="always", cache=True, nogil=True)
def _rk4_block(m, h, last, blk, big):
    """One RK4 substep of the robots of the block under the stage torques in rows _TA, _TB, _TC,
    vectorised across robots."""
    for j in range(m):
        c0, s0 = blk[_C * _B + j], blk[_S * _B + j]
        x0, x1, x2, x3, x4, x5, dphi, bg = rk4_substep(
            blk[_X * _B + j], blk[(_X + 1) * _B + j], blk[(_X + 2) * _B + j], blk[(_X + 3) * _B + j], blk[(_X + 4) * _B + j], blk[(_X + 5) * _B + j],
            c0, s0, (blk[_TA * _B + j], blk[(_TA + 1) * _B + j], blk[(_TA + 2) * _B + j], blk[(_TA + 3) * _B + j]),
            (blk[_TB * _B + j], blk[(_TB + 1) * _B + j], blk[(_TB + 2) * _B + j], blk[(_TB + 3) * _B + j]),
            (blk[_TC * _B + j], blk[(_TC + 1) * _B + j], blk[(_TC + 2) * _B + j], blk[(_TC + 3) * _B + j]),
            _coeffs_at(blk, j), h, True)
        if not last:
            c0, s0 = rotate_taylor(c0, s0, dphi)
            bg |= abs(dphi) > TAYLOR_MAX
        blk[_X * _B + j], blk[(_X + 1) * _B + j], blk[(_X + 2) * _B + j] = x0, x1, x2
        blk[(_X + 3) * _B + j], blk[(_X + 4) * _B + j], blk[(_X + 5) * _B + j] = x3, x4, x5
        blk[_C * _B + j], blk[_S * _B + j] = c0, s0
        big[j] |= bg


@nb.njit(inline="always", cache=True, nogil=True)
def _stage_torques(idx, m, dpar, t, sub, h, blk, tt, td, ttc, tdc, trig):
    """τ + τ_d at the three stage times of substep ``sub`` into rows _TA, _TB, _TC (as stage_torques).

    The times and τ_d of the last stage are kept in ``ttc``, ``tdc``: where the period ends at that
    very time, :func:`_finish` reuses them. The first stage of a period is at the time the last
    period ended, whose τ_d ``trig`` keeps (columns _TG_T, _TG_D): where every robot of the block
    has it, it is not evaluated again (the same function of the same time: the same bits).
    """
    hh = 0.5 * h
    for r in range(3):
        times = ttc if r == 2 else tt
        vals = tdc if r == 2 else td
        hit = r == 0
        for j in range(m):
            ts = t[idx[j]] + sub * h  # the stage times of integrator.stage_torques, in its arithmetic
            times[j] = ts if r == 0 else (ts + hh if r == 1 else ts + h)
            hit &= trig[idx[j], _TG_T] == times[j]
        if hit:
            for c in range(4):
                for j in range(m):
                    vals[c * _B + j] = trig[idx[j], _TG_D + c]
        else:
            dist_eval(dpar, m, times, vals)
        row = _TA + 4 * r
        for c in range(4):
            for j in range(m):
                blk[(row + c) * _B + j] = blk[(_TAU + c) * _B + j] + vals[c * _B + j]


@nb.njit(**_BLK)
def _integrate_exact(idx, m, state, t, plant, dist, dt, substeps, blk):
    """The robots of the block integrated one by one with :func:`rk4_point` (exact stage headings)."""
    for j in range(m):
        i = idx[j]
        rk4_point(state, i, (blk[_TAU * _B + j], blk[(_TAU + 1) * _B + j], blk[(_TAU + 2) * _B + j],
                             blk[(_TAU + 3) * _B + j]), plant, dist, t[i], dt, substeps, has_disturbance(dist, i))
        for c in range(6):
            blk[(_X + c) * _B + j] = state[i, c]


@nb.njit(**_BLK)
def _integrate(idx, m, t, dpar, dt, substeps, blk, anydist, tt, td, ttc, tdc, big, trig):
    """RK4 over one control period for the robots of the block, vectorised across robots.

    The vectorised loop takes every stage heading from the Taylor series. ``big[j]`` flags a robot
    for which that is not exact (a stage angle step beyond TAYLOR_MAX, i.e. |φ̇| > 20 rad/s at
    h = 1 ms): :func:`batch_step` leaves it to :func:`batch_step_exact`, so the result is always
    that of rk4_point. A robot without a disturbance has τ_d = 0 (its row evaluates to zeros, which
    add nothing). Returns whether a robot is flagged.
    """
    h = dt / substeps
    for j in range(m):
        big[j] = False
    if not anydist:
        for r in range(3):
            for c in range(4):
                for j in range(m):
                    blk[(_TA + 4 * r + c) * _B + j] = blk[(_TAU + c) * _B + j]
    for sub in range(substeps):
        if anydist:
            _stage_torques(idx, m, dpar, t, sub, h, blk, tt, td, ttc, tdc, trig)
        _rk4_block(m, h, sub + 1 == substeps, blk, big)
    flagged = False
    for j in range(m):
        flagged |= big[j]
    return flagged


@nb.njit(inline="always", cache=True, nogil=True)
def _set_aside(idx, m, blk, dpar, big, exact):
    """Drop the flagged robots from the block (columns of ``blk`` and ``dpar`` moved up), marking them in
    ``exact``; returns the new m."""
    w = 0
    for j in range(m):
        if big[j]:
            exact[idx[j]] = True
        else:
            if w != j:
                idx[w] = idx[j]
                for r in range(_ROWS):
                    blk[r * _B + w] = blk[r * _B + j]
                for r in range(N_DIST):
                    dpar[r * _B + w] = dpar[r * _B + j]
            w += 1
    return w


@nb.njit(**_BLK)
def _finish(idx, m, state, t, k, ref, dpar, dt, w, trig, blk, anydist, tt, td, ttc, tdc, refblk, scr, qdd, tau_prev, err, terms,
            reward, diverged, tau_dist):
    """Store the new state and time; τ_d, q̈ at the end of the period, the reference (into ``refblk``)
    and the per-robot outputs: errors, reward terms, divergence."""
    for j in range(m):
        i = idx[j]
        k[i] += 1
        ti = k[i] * dt
        t[i] = ti
        tt[j] = ti
        for c in range(6):
            state[i, c] = blk[(_X + c) * _B + j]
    for j in range(m):
        s, c = sin_cos(blk[(_X + 2) * _B + j])
        blk[_C * _B + j], blk[_S * _B + j] = c, s
    for j in range(m):
        i = idx[j]
        trig[i, 0], trig[i, 1], trig[i, 2] = blk[(_X + 2) * _B + j], blk[_C * _B + j], blk[_S * _B + j]
    if anydist:
        same = True  # the period ends at the last stage time of its last substep (bit for bit)
        for j in range(m):
            same &= tt[j] == ttc[j]
        if same:
            for j in range(4 * _B):
                td[j] = tdc[j]
        else:
            dist_eval(dpar, m, tt, td)
        for c in range(4):
            for j in range(m):
                tau_dist[idx[j], c] = td[c * _B + j]
                trig[idx[j], _TG_D + c] = td[c * _B + j]
                blk[(_TA + c) * _B + j] = blk[(_TAU + c) * _B + j] + td[c * _B + j]
        for j in range(m):
            trig[idx[j], _TG_T] = tt[j]
    else:
        for c in range(4):
            for j in range(m):
                tau_dist[idx[j], c] = 0.0
                blk[(_TA + c) * _B + j] = blk[(_TAU + c) * _B + j]
    _end_block(m, 1.0 / w[4], blk)
    ref_eval(ref, idx, m, t, refblk, scr)
    _reward(idx, m, w, blk, refblk, qdd, tau_prev, err, terms, reward, diverged)


@nb.njit(inline="always", cache=True, nogil=True)
def _end_block(m, inv_ts, blk):
    """q̈ under the total torque in rows _TA, and the effort sums; vectorised across robots."""
    for j in range(m):
        a0, a1, a2 = accel_cs(blk[_C * _B + j], blk[_S * _B + j], blk[(_X + 3) * _B + j], blk[(_X + 4) * _B + j], blk[(_X + 5) * _B + j],
                              blk[_TA * _B + j], blk[(_TA + 1) * _B + j], blk[(_TA + 2) * _B + j], blk[(_TA + 3) * _B + j], _coeffs_at(blk, j))
        blk[_QDD * _B + j], blk[(_QDD + 1) * _B + j], blk[(_QDD + 2) * _B + j] = a0, a1, a2
    _effort_sums(m, inv_ts, blk)


@nb.njit(inline="always", cache=True, nogil=True)
def _effort_sums(m, inv_ts, blk):
    """The reward's effort and smoothness sums of the applied (rows _TAU) and previous (_TP) torques."""
    for j in range(m):
        eff = 0.0
        smo = 0.0
        for c in range(4):
            u = blk[(_TAU + c) * _B + j] * inv_ts
            du = (blk[(_TAU + c) * _B + j] - blk[(_TP + c) * _B + j]) * inv_ts
            eff += u * u
            smo += du * du
        blk[_EFF * _B + j] = eff
        blk[_SMO * _B + j] = smo


@nb.njit(inline="always", cache=True, nogil=True)
def _reward(idx, m, w, blk, refblk, qdd, tau_prev, err, terms, reward, diverged):
    """Per-robot outputs of the block: q̈, the applied torque, the errors, the reward terms, divergence."""
    for j in range(m):
        i = idx[j]
        for c in range(3):
            qdd[i, c] = blk[(_QDD + c) * _B + j]
        for c in range(4):
            tau_prev[i, c] = blk[(_TAU + c) * _B + j]
    _score_block(idx, m, w, blk, refblk, err, terms, reward, diverged)


@nb.njit(inline="always", cache=True, nogil=True)
def _score_block(idx, m, w, blk, refblk, err, terms, reward, diverged):
    """Errors, reward terms, their sum and the divergence flag of the block's robots (the one formula)."""
    for j in range(m):
        i = idx[j]
        # reward terms: tracking on the true state, effort and smoothness on the applied torque
        ex = refblk[0 * _B + j] - blk[_X * _B + j]
        ey = refblk[1 * _B + j] - blk[(_X + 1) * _B + j]
        ep = _wrap(refblk[2 * _B + j] - blk[(_X + 2) * _B + j])
        err[i, 0], err[i, 1], err[i, 2] = ex, ey, ep
        r_track = -(w[0] * (ex * ex + ey * ey) + w[1] * ep * ep)
        r_eff = -w[2] * blk[_EFF * _B + j] / 4.0
        r_smo = -w[3] * blk[_SMO * _B + j] / 4.0
        terms[i, 0], terms[i, 1], terms[i, 2] = r_track, r_eff, r_smo
        # summed from 0.0 and left to right, as numpy's terms.sum(axis=1) does
        reward[i] = 0.0 + r_track + r_eff + r_smo
        finite = True
        for c in range(6):
            if not abs(blk[(_X + c) * _B + j]) <= _OBS_LIMIT:  # also NaN: the float32 observation must stay finite
                finite = False
        diverged[i] = (not finite) or (ex * ex + ey * ey > w[5] * w[5]) or (abs(ep) > w[6])


@nb.njit(cache=True, nogil=True, error_model="numpy")
def batch_step(action, active, order, state, t, k, plant, ref, dist, nstd, key, tau_prev, dt, substeps, w,
               obs, terms, err, qdd, tau_dist, diverged, reward, trig, exact, fw, iw, uw, bw, observe_only):
    """Advance the robots with ``active[i]`` by one control period.

    With ``observe_only`` (after a reset), only write their observation at their time: nothing is
    stepped, ``action`` is not read, and the outputs other than ``obs`` are left as they are (one
    compiled function for both, so that a reset and the first step compile once).

    ``action`` is float64 (N, 4): the kernel is compiled for that one type (the environments cast).
    ``order`` (N,) is a permutation of the robots: they are stepped in blocks of BLOCK in that order.
    Each robot's arithmetic is the same in any block; the order only decides which terms a block
    can skip (a term no robot of the block uses), so robots of one kind (reference, disturbance,
    noise) are best kept together (:meth:`~mecanum_env.batch.RobotBatch.reset_rows` sorts them).
    ``trig`` (N, N_TRIG) caches φ, cos φ, sin φ, t and τ_d(t) of each robot's last step; it is only
    used where φ (t) still equals the cached one; initialise it to NaN, and set the cached t to NaN
    where a robot's disturbance row changes.

    A robot whose yaw rate is too high for the vectorised integration (see :func:`_integrate`) is
    not stepped here but flagged in ``exact`` (N,); step those with :func:`batch_step_exact`, which
    is compiled only when first needed. Returns (-1 or the index of the first active robot whose
    action is not finite, in which case nothing has been changed; the number of flagged robots).
    """
    n = state.shape[0]
    blk, refblk, td, dpar, ttc, tdc, tt, g0, g1, scr, idx, kk = _scratch(fw, iw)
    if observe_only:
        i0 = 0
        while i0 < n:
            i0, m = _next_block(active, order, i0, idx)
            if m == 0:
                break
            ref_eval(ref, idx, m, t, refblk, scr)
            _observe_block(idx, m, state, k, nstd, key, tau_prev, refblk, obs, g0, g1, kk, uw)
        return -1, 0
    for i in range(n):
        exact[i] = False
        if active[i]:
            for j in range(4):
                if not math.isfinite(action[i, j]):
                    return i, 0
    flagged = 0
    big = bw
    _no_times(ttc)  # see _stage_torques
    i0 = 0
    while i0 < n:
        i0, m = _next_block(active, order, i0, idx)
        if m == 0:
            break
        anydist = _gather(idx, m, action, state, plant, dist, tau_prev, w, trig, blk, dpar)
        if _integrate(idx, m, t, dpar, dt, substeps, blk, anydist, tt, td, ttc, tdc, big, trig):
            m2 = _set_aside(idx, m, blk, dpar, big, exact)
            flagged += m - m2
            m = m2
            _no_times(ttc)  # its columns no longer match: _finish evaluates τ_d afresh
        _finish(idx, m, state, t, k, ref, dpar, dt, w, trig, blk, anydist, tt, td, ttc, tdc, refblk, scr, qdd, tau_prev, err, terms,
                reward, diverged, tau_dist)
        _observe_block(idx, m, state, k, nstd, key, tau_prev, refblk, obs, g0, g1, kk, uw)
    return -1, flagged


@nb.njit(cache=True, nogil=True, error_model="numpy")
def batch_step_exact(action, active, order, state, t, k, plant, ref, dist, nstd, key, tau_prev, dt, substeps, w,
                     obs, terms, err, qdd, tau_dist, diverged, reward, trig, fw, iw, uw, bw):
    """:func:`batch_step` for the robots it flagged: each integrated by :func:`rk4_point` (exact
    stage headings), then the same outputs. Their actions have been checked by batch_step."""
    n = state.shape[0]
    blk, refblk, td, dpar, ttc, tdc, tt, g0, g1, scr, idx, kk = _scratch(fw, iw)
    _no_times(ttc)  # see _stage_torques
    i0 = 0
    while i0 < n:
        i0, m = _next_block(active, order, i0, idx)
        if m == 0:
            break
        anydist = _gather(idx, m, action, state, plant, dist, tau_prev, w, trig, blk, dpar)
        _integrate_exact(idx, m, state, t, plant, dist, dt, substeps, blk)
        _finish(idx, m, state, t, k, ref, dpar, dt, w, trig, blk, anydist, tt, td, ttc, tdc, refblk, scr, qdd, tau_prev, err, terms,
                reward, diverged, tau_dist)
        _observe_block(idx, m, state, k, nstd, key, tau_prev, refblk, obs, g0, g1, kk, uw)


@nb.njit(cache=True, nogil=True, error_model="numpy")
def score_external(idx, tau, state, t, k, ref, nstd, key, tau_prev, w, obs, terms, err, diverged, reward):
    """The bookkeeping of :func:`batch_step` after a step integrated by another physics (e.g. MuJoCo).

    For the robots ``idx``, whose true ``state`` and time ``t`` (= ``k``·dt, ``k`` already advanced)
    are those at the end of the period and which were driven by the clipped torque ``tau`` (N, 4):
    evaluate the reference, write the reward ``terms``, their sum ``reward``, ``err``, ``diverged``,
    set ``tau_prev`` to ``tau`` and write the observation, with :func:`batch_step`'s own functions.
    """
    fw, iw, uw = np.empty(_W_ROWS * _B), np.empty(2 * _B, np.int64), np.empty(_B, np.uint64)
    blk, refblk, _, _, _, _, _, g0, g1, scr, _, kk = _scratch(fw, iw)
    for start in range(0, idx.shape[0], _B):
        part = idx[start:start + _B]
        m = part.shape[0]
        for j in range(m):
            i = part[j]
            for c in range(6):
                blk[(_X + c) * _B + j] = state[i, c]
            for c in range(4):
                blk[(_TAU + c) * _B + j] = tau[i, c]
                blk[(_TP + c) * _B + j] = tau_prev[i, c]
        _effort_sums(m, 1.0 / w[4], blk)
        ref_eval(ref, part, m, t, refblk, scr)
        _score_block(part, m, w, blk, refblk, err, terms, reward, diverged)
        for j in range(m):
            for c in range(4):
                tau_prev[part[j], c] = tau[part[j], c]
        _observe_block(part, m, state, k, nstd, key, tau_prev, refblk, obs, g0, g1, kk, uw)
