"""The centre of the mark in the key frame: where the click only says where to start looking.

A round mark (a disc in a ring, lying flat on the robot) is a set of concentric circles in
the calibration plane. Its *radial model* (:class:`~pipeline.tracking.template.Template`
with ``radial=True``) is the key frame averaged over angle about a centre; aligning that
model to the key frame by translation in the plane moves the centre to where the image is
most nearly round about it. Rebuilt about the new centre and aligned again, it converges
to the centre of the mark from a click off by up to about the mark's radius: the model of
a wrong centre is a blurred round mark, still best aligned at the mark's centre.
"""
from __future__ import annotations

import math

import numpy as np

from pipeline.tracking.lens import Lens, read_patch
from pipeline.tracking.subpixel import refine_lk
from pipeline.tracking.template import Template

_CENTRE_TOL_PX = 0.002    # the centre has converged when it moves less than this


def radial_template(gray: np.ndarray, lens: Lens, u: float, v: float, radius_px: float,
                    size: int, plane: np.ndarray) -> Template:
    """The radial model of the mark about (u, v) (image canvas, px) in ``gray``."""
    key_patch = read_patch(gray, size, u, v, lens)
    source = read_patch(gray, 2 * size + 1, u, v, lens)
    return Template(key_patch, radius_px, source, centre_px=(u, v), plane=plane, radial=True)


def locate_mark_centre(gray: np.ndarray, lens: Lens, u: float, v: float, radius_px: float,
                       size: int, plane: np.ndarray, *, rounds: int = 8,
                       iterations: int = 30) -> tuple[float, float, bool]:
    """The centre of the round mark near a click (u, v) (image canvas, px).

    Parameters
    ----------
    gray : ndarray (H, W), uint8
        The key frame.
    lens : Lens
    u, v : float
        The click (the ideal image's canvas coordinates).
    radius_px : float
        The mark's approximate radius (``marker.radius_px``).
    size : int
        The template's side, px (odd).
    plane : ndarray (3, 3)
        Canvas -> the marker's plane (the calibration's homography).

    Returns
    -------
    (u_px, v_px, found)
        The centre, or the click and False when the alignment does not settle within a
        radius of the click (no round mark there).
    """
    cu, cv = float(u), float(v)
    for _ in range(rounds):
        tmpl = radial_template(gray, lens, cu, cv, radius_px, size, plane)
        nu, nv, _, _ = refine_lk(gray, tmpl, cu, cv, iterations=iterations, lens=lens,
                                 model="translation")
        if not (math.isfinite(nu) and math.isfinite(nv)) \
                or math.hypot(nu - u, nv - v) > radius_px:
            return float(u), float(v), False
        step = math.hypot(nu - cu, nv - cv)
        cu, cv = nu, nv
        if step < _CENTRE_TOL_PX:
            return cu, cv, True
    return cu, cv, True
