"""Checks of the track stage (``track.json``): the calibration and the marker's track.

The track stage is the first that sees the calibration and the track, so it is where a bad
set-up is named: calibration points in different orders ("bowtie"), a scale that cannot be
right for the robot's size in the image, a click beside the marker (lost for long runs,
jumping). Pure functions; the stage CLI (:mod:`pipeline.track`) writes their result.
"""
from __future__ import annotations

from itertools import combinations
from typing import Mapping

import numpy as np
import pandas as pd

from pipeline.checks import Check, CheckParams


def _cross(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))


def point_order_conflicts(image_px: np.ndarray, world_m: np.ndarray, *, tol: float = 0.02
                          ) -> tuple[int, int, np.ndarray]:
    """Triples of calibration points whose winding differs between image and world.

    A plane-to-plane mapping of visible points (a homography, a scale stick) keeps or mirrors the
    winding of every triple of points *alike*; a triple wound the other way than the majority means
    the two lists are not in the same order. Triples closer to a line than ``tol`` times the
    squared span (in either list) are skipped.

    Returns
    -------
    (n_conflicting, n_triples, per_point) : the count of triples against the majority, the count
    of triples compared, and how often each point is in a conflicting triple.
    """
    img, world = np.asarray(image_px, float), np.asarray(world_m, float)
    n = len(img)
    per_point = np.zeros(n, int)
    if n < 4:
        return 0, 0, per_point
    span_i = float(np.ptp(img, axis=0).max()) ** 2
    span_w = float(np.ptp(world, axis=0).max()) ** 2
    signs, members = [], []
    for i, j, k in combinations(range(n), 3):
        ci, cw = _cross(img[i], img[j], img[k]), _cross(world[i], world[j], world[k])
        if abs(ci) < tol * span_i or abs(cw) < tol * span_w:
            continue
        signs.append(np.sign(ci) * np.sign(cw))
        members.append((i, j, k))
    if not signs:
        return 0, 0, per_point
    signs = np.asarray(signs)
    majority = 1.0 if (signs > 0).sum() >= (signs < 0).sum() else -1.0
    bad = [m for m, s in zip(members, signs) if s != majority]
    for m in bad:
        per_point[list(m)] += 1
    return len(bad), len(signs), per_point


def resolving_swap(image_px: np.ndarray, world_m: np.ndarray) -> tuple[int, int] | None:
    """The pair of world points whose exchange leaves no winding conflict, if exactly one does."""
    world = np.asarray(world_m, float)
    hits = []
    for i, j in combinations(range(len(world)), 2):
        trial = world.copy()
        trial[[i, j]] = trial[[j, i]]
        if point_order_conflicts(image_px, trial)[0] == 0:
            hits.append((i, j))
    return hits[0] if len(hits) == 1 else None


CLICK_ERROR_PX = 0.5   # a careful click on a calibration mark


def scale_rel_uncertainty(image_px: np.ndarray, residual_px: float | None) -> float | None:
    """Relative standard error of the calibration's scale.

    The scale of ``n`` points spread with RMS radius ``R`` px about their centre, each off by
    ``e`` px (the fit's RMS residual, at least a click's 0.5 px), is known to ``e / (R sqrt(n))``.
    An approximation: it ignores the perspective terms of a homography.
    """
    img = np.asarray(image_px, float).reshape(-1, 2)
    if len(img) < 2:
        return None
    radius = float(np.sqrt(np.mean(np.sum((img - img.mean(axis=0)) ** 2, axis=1))))
    if radius <= 0:
        return None
    e = max(float(residual_px or 0.0), CLICK_ERROR_PX)
    return e / (radius * np.sqrt(len(img)))


def local_scale_m_per_px(calibration, u_px: float, v_px: float, step_px: float = 1.0) -> float:
    """Metres per pixel of ``calibration`` at an image point (square root of the Jacobian's area)."""
    u = np.array([u_px, u_px + step_px, u_px])
    v = np.array([v_px, v_px, v_px + step_px])
    x, y = calibration.image_to_world(u, v)
    j = np.array([[x[1] - x[0], x[2] - x[0]], [y[1] - y[0], y[2] - y[0]]]) / step_px
    return float(np.sqrt(abs(np.linalg.det(j))))


