"""The tracker's accuracy on small synthetic videos with an exact sub-pixel truth.

The videos are those of ``tests/test_track.py`` (:func:`footage`): 160x120 px, 60 frames at
30 fps, a red disc of radius 7 px in a white ring on a textured floor, sensor noise sigma 2,
H.264 (``pipeline.bench_tracking.render_marker_video``, seeded, so the same bytes every time):

* ``clean``: no lens distortion, nothing in the way;
* ``hard``: a k1 = -0.25, k2 = 0.08 lens and a 6 px bar crossing the marker's path;
* ``hidden``: a 26 px bar that hides the marker completely for a few frames.

:func:`measure` tracks them with the settings a user can choose and returns one row per case;
``python -m pipeline.docs --only tracking_accuracy`` writes the rows into docs/tracking.md.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

#: the lens of the ``hard`` video (pixels of a 160x120 image)
CAMERA_MATRIX = np.array([[150.0, 0, 80], [0, 150.0, 60], [0, 0, 1]])
DIST_COEFFS = np.array([-0.25, 0.08, 0, 0, 0])
RADIUS_PX = 7.0
#: a user's click 2 px off the marker's centre (u, v)
CLICK_OFFSET_PX = (1.2, -1.6)


def footage(out_dir: Path) -> dict[str, tuple[Path, pd.DataFrame]]:
    """Render the three videos into ``out_dir``: ``{name: (path, truth)}``, the truth per frame
    with ``u_px``, ``v_px`` and ``visible_fraction``."""
    from pipeline.bench_tracking import Occluder, render_marker_video

    specs = {
        "clean": dict(seed=3),
        "hard": dict(seed=4, camera_matrix=CAMERA_MATRIX, dist_coeffs=DIST_COEFFS,
                     occluder=Occluder(95, 6)),
        "hidden": dict(seed=5, occluder=Occluder(88, 26)),
    }
    out = {}
    for name, kw in specs.items():
        path = Path(out_dir) / f"{name}.mp4"
        out[name] = (path, render_marker_video(path, radius_px=RADIUS_PX, **kw))
    return out


def track_error_px(track: pd.DataFrame, truth: pd.DataFrame,
                   frames: np.ndarray | None = None) -> tuple[float, float]:
    """RMS and maximum distance (px) between the found positions and the truth, over the frames
    the tracker did not mark lost (and within ``frames``, a boolean mask, when given)."""
    ok = ~track["lost"].to_numpy()
    if frames is not None:
        ok &= frames
    e = np.hypot(track["u_px"].to_numpy()[ok] - truth["u_px"].to_numpy()[ok],
                 track["v_px"].to_numpy()[ok] - truth["v_px"].to_numpy()[ok])
    return float(np.sqrt(np.mean(e ** 2))), float(e.max())


@dataclass(frozen=True)
class Case:
    """One tracked run: the video, the settings that differ from the defaults, the lens given."""
    label: str
    video: str
    params: dict
    lens: bool = False
    click_off: bool = False


CASES = (
    Case("defaults (LK affine, centre of the mark)", "clean", {}),
    Case("subpixel: quadratic", "clean", {"subpixel": "quadratic"}),
    Case("subpixel: gaussian", "clean", {"subpixel": "gaussian"}),
    Case("subpixel: centroid", "clean", {"subpixel": "centroid"}),
    Case("defaults, click 2 px off", "clean", {}, click_off=True),
    Case("defaults, lens model given", "hard", {}, lens=True),
    Case("defaults, lens model not given", "hard", {}),
    Case("defaults, lens model given, click 2 px off", "hard", {}, lens=True, click_off=True),
    Case("defaults (frames with > 95 % of the marker visible)", "hidden", {}),
)


def measure(out_dir: Path, cases: tuple[Case, ...] = CASES) -> list[dict]:
    """Track every case; rows with ``label``, ``video``, ``n_frames``, ``n_lost``,
    ``rmse_px``, ``max_px`` and ``n_hidden`` (frames with under 20 % of the marker visible)."""
    from pipeline.tracking import Marker, TrackingParams, track_frames
    from pipeline.video import iter_frames

    videos = footage(out_dir)
    rows = []
    for case in cases:
        path, truth = videos[case.video]
        du, dv = CLICK_OFFSET_PX if case.click_off else (0.0, 0.0)
        marker = Marker(0, float(truth.u_px[0]) + du, float(truth.v_px[0]) + dv, RADIUS_PX)
        lens = dict(camera_matrix=CAMERA_MATRIX, dist_coeffs=DIST_COEFFS) if case.lens else {}
        track = track_frames(iter_frames(path), marker, replace(TrackingParams(), **case.params),
                             **lens)
        visible = truth["visible_fraction"].to_numpy()
        rmse, worst = track_error_px(track, truth, visible > 0.95 if case.video == "hidden" else None)
        rows.append(dict(label=case.label, video=case.video, n_frames=len(track),
                         n_lost=int(track["lost"].sum()), n_hidden=int((visible < 0.2).sum()),
                         rmse_px=rmse, max_px=worst))
    return rows
