"""The marker tracker on synthetic footage with a known sub-pixel path.

Videos: 160x120, 60 frames, textured floor, anti-aliased red disc in a white ring, sensor
noise, H.264 (``pipeline.tracking_accuracy.footage``). Tolerances are the issue's
goals: RMSE <= 0.10 px on clean footage, <= 0.25 px with lens distortion and occlusion.
"""
import json
import math

import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline.errors import PipelineError
from pipeline.track import main as track_main
from pipeline.tracking import (Marker, Template, TrackingParams, quadratic_peak, to_tracker_text,
                               track_frames, track_video, update_template)
from pipeline.tracker_io import read_tracker_text, tracker_marks_from_text, compare_with_marks
from pipeline.tracking_accuracy import (CAMERA_MATRIX, DIST_COEFFS, RADIUS_PX, footage,
                                        track_error_px)
from pipeline.video import iter_frames

K, D, RADIUS = CAMERA_MATRIX, DIST_COEFFS, RADIUS_PX


_rmse = track_error_px


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    # the footage docs/tracking.md's accuracy table is measured on (pipeline.tracking_accuracy)
    return footage(tmp_path_factory.mktemp("track"))


def _marker(truth, frame=0):
    return Marker(frame, float(truth.u_px[frame]), float(truth.v_px[frame]), RADIUS)


def test_clean_footage_rmse_below_0_10_px(videos):
    path, truth = videos["clean"]
    track = track_frames(iter_frames(path), _marker(truth), TrackingParams())
    assert list(track.columns) == ["frame", "t_video_s", "u_px", "v_px", "score", "lost"]
    assert not track["lost"].any()
    rmse, _ = _rmse(track, truth)
    assert rmse <= 0.10, rmse
    assert track["score"].between(0, 1).all()


def test_distortion_and_partial_occlusion_rmse_below_0_25_px(videos):
    path, truth = videos["hard"]
    track = track_frames(iter_frames(path), _marker(truth), TrackingParams(),
                         camera_matrix=K, dist_coeffs=D)
    rmse, _ = _rmse(track, truth)
    assert rmse <= 0.25, rmse
    # only frames with a good part of the marker hidden may be lost
    assert (truth["visible_fraction"][track["lost"]] < 0.9).all()


def test_lens_model_matters(videos):
    """Without the lens model the distorted marker's shape change biases the track."""
    path, truth = videos["hard"]
    with_lens = _rmse(track_frames(iter_frames(path), _marker(truth), TrackingParams(),
                                   camera_matrix=K, dist_coeffs=D), truth)[0]
    without = _rmse(track_frames(iter_frames(path), _marker(truth), TrackingParams()), truth)[0]
    assert with_lens < without


def test_hidden_marker_is_lost_then_reacquired(videos):
    path, truth = videos["hidden"]
    track = track_frames(iter_frames(path), _marker(truth), TrackingParams())
    hidden = truth["visible_fraction"].to_numpy() < 0.2
    assert hidden.any()
    lost = track["lost"].to_numpy()
    assert lost[hidden].all()                       # never an invented position
    assert track.loc[lost, ["u_px", "v_px"]].isna().all().all()
    last_hidden = np.flatnonzero(hidden)[-1]
    back = truth["visible_fraction"].to_numpy() > 0.95
    assert not lost[last_hidden:][back[last_hidden:]].any()   # re-acquired after the occluder
    vis = truth["visible_fraction"].to_numpy() > 0.95
    ok = vis & ~lost
    e = np.hypot(track.u_px[ok] - truth.u_px[ok], track.v_px[ok] - truth.v_px[ok])
    assert np.sqrt(np.mean(e ** 2)) <= 0.10


def test_frames_before_the_key_frame_are_tracked_backwards(videos):
    path, truth = videos["clean"]
    track = track_frames(iter_frames(path), _marker(truth, frame=30), TrackingParams())
    assert len(track) == len(truth)
    # the key frame's row is the centre of the mark found from the click, not the click
    assert track.loc[track.frame == 30, "u_px"].item() == pytest.approx(truth.u_px[30], abs=0.1)
    rmse, _ = _rmse(track, truth)
    assert rmse <= 0.10, rmse


@pytest.mark.parametrize("plane", [None, np.eye(3)], ids=["image", "plane"])
@pytest.mark.parametrize("name, bound_px", [("clean", 0.10), ("hard", 0.16)])
def test_a_click_2_px_off_still_tracks_the_centre_of_the_mark(videos, name, plane, bound_px):
    """The click only seeds the search: 2 px off, the track is the mark's centre (measured
    0.041-0.044 px clean, 0.072-0.081 px with distortion and occlusion; bounds twice that).
    The synthetic view is fronto-parallel, so the identity is its plane homography (the
    radial model); without one the click snaps to the centre of point symmetry."""
    path, truth = videos[name]
    lens = dict(camera_matrix=K, dist_coeffs=D) if name == "hard" else {}
    click = Marker(0, float(truth.u_px[0]) + 1.2, float(truth.v_px[0]) - 1.6, RADIUS)
    track = track_frames(iter_frames(path), click, TrackingParams(), plane_homography=plane,
                         **lens)
    assert _rmse(track, truth)[0] <= bound_px
    clicked = track_frames(iter_frames(path), click, TrackingParams(centre="click"),
                           plane_homography=plane, **lens)
    assert _rmse(clicked, truth)[0] > 1.5     # centre: click follows the clicked point


def test_backward_pass_does_not_change_the_forward_track(videos):
    """The forward pass from the key frame starts from the key template, whatever the frames
    before it did to the template (the same rows as a clip that starts at the key frame)."""
    path, truth = videos["clean"]
    full = track_frames(iter_frames(path), _marker(truth, frame=30), TrackingParams())
    clip = track_frames(((i, t, f) for i, t, f in iter_frames(path) if i >= 30),
                        _marker(truth, frame=30), TrackingParams())
    forward = full[full.frame >= 30].reset_index(drop=True)
    pd.testing.assert_frame_equal(forward, clip.reset_index(drop=True))


