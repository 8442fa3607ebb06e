"""The tracker on the synthetic example drives in raw/ (skipped when absent), against
truth/marker.csv on the frames it found (visible frames)."""
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline.calibration import calibration_from_meta
from pipeline.config import validate_config
from pipeline.track import Marker, TrackingParams, track_video

REPO = Path(__file__).resolve().parent.parent
# goal of the issue: <= 0.10 px clean, <= 0.25 px with distortion and occlusion; the test
# tolerances leave room for the drives being regenerated with other noise.
DRIVES = {"paper_straight": 0.15, "skid_turn": 0.15, "low_friction": 0.15,
          "occluded_distorted": 0.25}


@pytest.mark.parametrize("drive", sorted(DRIVES))
def test_example_drive_track_rmse(drive):
    folder = REPO / "raw" / drive
    if not (folder / "truth" / "marker.csv").is_file():
        pytest.skip(f"raw/{drive} not generated")
    meta = yaml.safe_load((folder / "drive.yaml").read_text())
    config = validate_config(yaml.safe_load((REPO / "config" / "config.yaml").read_text()))
    cal = meta["calibration"]
    video = next(folder / n for n in ("video.mp4", "video.avi", "video.mov", "video.mkv")
                 if (folder / n).is_file())
    track = track_video(video, Marker.from_meta(meta),
                        TrackingParams.from_config(config["tracking"]),
                        fps_override=(meta.get("video") or {}).get("fps"),
                        camera_matrix=cal.get("camera_matrix"), dist_coeffs=cal.get("dist_coeffs"))
    truth = pd.read_csv(folder / "truth" / "marker.csv")
    m = track.merge(truth, on="frame", suffixes=("", "_true"))
    assert len(m) == len(truth)
    np.testing.assert_allclose(m.t_video_s, m.t_video_s_true, atol=1e-5)
    ok = ~m["lost"]
    e = np.hypot(m.u_px[ok] - m.u_px_true[ok], m.v_px[ok] - m.v_px_true[ok])
    rmse = float(np.sqrt(np.mean(e ** 2)))
    c = calibration_from_meta(meta)
    x, y = c.image_to_world(m.u_px[ok], m.v_px[ok])
    rmse_mm = 1000 * float(np.sqrt(np.mean((x - m.x_m[ok]) ** 2 + (y - m.y_m[ok]) ** 2)))
    print(f"{drive}: RMSE {rmse:.3f} px ({rmse_mm:.2f} mm), {int((~ok).sum())} lost")
    assert rmse <= DRIVES[drive]
    if "visible_fraction" in truth.columns:   # lost only where the marker is partly hidden
        assert (m.visible_fraction[~ok] < 0.95).all()
        assert ok[m.visible_fraction > 0.99].all()
