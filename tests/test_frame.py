"""`python -m pipeline.frame`: the marker of every example drive is among the printed candidates."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

from pipeline.frame import draw_grid, marker_candidates, read_frame
from tests.conftest import REPO

DRIVES = ["paper_straight", "skid_turn", "low_friction", "occluded_distorted"]   # round markers


@pytest.mark.parametrize("drive", DRIVES)
def test_marker_is_among_the_candidates(drive):
    folder = REPO / "raw" / drive
    if not folder.is_dir():
        pytest.skip(f"raw/{drive} not present")
    meta = yaml.safe_load((folder / "drive.yaml").read_text())
    frame = read_frame(folder / "video.mp4", meta["marker"]["frame"])
    found = marker_candidates(frame)[:5]
    u, v = meta["marker"]["center_px"]
    assert min(np.hypot(c[0] - u, c[1] - v) for c in found) < 1.0


def test_cli_writes_a_grid_png(tmp_path):
    out = tmp_path / "f.png"
    proc = subprocess.run([sys.executable, "-m", "pipeline.frame", str(REPO / "raw" / "paper_straight" / "video.mp4"),
                           "--frame", "0", "--out", str(out)], cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "640 x 480 px" in proc.stdout and "marker candidate: center_px:" in proc.stdout
    assert " frames at " in proc.stdout and " frames/s (" in proc.stdout   # count, rate, duration
    assert out.stat().st_size > 10_000
    grid = draw_grid(np.zeros((100, 100, 3), np.uint8), 50)
    assert grid[:, 50].any() and grid[50, :].any()


def test_cli_refuses_to_write_into_raw(tmp_path):
    video = REPO / "raw" / "paper_straight" / "video.mp4"
    for out in (REPO / "raw" / "paper_straight" / "f.png", REPO / "raw" / "f.png"):
        proc = subprocess.run([sys.executable, "-m", "pipeline.frame", str(video), "--out", str(out)],
                              cwd=REPO, capture_output=True, text=True)
        assert proc.returncode != 0 and "nothing may write" in proc.stderr
        assert not out.exists()


def test_tag_drive_draft_is_ready_once_measured(tmp_path):
    """A new user's set-up with tags: the draft names the robot's tag (the one that moves), the
    floor tags and the yaw offset; filled in with the measured sizes, height and floor positions
    (here the drive's own) it is a valid drive.yaml that calibrates the camera."""
    from pipeline.calibration import calibration_from_meta
    from pipeline.config import validate_drive_metadata

    folder = REPO / "raw" / "tags_turn"
    if not folder.is_dir():
        pytest.skip("raw/tags_turn not present")
    draft = tmp_path / "drive.yaml"
    proc = subprocess.run([sys.executable, "-m", "pipeline.frame", str(folder / "video.mp4"), "--out",
                           str(tmp_path / "f.png"), "--draft", str(draft)], cwd=REPO,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "id 7" in proc.stdout and "(moves: the robot's)" in proc.stdout
    meta = yaml.safe_load(draft.read_text())
    given = yaml.safe_load((folder / "drive.yaml").read_text())
    assert meta["marker"]["aruco"]["id"] == given["marker"]["aruco"]["id"]
    assert meta["marker"]["aruco"]["yaw_offset_rad"] == pytest.approx(given["marker"]["aruco"]["yaw_offset_rad"], abs=1e-5)
    assert sorted(meta["calibration"]["aruco"]["tags"]) == sorted(given["calibration"]["aruco"]["tags"])
    assert "MEASURE" in draft.read_text()
    # with the zeros of the draft the calibration refuses, naming the tags
    with pytest.raises(Exception, match="coincide or lie on a line"):
        calibration_from_meta(meta, drive="d", file=folder / "drive.yaml")
    meta["marker"]["aruco"]["size_m"] = given["marker"]["aruco"]["size_m"]
    meta["marker"]["height_m"] = given["marker"]["height_m"]
    meta["calibration"]["aruco"]["size_m"] = given["calibration"]["aruco"]["size_m"]
    meta["calibration"]["aruco"]["tags"] = given["calibration"]["aruco"]["tags"]
    assert validate_drive_metadata(meta, path=draft, drive="d", robots={"leo_rover": {}}) == []
    cal = calibration_from_meta(meta, drive="d", file=folder / "drive.yaml")
    assert cal.camera["reprojection_px"] < 0.6


def test_draft_is_never_written_into_raw(tmp_path):
    folder = REPO / "raw" / "tags_turn"
    if not folder.is_dir():
        pytest.skip("raw/tags_turn not present")
    proc = subprocess.run([sys.executable, "-m", "pipeline.frame", str(folder / "video.mp4"), "--out",
                           str(tmp_path / "f.png"), "--draft", str(folder / "draft.yaml")], cwd=REPO,
                          capture_output=True, text=True)
    assert proc.returncode != 0 and "not written into raw/" in proc.stderr
    assert not (folder / "draft.yaml").exists()
