"""The Rerun recording, read back from the .rrd: entities, the shared ``t_s`` timeline, frames at
``t_video + offset``, lost frames marked, every series sample present, a blueprint stored with it."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import rerun.chunk as rrc

from pipeline import recording
from test_report_inputs import OFFSET_S, ROBOT, make_summaries, make_tables, write_drive_results

REPO = Path(__file__).resolve().parent.parent
N_FRAMES, FPS, LOST = 20, 10.0, (7, 8)


@pytest.fixture(scope="module")
def rrd(tmp_path_factory):
    results = tmp_path_factory.mktemp("recording") / "results"
    p = write_drive_results(results, "synth_a", with_video=True)
    out = results / "synth_a" / "recording.rrd"
    run = subprocess.run(
        [sys.executable, "-m", "pipeline.recording", "--drive", "synth_a", "--params",
         json.dumps({"robot": ROBOT}), "--meta", str(p["meta"]), "--video", str(p["video"]),
         "--track", str(p["track"]), "--sync", str(p["sync"]), "--trajectory", str(p["trajectory"]),
         "--commanded", str(p["commanded"]), "--slip-csv", str(p["slip"]), "--fit", str(p["fit"]),
         "--simulation", str(p["simulation"]), "--out-recording", str(out)],
        capture_output=True, text=True, cwd=REPO)
    assert run.returncode == 0, run.stderr
    return out, p


def _chunks(path: Path, entity: str, *, static: bool = False) -> list[dict]:
    store = rrc.RrdReader(path).store()
    return [c.to_record_batch().to_pydict() for c in store.stream().to_chunks()
            if c.entity_path == entity and c.is_static == static]


def _column(path: Path, entity: str, column: str) -> list:
    values = []
    for batch in _chunks(path, entity):
        if column in batch:
            values += batch[column]
    return values


def _seconds(values) -> np.ndarray:
    return np.array([v.total_seconds() for v in values])


def test_entities_and_timeline(rrd):
    path, _ = rrd
    reader = rrc.RrdReader(path)
    assert [r.application_id for r in reader.recordings()] == ["slipstudy"]
    assert reader.blueprints(), "no blueprint stored with the recording"
    schema = reader.store().schema()
    entities = set(schema.entity_paths())
    expected = {"/video/frame", "/video/marker", "/video/trail",
                "/plane/tracked/path", "/plane/tracked/position", "/plane/commanded/path",
                "/plane/simulated/path", "/plane/simulated/position",
                *(f"/plane/wheels/{w}" for w in ("FL", "FR", "RL", "RR")),
                "/series/speed/v_track", "/series/speed/v_cmd", "/series/speed/v_sim", "/series/slip_ratio",
                "/series/torque/left", "/series/torque/right", "/series/torque/paper",
                *(f"/series/forces/{w}" for w in ("FL", "FR", "RL", "RR")), "/series/tracking/score"}
    assert expected <= entities, expected - entities
    timelines = {str(c) for c in schema.index_columns()}
    assert any("t_s" in t for t in timelines), timelines
    assert not any("log_time" in t for t in timelines), "wall-clock timeline makes runs differ"


def test_frames_are_jpeg_on_the_log_clock(rrd):
    path, _ = rrd
    t = _seconds(_column(path, "/video/frame", "t_s"))
    assert len(t) == N_FRAMES
    assert np.allclose(t, np.arange(N_FRAMES) / FPS + OFFSET_S, atol=1e-6)
    blobs = _column(path, "/video/frame", "EncodedImage:blob")
    img = cv2.imdecode(np.frombuffer(bytes(blobs[0][0]), np.uint8), cv2.IMREAD_COLOR)
    assert img.shape == (48, 64, 3)
    assert _column(path, "/video/frame", "EncodedImage:media_type")[0] == ["image/jpeg"]


def test_marker_follows_the_track_and_lost_frames_are_marked(rrd):
    path, _ = rrd
    frames = _column(path, "/video/marker", "frame")
    labels = dict(zip(frames, _column(path, "/video/marker", "Points2D:labels")))
    positions = dict(zip(frames, _column(path, "/video/marker", "Points2D:positions")))
    for i in range(N_FRAMES):
        if i in LOST:
            assert labels[i] == ["lost"]
            assert np.allclose(positions[i][0], [8.0 + 2.0 * (LOST[0] - 1), 24.0])  # last known
        else:
            assert labels[i][0].startswith("score")
            assert np.allclose(positions[i][0], [8.0 + 2.0 * i, 24.0])
    colours = dict(zip(frames, _column(path, "/video/marker", "Points2D:colors")))
    assert colours[LOST[0]] != colours[0]


def test_series_carry_every_sample(rrd):
    path, p = rrd
    slip = pd.read_csv(p["slip"])
    t = _seconds(_column(path, "/series/slip_ratio", "t_s"))
    v = np.array([x[0] for x in _column(path, "/series/slip_ratio", "Scalars:scalars")])
    assert np.allclose(t, slip["t_s"]) and np.allclose(v, slip["slip_ratio"])
    # the same samples on t_motion_s: counted from the first sample that is not at rest
    t0 = float(slip.loc[slip["phase"] != "rest", "t_s"].iloc[0])
    assert np.allclose(_seconds(_column(path, "/series/slip_ratio", "t_motion_s")), slip["t_s"] - t0)
    frames_t = _seconds(_column(path, "/video/frame", "t_s"))
    assert np.allclose(_seconds(_column(path, "/video/frame", "t_motion_s")), frames_t - t0)
    sim = pd.read_csv(p["simulation"])
    v = np.array([x[0] for x in _column(path, "/series/forces/RR", "Scalars:scalars")])
    assert np.allclose(v, sim["Fx_RR_N"])
    style = _chunks(path, "/series/speed/v_track", static=True)
    assert style and "SeriesLines:names" in style[0]
    score = np.array([x[0] for x in _column(path, "/series/tracking/score", "Scalars:scalars")])
    assert np.all(score[list(LOST)] == 0.0) and np.all(np.delete(score, LOST) > 0.9)
    # torque: exactly the knots (and the ends of the fitted span)
    fit = json.loads(Path(p["fit"]).read_text())
    t = _seconds(_column(path, "/series/torque/left", "t_s"))
    assert set(np.round(fit["knots_t_s"], 9)) <= set(np.round(t, 9))


def test_paths_in_the_plane(rrd):
    path, p = rrd
    traj = pd.read_csv(p["trajectory"])
    strips = _column_static(path, "/plane/tracked/path", "LineStrips3D:strips")
    xyz = np.array(strips[0][0])
    assert np.allclose(xyz[:, 0], traj["x_m"]) and np.allclose(xyz[:, 1], traj["y_m"])
    assert np.allclose(xyz[:, 2], 0.0)
    moving = _column(path, "/plane/tracked/position", "Points3D:positions")
    assert len(moving) == len(traj)


def _column_static(path: Path, entity: str, column: str) -> list:
    return [b[column] for b in _chunks(path, entity, static=True) if column in b][0]


def test_frame_rate_cap_skips_frames(tmp_path):
    video, track = _tiny_drive(tmp_path)
    tables = make_tables()
    data = recording.DriveRecordingData(
        drive_id="capped", video=video, fps_override=None, offset_s=OFFSET_S,
        track=recording.read_track(track, drive="capped"), trajectory=tables["trajectory"],
        commanded=tables["commanded"], slip=tables["slip"], fit=make_summaries(tables)["fit"],
        simulation=tables["simulation"], robot=ROBOT)
    out = tmp_path / "capped.rrd"
    info = recording.write_recording(out, data, recording.RecordingParams(max_fps=5.0))
    assert info["frames"] == N_FRAMES // 2
    assert len(_column(out, "/video/frame", "t_s")) == N_FRAMES // 2


def _tiny_drive(tmp_path: Path):
    from test_report_inputs import write_video_and_track
    return write_video_and_track(tmp_path, tmp_path, n_frames=N_FRAMES, fps=FPS, lost_frames=LOST)


def test_lost_column_as_text_is_read(tmp_path):
    track = tmp_path / "track.csv"
    track.write_text("frame,t_video_s,u_px,v_px,score,lost\n0,0.0,1.0,2.0,0.9,False\n1,0.1,,,0.0,True\n")
    t = recording.read_track(track, drive="d")
    assert t["lost"].tolist() == [False, True]
    (tmp_path / "bad.csv").write_text("frame,t_video_s,u_px,v_px,score\n0,0,1,2,0.9\n")
    with pytest.raises(recording.PipelineError, match="lost"):
        recording.read_track(tmp_path / "bad.csv", drive="d")


def test_robot_outline_at_the_measured_heading(tmp_path):
    """With a heading in trajectory.csv (a tag), the robot's outline is drawn at each sample's
    position and heading: quaternions about z read back equal the headings."""
    results = tmp_path / "results"
    p = write_drive_results(results, "synth_a", with_video=True)
    traj = pd.read_csv(p["trajectory"])
    yaw = np.linspace(-0.5, 1.2, len(traj))
    traj["yaw_rad"], traj["omega_rads"] = yaw, np.gradient(yaw, traj["t_s"])
    traj.to_csv(p["trajectory"], index=False)
    out = results / "synth_a" / "recording.rrd"
    run = subprocess.run(
        [sys.executable, "-m", "pipeline.recording", "--drive", "synth_a", "--params",
         json.dumps({"robot": ROBOT}), "--meta", str(p["meta"]), "--video", str(p["video"]),
         "--track", str(p["track"]), "--sync", str(p["sync"]), "--trajectory", str(p["trajectory"]),
         "--commanded", str(p["commanded"]), "--slip-csv", str(p["slip"]), "--fit", str(p["fit"]),
         "--simulation", str(p["simulation"]), "--out-recording", str(out)],
        capture_output=True, text=True, cwd=REPO)
    assert run.returncode == 0, run.stderr
    quats = [q for batch in _chunks(out, "/plane/robot") for k, v in batch.items()
             if "quaternion" in k.lower() for q in v]
    assert len(quats) == len(traj)
    q = np.array([np.ravel(x) for x in quats], float)
    np.testing.assert_allclose(2 * np.arctan2(q[:, 2], q[:, 3]), yaw, atol=1e-6)


def test_robot_outline_comes_from_the_robots_config_entry():
    """The outline is the robot's own: its body size where given, else its wheels' footprint
    (polimi_omni: 2 l + 2 r = 0.54 m by 2 w = 0.338 m), never another robot's."""
    from pipeline.config import read_yaml, validate_config

    robots = validate_config(read_yaml(REPO / "config" / "config.yaml"))["robots"]
    assert recording.robot_outline_m(robots["leo_rover"]) == (0.414, 0.438)
    length, width = recording.robot_outline_m(robots["polimi_omni"])
    assert (length, width) == pytest.approx((0.400 + 2 * 0.07, 0.338))
    with pytest.raises(recording.PipelineError, match="outline"):
        recording.robot_outline_m({})


def test_a_ros_clock_opens_on_the_motion_timeline():
    """A ROS clock (1.6e9 s since 1970) would read as some 19000 days on ``t_s``: the blueprint
    selects ``t_motion_s`` then; a drive-sized clock keeps ``t_s``."""
    from types import SimpleNamespace

    near = SimpleNamespace(trajectory=pd.DataFrame({"t_s": [1000.4, 1001.0]}))
    ros = SimpleNamespace(trajectory=pd.DataFrame({"t_s": [1649348648.8, 1649348650.0]}))
    assert recording.shown_timeline(near) == recording.TIMELINE
    assert recording.shown_timeline(ros) == recording.MOTION_TIMELINE
