"""One frame of the tracker: the search (or the whole-frame re-detection), the sub-pixel
refinement, the lost-target tests of every candidate match (:mod:`pipeline.tracking.lost`) and
the template policy. The prediction and the motion gate are :mod:`pipeline.tracking.motion`'s."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.tracking.lens import Lens
from pipeline.tracking.params import StepResult, TrackingParams
from pipeline.tracking.peaks import gaussian_peak
from pipeline.tracking.lost import appearance_score, background_score, stopped
from pipeline.tracking.search import search, search_candidates, search_score_map
from pipeline.tracking.subpixel import refine_centroid, refine_lk
from pipeline.tracking.template import Template

_MAX_SHAPE_CHANGE = 3.0    # an affine shape scaling by more than this is implausible: kept
# A peak of the square-window correlation this far below the acceptance score is not refined
# (its masked score, over the marker's circle, is rarely higher by more).
_PEAK_SLACK = 0.15
# Peaks of the square-window correlation within this of the best one may be near-equals
# (look-alikes) after refinement: they are judged together with it.
_NEAR_EQUAL_RAW = 0.1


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


@dataclass
class StepContext:
    """What the lost-target tests know of the frames before (all px, image canvas).

    Attributes
    ----------
    prev_gray : ndarray (H, W) or None
        The frame processed just before (for the background test).
    prev_uv : (float, float) or None
        Where the target was (found, or predicted when lost) in that frame.
    last_uv : (float, float) or None
        The last found position.
    expected_px : float
        The distance from ``last_uv`` the motion predicts for this frame.
    moving : bool
        The recent motion says the target is moving (the stop and background tests apply).
    prev_found : bool
        The target was found in the previous frame (at ``prev_uv``): the background test
        applies to matches further than a radius from there, whatever the motion.
    """

    prev_gray: np.ndarray | None = None
    prev_uv: tuple[float, float] | None = None
    prev_found: bool = False
    last_uv: tuple[float, float] | None = None
    expected_px: float = 0.0
    moving: bool = False


def _refine(gray: np.ndarray, tmpl: Template, u: float, v: float, score: float,
            params: TrackingParams, lens: Lens) -> tuple[float, float, np.ndarray | None, bool]:
    """Sub-pixel position of a match, the aligned shape with ``lk`` (None: keep the
    template's), and whether the template's ``at`` is to move there (a round mark's radial
    model, whose shape stays the key frame's)."""
    if params.subpixel == "lk":
        # On a poor match (part of the marker hidden) the shape is not re-estimated: the
        # occluder would pull it; only the position is aligned, with the last good shape.
        # The radial model of a round mark is aligned by translation in the plane (its size
        # there is fixed; its rotation is not observable): the warp's shape stays the key
        # frame's, and the search template follows the view's perspective through ``at``.
        poor = score < params.template_update_low
        model = "translation" if poor or tmpl.radial else params.lk_model
        u1, v1, A, _ = refine_lk(gray, tmpl, u, v, iterations=params.lk_iterations, lens=lens,
                                 shape=tmpl.shape, model=model)
        if math.hypot(u1 - u, v1 - v) > params.lk_max_shift_px:
            return u, v, None, False
        sv = np.linalg.svd(A, compute_uv=False)
        plausible = sv[-1] > 1.0 / _MAX_SHAPE_CHANGE and sv[0] < _MAX_SHAPE_CHANGE
        keep = model != "translation" and plausible and score >= params.template_update_low
        return u1, v1, (A if keep else None), bool(tmpl.radial and not poor)
    if params.subpixel == "gaussian":
        iu, iv = round(u), round(v)
        smap = search_score_map(gray, tmpl, iu, iv, lens)
        _, _, _, (ix, iy) = __import__("cv2").minMaxLoc(smap)
        dx, dy = gaussian_peak(smap, iy, ix)
        return (iu + (ix - (smap.shape[1] - 1) / 2.0) + dx,
                iv + (iy - (smap.shape[0] - 1) / 2.0) + dy, None, False)
    if params.subpixel == "centroid":
        u, v = refine_centroid(gray, tmpl, u, v, lens=lens)
    return u, v, None, False


def _judge(gray: np.ndarray, tmpl: Template, cand: tuple[float, float, float], u_pred: float,
           v_pred: float, params: TrackingParams, lens: Lens, after_loss: bool, gate_px: float,
           ctx: StepContext) -> tuple[str, float, float, tuple[np.ndarray | None, bool]]:
    """Run one candidate match through the lost-target tests, in order of cost.

    Returns ``(reason, u, v, update)``: ``reason`` is ``""`` when the candidate is the target,
    else the name of the first test it failed (:data:`LOST_REASONS`); ``update`` is
    ``(shape, move_at)`` of :func:`_refine`, for the template once the candidate is chosen.
    """
    u, v, score = cand
    if score < (params.reacquire_score if after_loss else params.lost_score):
        return "low_score", u, v, None
    if math.hypot(u - u_pred, v - v_pred) > gate_px and score < params.far_match_score:
        return "motion_gate", u, v, None
    u, v, shape, move_at = _refine(gray, tmpl, u, v, score, params, lens)
    w, h = lens.ideal_size
    if not (0 <= u <= w - 1 and 0 <= v <= h - 1):
        return "outside", u, v, None
    if ctx.moving and ctx.last_uv is not None and stopped(u, v, ctx.last_uv, ctx.expected_px,
                                                          params.stop_fraction):
        return "stopped", u, v, None
    if appearance_score(gray, tmpl, u, v, tmpl.shape if shape is None else shape,
                        lens) < params.appearance_score:
        return "appearance", u, v, None
    # Background: the matched patch was already at this place in the previous frame. A target
    # moving a radius or more per frame cannot have been; nor can a target found elsewhere.
    elsewhere = (ctx.prev_found and ctx.prev_uv is not None
                 and math.hypot(u - ctx.prev_uv[0], v - ctx.prev_uv[1]) > tmpl.radius_px)
    if ((ctx.moving or elsewhere)
            and background_score(ctx.prev_gray, gray, tmpl, u, v, lens) >= params.background_score):
        return "background", u, v, None
    return "", u, v, (shape, move_at)


def track_step(gray: np.ndarray, tmpl: Template, u_pred: float, v_pred: float,
               radius_px: float, params: TrackingParams, lens: Lens | None = None, *,
               after_loss: bool = False, gate_px: float = math.inf,
               context: StepContext | None = None) -> StepResult:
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
        Search half-size around the prediction, px; ``math.inf``: re-detection over the
        whole frame (its ``redetect_candidates`` best separate peaks, plus the best matches
        within ``gate_px`` of the prediction when that is finite).
    after_loss : bool
        The previous frame was lost: the match must reach ``reacquire_score``.
    gate_px : float
        Motion gate: a match further than this from the prediction is lost unless it reaches
        ``far_match_score``.
    context : StepContext, optional
        The previous frame and motion, for the stop and background tests (without it those
        tests are skipped).

    Returns
    -------
    StepResult
        The candidate that passes every lost-target test (:func:`_judge`; among near-equal
        scores, the one nearest the prediction), or lost (``ok=False``, NaN centre) with the
        reason the best-scoring candidate failed; a lost frame is data, never an exception.
    """
    if lens is None:
        lens = Lens((gray.shape[1], gray.shape[0]))
    ctx = context or StepContext()
    w, h = lens.ideal_size
    u_pred = float(np.clip(u_pred, 0, w - 1))
    v_pred = float(np.clip(v_pred, 0, h - 1))
    # secondary peaks far below the acceptance score are not worth refining
    floor = (params.reacquire_score if after_loss else params.lost_score) - _PEAK_SLACK
    wide = not math.isfinite(gate_px) or not math.isfinite(radius_px)

    memo: dict = {}   # the windows' score maps, computed once per frame

    def candidates(within: float) -> list[tuple[float, float, float]]:
        if params.candidates <= 1 and not wide:
            found = search(gray, tmpl, u_pred, v_pred, radius_px, lens)
            return [] if found is None else [found]
        n = params.redetect_candidates if wide else params.candidates
        out = search_candidates(gray, tmpl, lens, n, centre=(u_pred, v_pred), radius=radius_px,
                                min_score=floor, within=within, memo=memo)
        if not math.isfinite(radius_px) and math.isfinite(gate_px):
            out += search_candidates(gray, tmpl, lens, params.candidates,
                                     centre=(u_pred, v_pred),
                                     radius=max(gate_px, params.search_radius_px),
                                     min_score=floor, within=within, memo=memo)
        return sorted(out, key=lambda c: -c[2])

    def judge_all(cands):
        passed, first_reason = [], None
        for cand in cands:
            reason, u, v, shape = _judge(gray, tmpl, cand, u_pred, v_pred, params, lens,
                                         after_loss, gate_px, ctx)
            if reason:
                first_reason = first_reason or reason
                if reason == "low_score":
                    break        # sorted by score: no later candidate reaches it either
                continue
            passed.append((cand[2], u, v, shape))
        return passed, first_reason

    # First the best peak and its near-equals (look-alikes); only if none of them is the
    # target, the other peaks of the window (cheaper: in most frames one peak stands out).
    # (The first frame after the key frame, no motion known: every peak that may pass, since
    # the distance prior below may prefer a lower-scoring one near the key position.)
    first_frame = not math.isfinite(gate_px) and math.isfinite(radius_px)
    cands = candidates(math.inf if first_frame else _NEAR_EQUAL_RAW)
    if not cands:
        return StepResult(math.nan, math.nan, 0.0, False, "outside")
    passed, first_reason = judge_all(cands)
    if not passed and (wide or params.candidates > 1):
        more = [c for c in candidates(math.inf) if all(
            math.hypot(c[0] - d[0], c[1] - d[1]) > 0.5 for d in cands)]
        more_passed, _ = judge_all(more)
        passed = more_passed
    if not passed:
        return StepResult(math.nan, math.nan, cands[0][2], False, first_reason)
    # The motion gate is the prior: a match beyond it (a real sudden jump, far_match_score) is
    # taken only when no candidate within it passes. Among near-equal scores (look-alikes),
    # the candidate nearest the prediction.
    near = [p for p in passed if math.hypot(p[1] - u_pred, p[2] - v_pred) <= gate_px]
    pool = near or passed
    reach = gate_px if math.isfinite(gate_px) else radius_px
    if near and math.isfinite(reach):
        # within the gate (the first frame after the key frame: the widened window), the score
        # less a penalty growing with the distance from the prediction (the motion's prior): a
        # look-alike further off must score clearly more
        pool = [(p[0] - params.motion_weight * (math.hypot(p[1] - u_pred, p[2] - v_pred)
                                                / reach) ** 2,) + p[1:] + (p[0],) for p in near]
    else:
        pool = [p + (p[0],) for p in pool]
    best = max(p[0] for p in pool)
    near_equals = sorted((p for p in pool if p[0] >= best - params.ambiguity_margin),
                         key=lambda p: math.hypot(p[1] - u_pred, p[2] - v_pred))
    distinct = [near_equals[0]] + [p for p in near_equals[1:] if math.hypot(
        p[1] - near_equals[0][1], p[2] - near_equals[0][2]) > tmpl.radius_px]
    if len(distinct) > 1:
        # Look-alikes scoring alike (within the gate, if the motion is known) can only be told
        # apart if one is clearly the nearest to the prediction.
        d0, d1 = (math.hypot(p[1] - u_pred, p[2] - v_pred) for p in distinct[:2])
        if d0 > params.ambiguity_ratio * d1:
            return StepResult(math.nan, math.nan, best, False, "ambiguous")
    _, u, v, (shape, move_at), score = near_equals[0]
    if shape is not None:
        tmpl.shape = shape
        tmpl.at = (u, v)
    elif move_at:
        tmpl.at = (u, v)
    return StepResult(float(u), float(v), score, True)
