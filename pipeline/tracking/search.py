"""Normalised cross-correlation search of the template around a predicted centre."""
from __future__ import annotations

import math

import numpy as np

from pipeline.tracking.lens import Lens, image_size, read_patch, read_region
from pipeline.tracking.peaks import quadratic_peak
from pipeline.tracking.template import Template


def search_window(u: float, v: float, radius: float, half: int, w: int,
                   h: int) -> tuple[int, int, int, int]:
    """Pixel box ``(x0, y0, x1, y1)`` holding every template placement (half-size ``half``)
    within ``radius`` of ``(u, v)``, clipped to a ``w`` x ``h`` image."""
    r = int(math.ceil(radius))
    return (max(int(round(u)) - r - half, 0), max(int(round(v)) - r - half, 0),
            min(int(round(u)) + r + half + 1, w), min(int(round(v)) + r + half + 1, h))


def search(gray: np.ndarray, tmpl: Template, u: float, v: float, radius: float,
            lens: Lens | None = None) -> tuple[float, float, float] | None:
    """NCC search of ``tmpl.current`` within ``radius`` of (u, v).

    Returns (u, v, score) at the integer peak refined by the quadratic fit, or None when the
    window does not fit inside the image. For a large marker (``tmpl.level > 0``) a window
    wider than a few pixels is searched on the image reduced by ``2**level`` first, then
    at full size within ``2**level + 1`` px of the coarse peak.
    """
    import cv2

    f = 2 ** tmpl.level
    if tmpl.level and radius > f + 1:
        coarse = search_coarse(gray, tmpl, u, v, radius, lens)
        if coarse is None:
            return None
        u, v = coarse
        radius = f + 1

    w, h = image_size(gray, lens)
    half = int(tmpl.half)
    x0, y0, x1, y1 = search_window(u, v, radius, half, w, h)
    if x1 - x0 < tmpl.size or y1 - y0 < tmpl.size:
        return None
    region = read_region(gray, lens, x0, y0, x1, y1)
    score = cv2.matchTemplate(region, tmpl.current, cv2.TM_CCOEFF_NORMED)
    _, peak, _, (ix, iy) = cv2.minMaxLoc(score)
    if not np.isfinite(peak):
        return None
    # The frame's score: the same correlation restricted to the template's circular window
    # (the marker and its ring, not the square's corners, which show whatever lies behind
    # the marker), on the 5x5 neighbourhood of the peak (a mask doubles matchTemplate's
    # cost, so it is not used for the wide search).
    cx, cy = x0 + ix + half, y0 + iy + half
    bx0, by0 = cx - half - 2, cy - half - 2
    if bx0 >= 0 and by0 >= 0 and bx0 + tmpl.size + 4 <= w and by0 + tmpl.size + 4 <= h:
        near = read_region(gray, lens, bx0, by0, bx0 + tmpl.size + 4, by0 + tmpl.size + 4)
        masked = cv2.matchTemplate(near, tmpl.current, cv2.TM_CCOEFF_NORMED, mask=tmpl.mask)
        masked[~np.isfinite(masked)] = 0.0
        _, peak, _, (jx, jy) = cv2.minMaxLoc(masked)
        dx, dy = quadratic_peak(masked, jy, jx)
        return bx0 + jx + half + dx, by0 + jy + half + dy, float(np.clip(peak, 0.0, 1.0))
    dx, dy = quadratic_peak(score, iy, ix)
    return cx + dx, cy + dy, float(np.clip(peak, 0.0, 1.0))


def search_coarse(gray: np.ndarray, tmpl: Template, u: float, v: float, radius: float,
                   lens: Lens | None) -> tuple[float, float] | None:
    """Integer-level peak of the search on the image reduced by ``2**tmpl.level``."""
    import cv2

    f = 2 ** tmpl.level
    w, h = image_size(gray, lens)
    half = int(tmpl.half)
    x0, y0, x1, y1 = search_window(u, v, radius, half, w, h)
    nx, ny = (x1 - x0) // f, (y1 - y0) // f
    n = tmpl.current_small.shape[0]
    if nx < n or ny < n:
        return None
    x1, y1 = x0 + nx * f, y0 + ny * f
    region = read_region(gray, lens, x0, y0, x1, y1)
    small = cv2.resize(region, (nx, ny), interpolation=cv2.INTER_AREA)
    score = cv2.matchTemplate(small, tmpl.current_small, cv2.TM_CCOEFF_NORMED)
    _, peak, _, (ix, iy) = cv2.minMaxLoc(score)
    if not np.isfinite(peak):
        return None
    # centre of the small template's footprint, back in full-size pixels
    return x0 + (ix + n / 2.0) * f - 0.5, y0 + (iy + n / 2.0) * f - 0.5


def search_score_map(gray: np.ndarray, tmpl: Template, u: float, v: float,
                      lens: Lens | None = None):
    """The 3x3-capable score map around an integer position (for the Gaussian peak fit)."""
    import cv2

    size = tmpl.size + 4
    region = read_patch(gray, size, round(u), round(v), lens)
    return cv2.matchTemplate(region, tmpl.current, cv2.TM_CCOEFF_NORMED)


# The Lucas-Kanade loop compiled with numba: numpy's per-call overhead on a few hundred
