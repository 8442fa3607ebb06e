"""The tracker on the real footage of ``../shared/real`` (not in the repository): the figures of
the ``real_footage`` block of README.md and docs/tracking.md (:func:`pipeline.docs_real.real_footage`).

* ``BallToss.trz``: Tracker's example project, a ball hand-marked in frames 2-12. The track
  starts from Tracker's own mark at frame 2 (as a user's click) and is scored against the marks
  of frames 3-12 (frame 2 would score the click against itself).
* ``pendulum_film1_vga.mp4``: a swinging globe-patterned bob. Its centre in frame 0 was read off
  a saved frame. Tracked with ``lk_model: translation``; the swing periods are those between
  upward crossings of the median horizontal position, interpolated linearly.

``tests/test_track_real.py`` measures these (skipping where the footage is absent) and fails when
the committed block differs. To rewrite the block::

    python -m pipeline.real_footage --footage-dir ../shared/real --out DIR/footage.json
    python -m pipeline.docs --real-results-dir DIR README.md docs/tracking.md
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Sequence

import numpy as np

#: the file of the measured figures, in the folder given to ``pipeline.docs --real-results-dir``
FOOTAGE_JSON = "footage.json"
BALLTOSS = "BallToss.trz"
#: BallToss: the marked track, the frame whose mark is the click, the click's radius, the scored frames
BALLTOSS_TRACK, BALLTOSS_CLICK_FRAME, BALLTOSS_RADIUS_PX, BALLTOSS_SCORED = "ball", 2, 5.0, (3, 12)
PENDULUM = "pendulum_film1_vga.mp4"
#: the pendulum's bob in frame 0 (frame, u_px, v_px, radius_px), read off a saved frame
PENDULUM_MARKER = (0, 214.5, 112.5, 29.0)
#: what the pendulum is tracked with beyond the defaults: the bob's printed globe turns as it
#: swings, and an affine alignment absorbs part of that turn into a shift
PENDULUM_SETTINGS = {"lk_model": "translation"}


def _settings(params) -> dict:
    """The tracking settings that differ from :class:`~pipeline.tracking.TrackingParams`' defaults."""
    from pipeline.tracking import TrackingParams

    default = TrackingParams()
    return {f.name: getattr(params, f.name) for f in dataclasses.fields(params)
            if getattr(params, f.name) != getattr(default, f.name)}


def measure_balltoss(trz: Path, work_dir: Path) -> dict:
    """Track BallToss from Tracker's mark at :data:`BALLTOSS_CLICK_FRAME` with the default settings
    and score the track against the hand marks of :data:`BALLTOSS_SCORED` (``compare_with_marks``:
    ``rmse_px``, ``max_error_px``, ``n_frames``, ...), with the settings it was measured with and
    the ball's median step between consecutive marked frames (``mark_step_median_px``)."""
    from pipeline.tracker_io import compare_with_marks, read_tracker_project
    from pipeline.tracking import Marker, TrackingParams, track_video

    with zipfile.ZipFile(trz) as z:
        name = next(n for n in z.namelist() if n.endswith(".mp4"))
        video = Path(work_dir) / "balltoss.mp4"
        video.write_bytes(z.read(name))
    marks = read_tracker_project(trz).tracks[BALLTOSS_TRACK]
    start = marks[marks.frame == BALLTOSS_CLICK_FRAME].iloc[0]
    params = TrackingParams()
    marker = Marker(BALLTOSS_CLICK_FRAME, float(start.u_px), float(start.v_px), BALLTOSS_RADIUS_PX)
    track = track_video(video, marker, params)
    first, last = BALLTOSS_SCORED
    res = compare_with_marks(track, marks[(marks.frame >= first) & (marks.frame <= last)])
    steps = marks.sort_values("frame")[["frame", "u_px", "v_px"]].diff().dropna()
    steps = steps[steps.frame == 1]
    return {**res, "mark_step_median_px": float(np.median(np.hypot(steps.u_px, steps.v_px))), "file": trz.name, "click_frame": BALLTOSS_CLICK_FRAME, "click_radius_px": BALLTOSS_RADIUS_PX,
            "scored_frames": [first, last], "settings": _settings(params)}


def swing_periods(t_s: np.ndarray, u_px: np.ndarray) -> np.ndarray:
    """Periods between the upward crossings of the median of ``u_px`` (linearly interpolated), s."""
    x = u_px - np.median(u_px)
    i = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    crossings = t_s[i] - x[i] * (t_s[i + 1] - t_s[i]) / (x[i + 1] - x[i])
    return np.diff(crossings)


def measure_pendulum(mp4: Path) -> dict:
    """Track the pendulum film from :data:`PENDULUM_MARKER` with :data:`PENDULUM_SETTINGS`: frames,
    fps, lost frames and the swing periods' count, mean, standard deviation (ddof 1) and range."""
    from pipeline.tracking import Marker, TrackingParams, track_video

    params = TrackingParams(**PENDULUM_SETTINGS)
    track = track_video(mp4, Marker(*PENDULUM_MARKER), params)
    t_s = track["t_video_s"].to_numpy()
    p = swing_periods(t_s, track["u_px"].to_numpy())
    return {"file": mp4.name, "n_frames": int(len(track)), "fps": float((len(t_s) - 1) / (t_s[-1] - t_s[0])),
            "n_lost": int(track["lost"].sum()), "marker": list(PENDULUM_MARKER),
            "n_periods": int(len(p)), "period_mean_s": float(p.mean()), "period_std_s": float(p.std(ddof=1)),
            "period_range_s": float(np.ptp(p)), "settings": _settings(params)}


def measure(footage_dir: Path) -> dict:
    """Both measurements (``balltoss``, ``pendulum``), each None where its file is absent."""
    footage_dir = Path(footage_dir)
    out: dict = {"balltoss": None, "pendulum": None}
    if (footage_dir / BALLTOSS).is_file():
        with tempfile.TemporaryDirectory(prefix="slipstudy-footage-") as tmp:
            out["balltoss"] = measure_balltoss(footage_dir / BALLTOSS, Path(tmp))
    if (footage_dir / PENDULUM).is_file():
        out["pendulum"] = measure_pendulum(footage_dir / PENDULUM)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--footage-dir", default="../shared/real", help="the folder holding "
                        f"{BALLTOSS} and {PENDULUM}")
    parser.add_argument("--out", required=True, help=f"the JSON to write (name it {FOOTAGE_JSON} in "
                        "the folder given to pipeline.docs --real-results-dir)")
    args = parser.parse_args(argv)
    figures = measure(Path(args.footage_dir))
    if not any(figures.values()):
        print(f"slipstudy real_footage error: neither {BALLTOSS} nor {PENDULUM} in {args.footage_dir} "
              "(give --footage-dir the folder holding them)", file=sys.stderr)
        return 1
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
