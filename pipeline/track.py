"""Track the marked body point in the video (track.csv, Tracker-importable text).

The algorithm, per frame (see ``docs/tracking.md``):

1. *predict* the marker centre from the recent motion (constant velocity over the last two
   found positions); with no motion known yet, or after a loss, search a widened window;
2. *search* a window around the prediction with normalised cross-correlation
   (``cv2.matchTemplate``, ``TM_CCOEFF_NORMED``) of the search template; the correlation over
   the template's circular window at the peak, clipped to [0, 1], is the frame's ``score``;
   below ``lost_score`` (``reacquire_score`` right after a loss) the frame is ``lost`` (no
   position is written, never an invented one);
3. *refine* to sub-pixel: a 2-D quadratic fit of the 3x3 score neighbourhood of the peak
   (skipped at the edge of the score map) starts a Lucas-Kanade alignment (affine shape,
   normalised gain and bias, inverse compositional, robust weights) of the **key-frame**
   template, which ``subpixel`` selects by default because it measured most accurate; with a
   homography calibration the warp acts in the calibration plane, where the perspective of
   the view is exact (``lk_plane``);
4. *update* the search template by the policy of :func:`update_template` (always the key
   template, re-warped to the marker's current shape: no drift).

The marker is identified once, as in Tracker: ``drive.yaml``'s ``marker`` (frame, centre,
radius). Frames before ``marker.frame`` are tracked backwards from it. With a lens model
(``calibration.camera_matrix``, ``dist_coeffs``) the marker is tracked in the undistorted
image; ``track.csv`` is always in raw pixels.
"""
from __future__ import annotations

import logging
import math
import queue
import sys
import threading
import time
from dataclasses import dataclass
from typing import Iterable, Iterator, Sequence

import numba
import numpy as np
import pandas as pd

from pipeline.cli import run_stage, stage_parser
from pipeline.config import params_from_section
from pipeline.errors import PipelineError

log = logging.getLogger("slipstudy.track")

TRACK_COLUMNS = ["frame", "t_video_s", "u_px", "v_px", "score", "lost"]
_LK_MAX_POINTS = 1500      # sample points of the sub-pixel alignment, at most
_LK_STEP_TOL_PX = 0.003    # the alignment has converged when a step is shorter than this
_LK_MODELS = {"affine": 3, "similarity": 2, "scale": 1, "translation": 0}   # alignment warps
_MAX_SHAPE_CHANGE = 3.0    # an affine shape scaling by more than this is implausible: kept
_COARSE_RADIUS_PX = 10.0   # markers larger than this are searched coarse-to-fine
SUBPIXEL_METHODS = ("lk", "quadratic", "gaussian", "centroid")


@dataclass(frozen=True)
class TrackingParams:
    """Tunables of the tracker (config section ``tracking:``).

    Attributes
    ----------
    search_radius_px : float
        Half-size of the search window around the predicted centre, px.
    reacquire_radius_px : float
        Half-size of the widened search window used when no motion is known yet (the first
        frames after the key frame) and after a lost frame, px.
    lost_score : float
        Normalised-correlation score below which a frame is ``lost``.
    reacquire_score : float
        After a lost frame, the score a match needs to end the loss: a re-acquisition in the
        widened window must be confident, or a half-hidden marker or a patch of floor that
        happens to correlate could be taken for the marker and followed from then on.
    template_update_low, template_update_high : float
        Scores between these two count as *fair* matches, the only ones that update the
        template (see :func:`update_template`).
    lk_model : str
        Warp of the sub-pixel alignment: ``affine`` (the marker may change size and
        perspective; default) or ``translation``.
    template_scale : float
        Template half-size as a multiple of ``marker.radius_px``.
    subpixel : str
        Sub-pixel refinement: ``lk`` (Lucas-Kanade alignment of the key-frame template),
        ``quadratic`` or ``gaussian`` (peak fit on the score map), ``centroid``
        (intensity-weighted centroid of the marker's disc).
    lk_iterations : int
        Maximum Lucas-Kanade iterations per frame.
    lk_max_shift_px : float
        The LK result is rejected (the peak fit kept) when it moves further than this from
        the peak fit.
    progress_min_frames : int
        Videos with at least this many frames draw a progress bar on stderr.
    jump_gate_radii, jump_gate_growth_radii : float
        Motion gate, in marker radii: once the motion is known, a match further than
        ``jump_gate_radii + jump_gate_growth_radii * (frames since the last found one - 1)``
        radii from the prediction is not the marker unless it scores ``far_match_score``. A
        marker going behind an occluder otherwise hands the track to whatever patch of floor
        correlates best nearby (measured: 8-40 px jumps at scores 0.6-0.8 on a small marker).
    far_match_score : float
        Score a match beyond the motion gate needs to be accepted (a real sudden jump).
    min_template_contrast : float
        Standard deviation of grey levels (0-255) the key-frame patch around the click must
        reach: below it there is no marker to track there (a click on bare floor, or a frame
        where the marker is hidden), and following that patch would invent a track.
    lk_plane : bool
        With a homography calibration, align the marker in the calibration's plane (the
        marker lies flat, parallel to it): the view's perspective is then exact, where an
        affine warp of the image leaves ~0.1 px of error on oblique views.
    snap_start : bool
        Move the click of ``marker.center_px`` to the marker's centre of point symmetry
        (:func:`snap_to_symmetry_centre`), so a click a fraction of a pixel off does not
        offset the whole track; False tracks exactly the clicked point.
    """

    search_radius_px: float = 24.0
    reacquire_radius_px: float = 96.0
    lost_score: float = 0.6
    reacquire_score: float = 0.8
    template_update_low: float = 0.8
    template_update_high: float = 0.95
    lk_model: str = "affine"
    template_scale: float = 1.6
    subpixel: str = "lk"
    lk_iterations: int = 12
    lk_max_shift_px: float = 1.5
    progress_min_frames: int = 300
    min_template_contrast: float = 8.0
    jump_gate_radii: float = 1.5
    jump_gate_growth_radii: float = 0.5
    far_match_score: float = 0.95
    snap_start: bool = False
    lk_plane: bool = True

    def __post_init__(self) -> None:
        if self.subpixel not in SUBPIXEL_METHODS:
            raise PipelineError(f"expected one of {', '.join(SUBPIXEL_METHODS)}, got "
                                f"{self.subpixel!r}", key="tracking.subpixel")
        if self.lk_model not in _LK_MODELS:
            raise PipelineError(f"expected one of {', '.join(_LK_MODELS)}, got {self.lk_model!r}",
                                key="tracking.lk_model")
        if not self.template_update_low <= self.template_update_high:
            raise PipelineError("expected template_update_low <= template_update_high",
                                key="tracking.template_update_low")

    @classmethod
    def from_config(cls, section: dict | None) -> "TrackingParams":
        """Build from the validated ``tracking:`` config section (unknown keys are ignored)."""
        return params_from_section(cls, section)


