"""ArUco tags: the robot's tag tracked (centre and heading) and the camera calibrated from
the floor tags, on the tag example drives in raw/ (skipped when absent), against their truth."""
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline.calibration import calibration_from_meta
from pipeline.errors import PipelineError
from pipeline.tracking import TrackingParams
from pipeline.tracking.run import prefetch
from pipeline.tracking.tag import TagMarker, track_tag_frames
from pipeline.video import iter_frames

REPO = Path(__file__).resolve().parent.parent
TAG_DRIVES = ("tags_straight", "tags_turn")


def _drive(name):
    folder = REPO / "raw" / name
    if not (folder / "truth" / "marker.csv").is_file():
        pytest.skip(f"raw/{name} not generated")
    meta = yaml.safe_load((folder / "drive.yaml").read_text())
    truth = json.loads((folder / "truth" / "truth.json").read_text())
    return folder, meta, truth


@pytest.mark.parametrize("name", TAG_DRIVES)
def test_floor_tags_calibrate_the_camera(name):
    """Focal length estimated (no camera_matrix given) and the marker plane's mapping against
    the truth: measured 0.2 px focal, 0.10-0.17 mm RMS on the marker's path (bounds about twice);
    the clicked-points calibration of the same view (0.5-1.1 px clicks) is ~1 mm off."""
    folder, meta, truth = _drive(name)
    cal = calibration_from_meta(meta, drive=name, file=folder / "drive.yaml")
    assert cal.camera["focal_estimated"]
    assert cal.camera["focal_px"] == pytest.approx(truth["camera"]["camera_matrix"][0][0], abs=1.0)
    assert np.allclose(cal.camera["position_m"], truth["camera"]["position_m"], atol=0.005)
    assert cal.camera["reprojection_px"] < 0.6
    marker = pd.read_csv(folder / "truth" / "marker.csv")
    x, y = cal.image_to_world(marker.u_px, marker.v_px)
    err_mm = 1000 * np.sqrt(np.mean((x - marker.x_m) ** 2 + (y - marker.y_m) ** 2))
    clicked = calibration_from_meta({"calibration": truth["clicked_calibration"]})
    xc, yc = clicked.image_to_world(marker.u_px, marker.v_px)
    clicked_mm = 1000 * np.sqrt(np.mean((xc - marker.x_m) ** 2 + (yc - marker.y_m) ** 2))
    print(f"{name}: tags {err_mm:.2f} mm, clicked points {clicked_mm:.2f} mm from the truth")
    assert err_mm <= 0.35
    assert err_mm < clicked_mm


@pytest.mark.parametrize("name", TAG_DRIVES)
def test_tag_centre_and_heading_every_frame(name):
    """Measured: centre 0.032-0.033 px RMS, heading 0.10-0.15 degrees RMS, no frame lost
    (bounds about twice: 0.07 px, 0.3 degrees)."""
    folder, meta, _ = _drive(name)
    cal = calibration_from_meta(meta, drive=name, file=folder / "drive.yaml")
    track = track_tag_frames(prefetch(iter_frames(folder / "video.mp4")), TagMarker.from_meta(meta),
                             TrackingParams(), cal)
    truth = pd.read_csv(folder / "truth" / "marker.csv")
    m = track.merge(truth, on="frame", suffixes=("", "_true"))
    assert not m["lost"].any()
    e = np.hypot(m.u_px - m.u_px_true, m.v_px - m.v_px_true)
    dyaw = np.degrees(np.angle(np.exp(1j * (m.yaw_rad - m.yaw_rad_true))))
    rmse, yaw_rms = float(np.sqrt(np.mean(e ** 2))), float(np.sqrt(np.mean(dyaw ** 2)))
    print(f"{name}: centre {rmse:.3f} px, heading {yaw_rms:.3f} deg RMS")
    assert rmse <= 0.07
    assert yaw_rms <= 0.3
    assert m["score"].between(0, 1).all()
    if name == "tags_turn":     # it turns: the heading changes by more than 60 degrees
        assert np.ptp(np.unwrap(m.yaw_rad)) > math.radians(60)


def test_too_few_floor_tags_named(tmp_path):
    folder, meta, _ = _drive("tags_straight")
    meta["calibration"]["aruco"]["tags"] = {40: [0.0, 0.0], 41: [1.0, 0.0], 3: [-0.15, -0.45]}
    with pytest.raises(PipelineError) as err:
        calibration_from_meta(meta, drive="d", file=folder / "drive.yaml")
    assert err.value.key == "calibration.aruco.tags"
    assert "[40, 41]" not in str(err.value) and "found: [3]" in str(err.value)


def test_floor_tags_need_the_marker_height():
    folder, meta, _ = _drive("tags_straight")
    del meta["marker"]["height_m"]
    with pytest.raises(PipelineError) as err:
        calibration_from_meta(meta, drive="d", file=folder / "drive.yaml")
    assert err.value.key == "marker.height_m"


def test_track_json_reports_the_solved_camera(tmp_path):
    """track.json of a tag drive: the camera (focal estimated, reprojection error) and a scale
    uncertainty from the floor tags' corners (slip.json's uncertainty needs it)."""
    import subprocess
    import sys

    folder, meta, truth = _drive("tags_turn")
    out = tmp_path / "track.json"
    proc = subprocess.run([sys.executable, "-m", "pipeline.track", "--drive", "tags_turn", "--params", "{}",
                           "--meta", str(folder / "drive.yaml"), "--video", str(folder / "video.mp4"),
                           "--out-track", str(tmp_path / "track.csv"), "--out-tracker-text",
                           str(tmp_path / "t.txt"), "--out-track-json", str(out)],
                          cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    cal = json.loads(out.read_text())["calibration"]
    assert cal["camera"]["focal_estimated"] and cal["camera"]["tags"] == [3, 4, 5, 6]
    assert cal["camera"]["reprojection_px"] == cal["residual_px"] < 0.6
    assert 0 < cal["scale_rel_uncertainty"] < 0.01
    assert "yaw_rad" in pd.read_csv(tmp_path / "track.csv").columns


def test_hidden_tag_is_lost_then_found_again():
    """A hand over the tag (frames 60-74 painted over): those frames are lost, never an invented
    pose; the tag is found again right after and tracked as before."""
    folder, meta, _ = _drive("tags_turn")
    cal = calibration_from_meta(meta, drive="tags_turn", file=folder / "drive.yaml")
    truth = pd.read_csv(folder / "truth" / "marker.csv")
    hidden = range(60, 75)

    def frames():
        for i, t, bgr in iter_frames(folder / "video.mp4"):
            if i in hidden:
                bgr = bgr.copy()
                u, v = int(truth.u_px[i]), int(truth.v_px[i])
                bgr[v - 25:v + 25, u - 25:u + 25] = (120, 110, 100)
            yield i, t, bgr

    track = track_tag_frames(frames(), TagMarker.from_meta(meta), TrackingParams(), cal)
    lost = track.set_index("frame")["lost"]
    assert lost.loc[list(hidden)].all()
    assert track.loc[track.lost, ["u_px", "v_px", "yaw_rad"]].isna().all().all()
    assert not lost.drop(list(hidden)).any()
    m = track.merge(truth, on="frame", suffixes=("", "_true"))
    ok = ~m["lost"]
    e = np.hypot(m.u_px[ok] - m.u_px_true[ok], m.v_px[ok] - m.v_px_true[ok])
    assert float(np.sqrt(np.mean(e ** 2))) <= 0.07
