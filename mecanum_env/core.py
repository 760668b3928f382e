"""The compiled step of a batch of robots, shared by the single and the vector environment.

One call advances every robot of the batch by one control period: clip the command to the actuator
limit, integrate (RK4, torque held), advance time, evaluate the reference, draw the sensor noise,
write the observation and the reward terms, and flag divergence. The single environment is the
batch of one, so both environments run exactly the same arithmetic.

The robots are stepped in blocks of BLOCK, laid out as structures of arrays (one row per quantity,
one column per robot) so that the loops over robots vectorise. What stays fixed for an episode (the
dynamics coefficients, the disturbance, reference and noise rows) is kept in that layout in one slot
per block from step to step (:func:`slots`), and gathered from the per-robot rows again only where a
block's robots or episodes changed.

Sensor noise is counter-based: sample ``k`` of channel ``c`` of a robot is a pure function of the
robot's noise key (drawn from the environment's ``np_random`` at reset), ``k`` and ``c``, so a batch
and N single environments see the same noise, whatever order they step in.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import STAGE, kernel
from .disturbances import N_DIST, N_ROT, dist_eval_pair, dist_load, dist_rot
from .dynamics import N_COEFFS, Coeffs, accel_cs, coeffs
from .integrator import TAYLOR_MAX, has_disturbance, rk4_point, rk4_substep, rotate_taylor
from .observation import OBS_DIM
from .params import P
from .references import N_REF, ref_eval, ref_load
from .vmath import BLOCK as _B
from .vmath import at_most_block, load_rows, log_pos, sin_cos

__all__ = ["OBS_DIM", "N_WEIGHTS", "N_TRIG", "batch_step", "batch_step_exact", "score_external",
           "score_external_work", "gaussian",
           "workspace", "slots"]

_TMAX = P.TMAX
#: Largest |state| that does not diverge: beyond it the float32 observation (state + bounded noise) overflows.
_OBS_LIMIT = 3.0e38
# The stages of batch_step are compiled as functions of their own, each called once per block of
# robots: inlined into one function, numba's compilation of the step takes far longer (docs/speed.md).
_BLK = STAGE  # the stages, compiled apart (see above) and only called by the kernels
N_WEIGHTS = 7  # w_position, w_heading, w_effort, w_smoothness, torque_scale, max_pos_err, max_heading_err
_U64 = np.uint64
#: Columns of the per-robot cache ``trig`` of batch_step (the end of the robot's last step): φ, cos φ,
#: sin φ, the time and τ_d (4 columns) at that time. It is only used where φ (the time) still equals
#: the cached one; RobotBatch sets the time to NaN where a robot's disturbance changes.
N_TRIG, _TG_T, _TG_D = 8, 3, 4


@kernel(cache=True, nogil=True)
def _mix(z):
    z = (z ^ (z >> _U64(30))) * _U64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> _U64(27))) * _U64(0x94D049BB133111EB)
    return z ^ (z >> _U64(31))


@kernel(cache=True, nogil=True)
def _gaussian_pair(key, k, pair):
    """Two independent standard-normal samples, those of channels 2 pair and 2 pair + 1 (Box-Muller)."""
    base = _mix(key ^ _mix(_U64(k) * _U64(0x9E3779B97F4A7C15) + _U64(pair) * _U64(0xD1B54A32D192ED03)))
    u1 = (float(base >> _U64(11)) + 0.5) * (1.0 / 9007199254740992.0)
    u2 = float(_mix(base + _U64(0x9E3779B97F4A7C15)) >> _U64(11)) * (1.0 / 9007199254740992.0)
    r = math.sqrt(-2.0 * log_pos(u1))
    s, c = sin_cos(2.0 * math.pi * u2)
    return r * c, r * s


@kernel(cache=True, nogil=True)
def gaussian(key: np.uint64, k: np.int64, ch: np.int64) -> float:
    """A standard-normal sample that is a pure function of (key, k, ch) (SplitMix64 + Box-Muller).

    Channels 2p and 2p + 1 are the cosine and sine halves of one Box-Muller draw (independent
    samples). The same arithmetic as the noise of :func:`batch_step`.
    """
    z0, z1 = _gaussian_pair(key, k, ch >> 1)
    return z1 if ch & 1 else z0


@kernel(cache=True, nogil=True)
def _wrap(a):
    if -math.pi <= a < math.pi:
        return a
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@kernel(**_BLK)
def _observe_block(idx, m, state, k, cb, key, tau_prev, refblk, obs, noise0, noise1, steps, keys):
    """Write the observation of robots ``idx[:m]``, their references evaluated in ``refblk`` (rows of
    BLOCK), their noise levels in rows _CN of their constants ``cb``.

    The noise of a channel is drawn in a loop over the robots that vectorises, and skipped where no
    robot of the block has noise on it (a zero standard deviation adds a zero). ``noise0``, ``noise1``,
    ``steps``, ``keys`` are scratch (BLOCK each).
    """
    m = at_most_block(m)
    for j in range(m):
        steps[j] = k[idx[j]]
        keys[j] = key[idx[j]]
    for p in range(3):
        r0, r1 = (_CN + 2 * p) * _B, (_CN + 2 * p + 1) * _B
        noisy = False
        for j in range(m):
            noisy |= (cb[r0 + j] != 0.0) | (cb[r1 + j] != 0.0)
        if noisy:
            for j in range(m):
                noise0[j], noise1[j] = _gaussian_pair(keys[j], steps[j], p)
            for j in range(m):
                i = idx[j]
                obs[i, 2 * p] = state[i, 2 * p] + cb[r0 + j] * noise0[j]
                obs[i, 2 * p + 1] = state[i, 2 * p + 1] + cb[r1 + j] * noise1[j]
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
_EFF, _SMO = 28, 29  # sums of squared scaled torques and torque changes
_QDD = 30  # 30-32: q̈ at the end of the period
_ROWS = 33
# Rows of a block's episode constants, laid out as the block (row r at r * _B): they change only at
# a reset, so batch_step keeps them in a slot per block from step to step (see slots()) instead of
# gathering them from the per-robot rows every step.
_CK = 0  # 0-10: the robots' Coeffs
_CD = N_COEFFS  # 11-45: their disturbance rows (dist_load's layout)
_CR = _CD + N_DIST  # 46-97: their references (ref_load's layout)
_CN = _CR + N_REF  # 98-103: the standard deviations of their sensor noise
_CQ = _CN + 6  # 104-119: the rotation constants of their disturbance sinusoids (dist_rot) for half an RK4 step
_CHH = _CQ + N_ROT  # 120: that half step [s] (in column 0)
_CROWS = _CHH + 1
# The flat float64 workspace of batch_step, in rows of _B (allocated once per batch, see workspace()).
_W_BLK = 0
_W_REF = _W_BLK + _ROWS  # 9 rows: the references of the block
_W_TD = _W_REF + 9  # 4: τ_d at one time
_W_CB = _W_TD + 4  # _CROWS: the block's constants (where batch_step's slots are not used)
_W_TTC, _W_TDC = _W_CB + _CROWS, _W_CB + _CROWS + 1  # 1 + 4: the last stage's times and τ_d
_W_TT = _W_TDC + 4  # 1: times
_W_G0, _W_G1 = _W_TT + 1, _W_TT + 2  # noise scratch
_W_TTM, _W_TDM = _W_TT + 3, _W_TT + 4  # 1 + 4: the RK4 midpoints' times and τ_d
_W_ROWS = _W_TDM + 4


def workspace() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Scratch arrays of :func:`batch_step` (float64, int64, uint64, bool), allocated once per batch
    so that a step allocates nothing (by numpy: an allocation in a kernel costs compile time)."""
    return (np.empty(_W_ROWS * _B), np.empty(2 * _B, np.int64), np.empty(_B, np.uint64),
            np.empty(_B, np.bool_))


