"""``render_mode="rgb_array"``: the ring as ringsumo.animate draws it, cars as dots on a circle coloured by speed
(the animation's palette and speed range), the AVs bigger and red; a road as a straight line. Drawn straight
into an array (no figure per frame), so a frame costs well under a millisecond."""

from __future__ import annotations

import functools
import math

import numpy as np

from ..animate import AV_RGB, CMAP, SPEED_RANGE

SIZE = 256  # [px] frame width and height
CAR_RADIUS, AV_RADIUS = 4, 7  # [px]


@functools.cache
def _palette() -> np.ndarray:
    """(256, 3) uint8: the animation's colour map."""
    from matplotlib import colormaps

    return (colormaps[CMAP](np.linspace(0.0, 1.0, 256))[:, :3] * 255).astype(np.uint8)


def _disc(img: np.ndarray, cx: float, cy: float, r: int, rgb) -> None:
    h, w, _ = img.shape
    x0, x1 = max(int(cx) - r, 0), min(int(cx) + r + 1, w)
    y0, y1 = max(int(cy) - r, 0), min(int(cy) + r + 1, h)
    if x0 >= x1 or y0 >= y1:
        return
    yy, xx = np.mgrid[y0:y1, x0:x1]
    inside = (xx - cx) ** 2 + (yy - cy) ** 2 <= r * r
    img[y0:y1, x0:x1][inside] = rgb


def frame(positions, speeds, av, length: float, road: bool) -> np.ndarray:
    """(SIZE, SIZE, 3) uint8: vehicles at ``positions`` [m] (ring coordinates in [0, length), or along the road)
    with ``speeds`` [m/s], the vehicles ``av`` drawn as AVs."""
    img = np.full((SIZE, SIZE, 3), 255, np.uint8)
    lo, hi = SPEED_RANGE
    colour = _palette()[np.clip(((np.asarray(speeds) - lo) / (hi - lo) * 255).astype(int), 0, 255)]
    c, R = SIZE / 2, SIZE * 0.4
    if road:
        span = max(float(np.max(positions) - np.min(positions)), 1.0)
        xs = 16 + (np.asarray(positions) - np.min(positions)) / span * (SIZE - 32)
        ys = np.full_like(xs, c)
        img[int(c) - 1 : int(c) + 2, 8 : SIZE - 8] = 200
    else:
        ang = 2 * math.pi * np.asarray(positions) / length
        xs, ys = c + R * np.cos(ang), c - R * np.sin(ang)
        t = np.linspace(0, 2 * math.pi, 720)
        img[(c - R * np.sin(t)).astype(int), (c + R * np.cos(t)).astype(int)] = 200
    is_av = np.zeros(len(xs), bool)
    is_av[np.asarray(av, dtype=int)] = True
    for i in np.flatnonzero(~is_av):
        _disc(img, xs[i], ys[i], CAR_RADIUS, colour[i])
    for i in np.flatnonzero(is_av):
        _disc(img, xs[i], ys[i], AV_RADIUS, AV_RGB)
    return img


def ring_frame(batch, b: int) -> np.ndarray:
    """The frame of ring b of a ringsumo.envs._rings.RingBatch."""
    sc = batch.cfg.scenario
    positions = batch.system.ring_positions(batch.x[b : b + 1])[0]  # (lane positions converted: one state (1, n))
    return frame(positions, batch.v[b], batch.av[b], sc.length, not sc.geo.periodic)
