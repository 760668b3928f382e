"""Top-down RGB frames of the robot, its reference and its trail (numpy only)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .params import RobotParams
from .references import evaluate

__all__ = ["render_frame"]

_SIZE = 400
_BG = (255, 255, 255)
_REF = (160, 160, 160)
_TRAIL = (30, 110, 220)
_BODY = (60, 60, 60)
_WHEEL = (20, 20, 20)
_HEAD = (220, 40, 40)
_TARGET = (40, 170, 60)


def _fill_polygon(img: np.ndarray, pts: np.ndarray, color: tuple[int, int, int]) -> None:
    h, w, _ = img.shape
    x0, y0 = np.floor(pts.min(axis=0)).astype(int)
    x1, y1 = np.ceil(pts.max(axis=0)).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w - 1), min(y1, h - 1)
    if x1 < x0 or y1 < y0:
        return
    yy, xx = np.mgrid[y0:y1 + 1, x0:x1 + 1]
    inside = np.ones(xx.shape, dtype=bool)
    n = len(pts)
    sign = None
    for k in range(n):
        (ax, ay), (bx, by) = pts[k], pts[(k + 1) % n]
        cross = (bx - ax) * (yy - ay) - (by - ay) * (xx - ax)
        s = cross >= 0
        if sign is None:
            sign = s
            continue
        inside &= s == sign
    img[y0:y1 + 1, x0:x1 + 1][inside] = color


def _dots(img: np.ndarray, pts: np.ndarray, color: tuple[int, int, int], r: int = 1) -> None:
    h, w, _ = img.shape
    p = np.round(pts).astype(int)
    for dx in range(-r, r + 1):
        for dy in range(-r, r + 1):
            x, y = p[:, 0] + dx, p[:, 1] + dy
            ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
            img[y[ok], x[ok]] = color


def render_frame(state: np.ndarray, reference: np.ndarray, t: float, trail: Sequence[tuple[float, float]],
                 params: RobotParams, *, size: int = _SIZE) -> np.ndarray:
    """A (size, size, 3) uint8 image centred on the reference path, x to the right and y up."""
    img = np.empty((size, size, 3), dtype=np.uint8)
    img[:] = _BG
    horizon = max(t, 1.0) + 40.0
    ts = np.linspace(0.0, horizon, 600)
    path = evaluate(reference, ts)[:, 0, :2]
    tr = np.asarray(trail, float).reshape(-1, 2)
    allp = np.concatenate([path, tr, state[None, :2]])
    lo, hi = allp.min(axis=0) - 0.6, allp.max(axis=0) + 0.6
    centre = 0.5 * (lo + hi)
    scale = (size - 20) / float(max(hi - lo))

    def px(p: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(p)
        return np.stack([(p[:, 0] - centre[0]) * scale + size / 2, size / 2 - (p[:, 1] - centre[1]) * scale], -1)

    _dots(img, px(path), _REF, 0)
    if len(tr):
        _dots(img, px(tr[:: max(1, len(tr) // 2000)]), _TRAIL, 1)
    c, s = math.cos(state[2]), math.sin(state[2])
    rot = np.array([[c, -s], [s, c]])
    a, b, rw = params.half_width, params.half_length, params.wheel_radius

    def body_pts(local: np.ndarray) -> np.ndarray:
        return px(local @ rot.T + state[:2])

    _fill_polygon(img, body_pts(np.array([[-a, -b], [a, -b], [a, b], [-a, b]]) * 0.8), _BODY)
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        cx, cy = sx * a, sy * b
        wheel = np.array([[cx - 0.03, cy - rw], [cx + 0.03, cy - rw], [cx + 0.03, cy + rw], [cx - 0.03, cy + rw]])
        _fill_polygon(img, body_pts(wheel), _WHEEL)
    # heading: the body's +y axis (forward)
    _fill_polygon(img, body_pts(np.array([[-0.06, 0.0], [0.06, 0.0], [0.0, 0.8 * b]])), _HEAD)
    target = evaluate(reference, t)[0, :2]
    _dots(img, px(target), _TARGET, 3)
    return img