def calibration_checks(calibration, meta: Mapping, robot: Mapping | None,
                       image_size_px: tuple[int, int] | None,
                       params: CheckParams = CheckParams()) -> tuple[dict, list[Check]]:
    """The calibration's figures and checks: residual, point order, scale for the robot's size.

    Parameters
    ----------
    calibration : pipeline.calibration.Calibration
        Built from ``meta``.
    meta : mapping
        ``drive.yaml``: ``calibration.image_points``/``world_points``, ``marker.center_px``,
        ``marker.radius_px``.
    robot : mapping or None
        The robot's parameters (``body_length_m``, ``body_width_m``).
    image_size_px : (width, height) or None
        The video's frame size.

    Returns
    -------
    (summary, checks) : ``summary`` has ``kind, n_points, residual_px, residual_m,
    m_per_px_at_marker, marker_diameter_m, robot_length_px``.
    """
    cal = meta.get("calibration") or {}
    img = np.asarray(cal.get("image_points") or [], float).reshape(-1, 2)
    world = np.asarray(cal.get("world_points") or [], float).reshape(-1, 2)
    marker = meta.get("marker") or {}
    found: list[Check] = []
    summary = {"kind": calibration.kind, "n_points": int(len(img)),
               "residual_px": calibration.residual_px, "residual_m": calibration.residual_m}

    camera = getattr(calibration, "camera", None)
    if camera:   # tags on the floor: their corners are the calibration's points
        summary["camera"] = {k: camera[k] for k in ("focal_px", "focal_estimated", "position_m",
                                                    "reprojection_px", "tags", "tags_missing")}
    corners = np.asarray(camera["corners_px"], float) if camera and not len(img) else img
    summary["scale_rel_uncertainty"] = scale_rel_uncertainty(corners, calibration.residual_px)
    res = calibration.residual_px
    if res is not None and np.isfinite(res) and res > params.calibration_residual_px:
        found.append(Check(
            "calibration_residual", "warning",
            f"the {len(img)} calibration points fit one {calibration.kind} only to {res:.2f} px RMS "
            f"({1000 * (calibration.residual_m or 0):.1f} mm; limit {params.calibration_residual_px:g} px)",
            "re-click calibration.image_points and re-measure world_points (same order in both lists)",
            figures={"residual_px": res, "residual_m": calibration.residual_m}))

    n_bad, n_tri, per_point = point_order_conflicts(img, world)
    summary["point_order_conflicts"] = n_bad
    if n_bad:
        swap = resolving_swap(img, world)
        if swap is not None:
            suspects = [swap[0] + 1, swap[1] + 1]
            which = (f"swapping world points {suspects[0]} and {suspects[1]} (counting from 1) "
                     f"resolves every conflict")
        else:
            suspects = [int(i) + 1 for i in np.argsort(-per_point, kind="stable")[:2]]
            which = (f"points {suspects[0]} and {suspects[1]} (counting from 1) are in most of "
                     f"the conflicting triples")
        found.append(Check(
            "calibration_point_order", "error",
            f"{n_bad} of {n_tri} triples of calibration points wind the other way in the image than "
            f"in the world: {which}",
            f"list calibration.world_points in the same order as image_points (check points "
            f"{suspects[0]} and {suspects[1]})",
            figures={"conflicting_triples": n_bad, "triples": n_tri, "suspect_points": suspects}))

    center = marker.get("center_px")
    if center is not None and len(img):
        scale = local_scale_m_per_px(calibration, float(center[0]), float(center[1]))
        summary["m_per_px_at_marker"] = scale
        radius = marker.get("radius_px")
        size_m = max(float((robot or {}).get("body_length_m") or 0),
                     float((robot or {}).get("body_width_m") or 0))
        if radius is not None:
            summary["marker_diameter_m"] = 2 * float(radius) * scale
        if size_m > 0:
            robot_px = size_m / scale if scale > 0 else np.inf
            summary["robot_length_px"] = robot_px
            problems = []
            if radius is not None and 2 * float(radius) * scale > size_m:
                problems.append(f"the marker ({2 * float(radius):.1f} px across) would be "
                                f"{2 * float(radius) * scale:.2f} m wide, larger than the robot "
                                f"({size_m:.3f} m)")
            if image_size_px is not None:
                diag = float(np.hypot(*image_size_px))
                if robot_px > diag:
                    problems.append(f"the robot ({size_m:.3f} m) would be {robot_px:.0f} px long, "
                                    f"more than the image's diagonal ({diag:.0f} px)")
            if problems:
                found.append(Check(
                    "calibration_scale_implausible", "error",
                    f"{1000 * scale:.1f} mm/px at the marker: " + "; ".join(problems),
                    "check calibration.world_points (metres, same order as image_points) and "
                    "marker.radius_px",
                    figures={"m_per_px_at_marker": scale, "robot_length_px": robot_px}))
    return summary, found


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` index ranges where ``flags`` is true."""
    edges = np.diff(np.r_[0, flags.astype(int), 0])
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def track_checks(track: pd.DataFrame, radius_px: float | None,
                 params: CheckParams = CheckParams()) -> tuple[dict, list[Check]]:
    """The track's figures and checks: lost runs, lost fraction, jumps.

    Parameters
    ----------
    track : DataFrame
        ``track.csv``: ``frame, t_video_s, u_px, v_px, lost``.
    radius_px : float or None
        The marker's radius (jumps are measured in radii; None: no jump check).

    Returns
    -------
    (summary, checks) : ``summary`` has ``frames, visible_frames, lost_frames, lost_fraction,
    longest_lost_run_frames, longest_lost_run_s, max_step_px, jumps``.
    """
    lost = track["lost"].map(lambda x: str(x).strip().lower() in ("true", "1", "1.0")).to_numpy(bool)
    t = track["t_video_s"].to_numpy(float)
    frame = track["frame"].to_numpy(int)
    n = len(track)
    dt = float(np.median(np.diff(t))) if n > 1 else 0.0
    found: list[Check] = []
    runs = _runs(lost)
    longest = max(runs, key=lambda r: r[1] - r[0], default=None)
    summary = {"frames": n, "visible_frames": int((~lost).sum()), "lost_frames": int(lost.sum()),
               "lost_fraction": float(lost.mean()) if n else 0.0,
               "longest_lost_run_frames": 0, "longest_lost_run_s": 0.0}
    if longest is not None:
        a, b = longest
        # from the first lost frame until the next visible one (or one frame past the end)
        dur = (t[b] if b < n else t[-1] + dt) - t[a]
        summary.update(longest_lost_run_frames=int(b - a), longest_lost_run_s=float(dur))
        if dur > params.max_lost_run_s:
            found.append(Check(
                "marker_lost_run", "warning",
                f"marker lost for {dur:.2f} s ({b - a} frames) from frame {frame[a]} "
                f"(t_video {t[a]:.2f} s); {len(runs)} lost run(s) in all",
                "re-click marker.center_px on the marker's centre in marker.frame (python -m "
                "pipeline.frame shows the candidates); check marker.radius_px",
                figures={"lost_run_s": dur, "lost_run_frames": int(b - a), "first_frame": int(frame[a])}))
    if n and lost.mean() > params.max_lost_fraction:
        found.append(Check(
            "marker_lost_fraction", "warning",
            f"marker lost in {int(lost.sum())} of {n} frames ({100 * lost.mean():.0f} %; limit "
            f"{100 * params.max_lost_fraction:.0f} %)",
            "re-click marker.center_px on the marker's centre in marker.frame; check marker.radius_px",
            figures={"lost_fraction": float(lost.mean())}))
    vis = ~lost & np.isfinite(track["u_px"].to_numpy(float))
    u, v, fv = (track["u_px"].to_numpy(float)[vis], track["v_px"].to_numpy(float)[vis], frame[vis])
    if len(u) > 1:
        step = np.hypot(np.diff(u), np.diff(v)) / np.maximum(np.diff(fv), 1)
        summary["max_step_px"] = float(step.max())
        summary["jumps"] = None          # a tag marker has no radius to measure a jump by
        if radius_px:
            big = np.flatnonzero(step > params.jump_radii * float(radius_px))
            summary["jumps"] = int(len(big))
            if len(big):
                k = int(big[np.argmax(step[big])])
                found.append(Check(
                    "marker_jump", "warning",
                    f"the tracked point jumps {step[k]:.1f} px per frame at frame {fv[k + 1]} "
                    f"({step[k] / float(radius_px):.1f} marker radii; {len(big)} such step(s); "
                    f"limit {params.jump_radii:g} radii)",
                    "re-click marker.center_px on the marker's centre; a jump is the track "
                    "switching to another feature",
                    figures={"max_step_px": float(step[k]), "jumps": int(len(big)),
                             "frame": int(fv[k + 1])}))
    return summary, found


# Lost reasons of the tracker that reject a match which scored like the marker (the others,
# low_score and outside, are the score's and the image's own verdicts).
_REJECTING_TESTS = ("motion_gate", "stopped", "appearance", "background", "ambiguous")


def lost_reason_checks(counts: Mapping[str, int] | None, n_frames: int) -> tuple[dict, list[Check]]:
    """The tracker's lost frames by reason (``track.attrs["lost_reason_counts"]``) and their check.

    Returns
    -------
    (summary, checks) : ``summary`` is ``{"lost_reasons": {reason: frames}}``; the check
    ``marker_rejected`` (info: every lost frame is counted by reason, whatever the reason;
    warning when the lost-target tests rejected matches that scored like the marker in at least
    one frame: look-alikes, a static feature or an occluder that the score alone would have
    taken for the marker).
    """
    counts = {k: int(v) for k, v in (counts or {}).items() if v}
    found: list[Check] = []
    if counts:
        rejected = sum(counts.get(r, 0) for r in _REJECTING_TESTS)
        detail = ", ".join(f"{n} {r}" for r, n in sorted(counts.items(), key=lambda kv: -kv[1]))
        found.append(Check(
            "marker_rejected", "warning" if rejected else "info",
            f"{sum(counts.values())} of {n_frames} frames lost ({detail}); {rejected} of them "
            f"matched like the marker but failed a lost-target test",
            "the track's log names the frames of each reason; look at them (python -m "
            "pipeline.frame): a look-alike or a static feature near the marker's path, or an "
            "occluder, explains the rejections (docs/tracking.md, lost-target tests)",
            figures={"lost_reasons": counts, "rejected_frames": rejected}))
    return {"lost_reasons": counts}, found
