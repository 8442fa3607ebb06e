"""The tracker on real footage in ../shared/real (skipped when absent).

* BallToss.trz: Tracker's example project, a ball hand-marked in frames 2-12. We start from
  the mark at frame 2 (as a user's click) and compare with the marks of frames 3-12.
* pendulum_film1_vga.mp4: a swinging globe-patterned bob, 1535 frames at 59.9 fps. The bob
  centre in frame 0 was read off a saved frame: (214.5, 112.5) px, radius ~29 px. Goals:
  no lost frame; the swing period constant over the film (periods between upward crossings
  of the median horizontal position, interpolated linearly).
"""
import zipfile

import numpy as np
import pytest

from conftest import SHARED_REAL
from pipeline.tracking import Marker, TrackingParams, track_video
from pipeline.tracker_io import compare_with_marks, read_tracker_project

BALLTOSS = SHARED_REAL / "BallToss.trz"
PENDULUM = SHARED_REAL / "pendulum_film1_vga.mp4"


@pytest.mark.skipif(not BALLTOSS.is_file(), reason="../shared/real/BallToss.trz not present")
def test_balltoss_against_tracker_hand_marks(tmp_path):
    with zipfile.ZipFile(BALLTOSS) as z:
        name = next(n for n in z.namelist() if n.endswith(".mp4"))
        video = tmp_path / "balltoss.mp4"
        video.write_bytes(z.read(name))
    marks = read_tracker_project(BALLTOSS).tracks["ball"]
    start = marks[marks.frame == 2].iloc[0]
    track = track_video(video, Marker(2, start.u_px, start.v_px, 5.0), TrackingParams())
    # frame 2 is where the click is (Tracker's own mark): scoring it would score the click against
    # itself, so frames 3-12 are scored
    res = compare_with_marks(track, marks[(marks.frame >= 3) & (marks.frame <= 12)])
    print(f"BallToss: RMSE {res['rmse_px']:.3f} px, max {res['max_error_px']:.3f} px over "
          f"{res['n_frames']} frames")
    assert res["n_frames"] == 10
    # the figures README.md and docs/tracking.md give are this run's
    _docs_give(f"{res['rmse_px']:.2f} px RMS from Tracker's hand marks on frames 3–12",
               f"{res['rmse_px']:.2f} px RMS against the hand marks of frames 3–12\n(max "
               f"{res['max_error_px']:.2f} px")
    # measured 0.66 px RMS (tracking.centre: mark, the default); the bound is twice that
    assert res["rmse_px"] <= 1.3


def _docs_give(readme: str, tracking_md: str) -> None:
    """README.md and docs/tracking.md state these measured figures (line breaks as spaces)."""
    from tests.conftest import REPO

    for path, text in ((REPO / "README.md", readme), (REPO / "docs" / "tracking.md", tracking_md)):
        doc = " ".join(path.read_text(encoding="utf-8").split())
        assert " ".join(text.split()) in doc, f"{path.name} does not give this run's figures: {text!r}"


def _periods(t, u):
    x = u - np.median(u)
    i = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    crossings = t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])
    return np.diff(crossings)


@pytest.mark.skipif(not PENDULUM.is_file(), reason="../shared/real/pendulum_film1_vga.mp4 not present")
def test_pendulum_no_lost_frames_and_steady_period():
    # The bob is a ball whose printed globe turns in the image as it swings: an affine
    # alignment (the default, for flat markers seen in changing perspective) absorbs part of
    # that turn into a shift (measured: period std 18 ms); translation only: 6 ms.
    track = track_video(PENDULUM, Marker(0, 214.5, 112.5, 29.0),
                        TrackingParams(lk_model="translation"))
    assert len(track) == 1535
    assert int(track["lost"].sum()) == 0
    p = _periods(track["t_video_s"].to_numpy(), track["u_px"].to_numpy())
    print(f"pendulum: {len(p)} periods, mean {p.mean():.4f} s, std {1000 * p.std(ddof=1):.1f} ms, "
          f"range {1000 * np.ptp(p):.1f} ms")
    assert len(p) >= 20
    _docs_give(f"{len(p)} periods of {p.mean():.3f} s with {1000 * p.std(ddof=1):.1f} ms standard deviation",
               f"{len(p)} periods of {p.mean():.3f} s, standard deviation {1000 * p.std(ddof=1):.1f} ms")
    # measured 6.3 ms (24 periods of 1.025 s); 1 % of the period (10.2 ms) is 1.6 times that
    assert p.std(ddof=1) < 0.01 * p.mean()
