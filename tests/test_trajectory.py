"""Trajectory: world mapping of visible frames, Savitzky-Golay smoothing, gaps, CLI."""
import json

import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline.calibration import calibration_from_meta
from pipeline.trajectory import main as traj_main, smooth_trajectory, track_to_world


def test_constant_velocity_is_exact():
    t = np.arange(100) / 30
    out = smooth_trajectory(t, 0.5 * t + 1, -0.2 * t, window_s=0.25, polyorder=3)
    assert list(out.columns) == ["t_s", "x_m", "y_m", "s_m", "v_mps", "a_mps2"]
    np.testing.assert_allclose(out.v_mps, np.hypot(0.5, 0.2), atol=1e-9)
    np.testing.assert_allclose(out.a_mps2, 0, atol=1e-9)
    assert out.s_m.iloc[-1] == pytest.approx(np.hypot(0.5, 0.2) * t[-1], rel=1e-9)


def test_uniform_acceleration():
    t = np.arange(120) / 60
    x = 0.3 * t ** 2
    out = smooth_trajectory(t, x, np.zeros_like(t), window_s=0.2, polyorder=3)
    np.testing.assert_allclose(out.v_mps[1:], 0.6 * t[1:], atol=1e-6)
    np.testing.assert_allclose(out.a_mps2[1:], 0.6, atol=1e-6)


def test_jitter_at_rest_adds_little_length():
    rng = np.random.default_rng(0)
    t = np.arange(300) / 30
    x = rng.normal(0, 2e-4, t.size)     # 0.2 mm jitter, e.g. 0.1 px at 2 mm/px
    y = rng.normal(0, 2e-4, t.size)
    raw_len = np.hypot(np.diff(x), np.diff(y)).sum()
    out = smooth_trajectory(t, x, y, window_s=0.5, polyorder=2)
    assert out.s_m.iloc[-1] < 0.25 * raw_len


def test_gaps_split_segments_and_rows_only_at_visible_frames():
    t = np.arange(90) / 30
    keep = np.ones(90, bool)
    keep[40:60] = False   # a long gap (0.67 s): not bridged
    keep[10] = False      # a short one: bridged for the filter
    x = 0.4 * t
    out = smooth_trajectory(t[keep], x[keep], np.zeros(keep.sum()), window_s=0.25, polyorder=3,
                            max_gap_s=0.2)
    assert len(out) == keep.sum()
    np.testing.assert_allclose(out.t_s, t[keep])
    np.testing.assert_allclose(out.v_mps, 0.4, atol=1e-9)
    np.testing.assert_allclose(out.s_m.iloc[-1], x[keep][-1] - x[keep][0], rtol=1e-9)


def test_track_to_world_skips_lost_frames():
    cal = calibration_from_meta({"calibration": {"image_points": [[0, 0], [100, 0]],
                                                 "world_points": [[0, 0], [1, 0]]}})
    track = pd.DataFrame({"frame": [0, 1, 2], "t_video_s": [0, 0.1, 0.2],
                          "u_px": [10.0, np.nan, 30.0], "v_px": [0.0, np.nan, -50.0],
                          "score": [1, 0.2, 0.9], "lost": [False, True, False]})
    w = track_to_world(track, cal)
    assert list(w.frame) == [0, 2]
    np.testing.assert_allclose(w.x_m, [0.1, 0.3])
    np.testing.assert_allclose(w.y_m, [0.0, 0.5])


def test_cli_applies_sync_offset(tmp_path):
    meta = {"robot": "leo_rover", "marker": {"frame": 0, "center_px": [1, 1], "radius_px": 3},
            "calibration": {"image_points": [[0, 0], [200, 0]], "world_points": [[0, 0], [1, 0]]}}
    (tmp_path / "drive.yaml").write_text(yaml.safe_dump(meta))
    t = np.arange(60) / 30
    pd.DataFrame({"frame": range(60), "t_video_s": t, "u_px": 20 + 60 * t, "v_px": 50.0,
                  "score": 0.99, "lost": False}).to_csv(tmp_path / "track.csv", index=False)
    (tmp_path / "sync.json").write_text(json.dumps({"offset_s": 2.5, "method": "x",
                                                    "uncertainty_s": 0.01}))
    out = tmp_path / "trajectory.csv"
    from pipeline.measured import main as measured_main

    measured_main(["--drive", "d", "--meta", str(tmp_path / "drive.yaml"), "--track",
                   str(tmp_path / "track.csv"), "--out-measured", str(tmp_path / "measured.csv")])
    traj_main(["--drive", "d", "--params", json.dumps({"trajectory": {"savgol_window_s": 0.3}}),
               "--measured", str(tmp_path / "measured.csv"),
               "--sync", str(tmp_path / "sync.json"), "--out-trajectory", str(out)])
    tr = pd.read_csv(out)
    assert list(tr.columns) == ["t_s", "x_m", "y_m", "s_m", "v_mps", "a_mps2"]
    np.testing.assert_allclose(tr.t_s, t + 2.5)
    np.testing.assert_allclose(tr.v_mps, 0.3, atol=1e-6)


def test_jittered_timestamps_get_values_at_their_own_times():
    """Container timestamps jitter; the smoothed value belongs to the sample's time, not the grid's."""
    from pipeline.trajectory import smooth_trajectory

    rng = np.random.default_rng(2)
    t = np.arange(90) / 30.0 + rng.uniform(-0.012, 0.012, 90)   # +-12 ms on a 33 ms frame period
    t[0] = 0.0
    x = 0.4 * t                                                   # straight line at 0.4 m/s
    out = smooth_trajectory(t, x, np.zeros_like(t), window_s=0.25, polyorder=3)
    assert np.abs(out["x_m"].to_numpy() - x).max() < 2e-3      # grid-snapped values: up to 4.8 mm
    assert np.abs(out["v_mps"].to_numpy()[5:-5] - 0.4).max() < 0.05


def test_heading_is_smoothed_with_its_rate():
    """A tag's heading (track.csv yaw_rad) goes through the same filter: a constant turn rate
    across the +-pi wrap comes out unwrapped with that rate."""
    t = np.arange(0, 3, 1 / 30)
    yaw = np.angle(np.exp(1j * (3.0 + 0.8 * t)))         # wraps at pi
    traj = smooth_trajectory(t, np.cos(t), np.sin(t), window_s=0.25, polyorder=3, yaw_rad=yaw)
    assert list(traj.columns[-2:]) == ["yaw_rad", "omega_rads"]
    np.testing.assert_allclose(traj["omega_rads"], 0.8, atol=1e-6)
    np.testing.assert_allclose(traj["yaw_rad"], 3.0 + 0.8 * t, atol=1e-6)
    plain = smooth_trajectory(t, np.cos(t), np.sin(t), window_s=0.25, polyorder=3)
    assert "yaw_rad" not in plain.columns
