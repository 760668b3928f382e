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
from .integrator import accel_total, has_disturbance, rk4_point
from .observation import OBS_DIM
from .params import P
from .references import ref_point

__all__ = ["OBS_DIM", "N_WEIGHTS", "batch_step", "batch_observe", "gaussian"]

_TMAX = P.TMAX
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
def _observe_row(i, state, t, k, ref, nstd, key, tau_prev, obs, refbuf):
    ref_point(ref[i], t[i], refbuf)
    for c in range(6):
        v = state[i, c]
        if nstd[i, c] != 0.0:
            v += nstd[i, c] * gaussian(key[i], k[i], c)
        obs[i, c] = v
    for c in range(9):
        obs[i, 6 + c] = refbuf[c]
    for c in range(4):
        obs[i, 15 + c] = tau_prev[i, c]


@nb.njit(cache=True, nogil=True)
def batch_observe(idx, state, t, k, ref, nstd, key, tau_prev, obs):
    """Write the observation of robots ``idx`` (after a reset) into ``obs``."""
    refbuf = np.empty(9)
    for n in range(idx.shape[0]):
        _observe_row(idx[n], state, t, k, ref, nstd, key, tau_prev, obs, refbuf)


@nb.njit(cache=True, nogil=True)
def batch_step(action, active, state, t, k, plant, ref, dist, nstd, key, tau_prev, dt, substeps, w,
               obs, terms, err, qdd, tau_dist, diverged):
    """Advance the robots with ``active[i]`` by one control period.

    Returns -1, or the index of the first active robot whose action is not finite (then nothing
    has been changed).
    """
    n = state.shape[0]
    for i in range(n):
        if active[i]:
            for j in range(4):
                if not math.isfinite(action[i, j]):
                    return i
    refbuf = np.empty(9)
    tau = np.empty(4)
    for i in range(n):
        if not active[i]:
            continue
        p = plant[i]
        # the actuator limit of this episode, never beyond the action space's bound
        tmax = min(p[_TMAX], w[4])
        for j in range(4):
            a = action[i, j]
            tau[j] = tmax if a > tmax else (-tmax if a < -tmax else a)
        has_dist = has_disturbance(dist[i])
        rk4_point(state[i], tau, p, dist[i], t[i], dt, substeps, has_dist)
        k[i] += 1
        t[i] = k[i] * dt
        s = state[i]
        a0, a1, a2 = accel_total(s, tau, dist[i], t[i], p, has_dist)
        qdd[i, 0], qdd[i, 1], qdd[i, 2] = a0, a1, a2
        # reward terms: tracking on the true state, effort and smoothness on the applied torque
        inv_ts = 1.0 / w[4]
        eff = 0.0
        smo = 0.0
        for j in range(4):
            tau_dist[i, j] = dist_point(dist[i], t[i], j) if has_dist else 0.0
            u = tau[j] * inv_ts
            du = (tau[j] - tau_prev[i, j]) * inv_ts
            eff += u * u
            smo += du * du
            tau_prev[i, j] = tau[j]
        _observe_row(i, state, t, k, ref, nstd, key, tau_prev, obs, refbuf)
        ex = refbuf[0] - s[0]
        ey = refbuf[1] - s[1]
        ep = _wrap(refbuf[2] - s[2])
        err[i, 0], err[i, 1], err[i, 2] = ex, ey, ep
        terms[i, 0] = -(w[0] * (ex * ex + ey * ey) + w[1] * ep * ep)
        terms[i, 1] = -w[2] * eff / 4.0
        terms[i, 2] = -w[3] * smo / 4.0
        finite = True
        for c in range(6):
            if not math.isfinite(s[c]):
                finite = False
        diverged[i] = (not finite) or (ex * ex + ey * ey > w[5] * w[5]) or (abs(ep) > w[6])
    return -1