def test_marker_outside_image_raises(videos):
    path, truth = videos["clean"]
    with pytest.raises(PipelineError) as exc:
        track_frames(iter_frames(path), Marker(0, 500.0, 10.0, RADIUS), TrackingParams())
    assert exc.value.key == "marker.center_px"
    with pytest.raises(PipelineError) as exc:
        track_frames(iter_frames(path), Marker(999, 50.0, 50.0, RADIUS), TrackingParams())
    assert exc.value.key == "marker.frame"


@pytest.mark.parametrize("method", ["quadratic", "gaussian", "centroid"])
def test_other_subpixel_methods_work_but_lk_is_best(videos, method):
    path, truth = videos["clean"]
    other = _rmse(track_frames(iter_frames(path), _marker(truth),
                               TrackingParams(subpixel=method)), truth)[0]
    lk = _rmse(track_frames(iter_frames(path), _marker(truth), TrackingParams()), truth)[0]
    assert other < 0.3
    assert lk <= other + 0.01


def test_quadratic_peak_recovers_offset_and_skips_edges():
    y, x = np.mgrid[-3:4, -3:4].astype(float)
    z = 1 - 0.1 * ((x - 0.3) ** 2 + 0.5 * (y + 0.2) ** 2)
    dx, dy = quadratic_peak(z, 3, 3)
    assert dx == pytest.approx(0.3, abs=1e-9) and dy == pytest.approx(-0.2, abs=1e-9)
    assert quadratic_peak(z, 0, 3) == (0.0, 0.0)
    assert quadratic_peak(z, 3, 6) == (0.0, 0.0)


def test_template_policy():
    rng = np.random.default_rng(0)
    src = rng.uniform(0, 255, (31, 31)).astype(np.float32)
    key = src[8:23, 8:23].copy()
    p = TrackingParams(template_update_low=0.8, template_update_high=0.95)
    t = Template(key.copy(), 4.0, src)
    t.shape = np.diag([0.8, 0.9])                      # the marker has shrunk since the key frame
    update_template(t, 0.97, p)                        # good: keep
    assert np.array_equal(t.current, key)
    update_template(t, 0.5, p)                         # poor (occlusion): keep
    assert np.array_equal(t.current, key)
    update_template(t, 0.9, p)                         # fair: the KEY template, re-warped
    warped = t.current.copy()
    assert not np.array_equal(warped, key)
    # the warped template samples the key frame at shape^-1 y: its centre row, 2 px right,
    # shows the key frame 2/0.8 = 2.5 px right of the centre
    assert warped[7, 9] == pytest.approx(0.5 * (src[15, 17] + src[15, 18]), abs=1e-3)
    update_template(t, 0.9, p)                         # again: identical, nothing accumulates
    assert np.array_equal(t.current, warped)
    assert np.array_equal(t.key, key)


def test_params_from_config_and_guards():
    p = TrackingParams.from_config({"search_radius_px": 10, "subpixel": "quadratic",
                                    "lk_iterations": 5})
    assert p.search_radius_px == 10.0 and p.subpixel == "quadratic" and p.lk_iterations == 5
    with pytest.raises(PipelineError):
        TrackingParams(subpixel="magic")


def test_cli_writes_track_and_tracker_text(videos, tmp_path):
    path, truth = videos["clean"]
    meta = {"robot": "leo_rover",
            "calibration": {"image_points": [[0, 0], [100, 0]], "world_points": [[0, 0], [1, 0]]},
            "marker": {"frame": 0, "center_px": [float(truth.u_px[0]), float(truth.v_px[0])],
                       "radius_px": RADIUS}}
    (tmp_path / "drive.yaml").write_text(yaml.safe_dump(meta))
    out, txt = tmp_path / "track.csv", tmp_path / "track_tracker.txt"
    track_main(["--drive", "d1", "--params", json.dumps({"tracking": {"lost_score": 0.6}}),
                "--meta", str(tmp_path / "drive.yaml"), "--video", str(path),
                "--out-track", str(out), "--out-tracker-text", str(txt)])
    track = pd.read_csv(out)
    assert list(track.columns) == ["frame", "t_video_s", "u_px", "v_px", "score", "lost"]
    assert len(track) == 60
    # the Tracker text is read back as Tracker data and lands on our track
    data = read_tracker_text(txt)
    assert {"t", "x", "y"} <= set(data.columns) and data.attrs["track_name"] == "d1 marker"
    marks, method = tracker_marks_from_text(data.drop(columns=["frame"]), track)
    res = compare_with_marks(track, marks)
    assert res["n_frames"] == 60 and res["rmse_px"] < 1e-3


def test_cli_marker_outside_names_meta(videos, tmp_path):
    path, _ = videos["clean"]
    meta = {"robot": "leo_rover",
            "calibration": {"image_points": [[0, 0], [100, 0]], "world_points": [[0, 0], [1, 0]]},
            "marker": {"frame": 0, "center_px": [400.0, 10.0], "radius_px": 5}}
    (tmp_path / "drive.yaml").write_text(yaml.safe_dump(meta))
    with pytest.raises(PipelineError) as exc:
        track_main(["--drive", "d1", "--meta", str(tmp_path / "drive.yaml"), "--video", str(path),
                    "--out-track", str(tmp_path / "t.csv"),
                    "--out-tracker-text", str(tmp_path / "t.txt")])
    assert exc.value.key == "marker.center_px" and exc.value.drive == "d1"
    assert not (tmp_path / "t.csv").exists()
