"""Tracking features scaled for learning: what an agent sees instead of the raw 19-value observation.

The raw observation (:mod:`mecanum_env.observation`) holds poses in metres and radians on an
inertial frame, velocities, the reference and its derivatives, torques in N·m: magnitudes from 1e-3
to 1e2, and a heading that makes the same error look different at every orientation. The features
here are the tracking error in the robot's own frame, each divided by a fixed scale and clipped to
±:data:`OBS_CLIP` (no running normalisation, so nothing needs saving besides a model):

=========  ==========================================================  ==================
index      feature                                                     scale
=========  ==========================================================  ==================
0-1        position error R(φ)ᵀ (q_ref − q)_xy, body frame             0.02 m
2          heading error e_φ (wrapped)                                 0.02 rad
3-4        velocity error R(φ)ᵀ (q̇_ref − q̇)_xy, body frame             0.05 m/s
5          yaw-rate error                                              0.05 rad/s
6-7        sin φ, cos φ (measured heading)                             1
(8-10)     an observer's F̂: R(φ)ᵀ F̂_xy, F̂_φ, where the caller has one   2 m/s², 2 rad/s²
(next 4)   a base controller's wheel torques τ_base, where there is one 5 N·m
next 6     reference preview, h = 0.1 s and 0.3 s: the reference's     0.2 m/s, 0.2 rad/s
           displacement over h, R(φ)ᵀ(q̇_ref h + ½ q̈_ref h²)_xy and
           φ̇_ref h + ½ φ̈_ref h², divided by h (a mean rate)
last k     the agent's previous action                                 1
=========  ==========================================================  ==================

(q, q̇ are the measured pose and velocity, φ the measured heading.) The preview is a second-order
extrapolation: the observation carries the reference and its two derivatives at the current time only.
``MecanumTrackAgent-v0`` uses the features without F̂ and τ_base (18 values); the residual agents of
``train`` add both blocks from the model-free controller they run.
"""

from __future__ import annotations

import numpy as np

from .kinematics import wrap_angle
from .observation import OBS_DIM, unpack

__all__ = ["OBS_CLIP", "OBS_SCALES", "PREVIEW_HORIZONS", "feature_names", "scaled_features"]

#: Divisors of the features (see the module docstring).
OBS_SCALES: dict[str, float] = {"e_pos": 0.02, "e_phi": 0.02, "ed_pos": 0.05, "ed_phi": 0.05, "F_hat": 2.0,
                                "tau_base": 5.0, "preview_v": 0.2, "preview_w": 0.2}
#: Preview horizons [s].
PREVIEW_HORIZONS: tuple[float, ...] = (0.1, 0.3)
#: Every scaled feature is clipped to ±this.
OBS_CLIP = 10.0


def feature_names(action_dim: int, *, f_hat: bool = False, tau_base: bool = False) -> list[str]:
    """Names of the features in order, for ``action_dim`` previous actions and the optional blocks."""
    names = ["e_x_body", "e_y_body", "e_phi", "ed_x_body", "ed_y_body", "ed_phi", "sin_phi", "cos_phi"]
    if f_hat:
        names += ["F_hat_x_body", "F_hat_y_body", "F_hat_phi"]
    if tau_base:
        names += [f"tau_base_{i}" for i in range(1, 5)]
    for h in PREVIEW_HORIZONS:
        names += [f"preview_vx_body_{h:g}s", f"preview_vy_body_{h:g}s", f"preview_w_{h:g}s"]
    names += [f"last_action_{i}" for i in range(action_dim)]
    return names


def _body(c: np.ndarray, s: np.ndarray, vx: np.ndarray, vy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R(φ)ᵀ (vx, vy)."""
    return c * vx + s * vy, -s * vx + c * vy


def scaled_features(obs: np.ndarray, last_action: np.ndarray, *, f_hat: np.ndarray | None = None,
                    tau_base: np.ndarray | None = None) -> np.ndarray:
    """The features (N, D) float32 of the module docstring, from observations (N, 19).

    Args:
        obs: MecanumTrack-v0 observations, (N, 19).
        last_action: The agent's previous action, (N, k).
        f_hat: An observer's estimate F̂ (N, 3) on inertial axes [m/s², m/s², rad/s²], or None (no block).
        tau_base: A base controller's wheel torques (N, 4) [N·m], or None (no block).
    """
    o = unpack(np.asarray(obs).reshape(-1, OBS_DIM))
    phi = o.q[:, 2]
    c, s = np.cos(phi), np.sin(phi)
    e = o.q_ref - o.q
    e_phi = wrap_angle(e[:, 2])
    ed = o.qd_ref - o.qd
    ex, ey = _body(c, s, e[:, 0], e[:, 1])
    edx, edy = _body(c, s, ed[:, 0], ed[:, 1])
    sc = OBS_SCALES
    cols = [ex / sc["e_pos"], ey / sc["e_pos"], e_phi / sc["e_phi"], edx / sc["ed_pos"], edy / sc["ed_pos"],
            ed[:, 2] / sc["ed_phi"], s, c]
    if f_hat is not None:
        f = np.asarray(f_hat, dtype=np.float64)
        fx, fy = _body(c, s, f[:, 0], f[:, 1])
        cols += [fx / sc["F_hat"], fy / sc["F_hat"], f[:, 2] / sc["F_hat"]]
    if tau_base is not None:
        tb = np.asarray(tau_base, dtype=np.float64) / sc["tau_base"]
        cols += [tb[:, i] for i in range(4)]
    for h in PREVIEW_HORIZONS:
        d = o.qd_ref * h + 0.5 * o.qdd_ref * h * h
        dx, dy = _body(c, s, d[:, 0], d[:, 1])
        cols += [dx / (h * sc["preview_v"]), dy / (h * sc["preview_v"]), d[:, 2] / (h * sc["preview_w"])]
    la = np.asarray(last_action, dtype=np.float64)
    cols += [la[:, i] for i in range(la.shape[1])]
    out = np.stack(cols, axis=-1)
    np.clip(out, -OBS_CLIP, OBS_CLIP, out=out)
    return out.astype(np.float32)
