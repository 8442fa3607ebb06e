"""Set up a drive: the ArUco tags in its video as a ``drive.yaml`` draft, or a frame with a pixel grid.

``python -m pipeline.frame raw/<drive_id>/video.mp4 --frame 0 --out frame0.png [--grid 50]
[--draft drive.yaml]`` prints the frame size, the ArUco tags it sees (the one that moves between
this frame and a later one is the robot's; the others lie on the floor) and the centres of round,
saturated blobs (round-marker candidates), and writes the frame with a grid every ``--grid``
pixels (to read ``marker.center_px`` or ``calibration.image_points`` off, for a drive without
tags). ``--draft`` writes a ``drive.yaml`` draft from the tags seen: ``marker.aruco`` and
``calibration.aruco`` filled in, the tags' sizes, the floor tags' positions and the marker's
height left for the user to measure (never into ``raw/``: copy it there once filled in).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np


def read_frame(video: Path, index: int) -> np.ndarray:
    """Decode frame ``index`` (0-based) of ``video`` as a BGR array of shape (H, W, 3).

    ``video`` is a movie, a ``video/`` folder of numbered images or a Tracker project holding
    an image sequence (:func:`pipeline.video.iter_frames`).
    """
    from pipeline.errors import PipelineError
    from pipeline.video import iter_frames

    try:   # the frame rate does not matter here (an image sequence has none of its own)
        for _, _, frame in iter_frames(video, fps_override=1.0, start=index, stop=index + 1):
            return frame
    except PipelineError as exc:
        raise SystemExit(exc.describe()) from None
    raise SystemExit(f"{video}: has no frame {index}")


def _later_frame(video: Path, index: int, after: int) -> np.ndarray | None:
    """Frame ``index + after``, or the video's last frame when it is shorter."""
    from pipeline.video import iter_frames

    last = None
    for i, _, frame in iter_frames(video, fps_override=1.0, start=index + 1, stop=index + after + 1):
        last = frame
    return last


def marker_candidates(bgr: np.ndarray, *, min_area_px: float = 12.0) -> list[tuple[float, float, float]]:
    """Centres ``(u_px, v_px, radius_px)`` of saturated, elliptical blobs, best marker-like first.

    An oblique camera sees a round marker as an ellipse, so blobs are compared with the ellipse of
    their bounding box. A blob ranks higher the better it fills that ellipse and the whiter and less
    saturated the ring just outside it is (the recommended marker is a coloured disc with a white
    ring). ``radius_px`` is the semi-major axis.
    """
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    sat, val = hsv[..., 1].astype(float), hsv[..., 2].astype(float)
    mask = ((hsv[..., 1] > 120) & (hsv[..., 2] > 60)).astype(np.uint8)
    n, labels, stats, centroids = cv2.connectedComponentsWithStats(mask)
    yy, xx = np.mgrid[0:bgr.shape[0], 0:bgr.shape[1]]
    found = []
    for i in range(1, n):
        area = stats[i, cv2.CC_STAT_AREA]
        w, h = stats[i, cv2.CC_STAT_WIDTH], stats[i, cv2.CC_STAT_HEIGHT]
        if area < min_area_px or min(w, h) / max(w, h) < 0.25:
            continue
        fill = area / (np.pi * w * h / 4)
        if fill < 0.6:
            continue
        u, v = centroids[i]
        d = np.hypot((xx - u) / (w / 2), (yy - v) / (h / 2))   # 1 on the blob's ellipse
        ring = (d > 1.15) & (d < 1.7)
        whiteness = (val[ring].mean() - sat[ring].mean()) / 255.0 if ring.any() else 0.0
        found.append((float(u), float(v), float(max(w, h) / 2), min(fill, 1.0) * max(whiteness, 0.0)))
    found.sort(key=lambda c: -c[3])
    return [c[:3] for c in found]


#: dictionaries tried, most common first (the printable tags of OpenCV's and AprilTag's families)
DICTIONARIES = ("DICT_4X4_50", "DICT_5X5_100", "DICT_6X6_250", "DICT_7X7_250", "DICT_ARUCO_ORIGINAL",
                "DICT_APRILTAG_36H11", "DICT_APRILTAG_25H9", "DICT_APRILTAG_16H5")


