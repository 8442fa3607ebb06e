"""Tracking an ArUco tag on the robot (``marker.aruco``): its centre and heading every frame.

Per frame: predict the tag's pose in the marker's plane (constant velocity of centre and
heading over the last two found frames) and align the tag's design there
(:func:`pipeline.tags.align_tag`); when that does not match (the first frame, after a loss,
a score below ``lost_score``), detect the tag (``cv2.aruco``; in a window around the
prediction, else the whole frame), start from its corners and align again, which must then
reach ``reacquire_score``. No detection and no match: the frame is ``lost``.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Iterable

import numpy as np
import pandas as pd

from pipeline.errors import PipelineError
from pipeline.tags import TagTemplate, align_tag, detect_tags, fit_square
from pipeline.tracking.lens import Lens, to_gray
from pipeline.tracking.params import TrackingParams

log = logging.getLogger("slipstudy.track")

TAG_TRACK_COLUMNS = ["frame", "t_video_s", "u_px", "v_px", "score", "lost", "yaw_rad"]


@dataclass(frozen=True)
class TagMarker:
    """``drive.yaml``'s ``marker.aruco``: the tag on the robot."""

    dictionary: str
    id: int
    size_m: float
    yaw_offset_rad: float = 0.0

    @classmethod
    def from_meta(cls, meta: dict) -> "TagMarker | None":
        a = (meta.get("marker") or {}).get("aruco")
        if not a:
            return None
        return cls(str(a["dictionary"]), int(a["id"]), float(a["size_m"]),
                   float(a.get("yaw_offset_rad", 0.0) or 0.0))


def _apply(H, x, y):
    w = H[2, 0] * x + H[2, 1] * y + H[2, 2]
    return (H[0, 0] * x + H[0, 1] * y + H[0, 2]) / w, (H[1, 0] * x + H[1, 1] * y + H[1, 2]) / w


def track_tag_frames(frames: Iterable[tuple[int, float, np.ndarray]], tag: TagMarker,
                     params: TrackingParams, calibration) -> pd.DataFrame:
    """Track the tag through the frames.

    Parameters
    ----------
    frames : iterable of (frame_index, t_video_s, bgr)
    tag : TagMarker
    params : TrackingParams
        ``lost_score``, ``reacquire_score``, ``reacquire_radius_px`` are used.
    calibration : pipeline.calibration.Calibration
        A homography to the marker's plane (its ``H``, and its lens model).

    Returns
    -------
    DataFrame
        ``frame, t_video_s, u_px, v_px, score, lost, yaw_rad``: the tag's centre in raw pixels
        and the robot's heading it measures (the tag's x-axis plus ``yaw_offset_rad``) in the
        calibration's frame, in (-pi, pi]; empty where lost.
    """
    if calibration.kind != "homography":
        raise PipelineError("a tag (marker.aruco) needs a homography calibration (>= 4 points "
                            "or calibration.aruco), not a scale stick", key="calibration")
    rows = []
    lens = tmpl = None
    hist: list[tuple[int, float, float, float]] = []
    lost_since = True
    Hw = np.asarray(calibration.H, float)          # ideal px -> plane (m)
    for i, t, bgr in frames:
        gray = to_gray(bgr)
        if lens is None:
            h, w = gray.shape
            lens = Lens((w, h), calibration.camera_matrix, calibration.dist_coeffs)
            shift = np.array([[1.0, 0, lens.m], [0, 1.0, lens.m], [0, 0, 1.0]])
            P2I = shift @ np.linalg.inv(Hw)          # plane (m) -> image canvas
        pose = None
        if hist and not lost_since:
            f1, x1, y1, a1 = hist[-1]
            if len(hist) > 1:
                f0, x0, y0, a0 = hist[-2]
                k = (i - f1) / (f1 - f0)
                da = math.remainder(a1 - a0, 2 * math.pi)
                px, py, pa = x1 + (x1 - x0) * k, y1 + (y1 - y0) * k, a1 + da * k
            else:
                px, py, pa = x1, y1, a1
            r = align_tag(gray, tmpl, P2I, px, py, pa, lens=lens)
            if r[4] >= params.lost_score and math.hypot(r[0] - px, r[1] - py) < tag.size_m / 4:
                pose = r
        if pose is None:
            pose = _detect_and_align(gray, tag, tmpl, P2I, Hw, lens, hist, params)
            if pose is not None and tmpl is None:
                tmpl, pose = pose
            elif pose is not None:
                pose = pose[1]
            if pose is not None and pose[4] < params.reacquire_score:
                pose = None
        if pose is None:
            rows.append((i, t, math.nan, math.nan, 0.0, True, math.nan))
            lost_since = True
            continue
        x, y, yaw, _, score = pose
        hist = (hist + [(i, x, y, yaw)])[-2:]
        lost_since = False
        uc, vc = _apply(P2I, x, y)
        ur, vr = lens.to_raw(np.array([uc]), np.array([vc]))
        rows.append((i, t, float(ur[0]), float(vr[0]), float(score), False,
                     math.remainder(yaw + tag.yaw_offset_rad, 2 * math.pi)))
    if not rows:
        raise PipelineError("the video has no frames", key="video")
    track = pd.DataFrame(rows, columns=TAG_TRACK_COLUMNS)
    log.info("tag %s #%d: %d frames, %d lost", tag.dictionary, tag.id, len(track),
             int(track["lost"].sum()))
    return track


def _detect_and_align(gray, tag: TagMarker, tmpl, P2I, Hw, lens: Lens, hist, params):
    """Detect the tag (near the last pose, else everywhere) and align its design from the
    detected corners; ``(template, pose)`` or None."""
    found = None
    if hist:
        _, x, y, _ = hist[-1]
        uc, vc = _apply(P2I, x, y)
        ur, vr = lens.to_raw(np.array([uc]), np.array([vc]))
        r = int(params.reacquire_radius_px)
        H_, W_ = gray.shape
        x0, y0 = max(int(ur[0]) - r, 0), max(int(vr[0]) - r, 0)
        x1, y1 = min(int(ur[0]) + r, W_), min(int(vr[0]) + r, H_)
        if x1 - x0 > 16 and y1 - y0 > 16:
            found = detect_tags(gray[y0:y1, x0:x1], tag.dictionary, offset=(x0, y0)).get(tag.id)
    if found is None:
        found = detect_tags(gray, tag.dictionary).get(tag.id)
    if found is None:
        return None
    corners = found[0]
    ideal = np.array([lens.to_ideal(u, v) for u, v in corners]) - lens.m
    q = np.c_[ideal, np.ones(4)] @ Hw.T
    plane = q[:, :2] / q[:, 2:]
    x, y, yaw = fit_square(plane, tag.size_m)
    if tmpl is None:
        side_px = float(np.mean(np.linalg.norm(np.roll(ideal, -1, axis=0) - ideal, axis=1)))
        tmpl = TagTemplate.build(tag.dictionary, tag.id, tag.size_m, side_px / tag.size_m)
    return tmpl, align_tag(gray, tmpl, P2I, x, y, yaw, lens=lens)
