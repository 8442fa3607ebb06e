"""Save one video frame with a labelled pixel grid, to read the marker centre and calibration points.

``python -m pipeline.frame raw/<drive_id>/video.mp4 --frame 0 --out frame0.png [--grid 50]``
prints the frame size and the centres of round, saturated blobs (marker candidates), and writes the
frame with a grid every ``--grid`` pixels, so that ``marker.center_px`` and
``calibration.image_points`` can be read off it (or off the same frame in any image viewer).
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
    args = parser.parse_args(argv)
    raw = inside_raw(args.out, args.video)
    if raw is not None:
        raise SystemExit(f"--out {args.out}: inside the drives folder {raw}, which nothing may write "
                         f"into; write the PNG elsewhere (e.g. --out /tmp/frame{args.frame}.png)")
    from pipeline.video import probe_video

    info = probe_video(args.video)
    frame = read_frame(args.video, args.frame)
    h, w = frame.shape[:2]
    print(f"{args.video}: {info.n_frames} frames at {info.fps:.3f} frames/s "
          f"({info.n_frames / info.fps:.2f} s; the container's timestamps, video.fps in drive.yaml "
          f"overrides them); frame {args.frame}, {w} x {h} px")
    for u, v, r in marker_candidates(frame)[:5]:
        print(f"  marker candidate: center_px: [{u:.1f}, {v:.1f}]  radius_px: {r:.0f}")
    cv2.imwrite(str(args.out), draw_grid(frame, args.grid))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    sys.exit(main())
