"""The lost-target tests: a match is the target only if more than its score says so.

A normalised-correlation score measures how well the search template fits *somewhere*; on real
footage a patch of background, a hand, or a look-alike (another cup, a wheel nut) can score
0.7-0.8 while the target is hidden or has moved away, and a tracker left on it reports every
frame as found. So every candidate match also has to pass (see ``docs/tracking.md``):

* **appearance** (:func:`appearance_score`): the *key-frame* template, warped to the shape the
  sub-pixel alignment found (the plane/rotation alignment), must correlate with the image over
  the marker's circular window; the search template alone can fit a mere blob;
* **motion gate** (in :mod:`pipeline.tracking.motion`): near the position predicted from the
  recent motion, within a distance that grows with the predicted speed;
* **stop** (:func:`stopped`): while the recent motion says the target is moving, a match that
  did not move with it is what the tracker was left on;
* **background** (:func:`background_score`): a match whose patch was already at the same
  place in the previous frame, where the target was not, is a fixed feature of the scene.

Candidates failing a test are rejected with the test's name as the frame's ``lost`` reason
(:data:`pipeline.tracking.params.LOST_REASONS`).
"""
from __future__ import annotations

import math

import numpy as np

from pipeline.tracking.lens import Lens, read_patch
from pipeline.tracking.template import Template


def window_ncc(a: np.ndarray, b: np.ndarray, w: np.ndarray) -> float:
    """Normalised correlation of two patches (n, n) with the weights ``w`` (n, n); 0 if flat."""
    sw = float(w.sum())
    da = a - float((a * w).sum()) / sw
    db = b - float((b * w).sum()) / sw
    va, vb = float((da * da * w).sum()), float((db * db * w).sum())
    if va <= 1e-9 or vb <= 1e-9:
        return 0.0
    return float((da * db * w).sum() / math.sqrt(va * vb))


def appearance_score(gray: np.ndarray, tmpl: Template, u: float, v: float,
                     shape: np.ndarray, lens: Lens | None) -> float:
    """Correlation of the key template, warped to ``shape`` at ``(u, v)``, with the image.

    Parameters
    ----------
    gray : ndarray (H, W)
        The frame.
    tmpl : Template
    u, v : float
        The aligned centre (image canvas px).
    shape : ndarray (2, 2)
        The aligned shape (:attr:`Template.shape` convention: in the calibration plane's
        coordinates when the template has one).

    Returns
    -------
    float
        Normalised correlation over the template's circular window (the alignment's sample
        points), in [-1, 1].
    """
    from pipeline.tracking.subpixel import aligned_score

    if lens is None:
        lens = Lens((gray.shape[1], gray.shape[0]))
    return aligned_score(gray, tmpl, u, v, shape, lens)


def background_score(prev_gray: np.ndarray | None, gray: np.ndarray, tmpl: Template, u: float,
                     v: float, lens: Lens | None) -> float:
    """Correlation of the patch at ``(u, v)`` in this frame with the same place in the previous
    frame (0 without a previous frame or when either patch is flat)."""
    if prev_gray is None:
        return 0.0
    here = read_patch(gray, tmpl.size, u, v, lens)
    before = read_patch(prev_gray, tmpl.size, u, v, lens)
    return window_ncc(here, before, tmpl.window)


def stopped(u: float, v: float, last_uv: tuple[float, float], expected_px: float,
            stop_fraction: float) -> bool:
    """The match moved less than ``stop_fraction`` of the ``expected_px`` the motion predicted
    since the last found position ``last_uv``."""
    return math.hypot(u - last_uv[0], v - last_uv[1]) < stop_fraction * expected_px
