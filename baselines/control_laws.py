"""The model-free control laws as compiled batch kernels: iPD (eq. 21), iPDSMC (eq. 47) and one sample of each.

The one implementation of each law (:func:`ipd_law`, :func:`ipdsmc_law`); :func:`ipd_step` and
:func:`ipdsmc_step` run a whole sample in one compiled call: ζ⁺ of the applied torque, the LESO's
:func:`~baselines.observer.leso_step`, the law and the allocation, the same kernels one after the
other, without a Python round trip between them. :mod:`baselines.controllers` wraps them as stateful
controllers. Model-free: like that module, this one imports only numpy, numba, the observation
layout and the model-free modules (``tests/test_import_boundary.py`` enforces it).

Conventions: e = q_ref − q (heading wrapped to [−π, π)), ė = q̇_ref − q̇, both from the measured
pose and velocity; every array has a leading batch axis N (one row per robot).
"""

from __future__ import annotations

import math

import numpy as np

from mecanum_env.jit import kernel
from mecanum_env.observation import OBS_SLICES

from .allocation import allocate_rows, unallocate_rows
from .observer import leso_step

__all__ = ["double_power", "ipd_law", "ipd_step", "ipdsmc_law", "ipdsmc_step", "tracking_error", "wrap_heading"]

# observation columns, frozen into the kernels
_Q, _QD, _QR = OBS_SLICES["q"].start, OBS_SLICES["qd"].start, OBS_SLICES["q_ref"].start
_QDR, _QDDR = OBS_SLICES["qd_ref"].start, OBS_SLICES["qdd_ref"].start
_TP = OBS_SLICES["tau_prev"].start


@kernel(cache=True)
def wrap_heading(a: float) -> float:
    """The compiled twin of :func:`mecanum_env.kinematics.wrap_angle` for one angle [rad] (a test checks they agree)."""
    w = (a + math.pi) % (2.0 * math.pi) - math.pi
    return w - 2.0 * math.pi if w >= math.pi else w


@kernel(cache=True)
def _reach(s: float, k1: float, k2: float, gamma: float, beta: float) -> float:
    a = abs(s)
    sign = 1.0 if s > 0.0 else (-1.0 if s < 0.0 else 0.0)
    # γ = 2 (the paper gains) is a product: half the cost of the law is in pow
    high = a * a if gamma == 2.0 else a**gamma
    return sign * (k1 * high + k2 * a**beta)


@kernel(cache=True)
def _double_power_flat(s: np.ndarray, k1: np.ndarray, k2: np.ndarray, gamma: np.ndarray, beta: np.ndarray,
                       out: np.ndarray) -> None:
    for i in range(s.shape[0]):
        out[i] = _reach(s[i], k1[i], k2[i], gamma[i], beta[i])


def double_power(s: np.ndarray, k1: np.ndarray | float, k2: np.ndarray | float, gamma: np.ndarray | float,
                 beta: np.ndarray | float) -> np.ndarray:
    """Double-power reaching term k1 |s|^γ sign(s) + k2 |s|^β sign(s) (eq. 44 times α), element-wise.

    The same compiled term as :func:`ipdsmc_law`, broadcast over any shapes.
    """
    args = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (s, k1, k2, gamma, beta)))
    flat = [np.array(a, order="C").reshape(-1) for a in args]
    out = np.empty(flat[0].shape[0])
    _double_power_flat(*flat, out)
    return out.reshape(args[0].shape)


@kernel(cache=True)
def tracking_error(obs: np.ndarray, i: int, j: int) -> tuple[float, float]:
    """(e, ė) of row i, axis j of observations (N, 19): q_ref − q (heading wrapped) and q̇_ref − q̇."""
    e = obs[i, _QR + j] - obs[i, _Q + j]
    if j == 2:
        e = wrap_heading(e)
    return e, obs[i, _QDR + j] - obs[i, _QD + j]


@kernel(cache=True)
def ipd_law(obs: np.ndarray, f_hat: np.ndarray, kp: np.ndarray, kd: np.ndarray, alpha: np.ndarray,
            u: np.ndarray) -> None:
    """The iPD law (eq. 21) for every row: u = (Kp e + Kd ė + q̈_ref − F̂) / α.

    Args:
        obs: Observations (N, 19) float64 (only measurements and references are read).
        f_hat: The LESO's F̂ (N, 3).
        kp, kd, alpha: Gains, (1, 3) for every robot or (N, 3) per robot.
        u: Output (N, 3).
    """
    for i in range(obs.shape[0]):
        gp, gd, ga = (i if kp.shape[0] > 1 else 0), (i if kd.shape[0] > 1 else 0), (i if alpha.shape[0] > 1 else 0)
        for j in range(3):
            e, ed = tracking_error(obs, i, j)
            u[i, j] = (kp[gp, j] * e + kd[gd, j] * ed + obs[i, _QDDR + j] - f_hat[i, j]) / alpha[ga, j]


