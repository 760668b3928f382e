"""Layout of MecanumTrack-v0's flat observation vector, and a helper that unpacks it by name.

This module holds no physics: controllers that must stay model-free may import it.

=====  ==============  ====================================================  ========
index  name            meaning                                               unit
=====  ==============  ====================================================  ========
0-2    ``q``           measured pose (x, y, φ), inertial frame               m, m, rad
3-5    ``qd``          measured velocity (ẋ, ẏ, φ̇), inertial frame           m/s, rad/s
6-8    ``q_ref``       reference pose                                        m, m, rad
9-11   ``qd_ref``      reference velocity                                    m/s, rad/s
12-14  ``qdd_ref``     reference acceleration                                m/s², rad/s²
15-18  ``tau_prev``    wheel torques applied over the last period (clipped)  N·m
=====  ==============  ====================================================  ========
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .validation import real_array

__all__ = ["OBS_DIM", "OBS_SLICES", "Observation", "unpack"]

OBS_SLICES: dict[str, slice] = {
    "q": slice(0, 3),
    "qd": slice(3, 6),
    "q_ref": slice(6, 9),
    "qd_ref": slice(9, 12),
    "qdd_ref": slice(12, 15),
    "tau_prev": slice(15, 19),
}
OBS_DIM = 19


class Observation(NamedTuple):
    """Named views into an observation (or a batch of them, leading axes kept)."""

    q: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    qdd_ref: np.ndarray
    tau_prev: np.ndarray


def unpack(obs: np.ndarray) -> Observation:
    """Split observation(s) of shape (..., OBS_DIM) into named float64 arrays (..., 3) / (..., 4)."""
    o = real_array("observation", obs, f"real numbers of shape (..., {OBS_DIM})")  # no silent conversion
    o = np.asarray(o, dtype=np.float64)
    if o.shape[-1:] != (OBS_DIM,):
        raise ValueError(f"observation must have shape (..., {OBS_DIM}), got {o.shape}")
    return Observation(**{name: o[..., sl] for name, sl in OBS_SLICES.items()})