def find_tags(bgr: np.ndarray) -> tuple[str | None, dict[int, np.ndarray]]:
    """The dictionary with the most tags in the frame and those tags' corners ``{id: (4, 2) px}``."""
    from pipeline.tags import detect_tags

    gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY) if bgr.ndim == 3 else bgr
    best: tuple[str | None, dict] = (None, {})
    for name in DICTIONARIES:
        found = {i: c for i, (c, _) in detect_tags(gray, name, upsample=2).items()}
        if len(found) > len(best[1]):
            best = (name, found)
    return best


def moving_tags(first: dict[int, np.ndarray], later: dict[int, np.ndarray],
                min_move_px: float = 3.0) -> list[int]:
    """Ids of the tags whose centre moved more than ``min_move_px`` between two frames."""
    return sorted(i for i in first if i in later
                  and np.hypot(*(first[i].mean(axis=0) - later[i].mean(axis=0))) > min_move_px)


def yaw_offset_guess(first: np.ndarray, later: np.ndarray) -> float:
    """The robot tag's ``yaw_offset_rad`` guessed from its motion between two frames (corners
    (4, 2) px each), assuming the robot drove forwards and the tag is mounted square to it: the
    angle from the tag's x-axis to the direction of motion, to the nearest quarter turn. The
    image is the floor seen from above mirrored (v points down), hence the sign."""
    axis = first[1] - first[0]
    motion = later.mean(axis=0) - first.mean(axis=0)
    a = -(np.arctan2(motion[1], motion[0]) - np.arctan2(axis[1], axis[0]))
    q = round(float(np.angle(np.exp(1j * a))) / (np.pi / 2)) * (np.pi / 2)
    return float(np.angle(np.exp(1j * q))) if abs(q) > 1e-9 else 0.0


def draft_yaml(dictionary: str, robot_ids: list[int], floor_ids: list[int], frame: int,
               yaw_offset_rad: float | None = None) -> str:
    """A ``drive.yaml`` draft for a drive filmed with tags (comments say what to measure)."""
    robot = robot_ids[0] if robot_ids else None
    lines = ["# drive.yaml draft written by python -m pipeline.frame: measure and fill in the values",
             "# marked MEASURE, then copy it to raw/<drive_id>/drive.yaml", "robot: leo_rover",
             "marker:", "  aruco:", f"    dictionary: {dictionary}"]
    if robot is None:
        lines.append("    id: 0             # MEASURE: no tag moved between the two frames; the robot's tag id")
    else:
        lines.append(f"    id: {robot}" + (f"             # moved; other moving tags: {robot_ids[1:]}"
                                           if len(robot_ids) > 1 else ""))
    lines += ["    size_m: 0.10        # MEASURE: side of the robot tag's black square, m",
              (f"    yaw_offset_rad: {yaw_offset_rad:.6f}  # CHECK: from the tag's motion; the angle from the "
               "tag's x-axis (printed left to right) to the robot's forward axis" if yaw_offset_rad is not None else
               "    yaw_offset_rad: 0.0 # MEASURE: angle from the tag's x-axis (printed left to right) to the robot's "
               "forward axis"),
              "  height_m: 0.18      # MEASURE: height of the robot tag above the floor, m"]
    if floor_ids:
        lines += ["calibration:", "  aruco:", f"    dictionary: {dictionary}",
                  "    size_m: 0.15      # MEASURE: side of the floor tags' black squares, m",
                  f"    frame: {frame}",
                  "    tags:             # MEASURE: each floor tag's centre [x, y] on the floor, m"]
        lines += [f"      {i}: [0.0, 0.0]" for i in floor_ids]
    else:
        lines += ["calibration:          # no floor tags seen: click points (--out grid) or lay tags",
                  "  image_points: []", "  world_points: []"]
    return "\n".join(lines) + "\n"


def draw_grid(bgr: np.ndarray, step_px: int) -> np.ndarray:
    """A copy of ``bgr`` with grid lines every ``step_px`` and their pixel coordinates."""
    out = bgr.copy()
    h, w = out.shape[:2]
    for x in range(0, w, step_px):
        cv2.line(out, (x, 0), (x, h - 1), (255, 255, 0), 1)
        cv2.putText(out, str(x), (x + 2, 12), cv2.FONT_HERSHEY_PLAIN, 0.8, (255, 255, 0), 1)
    for y in range(0, h, step_px):
        cv2.line(out, (0, y), (w - 1, y), (255, 255, 0), 1)
        cv2.putText(out, str(y), (2, y - 2), cv2.FONT_HERSHEY_PLAIN, 0.8, (255, 255, 0), 1)
    return out


