"""Normalised cross-correlation search of the template around a predicted centre."""
from __future__ import annotations

import math

import numpy as np

from pipeline.tracking.lens import Lens, image_size, read_patch, read_region
from pipeline.tracking.peaks import quadratic_peak
from pipeline.tracking.template import Template

_MIN_REDUCED_SIZE = 9   # px: the whole-frame re-detection runs reduced if the template keeps this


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
    return peak_at(gray, tmpl, score, ix, iy, x0, y0, lens)


def peak_at(gray: np.ndarray, tmpl: Template, score: np.ndarray, ix: int, iy: int, x0: int,
            y0: int, lens: Lens | None) -> tuple[float, float, float]:
    """(u, v, score) of the peak ``(ix, iy)`` of the score map ``score`` of a window whose
    top-left pixel is ``(x0, y0)``: the masked score and its sub-pixel peak."""
    import cv2

    w, h = image_size(gray, lens)
    half = int(tmpl.half)
    peak = float(score[iy, ix])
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


def search_candidates(gray: np.ndarray, tmpl: Template, lens: Lens | None, n: int, *,
                      centre: tuple[float, float] | None = None, radius: float = math.inf,
                      min_score: float = 0.0, within: float = math.inf,
                      memo: dict | None = None) -> list[tuple[float, float, float]]:
    """The ``n`` best separate matches of ``tmpl.current`` within ``radius`` of ``centre``
    (``radius = inf``: over the whole frame, the re-detection once the target is lost).

    The window (reduced by ``2**tmpl.level`` for a large marker) is correlated with the search
    template once; the ``n`` highest peaks at least a template half-size apart are each
    refined (masked score, sub-pixel peak; a reduced image's peaks are re-searched at full
    size); after the best, peaks whose correlation is below ``min_score``, or more than
    ``within`` below the best's, are not refined. ``memo`` (a dict kept for one frame) holds
    the score maps of windows already correlated, so a second call on the same window only
    refines more peaks.

    Returns
    -------
    list of (u, v, score)
        Best first; empty when the template does not fit in the window.
    """
    import cv2

    key = (None if centre is None else (round(centre[0], 3), round(centre[1], 3)), radius)
    if memo is not None and key in memo:
        score, x0, y0, level, templ_n = memo[key]
        return _refine_peaks(gray, tmpl, lens, score, x0, y0, level, templ_n, n, min_score,
                             within)
    w, h = image_size(gray, lens)
    level = tmpl.level
    half = int(tmpl.half)
    if math.isfinite(radius):
        x0, y0, x1, y1 = search_window(centre[0], centre[1], radius, half, w, h)
    else:   # the whole frame, reduced at least once when the template stays large enough
        x0, y0, x1, y1 = 0, 0, w, h
        if not level and tmpl.size >= 2 * _MIN_REDUCED_SIZE:
            level = 1
    f = 2 ** level
    templ = tmpl.current
    if level:
        nx, ny = (x1 - x0) // f, (y1 - y0) // f
        templ = (tmpl.current_small if level == tmpl.level else
                 cv2.resize(tmpl.current, (tmpl.size // f,) * 2, interpolation=cv2.INTER_AREA))
        if nx < templ.shape[1] or ny < templ.shape[0]:
            return []
        x1, y1 = x0 + nx * f, y0 + ny * f
        if not math.isfinite(radius):   # the whole frame: reduce first, then undistort
            region = (lens or Lens((w, h))).reduced(gray, f)[:ny, :nx]
        else:
            region = cv2.resize(read_region(gray, lens, x0, y0, x1, y1), (nx, ny),
                                interpolation=cv2.INTER_AREA)
    else:
        if x1 - x0 < tmpl.size or y1 - y0 < tmpl.size:
            return []
        region = read_region(gray, lens, x0, y0, x1, y1)
    score = cv2.matchTemplate(region, templ, cv2.TM_CCOEFF_NORMED)
    score[~np.isfinite(score)] = -1.0
    if memo is not None:
        memo[key] = (score, x0, y0, level, templ.shape[0])
    return _refine_peaks(gray, tmpl, lens, score, x0, y0, level, templ.shape[0], n, min_score,
                         within)


def _refine_peaks(gray, tmpl, lens, score, x0, y0, level, templ_n, n, min_score, within):
    """The ``n`` best separate peaks of a window's score map, refined (:func:`search_candidates`)."""
    import cv2

    f = 2 ** level
    sep = max(1, int(tmpl.half) // f)
    half_t = templ_n / 2.0
    found = []
    work = score.copy()
    first = None
    for k in range(max(int(n), 0)):
        _, peak, _, (ix, iy) = cv2.minMaxLoc(work)
        first = peak if first is None else first
        if peak <= 0 or (k and (peak < min_score or peak < first - within)):
            break
        work[max(iy - sep, 0):iy + sep + 1, max(ix - sep, 0):ix + sep + 1] = -1.0
        if level:
            u, v = x0 + (ix + half_t) * f - 0.5, y0 + (iy + half_t) * f - 0.5
            refined = search(gray, tmpl, u, v, f + 1, lens)
        else:
            refined = peak_at(gray, tmpl, score, ix, iy, x0, y0, lens)
        if refined is not None:
            found.append(refined)
    found.sort(key=lambda c: -c[2])
    return found
