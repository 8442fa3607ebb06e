"""The synthetic hard case of the tracker (pipeline.synth.hard_case): it must reproduce the failure
class of real lab footage (fast, turning, blurred target, partly covered by a passing hand), written
as an image-sequence video that the pipeline reads."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.synth.hard_case import write_hard_case
from pipeline.video import iter_frames, probe_video


@pytest.fixture(scope="module")
def case(tmp_path_factory):
    folder = tmp_path_factory.mktemp("hard_case")
    return folder, write_hard_case(folder)


def test_hard_case_is_fast_turning_and_covered(case):
    _, info = case
    truth = info["truth"]
    speed = truth["speed_px_per_frame"].to_numpy()[1:]
    assert speed.min() >= 30 and speed.max() <= 70            # the 30-70 px/frame
    turn_deg = np.degrees(np.abs(np.diff(np.unwrap(truth["yaw_rad"]))))
    assert turn_deg.min() > 20                                  # the body turns every frame
    vis = truth["visible_fraction"].to_numpy()
    assert vis[0] == 1.0                                        # marked where fully visible
    assert (vis < 0.3).sum() >= 1 and ((vis > 0.3) & (vis < 0.9)).sum() >= 1   # hidden, half
    assert (vis >= 0.999).sum() >= 0.8 * len(vis)
    w, h = info["width"], info["height"]
    assert truth["u_px"].between(0, w - 1).all() and truth["v_px"].between(0, h - 1).all()


def test_hard_case_reads_as_an_image_sequence(case):
    folder, info = case
    video = folder / "video"
    meta = probe_video(video, fps_override=info["fps"])
    assert (meta.n_frames, meta.width, meta.height) == (len(info["truth"]), info["width"], info["height"])
    frames = list(iter_frames(video, fps_override=info["fps"]))
    np.testing.assert_allclose([t for _, t, _ in frames], info["truth"]["t_video_s"], atol=1e-9)
    # the marker (a red disc) is at its truth position in a frame where it is visible
    k = 3
    u, v = info["truth"].loc[k, ["u_px", "v_px"]]
    b, g, r = frames[k][2][int(round(v)), int(round(u))].astype(int)
    assert r > 120 and r > g + 50 and r > b + 50
