"""The marker tracker: follows the marked body point through a video (``track.csv``).

The algorithm, per frame (see ``docs/tracking.md``):

1. *predict* the marker centre from the recent motion (constant speed and turn rate,
   :mod:`~pipeline.tracking.motion`); the search window is sized from the predicted speed;
   with no motion known yet a widened window, once the motion is forgotten the whole frame;
2. *search* the window with normalised cross-correlation (``cv2.matchTemplate``,
   ``TM_CCOEFF_NORMED``) of the search template; the correlation over the template's circular
   window at a peak, clipped to [0, 1], is its ``score``; the best separate peaks are
   candidates;
3. *refine* each candidate to sub-pixel: a 2-D quadratic fit of the 3x3 score neighbourhood of
   the peak (skipped at the edge of the score map) starts a Lucas-Kanade alignment (affine
   shape, normalised gain and bias, inverse compositional, robust weights) of the **key-frame**
   template, which ``subpixel`` selects by default because it measured most accurate; with a
   homography calibration the warp acts in the calibration plane, where the perspective of
   the view is exact (``lk_plane``);
4. *test* it (:mod:`~pipeline.tracking.lost`): score, motion gate, stop, appearance against the
   key template after the alignment, static background, ambiguity among look-alikes; a frame
   whose candidates all fail is ``lost`` (no position is written, never an invented one), with
   the failed test as its reason;
5. *update* the search template by the policy of :func:`update_template` (always the key
   template, re-warped to the marker's current shape: no drift).

The marker is identified once, as in Tracker: ``drive.yaml``'s ``marker`` (frame, centre,
radius). Frames before ``marker.frame`` are tracked backwards from it. With a lens model
(``calibration.camera_matrix``, ``dist_coeffs``) the marker is tracked in the undistorted
image; ``track.csv`` is always in raw pixels.

Modules: :mod:`~pipeline.tracking.params` (tunables, marker), :mod:`~pipeline.tracking.lens`
(grey frames, undistortion), :mod:`~pipeline.tracking.plane` (calibration plane),
:mod:`~pipeline.tracking.template` (appearance model), :mod:`~pipeline.tracking.search` (NCC
search, whole-frame re-detection), :mod:`~pipeline.tracking.motion` (prediction, search window
and motion gate from the recent motion), :mod:`~pipeline.tracking.lost` (the lost-target tests),
:mod:`~pipeline.tracking.peaks` and :mod:`~pipeline.tracking.subpixel` (sub-pixel refinement), :mod:`~pipeline.tracking.step` (one frame: candidates, tests, template policy),
:mod:`~pipeline.tracking.run` (a whole video), :mod:`~pipeline.tracking.tracker_text`
(Tracker's data-track text). The stage's CLI is ``python -m pipeline.track``.
"""
from pipeline.tracking.lens import Lens, to_gray
from pipeline.tracking.params import (SUBPIXEL_METHODS, TRACK_COLUMNS, Marker, StepResult,
                                      TrackingParams)
from pipeline.tracking.peaks import gaussian_peak, quadratic_peak
from pipeline.tracking.plane import plane_of
from pipeline.tracking.run import prefetch, track_frames, track_video
from pipeline.tracking.step import track_step, update_template
from pipeline.tracking.subpixel import refine_centroid, refine_lk, snap_to_symmetry_centre
from pipeline.tracking.template import Template
from pipeline.tracking.tracker_text import to_tracker_text

__all__ = ["Lens", "Marker", "StepResult", "SUBPIXEL_METHODS", "Template", "TRACK_COLUMNS",
           "TrackingParams", "gaussian_peak", "plane_of", "prefetch", "quadratic_peak",
           "refine_centroid", "refine_lk", "snap_to_symmetry_centre", "to_gray", "to_tracker_text",
           "track_frames", "track_step", "track_video", "update_template"]
