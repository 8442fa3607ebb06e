"""validation.json against hand-built results with known answers."""
from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from pipeline.errors import PipelineError
from pipeline.validate import main, position_errors, track_errors, validate

FPS = 30.0


def _marker(n=60, hidden=range(20, 25)):
    f = np.arange(n)
    t = f / FPS
    vis = np.ones(n)
    vis[list(hidden)] = 0.0
    return pd.DataFrame({"frame": f, "t_video_s": t, "u_px": 100 + f * 1.0, "v_px": 50 + 2.0 * f,
                         "x_m": 0.5 * t, "y_m": 0.1 + 0 * t, "visible_fraction": vis})


def _track(marker, du=3.0, dv=4.0, lost=(30, 31)):
    tr = pd.DataFrame({"frame": marker["frame"], "t_video_s": marker["t_video_s"],
                       "u_px": marker["u_px"] + du, "v_px": marker["v_px"] + dv,
                       "score": 0.9, "lost": False})
    tr.loc[list(lost), ["u_px", "v_px"]] = np.nan
    tr.loc[list(lost), "lost"] = True
    return tr


def test_track_rmse_over_visible_unlost_frames():
    m = _marker()
    tr = _track(m)
    tr.loc[10, ["u_px", "v_px"]] += [30.0, 40.0]          # one bad frame: error 55 px
    tr.loc[22, ["u_px", "v_px"]] += [500.0, 500.0]        # hidden in truth: must not count
    r = track_errors(tr, m)
    assert r["track_frames_visible"] == 55
    assert r["track_frames_compared"] == 53
    expected = math.sqrt((52 * 25 + 55 ** 2) / 53)
    assert r["track_rmse_px"] == pytest.approx(expected, rel=1e-12)
    assert r["track_max_error_px"] == pytest.approx(55.0)
    assert r["track_lost_fraction_visible"] == pytest.approx(2 / 55)
    assert r["track_reported_while_hidden"] == 5


def test_track_lost_as_text_column():
    m = _marker(hidden=())
    tr = _track(m, 1.0, 0.0)
    tr["lost"] = tr["lost"].map({True: "true", False: "false"})
    r = track_errors(tr, m)
    assert r["track_frames_compared"] == 58
    assert r["track_rmse_px"] == pytest.approx(1.0)


def test_position_error_includes_sync_error_and_frame_matched_does_not():
    m = _marker()
    true_off, est_off = 1000.37, 1000.47
    traj = pd.DataFrame({"t_s": m["t_video_s"] + est_off, "x_m": m["x_m"], "y_m": m["y_m"]})
    r = position_errors(traj, m, truth_offset_s=true_off, estimated_offset_s=est_off)
    # at log time t the truth is 0.1 s further along at 0.5 m/s (inside the truth's span)
    assert r["position_rmse_m"] == pytest.approx(0.05, abs=1e-9)
    assert r["position_rmse_frame_matched_m"] == pytest.approx(0.0, abs=1e-12)
    assert r["position_samples"] == 60 - 3     # the last 3 frames fall beyond the truth's end


def test_validate_figures_and_signs():
    m = _marker()
    traj = pd.DataFrame({"t_s": m["t_video_s"] + 5.0, "x_m": m["x_m"] + 0.03, "y_m": m["y_m"] - 0.04})
    out = validate(_track(m), traj, {"offset_s": 5.0}, {"displacement_difference_pct": 4.0,
                                                        "velocity_difference_pct": 1.0},
                   m, {"offset_s": 5.02, "displacement_difference_pct": 6.5,
                       "velocity_difference_pct": 0.5})
    assert list(out)[:4] == ["track_rmse_px", "position_rmse_m", "sync_error_s",
                             "displacement_difference_error_pct"]
    assert out["track_rmse_px"] == pytest.approx(5.0)
    assert out["sync_error_s"] == pytest.approx(-0.02)
    assert out["displacement_difference_error_pct"] == pytest.approx(-2.5)
    assert out["velocity_difference_error_pct"] == pytest.approx(0.5)
    assert out["position_rmse_frame_matched_m"] == pytest.approx(0.05)


def _write_inputs(tmp_path, m, track):
    truth = tmp_path / "truth"
    truth.mkdir()
    m.to_csv(truth / "marker.csv", index=False)
    (truth / "truth.json").write_text(json.dumps({"offset_s": 2.0, "displacement_difference_pct": 3.0}))
    track.to_csv(tmp_path / "track.csv", index=False)
    pd.DataFrame({"t_s": m["t_video_s"] + 2.0, "x_m": m["x_m"], "y_m": m["y_m"], "s_m": 0, "v_mps": 0,
                  "a_mps2": 0}).to_csv(tmp_path / "trajectory.csv", index=False)
    (tmp_path / "sync.json").write_text(json.dumps({"offset_s": 2.0, "method": "x", "uncertainty_s": 0.01}))
    (tmp_path / "slip.json").write_text(json.dumps({"displacement_difference_pct": 3.25}))
    (tmp_path / "drive.yaml").write_text("robot: leo_rover\n")
    return ["--drive", "d1", "--meta", str(tmp_path / "drive.yaml"), "--truth", str(truth),
            "--track", str(tmp_path / "track.csv"), "--trajectory", str(tmp_path / "trajectory.csv"),
            "--sync", str(tmp_path / "sync.json"), "--slip-json", str(tmp_path / "slip.json"),
            "--out-validation", str(tmp_path / "out" / "validation.json")]


def test_cli_writes_validation_json(tmp_path):
    m = _marker(hidden=())
    argv = _write_inputs(tmp_path, m, _track(m, 0.0, 2.0, lost=()))
    main(argv)
    out = json.loads((tmp_path / "out" / "validation.json").read_text())
    assert out["track_rmse_px"] == pytest.approx(2.0)
    assert out["position_rmse_m"] == pytest.approx(0.0, abs=1e-12)
    assert out["sync_error_s"] == pytest.approx(0.0)
    assert out["displacement_difference_error_pct"] == pytest.approx(0.25)


def test_cli_missing_column_names_file_and_column(tmp_path):
    m = _marker(hidden=())
    argv = _write_inputs(tmp_path, m, _track(m).drop(columns=["lost"]))
    with pytest.raises(PipelineError) as err:
        main(argv)
    msg = str(err.value)
    assert "track.csv" in msg and "'lost'" in msg and "d1" in msg
    assert not (tmp_path / "out" / "validation.json").exists()


def test_heading_error_of_a_tag():
    """With yaw_rad in both track.csv and the truth (a tag), the heading error is reported,
    wrapped (a heading of pi - 0.01 against -pi + 0.01 is 0.02 rad off)."""
    import math

    import pandas as pd

    from pipeline.validate import track_errors

    marker = pd.DataFrame({"frame": [0, 1, 2], "u_px": [1.0, 2, 3], "v_px": [1.0, 1, 1],
                           "yaw_rad": [0.0, math.pi - 0.01, 0.5]})
    track = pd.DataFrame({"frame": [0, 1, 2], "u_px": [1.0, 2, 3], "v_px": [1.0, 1, 1],
                          "lost": [False, False, True], "yaw_rad": [0.01, -math.pi + 0.01, float("nan")]})
    out = track_errors(track, marker)
    assert out["track_heading_max_error_deg"] == pytest.approx(math.degrees(0.02))
    assert out["track_heading_rmse_deg"] == pytest.approx(math.degrees(math.sqrt((0.01 ** 2 + 0.02 ** 2) / 2)))
    assert "track_heading_rmse_deg" not in track_errors(track.drop(columns="yaw_rad"), marker)