#: Columns of a slot's int64 record (:func:`slots`): robots m, whether one has a disturbance, then
#: the robot of each column (_B) and that robot's episode count ``gen`` when it was loaded (_B).
_SL_M, _SL_DIST, _SL_ID = 0, 1, 2
_SL_GEN = _SL_ID + _B


def slots(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The per-block constant slots of :func:`batch_step` for ``n`` robots: (float64 (n_blocks,
    _CROWS·BLOCK): each block's constants, int64 (n_blocks, 2 + 2·BLOCK): which robots, of which
    episode, they hold). A slot is used where it holds exactly the block's robots and episodes
    (``gen``, which RobotBatch.load increments); otherwise it is filled again. Initially empty."""
    nb_ = -(-n // _B)
    return np.zeros((nb_, _CROWS * _B)), np.full((nb_, _SL_GEN + _B), -1, np.int64)


@kernel(inline="always", cache=True, nogil=True)
def _scratch(work_float, work_int):
    """The named views of the workspace (:func:`workspace`): the block, its references, τ_d, the
    block's constants, the last stage's times and τ_d, times, noise scratch, the robot indices,
    their step counts, and the midpoints' times and τ_d."""
    return (work_float[_W_BLK * _B:(_W_BLK + _ROWS) * _B], work_float[_W_REF * _B:(_W_REF + 9) * _B],
            work_float[_W_TD * _B:(_W_TD + 4) * _B], work_float[_W_CB * _B:(_W_CB + _CROWS) * _B],
            work_float[_W_TTC * _B:(_W_TTC + 1) * _B], work_float[_W_TDC * _B:(_W_TDC + 4) * _B], work_float[_W_TT * _B:(_W_TT + 1) * _B],
            work_float[_W_G0 * _B:(_W_G0 + 1) * _B], work_float[_W_G1 * _B:(_W_G1 + 1) * _B], work_int[:_B], work_int[_B:2 * _B],
            work_float[_W_TTM * _B:(_W_TTM + 1) * _B], work_float[_W_TDM * _B:(_W_TDM + 4) * _B])


@kernel(inline="always", cache=True, nogil=True)
def _no_times(times):
    """Set the cached stage times ``times`` to NaN: no time equals them (see :func:`_stage_torques`)."""
    for j in range(times.shape[0]):
        times[j] = np.nan


@kernel(inline="always", cache=True, nogil=True)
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


@kernel(inline="always", cache=True, nogil=True)
def _coeffs_at(cb: np.ndarray, j: int) -> Coeffs:
    return Coeffs(cb[_CK * _B + j], cb[(_CK + 1) * _B + j], cb[(_CK + 2) * _B + j], cb[(_CK + 3) * _B + j], cb[(_CK + 4) * _B + j], cb[(_CK + 5) * _B + j],
                  cb[(_CK + 6) * _B + j], cb[(_CK + 7) * _B + j], cb[(_CK + 8) * _B + j], cb[(_CK + 9) * _B + j], cb[(_CK + 10) * _B + j])


@kernel(**_BLK)
def _fill(idx, m, plant, dist, ref, nstd, hh, cb):
    """Load the episode constants of robots ``idx[:m]`` into ``cb``: coefficients, references, noise
    and, where a robot of the block has a disturbance, the disturbance rows and their rotation
    constants for the half RK4 step ``hh`` [s]. Returns whether one has."""
    m = at_most_block(m)
    _fill_obs(idx, m, ref, nstd, cb)
    anydist = False
    for j in range(m):
        i = idx[j]
        kc = coeffs(plant, i)
        for c in range(N_COEFFS):
            cb[(_CK + c) * _B + j] = kc[c]
        anydist |= has_disturbance(dist, i)
    cb[_CHH * _B] = hh
    if anydist:
        dist_load(dist, idx, m, cb[_CD * _B:])
        dist_rot(cb[_CD * _B:], m, hh, cb[_CQ * _B:])
    return anydist


@kernel(**_BLK)
def _fill_obs(idx, m, ref, nstd, cb):
    """Load what the observation of robots ``idx[:m]`` takes into ``cb``: references and noise."""
    ref_load(ref, idx, m, cb[_CR * _B:])
    load_rows(nstd, idx, m, cb[_CN * _B:])


@kernel(inline="always", cache=True, nogil=True)
def _refs_now(idx, m, ref, nstd, t, cb, times, refblk):
    """The references of robots ``idx[:m]`` at their times ``t`` into ``refblk``, their observation
    constants loaded into ``cb`` and their times into ``times`` (where no step has loaded them)."""
    _fill_obs(idx, m, ref, nstd, cb)
    for j in range(m):
        times[j] = t[idx[j]]
    ref_eval(cb[_CR * _B:], m, times, refblk)


@kernel(inline="always", cache=True, nogil=True)
def _slot(bn, idx, m, plant, dist, ref, nstd, gen, hh, slot_consts, slot_records):
    """The constants of the block ``idx[:m]``, the ``bn``-th of the step, from its slot (filled
    again unless it holds exactly these robots and episodes, for the half RK4 step ``hh``): (the
    slot's row, whether a robot of the block has a disturbance)."""
    cb = slot_consts[bn]
    rec = slot_records[bn]
    same = (rec[_SL_M] == m) & (cb[_CHH * _B] == hh)
    if same:
        for j in range(m):
            same &= (rec[_SL_ID + j] == idx[j]) & (rec[_SL_GEN + j] == gen[idx[j]])
    if same:
        return cb, rec[_SL_DIST] != 0
    anydist = _fill(idx, m, plant, dist, ref, nstd, hh, cb)
    rec[_SL_M] = m
    rec[_SL_DIST] = 1 if anydist else 0
    for j in range(m):
        rec[_SL_ID + j] = idx[j]
        rec[_SL_GEN + j] = gen[idx[j]]
    return cb, anydist


@kernel(**_BLK)
def _gather(idx, m, action, state, plant, tau_prev, w, trig, blk):
    """Load the robots ``idx[:m]`` into the block: state, cos/sin φ, clipped torque.

    cos φ and sin φ come from ``trig`` (φ, cos φ, sin φ of the last step's end) when φ has not changed.
    """
    m = at_most_block(m)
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


@kernel(inline="always", cache=True, nogil=True)
def _rk4_block(m, h, last, blk, cb, big):
    """One RK4 substep of the robots of the block under the stage torques in rows _TA, _TB, _TC,
    vectorised across robots."""
    for j in range(m):
        c0, s0 = blk[_C * _B + j], blk[_S * _B + j]
        x0, x1, x2, x3, x4, x5, dphi, bg = rk4_substep(
            blk[_X * _B + j], blk[(_X + 1) * _B + j], blk[(_X + 2) * _B + j], blk[(_X + 3) * _B + j], blk[(_X + 4) * _B + j], blk[(_X + 5) * _B + j],
            c0, s0, (blk[_TA * _B + j], blk[(_TA + 1) * _B + j], blk[(_TA + 2) * _B + j], blk[(_TA + 3) * _B + j]),
            (blk[_TB * _B + j], blk[(_TB + 1) * _B + j], blk[(_TB + 2) * _B + j], blk[(_TB + 3) * _B + j]),
            (blk[_TC * _B + j], blk[(_TC + 1) * _B + j], blk[(_TC + 2) * _B + j], blk[(_TC + 3) * _B + j]),
            _coeffs_at(cb, j), h, True)
        if not last:
            c0, s0 = rotate_taylor(c0, s0, dphi)
            bg |= abs(dphi) > TAYLOR_MAX
        blk[_X * _B + j], blk[(_X + 1) * _B + j], blk[(_X + 2) * _B + j] = x0, x1, x2
        blk[(_X + 3) * _B + j], blk[(_X + 4) * _B + j], blk[(_X + 5) * _B + j] = x3, x4, x5
        blk[_C * _B + j], blk[_S * _B + j] = c0, s0
        big[j] |= bg


@kernel(inline="always", cache=True, nogil=True)
def _stage_torques(idx, m, dist_rows, rot_consts, t, k, sub, substeps, h, dt, blk, times, taud, mid_times, mid_taud, end_times, end_taud, trig):
    """τ + τ_d at the three stage times of substep ``sub`` into rows _TA, _TB, _TC (as
    integrator.stage_torques, in rk4_point's stage times).

    The end of the substep (its time and τ_d in ``end_times``, ``end_taud``) is the start of the next one,
    and the end of the last is the end of the period, (k + 1)·dt, where :func:`_finish` reuses
    them. The start of the first is the time the last period ended, whose τ_d ``trig`` keeps
    (columns _TG_T, _TG_D): where every robot of the block has it, it is not evaluated again (the
    same function of the same time: the same bits).
    """
    hh = 0.5 * h
    if sub == 0:
        hit = True
        for j in range(m):
            times[j] = t[idx[j]]  # t + 0·h, the first stage time of rk4_point
            hit &= trig[idx[j], _TG_T] == times[j]
        if hit:
            for j in range(m):
                i = idx[j]
                for c in range(4):
                    blk[(_TA + c) * _B + j] = blk[(_TAU + c) * _B + j] + trig[i, _TG_D + c]
        else:
            dist_eval_pair(dist_rows, rot_consts, m, times, times, taud, mid_taud)  # τ_d at times (mid_taud: scratch)
            _add_rows(m, blk, _TA, taud)
    else:
        _add_rows(m, blk, _TA, end_taud)  # the end of the last substep, t + sub·h in the same arithmetic
    last = sub + 1 == substeps
    for j in range(m):
        i = idx[j]
        mid_times[j] = (t[i] + sub * h) + hh
        end_times[j] = (k[i] + 1) * dt if last else t[i] + (sub + 1) * h
    dist_eval_pair(dist_rows, rot_consts, m, end_times, mid_times, end_taud, mid_taud)
    _add_rows(m, blk, _TB, mid_taud)
    _add_rows(m, blk, _TC, end_taud)


@kernel(inline="always", cache=True, nogil=True)
def _add_rows(m, blk, row, vals):
    """The total torques τ + τ_d into rows ``row`` to ``row + 3`` of the block, τ_d from ``vals`` (4 rows)."""
    for c in range(4):
        for j in range(m):
            blk[(row + c) * _B + j] = blk[(_TAU + c) * _B + j] + vals[c * _B + j]


@kernel(**_BLK)
def _integrate_exact(idx, m, state, t, k, plant, dist, dt, substeps, blk):
    """The robots of the block integrated one by one with :func:`rk4_point` (exact stage headings)."""
    for j in range(m):
        i = idx[j]
        rk4_point(state, i, (blk[_TAU * _B + j], blk[(_TAU + 1) * _B + j], blk[(_TAU + 2) * _B + j],
                             blk[(_TAU + 3) * _B + j]), plant, dist, t[i], (k[i] + 1) * dt, dt, substeps,
                  has_disturbance(dist, i))
        for c in range(6):
            blk[(_X + c) * _B + j] = state[i, c]


@kernel(**_BLK)
def _integrate(idx, m, t, k, cb, dt, substeps, blk, anydist, times, taud, mid_times, mid_taud, end_times, end_taud, big, trig):
    """RK4 over one control period for the robots of the block, vectorised across robots.

    The vectorised loop takes every stage heading from the Taylor series. ``big[j]`` flags a robot
    for which that is not exact (a stage angle step beyond TAYLOR_MAX, i.e. |φ̇| > 20 rad/s at
    h = 1 ms): :func:`batch_step` leaves it to :func:`batch_step_exact`, so the result is always
    that of rk4_point. A robot without a disturbance has τ_d = 0 (its row evaluates to zeros, which
    add nothing). Returns whether a robot is flagged.
    """
    m = at_most_block(m)
    h = dt / substeps
    for j in range(m):
        big[j] = False
    if not anydist:
        for r in range(3):
            for c in range(4):
                for j in range(m):
                    blk[(_TA + 4 * r + c) * _B + j] = blk[(_TAU + c) * _B + j]
    dist_rows = cb[_CD * _B:]
    rot_consts = cb[_CQ * _B:]
    for sub in range(substeps):
        if anydist:
            _stage_torques(idx, m, dist_rows, rot_consts, t, k, sub, substeps, h, dt, blk, times, taud, mid_times, mid_taud, end_times, end_taud, trig)
        _rk4_block(m, h, sub + 1 == substeps, blk, cb, big)
    flagged = False
    for j in range(m):
        flagged |= big[j]
    return flagged


@kernel(inline="always", cache=True, nogil=True)
def _set_aside(idx, m, blk, cb, big, exact):
    """Drop the flagged robots from the block (columns of ``blk`` and of its constants ``cb`` moved up),
    marking them in ``exact``; returns the new m."""
    w = 0
    for j in range(m):
        if big[j]:
            exact[idx[j]] = True
        else:
            if w != j:
                idx[w] = idx[j]
                for r in range(_ROWS):
                    blk[r * _B + w] = blk[r * _B + j]
                for r in range(_CROWS):
                    cb[r * _B + w] = cb[r * _B + j]
            w += 1
    return w


@kernel(**_BLK)
def _finish(idx, m, state, t, k, cb, dt, w, trig, blk, anydist, times, taud, end_times, end_taud, mid_taud, refblk, qdd, tau_prev, err, terms,
            reward, diverged, tau_dist):
    """Store the new state and time; τ_d, q̈ at the end of the period, the reference (into ``refblk``)
    and the per-robot outputs: errors, reward terms, divergence."""
    m = at_most_block(m)
    for j in range(m):
        i = idx[j]
        k[i] += 1
        ti = k[i] * dt
        t[i] = ti
        times[j] = ti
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
            same &= times[j] == end_times[j]
        if not same:
            dist_eval_pair(cb[_CD * _B:], cb[_CQ * _B:], m, times, times, taud, mid_taud)  # τ_d at times (mid_taud: scratch)
        end = end_taud if same else taud
        _add_rows(m, blk, _TA, end)
        for j in range(m):
            i = idx[j]
            for c in range(4):
                tau_dist[i, c] = end[c * _B + j]
                trig[i, _TG_D + c] = end[c * _B + j]
            trig[i, _TG_T] = times[j]
    else:
        for c in range(4):
            for j in range(m):
                tau_dist[idx[j], c] = 0.0
                blk[(_TA + c) * _B + j] = blk[(_TAU + c) * _B + j]
    _end_block(m, 1.0 / w[4], blk, cb)
    ref_eval(cb[_CR * _B:], m, times, refblk)
    _reward(idx, m, w, blk, refblk, qdd, tau_prev, err, terms, reward, diverged)


@kernel(inline="always", cache=True, nogil=True)
def _end_block(m, inv_ts, blk, cb):
    """q̈ under the total torque in rows _TA, and the effort sums; vectorised across robots."""
    for j in range(m):
        a0, a1, a2 = accel_cs(blk[_C * _B + j], blk[_S * _B + j], blk[(_X + 3) * _B + j], blk[(_X + 4) * _B + j], blk[(_X + 5) * _B + j],
                              blk[_TA * _B + j], blk[(_TA + 1) * _B + j], blk[(_TA + 2) * _B + j], blk[(_TA + 3) * _B + j], _coeffs_at(cb, j))
        blk[_QDD * _B + j], blk[(_QDD + 1) * _B + j], blk[(_QDD + 2) * _B + j] = a0, a1, a2
    _effort_sums(m, inv_ts, blk)


@kernel(inline="always", cache=True, nogil=True)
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


@kernel(inline="always", cache=True, nogil=True)
def _reward(idx, m, w, blk, refblk, qdd, tau_prev, err, terms, reward, diverged):
    """Per-robot outputs of the block: q̈, the applied torque, the errors, the reward terms, divergence."""
    for j in range(m):
        i = idx[j]
        for c in range(3):
            qdd[i, c] = blk[(_QDD + c) * _B + j]
        for c in range(4):
            tau_prev[i, c] = blk[(_TAU + c) * _B + j]
    _score_block(idx, m, w, blk, refblk, err, terms, reward, diverged)


@kernel(inline="always", cache=True, nogil=True)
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


@kernel(cache=True, nogil=True, error_model="numpy")
def batch_step(action, active, order, state, t, k, plant, ref, dist, nstd, key, tau_prev, dt, substeps, w,
               obs, terms, err, qdd, tau_dist, diverged, reward, trig, exact, gen, slot_consts, slot_records, work_float, work_int, work_key, work_flag,
               observe_only):
    """Advance the robots with ``active[i]`` by one control period.

    The arguments, in groups (flat rather than tuples: numba's dispatcher types every tuple argument
    again at each call, a cost a single env's step would pay every step; docs/speed.md):

    * the call: ``action`` float64 (N, 4) [N·m] (the kernel is compiled for that one type: the
      environments cast), ``active`` (N,), ``order`` (N,);
    * each robot's episode (:class:`~mecanum_env.batch.RobotBatch`'s rows): ``state``, ``t``, ``k``,
      ``plant``, ``ref``, ``dist``, ``nstd``, ``key``, ``tau_prev``;
    * the settings: ``dt`` [s], ``substeps``, the reward weights ``w`` (N_WEIGHTS,);
    * the outputs: ``obs``, ``terms``, ``err``, ``qdd``, ``tau_dist``, ``diverged``, ``reward``;
    * the caches kept from step to step: ``trig``, ``exact``, ``gen``, ``slot_consts``,
      ``slot_records`` (:func:`slots`);
    * the scratch of :func:`workspace`: ``work_float``, ``work_int``, ``work_key``, ``work_flag``;
    * ``observe_only``.

    With ``observe_only`` (after a reset), only write their observation at their time: nothing is
    stepped, ``action`` is not read, and the outputs other than ``obs`` are left as they are (one
    compiled function for both, so that a reset and the first step compile once).

    ``order`` is a permutation of the robots: they are stepped in blocks of BLOCK in that order.
    Each robot's arithmetic is the same in any block; the order only decides which terms a block
    can skip (a term no robot of the block uses), so robots of one kind (reference, disturbance,
    noise) are best kept together (:meth:`~mecanum_env.batch.RobotBatch.reset_rows` sorts them).
    ``trig`` (N, N_TRIG) caches φ, cos φ, sin φ, t and τ_d(t) of each robot's last step; it is only
    used where φ (t) still equals the cached one; initialise it to NaN, and set the cached t to NaN
    where a robot's disturbance row changes. ``slot_consts``, ``slot_records`` keep each block's
    constants (coefficients, disturbance rows and their rotation constants, reference and noise
    rows) from step to step; ``gen`` (N,) counts each robot's episodes: increment it wherever a
    robot's ``plant``, ``ref``, ``dist`` or ``nstd`` row changes.

    A robot whose yaw rate is too high for the vectorised integration (see :func:`_integrate`) is
    not stepped here but flagged in ``exact`` (N,); step those with :func:`batch_step_exact`, which
    is compiled only when first needed. Returns (-1 or the index of the first active robot whose
    action is not finite, in which case nothing has been changed; the number of flagged robots).
    """
    n = state.shape[0]
    blk, refblk, taud, cbs, end_times, end_taud, times, noise0, noise1, idx, steps, mid_times, mid_taud = _scratch(work_float, work_int)
    if observe_only:
        i0 = 0
        while i0 < n:
            i0, m = _next_block(active, order, i0, idx)
            if m == 0:
                break
            _refs_now(idx, m, ref, nstd, t, cbs, times, refblk)
            _observe_block(idx, m, state, k, cbs, key, tau_prev, refblk, obs, noise0, noise1, steps, work_key)
        return -1, 0
    for i in range(n):
        exact[i] = False
        if active[i]:
            for j in range(4):
                if not math.isfinite(action[i, j]):
                    return i, 0
    flagged = 0
    big = work_flag
    _no_times(end_times)  # see _stage_torques
    hh = 0.5 * (dt / substeps)  # half an RK4 step, as rk4_point computes it
    i0 = 0
    bn = 0
    while i0 < n:
        i0, m = _next_block(active, order, i0, idx)
        if m == 0:
            break
        cb, anydist = _slot(bn, idx, m, plant, dist, ref, nstd, gen, hh, slot_consts, slot_records)
        _gather(idx, m, action, state, plant, tau_prev, w, trig, blk)
        if _integrate(idx, m, t, k, cb, dt, substeps, blk, anydist, times, taud, mid_times, mid_taud, end_times, end_taud, big, trig):
            m2 = _set_aside(idx, m, blk, cb, big, exact)
            flagged += m - m2
            m = m2
            slot_records[bn, _SL_M] = -1  # its columns no longer match the robots it records
            _no_times(end_times)  # nor those of the last stage: _finish evaluates τ_d afresh
        _finish(idx, m, state, t, k, cb, dt, w, trig, blk, anydist, times, taud, end_times, end_taud, mid_taud, refblk, qdd, tau_prev, err, terms,
                reward, diverged, tau_dist)
        _observe_block(idx, m, state, k, cb, key, tau_prev, refblk, obs, noise0, noise1, steps, work_key)
        bn += 1
    return -1, flagged


@kernel(cache=True, nogil=True, error_model="numpy")
def batch_step_exact(action, active, order, state, t, k, plant, ref, dist, nstd, key, tau_prev, dt, substeps, w,
                     obs, terms, err, qdd, tau_dist, diverged, reward, trig, work_float, work_int, work_key, work_flag):
    """:func:`batch_step` for the robots it flagged: each integrated by :func:`rk4_point` (exact
    stage headings), then the same outputs. Their actions have been checked by batch_step."""
    n = state.shape[0]
    blk, refblk, taud, cb, end_times, end_taud, times, noise0, noise1, idx, steps, _, mid_taud = _scratch(work_float, work_int)
    _no_times(end_times)  # see _stage_torques
    i0 = 0
    while i0 < n:
        i0, m = _next_block(active, order, i0, idx)
        if m == 0:
            break
        anydist = _fill(idx, m, plant, dist, ref, nstd, 0.5 * (dt / substeps), cb)
        _gather(idx, m, action, state, plant, tau_prev, w, trig, blk)
        _integrate_exact(idx, m, state, t, k, plant, dist, dt, substeps, blk)
        _finish(idx, m, state, t, k, cb, dt, w, trig, blk, anydist, times, taud, end_times, end_taud, mid_taud, refblk, qdd, tau_prev, err, terms,
                reward, diverged, tau_dist)
        _observe_block(idx, m, state, k, cb, key, tau_prev, refblk, obs, noise0, noise1, steps, work_key)


@kernel(cache=True, nogil=True, error_model="numpy")
def score_external(idx, tau, state, t, k, ref, nstd, key, tau_prev, w, obs, terms, err, diverged, reward):
    """The bookkeeping of :func:`batch_step` after a step integrated by another physics (e.g. MuJoCo).

    For the robots ``idx``, whose true ``state`` and time ``t`` (= ``k``·dt, ``k`` already advanced)
    are those at the end of the period and which were driven by the clipped torque ``tau`` (N, 4):
    evaluate the reference, write the reward ``terms``, their sum ``reward``, ``err``, ``diverged``,
    set ``tau_prev`` to ``tau`` and write the observation, with :func:`batch_step`'s own functions.
    Allocates its scratch; :func:`score_external_work` is the same with a kept :func:`workspace`.
    """
    work_float, work_int, work_key = np.empty(_W_ROWS * _B), np.empty(2 * _B, np.int64), np.empty(_B, np.uint64)
    score_external_work(idx, tau, state, t, k, ref, nstd, key, tau_prev, w, obs, terms, err, diverged, reward,
                        work_float, work_int, work_key)


@kernel(cache=True, nogil=True, error_model="numpy")
def score_external_work(idx, tau, state, t, k, ref, nstd, key, tau_prev, w, obs, terms, err, diverged, reward,
                        work_float, work_int, work_key):
    """:func:`score_external` in the scratch ``work_float``, ``work_int``, ``work_key`` of
    :func:`workspace` (its first three arrays), so that a step allocates nothing."""
    blk, refblk, _, cb, _, _, times, noise0, noise1, _, steps, _, _ = _scratch(work_float, work_int)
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
        _refs_now(part, m, ref, nstd, t, cb, times, refblk)
        _score_block(part, m, w, blk, refblk, err, terms, reward, diverged)
        for j in range(m):
            for c in range(4):
                tau_prev[part[j], c] = tau[part[j], c]
        _observe_block(part, m, state, k, cb, key, tau_prev, refblk, obs, noise0, noise1, steps, work_key)