@kernel(cache=True)
def ipdsmc_law(obs: np.ndarray, f_hat: np.ndarray, lam: np.ndarray, k1: np.ndarray, k2: np.ndarray,
               gamma: np.ndarray, beta: np.ndarray, alpha: np.ndarray, u: np.ndarray, u_ipd: np.ndarray,
               u_sw: np.ndarray, s: np.ndarray) -> None:
    """The iPDSMC law (eq. 47) for every row.

    s = ė + λ e, u_ipd = (q̈_ref + λ ė − F̂)/α, u_sw = (k1 |s|^γ + k2 |s|^β) sign(s)/α, u = u_ipd + u_sw.

    Args:
        obs: Observations (N, 19) float64. f_hat: F̂ (N, 3).
        lam, k1, k2, gamma, beta, alpha: Gains, (1, 3) or (N, 3).
        u, u_ipd, u_sw, s: Outputs (N, 3).
    """
    for i in range(obs.shape[0]):
        gl, g1, g2 = (i if lam.shape[0] > 1 else 0), (i if k1.shape[0] > 1 else 0), (i if k2.shape[0] > 1 else 0)
        gg, gb, ga = (i if gamma.shape[0] > 1 else 0), (i if beta.shape[0] > 1 else 0), (i if alpha.shape[0] > 1 else 0)
        for j in range(3):
            e, ed = tracking_error(obs, i, j)
            sv = ed + lam[gl, j] * e
            a = alpha[ga, j]
            ui = (obs[i, _QDDR + j] + lam[gl, j] * ed - f_hat[i, j]) / a
            us = _reach(sv, k1[g1, j], k2[g2, j], gamma[gg, j], beta[gb, j]) / a
            s[i, j], u_ipd[i, j], u_sw[i, j], u[i, j] = sv, ui, us, ui + us


@kernel(cache=True)
def _estimate(obs: np.ndarray, phi_prev: np.ndarray, lever: float, x1: np.ndarray, f: np.ndarray, y_prev: np.ndarray,
              fresh: np.ndarray, l1: np.ndarray, l2: np.ndarray, l_alpha: np.ndarray, dt: float, exact: bool,
              tau_prev: np.ndarray, y: np.ndarray, u_prev: np.ndarray, f_hat: np.ndarray) -> None:
    """The first half of an ultra-local sample: the control applied over the last period,
    u_prev = ζ⁺(φ_prev) τ_prev (τ_prev read from the observation into ``tau_prev`` (N, 4)), one
    LESO sample (:func:`leso_step` on the observer's arrays) with the measured q̇ (into ``y``
    (N, 3)), and a copy of its F̂ into ``f_hat`` (N, 3)."""
    # copied into the caller's C arrays, so that every kernel keeps its one compiled signature
    for i in range(obs.shape[0]):
        for c in range(4):
            tau_prev[i, c] = obs[i, _TP + c]
        for j in range(3):
            y[i, j] = obs[i, _QD + j]
    unallocate_rows(tau_prev, phi_prev, lever, u_prev)
    leso_step(y, u_prev, x1, f, y_prev, fresh, l1, l2, l_alpha, dt, exact)
    for i in range(f.shape[0]):
        for j in range(3):
            f_hat[i, j] = f[i, j]


@kernel(cache=True)
def _allocate_at_heading(obs: np.ndarray, u: np.ndarray, lever: float, phi_prev: np.ndarray, tau: np.ndarray) -> None:
    """The second half: τ = ζ(φ) u at the measured heading φ, which becomes ``phi_prev`` (N,)."""
    for i in range(obs.shape[0]):
        phi_prev[i] = obs[i, _Q + 2]
    allocate_rows(u, phi_prev, lever, tau)


@kernel(cache=True)
def ipd_step(obs: np.ndarray, phi_prev: np.ndarray, lever: float, x1: np.ndarray, f: np.ndarray, y_prev: np.ndarray,
             fresh: np.ndarray, l1: np.ndarray, l2: np.ndarray, l_alpha: np.ndarray, dt: float, exact: bool,
             tau_prev: np.ndarray, y: np.ndarray, kp: np.ndarray, kd: np.ndarray, alpha: np.ndarray,
             u_prev: np.ndarray, f_hat: np.ndarray, u: np.ndarray, tau: np.ndarray) -> None:
    """One sample of :class:`IPD` in one call: LESO (:func:`_estimate`), :func:`ipd_law`, allocation.

    Args:
        obs: Observations (N, 19) float64. phi_prev: Headings of the last allocation (N,), updated.
        lever: a + b [m]. x1 … exact: The LESO's :meth:`~baselines.observer.LESO.kernel_state`.
        tau_prev, y: Scratch (N, 4) and (N, 3). kp, kd, alpha: Gains, (1, 3) or (N, 3).
        u_prev, f_hat, u: Outputs (N, 3). tau: Output (N, 4) [N·m], not yet clipped.
    """
    _estimate(obs, phi_prev, lever, x1, f, y_prev, fresh, l1, l2, l_alpha, dt, exact, tau_prev, y, u_prev, f_hat)
    ipd_law(obs, f_hat, kp, kd, alpha, u)
    _allocate_at_heading(obs, u, lever, phi_prev, tau)


@kernel(cache=True)
def ipdsmc_step(obs: np.ndarray, phi_prev: np.ndarray, lever: float, x1: np.ndarray, f: np.ndarray,
                y_prev: np.ndarray, fresh: np.ndarray, l1: np.ndarray, l2: np.ndarray, l_alpha: np.ndarray, dt: float,
                exact: bool, tau_prev: np.ndarray, y: np.ndarray, lam: np.ndarray, k1: np.ndarray, k2: np.ndarray, gamma: np.ndarray, beta: np.ndarray,
                alpha: np.ndarray, u_prev: np.ndarray, f_hat: np.ndarray, u: np.ndarray, u_ipd: np.ndarray,
                u_sw: np.ndarray, s: np.ndarray, tau: np.ndarray) -> None:
    """One sample of :class:`IPDSMC` in one call: LESO, :func:`ipdsmc_law`, allocation (arguments as
    :func:`ipd_step`, then the law's gains and outputs)."""
    _estimate(obs, phi_prev, lever, x1, f, y_prev, fresh, l1, l2, l_alpha, dt, exact, tau_prev, y, u_prev, f_hat)
    ipdsmc_law(obs, f_hat, lam, k1, k2, gamma, beta, alpha, u, u_ipd, u_sw, s)
    _allocate_at_heading(obs, u, lever, phi_prev, tau)