@dataclass(frozen=True)
class Marker:
    """The marked point as identified once by the user (``drive.yaml`` ``marker``)."""

    frame: int
    u_px: float
    v_px: float
    radius_px: float

    @classmethod
    def from_meta(cls, meta: dict) -> "Marker":
        m = meta["marker"]
        return cls(int(m["frame"]), float(m["center_px"][0]), float(m["center_px"][1]),
                   float(m["radius_px"]))


@dataclass(frozen=True)
class StepResult:
    """One frame's match: centre (NaN when lost), score in [0, 1], and whether it was found."""

    u_px: float
    v_px: float
    score: float
    ok: bool


# --------------------------------------------------------------------------------------
# Image helpers


def to_gray(bgr: np.ndarray) -> np.ndarray:
    """BGR uint8 (H, W, 3) -> uint8 grey (H, W); the tracker converts only the small windows
    it reads to float32 (a whole-frame conversion per frame costs more than the search)."""
    import cv2

    if bgr.ndim == 2:
        return bgr
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)


class Lens:
    """Where the tracker looks: raw image pixels, or the *ideal* (undistorted) image.

    With a camera matrix and distortion coefficients the marker is tracked in the ideal
    pinhole image, where a planar marker keeps its shape across the field, so the key-frame
    template fits everywhere; the distorted image of a disc is egg-shaped and its centre of
    shape is off the projected centre by up to ~0.1 px on strong lenses. The ideal image is
    sampled through a look-up map computed once (``cv2.initUndistortRectifyMap``), only in
    the small windows the tracker reads. Positions are converted back to raw pixels for
    ``track.csv``.

    Without a lens model every method is the identity.
    """

    def __init__(self, size_wh: tuple[int, int], camera_matrix=None, dist_coeffs=None,
                 margin_px: int = 0):
        import cv2

        self.w, self.h = size_wh
        self.K = None if camera_matrix is None else np.asarray(camera_matrix, float)
        self.D = None if dist_coeffs is None else np.asarray(dist_coeffs, float)
        self.distorted = self.K is not None and self.D is not None and np.any(self.D != 0)
        self.m = 0
        if self.distorted:
            self.m = int(margin_px or 0.25 * max(self.w, self.h))
            Kc = self.K.copy()
            Kc[0, 2] += self.m
            Kc[1, 2] += self.m
            self.mapx, self.mapy = cv2.initUndistortRectifyMap(
                self.K, self.D, None, Kc, (self.w + 2 * self.m, self.h + 2 * self.m), cv2.CV_32FC1)

    @property
    def ideal_size(self) -> tuple[int, int]:
        return self.w + 2 * self.m, self.h + 2 * self.m

    def to_ideal(self, u: float, v: float) -> tuple[float, float]:
        """Raw pixel -> canvas coordinates of the ideal image."""
        if not self.distorted:
            return u, v
        import cv2

        p = cv2.undistortPoints(np.array([[[u, v]]], float), self.K, self.D, P=self.K,
                                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10))
        return float(p[0, 0, 0]) + self.m, float(p[0, 0, 1]) + self.m

    def to_raw(self, u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Canvas coordinates of the ideal image -> raw pixels (arrays; NaN stays NaN)."""
        u = np.asarray(u, float)
        v = np.asarray(v, float)
        if not self.distorted:
            return u, v
        import cv2

        ok = np.isfinite(u) & np.isfinite(v)
        ru, rv = np.full(u.shape, np.nan), np.full(v.shape, np.nan)
        if ok.any():
            obj = np.column_stack([(u[ok] - self.m - self.K[0, 2]) / self.K[0, 0],
                                   (v[ok] - self.m - self.K[1, 2]) / self.K[1, 1],
                                   np.ones(int(ok.sum()))])
            p, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), self.K, self.D)
            ru[ok], rv[ok] = p[:, 0, 0], p[:, 0, 1]
        return ru, rv

    def region(self, gray: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        """The ideal image's pixels ``[y0:y1, x0:x1]`` (canvas coordinates), float32."""
        if not self.distorted:
            return gray[y0:y1, x0:x1].astype(np.float32)
        import cv2

        mx, my = self.mapx[y0:y1, x0:x1], self.mapy[y0:y1, x0:x1]
        H, W = gray.shape
        ax0 = min(max(int(math.floor(float(mx.min()))) - 1, 0), W - 2)
        ay0 = min(max(int(math.floor(float(my.min()))) - 1, 0), H - 2)
        ax1 = max(min(int(math.ceil(float(mx.max()))) + 2, W), ax0 + 2)
        ay1 = max(min(int(math.ceil(float(my.max()))) + 2, H), ay0 + 2)
        crop = gray[ay0:ay1, ax0:ax1].astype(np.float32)   # float, so remap keeps sub-levels
        return cv2.remap(crop, mx - np.float32(ax0), my - np.float32(ay0), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE)

    def patch(self, gray: np.ndarray, size: int, u: float, v: float) -> np.ndarray:
        """Square ``size`` x ``size`` patch of the ideal image centred (sub-pixel) at (u, v)."""
        import cv2

        if not self.distorted:
            return cv2.getRectSubPix(gray, (size, size), (float(u), float(v)),
                                     patchType=cv2.CV_32F)
        x0, y0 = int(math.floor(u)) - size // 2 - 2, int(math.floor(v)) - size // 2 - 2
        W, H = self.ideal_size
        x0 = min(max(x0, 0), W - size - 5)
        y0 = min(max(y0, 0), H - size - 5)
        reg = self.region(gray, x0, y0, x0 + size + 5, y0 + size + 5)
        return cv2.getRectSubPix(reg, (size, size), (float(u - x0), float(v - y0)))


def _patch(gray: np.ndarray, size: int, u: float, v: float, lens: "Lens | None" = None
           ) -> np.ndarray:
    """Square ``size`` x ``size`` patch centred (sub-pixel, bilinear) at ``(u, v)``."""
    import cv2

    if lens is not None:
        return lens.patch(gray, size, u, v)
    return cv2.getRectSubPix(gray, (size, size), (float(u), float(v)), patchType=cv2.CV_32F)


class Template:
    """The tracker's appearance model: the key-frame patch, the current (possibly updated)
    patch used for the search, and what the Lucas-Kanade refinement needs of the key patch.

    Parameters
    ----------
    key_patch : ndarray, shape (n, n), float32
        The key-frame patch, centred at the marked point (n odd).
    radius_px : float
        Marker radius; the refinement weights pixels within ``1.6 * radius_px`` of the centre.
    key_source : ndarray, shape (m, m), float32, optional
        A wider key-frame patch around the same centre (for re-shaping the search template).
    centre_px : (float, float), optional
        The key patch's centre in the image (canvas) coordinates; needed with ``plane``.
    plane : ndarray (3, 3), optional
        Homography from the image (canvas) to the marker's plane (the calibration's, in any
        unit): the alignment then runs in that plane, where a flat round marker is round and
        its motion is a rigid motion, so the perspective of the view is modelled exactly
        (an affine warp of the image is not: it leaves ~0.1 px of error on oblique views,
        since the image of the marker's centre is not the centre of its image ellipse).
    """

    def __init__(self, key_patch: np.ndarray, radius_px: float,
                 key_source: np.ndarray | None = None, *,
                 centre_px: tuple[float, float] = (0.0, 0.0), plane: np.ndarray | None = None):
        import cv2

        self.size = key_patch.shape[0]
        self.key_source = (key_patch if key_source is None else key_source).astype(np.float32)
        self.shape = np.eye(2)   # affine shape of the marker now, relative to the key frame
        self.c0 = (float(centre_px[0]), float(centre_px[1]))
        self.at = self.c0        # where the shape was last measured (image canvas, px)
        self.half = (self.size - 1) / 2.0
        self.key = key_patch.astype(np.float32)
        self.radius_px = radius_px
        # Large markers: the wide search runs on a reduced image (2**level), so its cost
        # does not grow with the marker's area; the final search and refinement are full size.
        self.level = 0
        while radius_px / 2 ** self.level > _COARSE_RADIUS_PX:
            self.level += 1
        self.set_current(self.key.copy())
        yy, xx = np.mgrid[0:self.size, 0:self.size].astype(np.float32) - self.half
        r = np.hypot(xx, yy)
        # soft circular window: the marker and its immediate surround, not the floor corners
        self.window = np.clip(self.half - r, 0.0, 1.0).astype(np.float32)
        self.mask = (self.window > 0.5).astype(np.float32)
        self.xx, self.yy = xx, yy
        key_n = self._normalise(self.key)
        gx = cv2.Sobel(key_n, cv2.CV_32F, 1, 0, ksize=3) / 8.0
        gy = cv2.Sobel(key_n, cv2.CV_32F, 0, 1, ksize=3) / 8.0
        # The refinement's sample points: pixels of the window, at most _LK_MAX_POINTS of them,
        # those with the strongest gradient (where the alignment information is), so the
        # cost per frame does not grow with the marker's area.
        inside = np.flatnonzero(self.window.ravel() > 0.5)
        if inside.size > _LK_MAX_POINTS:
            mag = np.hypot(gx, gy).ravel()[inside]
            inside = inside[np.argsort(-mag)[:_LK_MAX_POINTS]]
        self.pts = inside
        self.px = xx.ravel()[inside].astype(np.float64)   # offsets from the centre, px
        self.py = yy.ravel()[inside].astype(np.float64)
        self.key_s = self._normalise_pts(self.key.ravel()[inside].astype(np.float64))
        self.gx_s = gx.ravel()[inside].astype(np.float64)
        self.gy_s = gy.ravel()[inside].astype(np.float64)
        # The alignment's coordinates: the marker's plane, scaled to ~pixels at the key
        # position and centred there; or the image itself (R = identity).
        self.plane = plane is not None
        self.Hn = np.eye(3)
        if plane is not None:
            P = np.asarray(plane, np.float64)
            J = _homography_jacobian(P, *self.c0)
            X0 = _apply_h3(P, *self.c0)
            k = 1.0 / math.sqrt(abs(np.linalg.det(J)))
            self.Hn = np.array([[k, 0, -k * X0[0]], [0, k, -k * X0[1]], [0, 0, 1.0]]) @ P
            X, Y = _apply_h3(self.Hn, self.c0[0] + self.px, self.c0[1] + self.py)
            self.px, self.py = X, Y   # the samples' plane coordinates (key centre at 0)
            # template gradient in plane coordinates: (dx/dX)^T grad_x T at each sample
            Rm = np.linalg.inv(self.Hn)
            wz = Rm[2, 0] * X + Rm[2, 1] * Y + Rm[2, 2]
            xs, ys = self.c0[0] + xx.ravel()[inside], self.c0[1] + yy.ravel()[inside]
            dxdX = (Rm[0, 0] - xs * Rm[2, 0]) / wz
            dxdY = (Rm[0, 1] - xs * Rm[2, 1]) / wz
            dydX = (Rm[1, 0] - ys * Rm[2, 0]) / wz
            dydY = (Rm[1, 1] - ys * Rm[2, 1]) / wz
            self.gx_s, self.gy_s = (dxdX * self.gx_s + dydX * self.gy_s,
                                    dxdY * self.gx_s + dydY * self.gy_s)
        self.R = np.linalg.inv(self.Hn)

    def to_plane(self, u: float, v: float) -> tuple[float, float]:
        """Image canvas px -> the alignment's plane coordinates."""
        if not self.plane:
            return float(u), float(v)
        X, Y = _apply_h3(self.Hn, u, v)
        return float(X), float(Y)

    def to_image(self, X: float, Y: float) -> tuple[float, float]:
        """The alignment's plane coordinates -> image canvas px."""
        if not self.plane:
            return float(X), float(Y)
        u, v = _apply_h3(self.R, X, Y)
        return float(u), float(v)

    def image_shape(self) -> np.ndarray:
        """The current shape as seen in the image: the Jacobian (2, 2) at the key centre of the
        map from key-frame image offsets to the current image (``shape`` itself without a
        plane)."""
        if not self.plane:
            return self.shape
        X, Y = self.to_plane(*self.at)
        W = np.array([[self.shape[0, 0], self.shape[0, 1], X],
                      [self.shape[1, 0], self.shape[1, 1], Y], [0, 0, 1.0]])
        return _homography_jacobian(self.R @ W @ self.Hn, *self.c0)

    @staticmethod
    def _normalise_pts(values: np.ndarray) -> np.ndarray:
        d = values - values.mean()
        return d / (float(np.sqrt((d * d).mean())) or 1.0)

    def warped_key(self) -> np.ndarray:
        """The key-frame template seen through the current shape: ``S(y) = T(shape^-1 y)``,
        sampled from the key frame's wider neighbourhood (so shrinking adds no border)."""
        import cv2

        Ainv = np.linalg.inv(self.image_shape())
        cs = (self.key_source.shape[0] - 1) / 2.0
        c = np.array([self.half, self.half])
        M = np.hstack([Ainv, (np.array([cs, cs]) - Ainv @ c)[:, None]])
        return cv2.warpAffine(self.key_source, M, (self.size, self.size),
                              flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                              borderMode=cv2.BORDER_REPLICATE)

    def set_current(self, patch: np.ndarray) -> None:
        """Replace the search template (and its reduced copy for the coarse search)."""
        import cv2

        self.current = patch.astype(np.float32)
        if self.level:
            f = 2 ** self.level
            n = max(3, self.size // f)
            self.current_small = cv2.resize(self.current, (n, n), interpolation=cv2.INTER_AREA)

    def _normalise(self, patch: np.ndarray) -> np.ndarray:
        w = self.window
        m = float((patch * w).sum() / w.sum())
        d = patch - m
        s = math.sqrt(float((d * d * w).sum() / w.sum())) or 1.0
        return d / s


def _apply_h3(H: np.ndarray, u, v):
    """Apply a homography (3, 3) to points (scalars or arrays)."""
    w = H[2, 0] * u + H[2, 1] * v + H[2, 2]
    return (H[0, 0] * u + H[0, 1] * v + H[0, 2]) / w, (H[1, 0] * u + H[1, 1] * v + H[1, 2]) / w


def _homography_jacobian(H: np.ndarray, u: float, v: float) -> np.ndarray:
    """The Jacobian (2, 2) of the homography ``H`` at (u, v)."""
    x, y = _apply_h3(H, u, v)
    w = H[2, 0] * u + H[2, 1] * v + H[2, 2]
    return np.array([[H[0, 0] - x * H[2, 0], H[0, 1] - x * H[2, 1]],
                     [H[1, 0] - y * H[2, 0], H[1, 1] - y * H[2, 1]]]) / w


# --------------------------------------------------------------------------------------
# Sub-pixel peak fits on the score map


def quadratic_peak(score: np.ndarray, iy: int, ix: int) -> tuple[float, float]:
    """Sub-pixel peak offset (dx, dy) from a least-squares 2-D quadratic on the 3x3 neighbourhood.

    Returns (0, 0) at the edge of the score map (no neighbourhood to fit) or when the fit has
    no maximum; offsets are clipped to half a pixel.
    """
    h, w = score.shape
    if iy < 1 or ix < 1 or iy > h - 2 or ix > w - 2:
        return 0.0, 0.0
    z = score[iy - 1:iy + 2, ix - 1:ix + 2].tolist()   # plain floats: 9 values, no numpy overhead
    col = [z[0][j] + z[1][j] + z[2][j] for j in range(3)]
    row = [sum(z[i]) for i in range(3)]
    # f = a + b x + c y + d x^2 + e x y + f y^2 on x, y in {-1, 0, 1}
    b = (col[2] - col[0]) / 6.0
    c = (row[2] - row[0]) / 6.0
    d = (col[0] + col[2]) / 6.0 - col[1] / 3.0
    f = (row[0] + row[2]) / 6.0 - row[1] / 3.0
    e = (z[2][2] + z[0][0] - z[0][2] - z[2][0]) / 4.0
    det = 4 * d * f - e * e
    if det <= 0 or d >= 0:
        return 0.0, 0.0
    dx = (e * c - 2 * f * b) / det
    dy = (e * b - 2 * d * c) / det
    return min(max(dx, -0.5), 0.5), min(max(dy, -0.5), 0.5)


def gaussian_peak(score: np.ndarray, iy: int, ix: int) -> tuple[float, float]:
    """Sub-pixel peak offset (dx, dy) from separable 3-point Gaussian fits (log-parabola)."""
    h, w = score.shape
    if iy < 1 or ix < 1 or iy > h - 2 or ix > w - 2:
        return 0.0, 0.0
    eps = 1e-6
    z = np.log(np.clip(score[iy - 1:iy + 2, ix - 1:ix + 2].astype(np.float64), eps, None))

    def one(lm: float, c0: float, rp: float) -> float:
        den = lm - 2 * c0 + rp
        return 0.0 if den >= 0 else float(np.clip(0.5 * (lm - rp) / den, -0.5, 0.5))

    return one(z[1, 0], z[1, 1], z[1, 2]), one(z[0, 1], z[1, 1], z[2, 1])


# --------------------------------------------------------------------------------------
# The tracker


def _image_size(gray: np.ndarray, lens: "Lens | None") -> tuple[int, int]:
    """(width, height) of the image the search runs in (the undistorted canvas with a lens)."""
    return lens.ideal_size if lens is not None else (gray.shape[1], gray.shape[0])


def _search_window(u: float, v: float, radius: float, half: int, w: int,
                   h: int) -> tuple[int, int, int, int]:
    """Pixel box ``(x0, y0, x1, y1)`` holding every template placement (half-size ``half``)
    within ``radius`` of ``(u, v)``, clipped to a ``w`` x ``h`` image."""
    r = int(math.ceil(radius))
    return (max(int(round(u)) - r - half, 0), max(int(round(v)) - r - half, 0),
            min(int(round(u)) + r + half + 1, w), min(int(round(v)) + r + half + 1, h))


def _region(gray: np.ndarray, lens: "Lens | None", x0: int, y0: int, x1: int,
            y1: int) -> np.ndarray:
    """The box ``[y0:y1, x0:x1]`` of the (undistorted, with a lens) image as float32."""
    if lens is not None:
        return lens.region(gray, x0, y0, x1, y1)
    return gray[y0:y1, x0:x1].astype(np.float32)


def _search(gray: np.ndarray, tmpl: Template, u: float, v: float, radius: float,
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
        coarse = _search_coarse(gray, tmpl, u, v, radius, lens)
        if coarse is None:
            return None
        u, v = coarse
        radius = f + 1

    w, h = _image_size(gray, lens)
    half = int(tmpl.half)
    x0, y0, x1, y1 = _search_window(u, v, radius, half, w, h)
    if x1 - x0 < tmpl.size or y1 - y0 < tmpl.size:
        return None
    region = _region(gray, lens, x0, y0, x1, y1)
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
        near = _region(gray, lens, bx0, by0, bx0 + tmpl.size + 4, by0 + tmpl.size + 4)
        masked = cv2.matchTemplate(near, tmpl.current, cv2.TM_CCOEFF_NORMED, mask=tmpl.mask)
        masked[~np.isfinite(masked)] = 0.0
        _, peak, _, (jx, jy) = cv2.minMaxLoc(masked)
        dx, dy = quadratic_peak(masked, jy, jx)
        return bx0 + jx + half + dx, by0 + jy + half + dy, float(np.clip(peak, 0.0, 1.0))
    dx, dy = quadratic_peak(score, iy, ix)
    return cx + dx, cy + dy, float(np.clip(peak, 0.0, 1.0))


def _search_coarse(gray: np.ndarray, tmpl: Template, u: float, v: float, radius: float,
                   lens: Lens | None) -> tuple[float, float] | None:
    """Integer-level peak of the search on the image reduced by ``2**tmpl.level``."""
    import cv2

    f = 2 ** tmpl.level
    w, h = _image_size(gray, lens)
    half = int(tmpl.half)
    x0, y0, x1, y1 = _search_window(u, v, radius, half, w, h)
    nx, ny = (x1 - x0) // f, (y1 - y0) // f
    n = tmpl.current_small.shape[0]
    if nx < n or ny < n:
        return None
    x1, y1 = x0 + nx * f, y0 + ny * f
    region = _region(gray, lens, x0, y0, x1, y1)
    small = cv2.resize(region, (nx, ny), interpolation=cv2.INTER_AREA)
    score = cv2.matchTemplate(small, tmpl.current_small, cv2.TM_CCOEFF_NORMED)
    _, peak, _, (ix, iy) = cv2.minMaxLoc(score)
    if not np.isfinite(peak):
        return None
    # centre of the small template's footprint, back in full-size pixels
    return x0 + (ix + n / 2.0) * f - 0.5, y0 + (iy + n / 2.0) * f - 0.5


def _search_score_map(gray: np.ndarray, tmpl: Template, u: float, v: float,
                      lens: Lens | None = None):
    """The 3x3-capable score map around an integer position (for the Gaussian peak fit)."""
    import cv2

    size = tmpl.size + 4
    region = _patch(gray, size, round(u), round(v), lens)
    return cv2.matchTemplate(region, tmpl.current, cv2.TM_CCOEFF_NORMED)


# The Lucas-Kanade loop compiled with numba: numpy's per-call overhead on a few hundred
# points dominated the per-frame cost; compiled, one alignment takes tens of microseconds.
# Module-level functions so that numba's on-disk cache is reused by every stage process.
@numba.njit(cache=True)
def _bilinear(img, x, y):
    h, w = img.shape
    x = min(max(x, 0.0), w - 1.000001)
    y = min(max(y, 0.0), h - 1.000001)
    x0 = int(x)
    y0 = int(y)
    fx = x - x0
    fy = y - y0
    return ((1 - fy) * ((1 - fx) * img[y0, x0] + fx * img[y0, x0 + 1])
            + fy * ((1 - fx) * img[y0 + 1, x0] + fx * img[y0 + 1, x0 + 1]))

@numba.njit(cache=True)
def _lk_loop(img, mapx, mapy, use_map, R, px, py, key, gx, gy, u, v, A, iterations, tol, model):
    """Inverse-compositional LK of the warp ``W(X) = A X + (u, v)`` in the plane coordinates
    ``X`` of the samples; a sample is read in the image at ``R W(X)`` (``R``, 3x3: plane ->
    image canvas, a homography; the identity aligns in the image itself).

    ``model``: 0 translation, 1 per-axis scale, 2 similarity, 3 affine.
    """
    n_par = (2, 4, 4, 6)[model]
    n = px.shape[0]
    vals = np.empty(n)
    err = np.empty(n)
    wts = np.ones(n)
    J = np.empty((n, n_par))
    for k in range(n):
        J[k, 0] = gx[k]
        J[k, 1] = gy[k]
        if model == 3:
            J[k, 2] = gx[k] * px[k]
            J[k, 3] = gx[k] * py[k]
            J[k, 4] = gy[k] * px[k]
            J[k, 5] = gy[k] * py[k]
        elif model == 2:
            J[k, 2] = gx[k] * px[k] + gy[k] * py[k]
            J[k, 3] = -gx[k] * py[k] + gy[k] * px[k]
        elif model == 1:
            J[k, 2] = gx[k] * px[k]
            J[k, 3] = gy[k] * py[k]
    a11, a12, a21, a22 = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    converged = False
    for it in range(iterations):
        m = 0.0
        for k in range(n):   # sample the warped template footprint, normalise
            X = u + a11 * px[k] + a12 * py[k]
            Y = v + a21 * px[k] + a22 * py[k]
            wz = R[2, 0] * X + R[2, 1] * Y + R[2, 2]
            x = (R[0, 0] * X + R[0, 1] * Y + R[0, 2]) / wz
            y = (R[1, 0] * X + R[1, 1] * Y + R[1, 2]) / wz
            if use_map:
                x, y = _bilinear(mapx, x, y), _bilinear(mapy, x, y)
            vals[k] = _bilinear(img, x, y)
            m += vals[k]
        m /= n
        var = 0.0
        for k in range(n):
            var += (vals[k] - m) ** 2
        sd = np.sqrt(var / n)
        if sd <= 0:
            break
        for k in range(n):
            err[k] = (vals[k] - m) / sd - key[k]
        if it == 2 or it == 4:   # Tukey weights once roughly aligned
            scale = 1.4826 * np.median(np.abs(err)) + 1e-3
            c = 4.685 * scale
            for k in range(n):
                r = 1.0 - (err[k] / c) ** 2
                wts[k] = r * r if r > 0 else 0.0
        H = np.zeros((n_par, n_par))
        b = np.zeros(n_par)
        for k in range(n):
            for i in range(n_par):
                wj = wts[k] * J[k, i]
                b[i] += wj * err[k]
                for j in range(i, n_par):
                    H[i, j] += wj * J[k, j]
        for i in range(n_par):
            for j in range(i):
                H[i, j] = H[j, i]
        if np.linalg.cond(H) > 1e10:
            break
        d = np.linalg.solve(H, b)
        if model == 3:
            m11, m12, m21, m22 = 1 + d[2], d[3], d[4], 1 + d[5]
        elif model == 2:
            m11, m12, m21, m22 = 1 + d[2], -d[3], d[3], 1 + d[2]
        elif model == 1:
            m11, m12, m21, m22 = 1 + d[2], 0.0, 0.0, 1 + d[3]
        else:
            m11, m12, m21, m22 = 1.0, 0.0, 0.0, 1.0
        det = m11 * m22 - m12 * m21
        if abs(det) < 1e-6:
            break
        i11, i12, i21, i22 = m22 / det, -m12 / det, -m21 / det, m11 / det
        # W <- W o dW^-1: A <- A M^-1, p <- p - A M^-1 d
        b11 = a11 * i11 + a12 * i21
        b12 = a11 * i12 + a12 * i22
        b21 = a21 * i11 + a22 * i21
        b22 = a21 * i12 + a22 * i22
        du = b11 * d[0] + b12 * d[1]
        dv = b21 * d[0] + b22 * d[1]
        a11, a12, a21, a22 = b11, b12, b21, b22
        u -= du
        v -= dv
        if du * du + dv * dv < tol * tol and it >= 4:
            converged = True
            break
    A2 = np.empty((2, 2))
    A2[0, 0], A2[0, 1], A2[1, 0], A2[1, 1] = a11, a12, a21, a22
    return u, v, A2, converged



def _lk_kernel():
    return _lk_loop


_NO_MAP = np.zeros((2, 2), np.float32)


def refine_lk(gray: np.ndarray, tmpl: Template, u: float, v: float, *, iterations: int,
              lens: Lens, shape: np.ndarray | None = None, model: str = "affine"
              ) -> tuple[float, float, np.ndarray, bool]:
    """Align the key-frame template to the image near (u, v).

    Inverse-compositional Lucas-Kanade of the warp ``X -> shape @ X + t`` (affine, 6
    parameters, so the marker may shrink, grow and flatten; similarity, per-axis scale or
    translation only) on mean/variance-normalised samples (gain and bias changes of the
    lighting do not bias it), at the template's sample points, with Tukey weights on the
    residuals from the third iteration on (pixels covered by an occluder stop counting).
    ``X`` are the samples' coordinates in the marker's plane when the template has one
    (:attr:`Template.plane`, from the calibration homography), so the perspective of the
    view is exact; otherwise image pixels. With a lens model the samples are taken in the
    ideal image through the look-up map.

    Parameters
    ----------
    u, v : float
        Starting centre, px (image canvas).
    shape : ndarray (2, 2), optional
        Starting shape of the warp (the last frame's); identity by default.

    Returns
    -------
    (u_px, v_px, shape, converged)
        The key template's centre (the marked point) in this frame (image canvas, px), and
        the warp's shape (in the plane coordinates).
    """
    lk = _lk_kernel()
    if lens.distorted:
        mapx, mapy, use_map = lens.mapx, lens.mapy, True
    else:
        mapx, mapy, use_map = _NO_MAP, _NO_MAP, False
    A = np.eye(2) if shape is None else np.asarray(shape, np.float64)
    X, Y = tmpl.to_plane(u, v)
    X1, Y1, A1, ok = lk(gray, mapx, mapy, use_map, tmpl.R, tmpl.px, tmpl.py, tmpl.key_s,
                        tmpl.gx_s, tmpl.gy_s, X, Y, A, int(iterations), _LK_STEP_TOL_PX,
                        _LK_MODELS[model])
    u1, v1 = tmpl.to_image(X1, Y1)
    return u1, v1, A1, bool(ok)


def refine_centroid(gray: np.ndarray, tmpl: Template, u: float, v: float, *,
                    iterations: int = 3, lens: Lens | None = None) -> tuple[float, float]:
    """Centroid of the marker's contrast against its surround, within the marker's radius.

    Weights are ``|I - I_ring_mean|`` inside ``radius_px + 1`` of the current estimate,
    iterated a few times so the window re-centres.
    """
    r = tmpl.radius_px + 1.0
    for _ in range(iterations):
        p = _patch(gray, tmpl.size, u, v, lens)
        rr = np.hypot(tmpl.xx, tmpl.yy)
        inner = np.clip(r - rr + 0.5, 0, 1)
        ring = (rr > r + 1) & (rr < r + 3)
        ref = float(p[ring].mean()) if ring.any() else float(p.mean())
        wgt = np.abs(p - ref) * inner
        s = float(wgt.sum())
        if s <= 0:
            break
        u += float((wgt * tmpl.xx).sum() / s)
        v += float((wgt * tmpl.yy).sum() / s)
    return u, v


def snap_to_symmetry_centre(gray: np.ndarray, u: float, v: float, radius_px: float, *,
                            lens: Lens, iterations: int = 20) -> tuple[float, float, bool]:
    """The centre of point symmetry of the marker near a click (u, v).

    A round marker (a disc in a ring, a ball) is point-symmetric about its centre:
    ``I(c + x) = I(c - x)``. Gauss-Newton on ``sum w (I(c + x) - I(c - x))^2`` over a disc of
    radius ``1.6 * radius_px`` (the marker and its ring), with Tukey weights, finds ``c`` to a
    few hundredths of a pixel from a click within about a radius. It fails (returns the click,
    False) when it wanders further than half a radius: the marker is not symmetric.
    """
    import cv2

    half = max(3, int(math.ceil(1.6 * radius_px)))
    n = 2 * half + 1
    yy, xx = np.mgrid[0:n, 0:n] - half
    win = (np.hypot(xx, yy) <= half).astype(np.float64)
    cu, cv = float(u), float(v)
    ok = False
    w = win
    for it in range(iterations):
        q = lens.patch(gray, n + 2, cu, cv).astype(np.float64)
        gx = (q[1:-1, 2:] - q[1:-1, :-2]) / 2.0
        gy = (q[2:, 1:-1] - q[:-2, 1:-1]) / 2.0
        q = q[1:-1, 1:-1]
        e = q - q[::-1, ::-1]
        jx = gx - gx[::-1, ::-1]
        jy = gy - gy[::-1, ::-1]
        if it >= 3:
            sc = 1.4826 * float(np.median(np.abs(e[win > 0]))) + 1e-6
            r = np.clip(1 - (e / (4.685 * sc)) ** 2, 0, None)
            w = win * r * r
        h11, h12, h22 = (w * jx * jx).sum(), (w * jx * jy).sum(), (w * jy * jy).sum()
        b1, b2 = (w * jx * e).sum(), (w * jy * e).sum()
        det = h11 * h22 - h12 * h12
        if det <= 1e-12:
            break
        du = -(h22 * b1 - h12 * b2) / det
        dv = -(h11 * b2 - h12 * b1) / det
        cu, cv = cu + du, cv + dv
        if du * du + dv * dv < 1e-8:
            ok = True
            break
    if not ok or math.hypot(cu - u, cv - v) > 0.5 * radius_px:
        return float(u), float(v), False
    return cu, cv, True


def update_template(tmpl: Template, score: float, params: TrackingParams) -> None:
    """The template policy, in one place.

    The *search* template is always the key-frame template, possibly warped by the marker's
    current shape (``tmpl.shape``, the affine part found by the sub-pixel alignment); no
    pixel of a later frame ever enters it, so errors cannot accumulate and the track cannot
    drift (unlike Tracker's AutoTracker, whose template evolves 20 % a frame from the
    previous one).

    * ``score >= template_update_high`` (good match): keep the search template; it fits.
    * ``template_update_low <= score < template_update_high`` (fair match): the marker's
      appearance has changed (perspective, distance), so the search template is re-made from
      the key-frame template warped to the current shape (Kinovea's rule: update on fair
      matches only).
    * ``score < template_update_low`` (poor match: occlusion, motion blur, a reflection):
      keep the template, and (in :func:`track_step`) keep the previous shape, so an occluder
      is never learned.
    """
    if params.template_update_low <= score < params.template_update_high:
        tmpl.set_current(tmpl.warped_key())


def track_step(gray: np.ndarray, tmpl: Template, u_pred: float, v_pred: float,
               radius_px: float, params: TrackingParams, lens: Lens | None = None, *,
               after_loss: bool = False, gate_px: float = math.inf) -> StepResult:
    """Find the marker in one frame.

    Parameters
    ----------
    gray : ndarray, shape (H, W), float32
        The frame in grey levels.
    tmpl : Template
        The appearance model (its search template may be updated by the caller).
    u_pred, v_pred : float
        Predicted centre, px.
    radius_px : float
        Search half-size around the prediction, px.
    after_loss : bool
        The previous frame was lost: the match must reach ``reacquire_score``.
    gate_px : float
        Motion gate: a match further than this from the prediction is lost unless it reaches
        ``far_match_score``.

    Returns
    -------
    StepResult
        Lost (``ok=False``, NaN centre) when the score is below ``lost_score`` or the search
        window does not fit in the image; a lost frame is data, never an exception.
    """
    if lens is None:
        lens = Lens((gray.shape[1], gray.shape[0]))
    w, h = lens.ideal_size
    u_pred = float(np.clip(u_pred, 0, w - 1))
    v_pred = float(np.clip(v_pred, 0, h - 1))
    found = _search(gray, tmpl, u_pred, v_pred, radius_px, lens)
    if found is None:
        return StepResult(math.nan, math.nan, 0.0, False)
    u, v, score = found
    if score < (params.reacquire_score if after_loss else params.lost_score):
        return StepResult(math.nan, math.nan, score, False)
    if math.hypot(u - u_pred, v - v_pred) > gate_px and score < params.far_match_score:
        return StepResult(math.nan, math.nan, score, False)
    if params.subpixel == "lk":
        # On a poor match (part of the marker hidden) the shape is not re-estimated: the
        # occluder would pull it; only the position is aligned, with the last good shape.
        poor = score < params.template_update_low
        model = "translation" if poor else params.lk_model
        affine = model != "translation"
        u1, v1, A, _ = refine_lk(gray, tmpl, u, v, iterations=params.lk_iterations, lens=lens,
                                 shape=tmpl.shape, model=model)
        if math.hypot(u1 - u, v1 - v) <= params.lk_max_shift_px:
            u, v = u1, v1
            sv = np.linalg.svd(A, compute_uv=False)
            plausible = sv[-1] > 1.0 / _MAX_SHAPE_CHANGE and sv[0] < _MAX_SHAPE_CHANGE
            if affine and plausible and score >= params.template_update_low:
                tmpl.shape = A
                tmpl.at = (u, v)
    elif params.subpixel == "gaussian":
        iu, iv = round(u), round(v)
        smap = _search_score_map(gray, tmpl, iu, iv, lens)
        _, _, _, (ix, iy) = __import__("cv2").minMaxLoc(smap)
        dx, dy = gaussian_peak(smap, iy, ix)
        u = iu + (ix - (smap.shape[1] - 1) / 2.0) + dx
        v = iv + (iy - (smap.shape[0] - 1) / 2.0) + dy
    elif params.subpixel == "centroid":
        u, v = refine_centroid(gray, tmpl, u, v, lens=lens)
    if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
        return StepResult(math.nan, math.nan, score, False)
    return StepResult(float(u), float(v), score, True)


class _Predictor:
    """Constant-velocity prediction from the last two found positions (px per frame)."""

    def __init__(self, frame: int, u: float, v: float):
        self.hist: list[tuple[int, float, float]] = [(frame, u, v)]
        self.lost_since_found = False

    def found(self, frame: int, u: float, v: float) -> None:
        self.hist = (self.hist + [(frame, u, v)])[-2:]
        self.lost_since_found = False

    def lost(self) -> None:
        self.lost_since_found = True

    def gate_px(self, frame: int, marker_radius_px: float, params: TrackingParams) -> float:
        """Largest plausible distance (px) of the marker from the prediction at ``frame``."""
        if len(self.hist) < 2:
            return math.inf          # no motion known yet: the widened search decides
        n_missed = max(abs(frame - self.hist[-1][0]) - 1, 0)
        return marker_radius_px * (params.jump_gate_radii + params.jump_gate_growth_radii * n_missed)

    def predict(self, frame: int, params: TrackingParams) -> tuple[float, float, float]:
        """(u, v, search radius) for ``frame``."""
        f1, u1, v1 = self.hist[-1]
        if len(self.hist) < 2:
            return u1, v1, params.reacquire_radius_px
        f0, u0, v0 = self.hist[-2]
        k = (frame - f1) / (f1 - f0)
        u, v = u1 + (u1 - u0) * k, v1 + (v1 - v0) * k
        radius = params.reacquire_radius_px if self.lost_since_found else params.search_radius_px
        return u, v, radius


def _template_size(radius_px: float, params: TrackingParams) -> int:
    half = max(3, int(math.ceil(params.template_scale * radius_px)))
    return 2 * half + 1


class _Progress:
    """A one-line progress bar on stderr for long videos (no dependency)."""

    def __init__(self, total: int | None, enabled: bool, stream=sys.stderr):
        self.total, self.enabled, self.stream = total, enabled and bool(total), stream
        self.n, self.t0, self.last = 0, time.perf_counter(), 0.0

    def tick(self) -> None:
        self.n += 1
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self.last < 0.5 and self.n < self.total:
            return
        self.last = now
        frac = min(self.n / self.total, 1.0)
        bar = "#" * int(30 * frac)
        fps = self.n / max(now - self.t0, 1e-9)
        self.stream.write(f"\rtracking [{bar:<30}] {self.n}/{self.total} frames {fps:7.0f} fps")
        self.stream.flush()

    def close(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def track_frames(frames: Iterable[tuple[int, float, np.ndarray]], marker: Marker,
                 params: TrackingParams, *, n_frames: int | None = None,
                 camera_matrix=None, dist_coeffs=None, plane_homography=None) -> pd.DataFrame:
    """Track the marker through a sequence of frames.

    Parameters
    ----------
    frames : iterable of (frame_index, t_video_s, bgr)
        As yielded by :func:`pipeline.video.iter_frames`, in order from frame 0.
    marker : Marker
        The marked point in its key frame (raw pixels).
    params : TrackingParams
    n_frames : int, optional
        Number of frames (for the progress bar).
    camera_matrix : array (3, 3), optional
    dist_coeffs : array (4..8,), optional
        The lens model of ``calibration``; when both are given the marker is tracked in the
        undistorted image (see :class:`Lens`); positions are always reported in raw pixels.
    plane_homography : array (3, 3), optional
        Ideal (undistorted) pixel -> the marker's plane (``Calibration.H`` of a homography
        calibration). With ``params.lk_plane`` the sub-pixel alignment runs in that plane
        (see :class:`Template`), which models the view's perspective exactly.

    Returns
    -------
    DataFrame
        ``frame, t_video_s, u_px, v_px, score, lost`` (track.csv), one row per frame; lost
        frames have NaN ``u_px, v_px``.

    Raises
    ------
    PipelineError
        If the marker's centre is outside the image (key ``marker.center_px``) or the video
        ends before ``marker.frame`` (key ``marker.frame``).
    """
    rows: dict[int, tuple[float, float, float, float, bool]] = {}
    before: list[tuple[int, float, np.ndarray]] = []  # grey frames before the key frame
    tmpl: Template | None = None
    lens: Lens | None = None
    progress = _Progress(n_frames, n_frames is not None and n_frames >= params.progress_min_frames)
    t0 = time.perf_counter()
    n_seen = 0

    def run(i: int, t: float, gray: np.ndarray, p: _Predictor) -> None:
        u, v, radius = p.predict(i, params)
        res = track_step(gray, tmpl, u, v, radius, params, lens, after_loss=p.lost_since_found,
                         gate_px=p.gate_px(i, tmpl.radius_px, params))
        if res.ok:
            p.found(i, res.u_px, res.v_px)
            update_template(tmpl, res.score, params)
        else:
            p.lost()
        rows[i] = (t, res.u_px, res.v_px, res.score, not res.ok)

    for i, t, bgr in frames:
        n_seen += 1
        gray = to_gray(bgr)
        if i < marker.frame:
            before.append((i, t, gray))
        elif i == marker.frame:
            h, w = gray.shape
            if not (0 <= marker.u_px <= w - 1 and 0 <= marker.v_px <= h - 1):
                raise PipelineError(f"the marker centre ({marker.u_px}, {marker.v_px}) is outside "
                                    f"the {w}x{h} image; expected 0 <= u <= {w - 1}, "
                                    f"0 <= v <= {h - 1}", key="marker.center_px")
            lens = Lens((w, h), camera_matrix, dist_coeffs)
            u0, v0 = lens.to_ideal(marker.u_px, marker.v_px)
            if params.snap_start:
                u1, v1, snapped = snap_to_symmetry_centre(gray, u0, v0, marker.radius_px,
                                                          lens=lens)
                log.info("marker click (%.2f, %.2f) %s", marker.u_px, marker.v_px,
                         f"snapped to the marker's centre of symmetry, moved "
                         f"{math.hypot(u1 - u0, v1 - v0):.3f} px" if snapped else
                         "kept (no centre of symmetry found near it)")
                u0, v0 = u1, v1
            size = _template_size(marker.radius_px, params)
            key_patch = _patch(gray, size, u0, v0, lens)
            contrast = float(np.std(key_patch))
            if contrast < params.min_template_contrast:
                raise PipelineError(
                    f"no marker at ({marker.u_px}, {marker.v_px}) in frame {marker.frame}: the "
                    f"patch there is featureless (grey-level spread {contrast:.1f}, expected >= "
                    f"{params.min_template_contrast:g}); check marker.center_px and marker.frame "
                    f"against the video (python -m pipeline.frame)", key="marker.center_px")
            plane = None
            if plane_homography is not None and params.lk_plane:
                m = lens.m   # canvas -> ideal pixels -> plane
                plane = np.asarray(plane_homography, float) @ np.array(
                    [[1.0, 0, -m], [0, 1.0, -m], [0, 0, 1.0]])
            source = _patch(gray, 2 * size + 1, u0, v0, lens)

            def key_template() -> Template:
                return Template(key_patch, marker.radius_px, source, centre_px=(u0, v0),
                                plane=plane)

            tmpl = key_template()
            rows[i] = (t, u0, v0, 1.0, False)
            pred = _Predictor(i, u0, v0)
            back = _Predictor(i, u0, v0)
            if before:
                for j, tj, gj in reversed(before):   # frames before the key frame: backwards
                    run(j, tj, gj, back)
                # The backward pass reshaped the template towards the first frame; the forward
                # pass starts again from the key frame's own template.
                tmpl = key_template()
            before.clear()
        else:
            run(i, t, gray, pred)
        progress.tick()
    progress.close()
    if tmpl is None:
        raise PipelineError(f"the video has only {n_seen} frames, so the marker's frame "
                            f"{marker.frame} does not exist", key="marker.frame")
    dt = time.perf_counter() - t0
    idx = sorted(rows)
    data = np.array([rows[i] for i in idx], dtype=float)
    u_raw, v_raw = lens.to_raw(data[:, 1], data[:, 2])
    key = idx.index(marker.frame)
    if not params.snap_start:
        u_raw[key], v_raw[key] = marker.u_px, marker.v_px   # the user's click, exactly
    track = pd.DataFrame({
        "frame": np.asarray(idx, dtype=int),
        "t_video_s": data[:, 0],
        "u_px": u_raw,
        "v_px": v_raw,
        "score": data[:, 3],
        "lost": data[:, 4].astype(bool),
    })
    log.info("tracked %d frames in %.2f s (%.0f frames/s, decoding included); %d lost",
             len(track), dt, len(track) / max(dt, 1e-9), int(track["lost"].sum()))
    return track


def prefetch(iterator: Iterator, depth: int = 16) -> Iterator:
    """Run ``iterator`` (frame decoding) in a background thread, ``depth`` items ahead.

    OpenCV releases the GIL while decoding, so decoding and tracking overlap on two cores.
    Exceptions of the producer are re-raised in the consumer.
    """
    q: queue.Queue = queue.Queue(maxsize=depth)
    done = object()
    stop = threading.Event()

    def produce() -> None:
        try:
            for item in iterator:
                if stop.is_set():
                    return
                q.put(item)
            q.put(done)
        except BaseException as exc:  # handed to the consumer
            q.put(exc)

    th = threading.Thread(target=produce, daemon=True)
    th.start()
    try:
        while True:
            item = q.get()
            if item is done:
                break
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        while th.is_alive():   # drain so the producer can finish
            try:
                q.get_nowait()
            except queue.Empty:
                th.join(timeout=0.05)


def track_video(path, marker: Marker, params: TrackingParams, *,
                fps_override: float | None = None, camera_matrix=None,
                dist_coeffs=None, plane_homography=None) -> pd.DataFrame:
    """Decode ``path`` (in a background thread) and track the marker (:func:`track_frames`)."""
    from pipeline.video import iter_frames, probe_video

    info = probe_video(path, fps_override)
    return track_frames(prefetch(iter_frames(path, fps_override)), marker, params,
                        n_frames=info.n_frames, camera_matrix=camera_matrix,
                        dist_coeffs=dist_coeffs, plane_homography=plane_homography)


def to_tracker_text(track: pd.DataFrame, *, width: int, height: int,
                    name: str = "slipstudy marker") -> str:
    """Our track as delimited text that Tracker imports as a data track.

    Tracker's data-track format: an optional first line with the track's name, then a header
    row of column names (``t``, ``x``, ``y``), then one tab-separated row per step. Positions
    are in Tracker's *default* coordinate system of the video (origin at the image centre,
    y up, 1 unit = 1 pixel), so the imported track lies on the marker in a fresh Tracker tab.
    Tracker's image positions put pixel corners on integers (pixel centres at ``+0.5``);
    ours (OpenCV's) put pixel centres on integers. Lost frames are left out (no invented
    positions); ``frame`` and ``score`` columns follow for reference.
    """
    ok = ~track["lost"].astype(bool)
    t = track.loc[ok, "t_video_s"].to_numpy(float)
    x = track.loc[ok, "u_px"].to_numpy(float) + 0.5 - width / 2.0
    y = height / 2.0 - (track.loc[ok, "v_px"].to_numpy(float) + 0.5)
    lines = [name, "t\tx\ty\tframe\tscore"]
    for ti, xi, yi, fi, si in zip(t, x, y, track.loc[ok, "frame"], track.loc[ok, "score"]):
        lines.append(f"{ti:.6f}\t{xi:.4f}\t{yi:.4f}\t{int(fi)}\t{si:.4f}")
    return "\n".join(lines) + "\n"


def _plane_of(meta: dict, drive: str | None, meta_path) -> np.ndarray | None:
    """The calibration's homography (ideal px -> the marker's plane), or None for a scale
    stick or no calibration (the alignment then runs in the image)."""
    if not meta.get("calibration"):
        return None
    from pipeline.calibration import calibration_from_meta

    cal = calibration_from_meta(meta, drive=drive, file=meta_path)
    return cal.H if cal.kind == "homography" else None


def main(argv: Sequence[str] | None = None) -> None:
    from pipeline.config import read_yaml
    from pipeline.io import atomic_path, write_csv
    from pipeline.video import probe_video

    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--video", required=True)
    parser.add_argument("--out-track", required=True)
    parser.add_argument("--out-tracker-text", required=True)
    args = parser.parse_args(argv)
    try:
        meta = read_yaml(args.meta)
        params = TrackingParams.from_config(args.params.get("tracking"))
        marker = Marker.from_meta(meta)
        fps = (meta.get("video") or {}).get("fps")
        info = probe_video(args.video, fps)
        try:
            cal = meta.get("calibration") or {}
            track = track_video(args.video, marker, params, fps_override=fps,
                                camera_matrix=cal.get("camera_matrix"),
                                dist_coeffs=cal.get("dist_coeffs"),
                                plane_homography=_plane_of(meta, args.drive, args.meta))
        except PipelineError as exc:
            f = args.meta if exc.key and exc.key.startswith("marker") else args.video
            raise exc.with_context(drive=args.drive, file=f) from None
    except PipelineError as exc:
        raise exc.with_context(drive=args.drive, file=args.video) from None
    write_csv(args.out_track, track)
    with atomic_path(args.out_tracker_text) as tmp:
        tmp.write_text(to_tracker_text(track, width=info.width, height=info.height,
                                       name=f"{args.drive} marker"), encoding="utf-8")


if __name__ == "__main__":
    run_stage(main, stage="track")
