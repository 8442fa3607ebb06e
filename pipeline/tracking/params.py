"""The tracker's tunables (``tracking:``), the user's marker (``drive.yaml`` ``marker``) and one
frame's result."""
from __future__ import annotations

from dataclasses import dataclass

from pipeline.config import params_from_section
from pipeline.errors import PipelineError

TRACK_COLUMNS = ["frame", "t_video_s", "u_px", "v_px", "score", "lost"]
LK_MODELS = {"affine": 3, "similarity": 2, "scale": 1, "translation": 0}   # alignment warps
SUBPIXEL_METHODS = ("lk", "quadratic", "gaussian", "centroid")
CENTRE_METHODS = ("mark", "click")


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
    centre : str
        What the track follows. ``mark`` (default): the centre of the round mark, found in
        the key frame from the click (:func:`~pipeline.tracking.centre.locate_mark_centre`)
        and in every frame by aligning the mark's radial model in the calibration plane
        (needs a homography calibration; otherwise the click is moved to the mark's centre
        of point symmetry in the image), so a click a few pixels off changes nothing.
        ``click``: the clicked point itself, as Tracker does.
    search_speed_frac : float
        Fast targets: the search window's half-size is at least this fraction of the
        predicted motion per frame (a target moving 50 px/frame needs a window of tens of px
        for the prediction's error alone).
    gate_speed_frac : float
        The motion gate widens by this fraction of the predicted motion per frame (per frame
        since the last found one): the prediction of a fast, turning target errs by a part of
        its motion.
    moving_radii : float
        The target counts as *moving* while its predicted motion is at least this many marker
        radii per frame; only then the stop and background tests apply.
    stop_fraction : float
        Stop test: a match that moved less than this fraction of the predicted motion since
        the last found frame, while the target was moving, is not the target (a target cannot
        stop within one frame; a tracker left behind on the background does).
    background_score : float
        Background test: a match whose patch correlates at least this much with the same
        image place in the previous frame, while the target was more than a radius away from
        that place then, is a static feature of the background.
    appearance_score : float
        Appearance test: after the sub-pixel alignment, the key-frame template warped to the
        aligned shape must correlate at least this much with the image over the marker's
        circular window; a match that only the search template fits is not the target.
    motion_memory_frames : int
        After this many frames without a found one the recent motion is forgotten: the
        target is searched as at the start (whole frame, ``reacquire_score``), without the
        motion-based tests; the motion gate, still growing with the frames missed, bounds
        where a match below ``far_match_score`` may be.
    candidates : int
        The search window's best-scoring separate peaks tested in turn by the lost-target
        tests; 1 tests the best peak only.
    redetect_candidates : int
        The same for the wide searches: the first frame after the key frame (no motion known
        yet) and the re-detection over the whole frame once lost.
    ambiguity_margin : float
        Among candidates passing every test, those scoring within this of the best are
        near-equals (look-alikes: several identical cups, wheels); the one nearest the
        prediction is taken.
    motion_weight : float
        Among candidates within the motion gate, the score counts less by this times the
        squared distance from the prediction in gate units (the motion's prior): a look-alike
        near the gate's edge must score this much more than one at the prediction.
    ambiguity_ratio : float
        Near-equal look-alikes more than a radius apart (within the motion gate when the
        motion is known) make the frame ``lost`` (``ambiguous``) unless the nearest is closer
        than this fraction of the next one's distance to the prediction.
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
    centre: str = "mark"
    search_speed_frac: float = 0.75
    gate_speed_frac: float = 0.75
    moving_radii: float = 1.0
    stop_fraction: float = 0.25
    background_score: float = 0.9
    appearance_score: float = 0.4
    motion_memory_frames: int = 5
    candidates: int = 5
    redetect_candidates: int = 8
    ambiguity_margin: float = 0.05
    ambiguity_ratio: float = 0.5
    motion_weight: float = 0.5

    def __post_init__(self) -> None:
        if self.subpixel not in SUBPIXEL_METHODS:
            raise PipelineError(f"expected one of {', '.join(SUBPIXEL_METHODS)}, got "
                                f"{self.subpixel!r}", key="tracking.subpixel")
        if self.centre not in CENTRE_METHODS:
            raise PipelineError(f"expected one of {', '.join(CENTRE_METHODS)}, got "
                                f"{self.centre!r}", key="tracking.centre")
        if self.lk_model not in LK_MODELS:
            raise PipelineError(f"expected one of {', '.join(LK_MODELS)}, got {self.lk_model!r}",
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


#: Why a frame is ``lost`` (the log and the stage's checks count them by these names).
LOST_REASONS = {
    "low_score": "no match scores lost_score (reacquire_score after a loss)",
    "motion_gate": "the best match is further from the predicted position than the target can go",
    "appearance": "the key template, aligned to the match, does not fit it (appearance_score)",
    "stopped": "the match stopped although the target was moving (stop_fraction)",
    "background": "the match was already there in the previous frame, where the target was not",
    "ambiguous": "look-alikes score alike and the motion does not tell them apart",
    "outside": "the search window or the match lies outside the image",
}


@dataclass(frozen=True)
class StepResult:
    """One frame's match: centre (NaN when lost), score in [0, 1], whether it was found and,
    when lost, why (a key of :data:`LOST_REASONS`)."""

    u_px: float
    v_px: float
    score: float
    ok: bool
    reason: str = ""
