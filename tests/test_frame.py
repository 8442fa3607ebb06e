"""`python -m pipeline.frame`: the marker of every example drive is among the printed candidates."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import yaml

from pipeline.frame import draw_grid, marker_candidates, read_frame
from tests.conftest import REPO

DRIVES = ["paper_straight", "skid_turn", "low_friction", "occluded_distorted"]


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