def inside_raw(out: Path, video: Path) -> Path | None:
    """The drives folder ``out`` would land in, or None: the repository's ``raw/``, or the folder
    holding the video's drive (a folder with a ``drive.yaml``)."""
    out = out.resolve()
    roots = [Path(__file__).resolve().parent.parent / "raw"]
    drive = next((p for p in Path(video).resolve().parents if (p / "drive.yaml").is_file()), None)
    if drive is not None:
        roots.append(drive.parent)
    for root in roots:
        if out == root or root in out.parents:
            return root
    return None


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("video", type=Path)
    parser.add_argument("--frame", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True, help="PNG to write (outside raw/)")
    parser.add_argument("--grid", type=int, default=50, help="grid spacing in pixels")
    parser.add_argument("--draft", type=Path, help="write a drive.yaml draft from the tags seen (outside raw/)")
    parser.add_argument("--later", type=int, default=60,
                        help="frames after --frame to compare with: the tag that moves is the robot's")
    args = parser.parse_args(argv)
    raw = inside_raw(args.out, args.video)
    if raw is not None:
        raise SystemExit(f"--out {args.out}: inside the drives folder {raw}, which nothing may write "
                         f"into; write the PNG elsewhere (e.g. --out /tmp/frame{args.frame}.png)")
    if args.draft is not None:
        raw = inside_raw(args.draft, args.video)
        if raw is not None or "raw" in args.draft.resolve().parent.parts:
            raise SystemExit(f"--draft {args.draft}: the draft is not written into raw/ or the "
                             f"drives folder; write it elsewhere and copy it there once filled in")
    from pipeline.video import probe_video

    info = probe_video(args.video)
    frame = read_frame(args.video, args.frame)
    h, w = frame.shape[:2]
    print(f"{args.video}: {info.n_frames} frames at {info.fps:.3f} frames/s "
          f"({info.n_frames / info.fps:.2f} s; the container's timestamps, video.fps in drive.yaml "
          f"overrides them); frame {args.frame}, {w} x {h} px")
    dictionary, tags = find_tags(frame)
    robot_ids: list[int] = []
    yaw_offset = None
    if tags:
        later = _later_frame(args.video, args.frame, args.later) if args.later > 0 else None
        if later is not None:
            from pipeline.tags import detect_tags
            seen = detect_tags(cv2.cvtColor(later, cv2.COLOR_BGR2GRAY), dictionary, upsample=2)
            seen = {i: c for i, (c, _) in seen.items()}
            robot_ids = moving_tags(tags, seen)
            yaw_offset = yaw_offset_guess(tags[robot_ids[0]], seen[robot_ids[0]]) if robot_ids else None
        for i, c in sorted(tags.items()):
            u, v = c.mean(axis=0)
            role = "moves: the robot's" if i in robot_ids else "static: on the floor"
            print(f"  tag {dictionary} id {i} at [{u:.1f}, {v:.1f}] ({role})")
    for u, v, r in ([] if robot_ids else marker_candidates(frame)[:5]):
        print(f"  marker candidate: center_px: [{u:.1f}, {v:.1f}]  radius_px: {r:.0f}")
    cv2.imwrite(str(args.out), draw_grid(frame, args.grid))
    print(f"wrote {args.out}")
    if args.draft is not None:
        if not tags:
            raise SystemExit(f"{args.video}: no ArUco tags in frame {args.frame} (tried "
                             f"{', '.join(DICTIONARIES)}); no draft written")
        floor = [i for i in sorted(tags) if i not in robot_ids]
        from pipeline.io import atomic_path

        with atomic_path(args.draft) as tmp:
            tmp.write_text(draft_yaml(dictionary, robot_ids, floor, args.frame, yaw_offset),
                           encoding="utf-8")
        print(f"wrote the draft {args.draft}: fill in the values marked MEASURE")


if __name__ == "__main__":
    sys.exit(main())
