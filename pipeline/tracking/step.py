"""One frame of the tracker: the search, the sub-pixel refinement, the template policy and the
constant-velocity prediction with its motion gate."""
from __future__ import annotations

import math

import numpy as np

from pipeline.tracking.lens import Lens
from pipeline.tracking.params import StepResult, TrackingParams
from pipeline.tracking.peaks import gaussian_peak
from pipeline.tracking.search import search, search_score_map
from pipeline.tracking.subpixel import refine_centroid, refine_lk
from pipeline.tracking.template import Template

_MAX_SHAPE_CHANGE = 3.0    # an affine shape scaling by more than this is implausible: kept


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
    found = search(gray, tmpl, u_pred, v_pred, radius_px, lens)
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
        # The radial model of a round mark is aligned by translation in the plane (its size
        # there is fixed; its rotation is not observable): the warp's shape stays the key
        # frame's, and the search template follows the view's perspective through ``at``.
        poor = score < params.template_update_low
        model = "translation" if poor or tmpl.radial else params.lk_model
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
            elif tmpl.radial and not poor:
                tmpl.at = (u, v)
    elif params.subpixel == "gaussian":
        iu, iv = round(u), round(v)
        smap = search_score_map(gray, tmpl, iu, iv, lens)
        _, _, _, (ix, iy) = __import__("cv2").minMaxLoc(smap)
        dx, dy = gaussian_peak(smap, iy, ix)
        u = iu + (ix - (smap.shape[1] - 1) / 2.0) + dx
        v = iv + (iy - (smap.shape[0] - 1) / 2.0) + dy
    elif params.subpixel == "centroid":
        u, v = refine_centroid(gray, tmpl, u, v, lens=lens)
    if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
        return StepResult(math.nan, math.nan, score, False)
    return StepResult(float(u), float(v), score, True)


class Predictor:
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
