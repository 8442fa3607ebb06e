"""Tracker interoperability through the workflow, on real footage no one here made.

Tracker's own BallToss project (../shared/real/BallToss.trz: its video and its hand marks) becomes a
drive folder: the video, the project as `tracker.trz`, a `drive.yaml` whose marker is Tracker's mark at
frame 2 (as a user's click). `snakemake` builds `tracker_comparison.json`; our track must lie within
1.5 px RMS of the hand marks. Skipped where ../shared/real is absent.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import zipfile

import pytest
import yaml

from pipeline.tracker_io import read_tracker_project
from tests.conftest import REPO, SNAKEMAKE, snakemake_env, tree_checksums

pytestmark = pytest.mark.slow


def test_balltoss_project_as_a_drive(tmp_path, shared_real):
    trz = shared_real / "BallToss.trz"
    raw = tmp_path / "raw"
    folder = raw / "balltoss"
    folder.mkdir(parents=True)
    with zipfile.ZipFile(trz) as z:
        video = next(n for n in z.namelist() if n.endswith(".mp4"))
        (folder / "video.mp4").write_bytes(z.read(video))
    shutil.copyfile(trz, folder / "tracker.trz")
    marks = read_tracker_project(trz).tracks["ball"]
    click = marks[marks.frame == 2].iloc[0]
    (folder / "drive.yaml").write_text(yaml.safe_dump({
        "robot": "leo_rover",
        "description": "Tracker's BallToss example: a thrown ball, hand-marked in Tracker",
        "calibration": {"image_points": [[0, 0], [100, 0]], "world_points": [[0, 0], [1, 0]]},
        "marker": {"frame": 2, "center_px": [float(click.u_px), float(click.v_px)], "radius_px": 5},
    }))
    # A drive needs a wheel log to be discovered; this one is never read for this target.
    (folder / "wheels.csv").write_text("t_s,FL_rad,FR_rad,RL_rad,RR_rad\n0,0,0,0,0\n1,0,0,0,0\n")
    before = tree_checksums(raw)
    results = tmp_path / "results"
    target = results / "balltoss" / "tracker_comparison.json"
    proc = subprocess.run([SNAKEMAKE, "--cores", "1", "--config", f"raw_dir={raw}",
                           f"results_dir={results}", "--", str(target)],
                          cwd=REPO, capture_output=True, text=True, env=snakemake_env(), timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    comparison = json.loads(target.read_text())
    print(f"BallToss via snakemake: RMSE {comparison['rmse_px']:.3f} px over {comparison['n_frames']} frames")
    assert comparison["kind"] == "project" and comparison["track_name"] == "ball"
    assert comparison["n_frames"] >= 10
    assert comparison["rmse_px"] <= 1.5
    assert tree_checksums(raw) == before
    text = (results / "balltoss" / "track_tracker.txt").read_text().splitlines()
    assert text[0] == "balltoss marker"                      # Tracker's data-file layout: name,
    assert text[1].split("\t")[:3] == ["t", "x", "y"]       # then the column header
    track = (results / "balltoss" / "track.csv").read_text().splitlines()
    n_found = sum(1 for row in track[1:] if row.rsplit(",", 1)[-1] == "False")
    assert len(text) - 2 == n_found                           # one row per frame with a position


def _cupsclips_drive(raw, cups, name="cups7", mark="cup 7", click_error_px=(-0.7, 0.4)):
    """Tracker's CupsClips project as it is (an image sequence inside the .trz) as a drive:
    `tracker.trz`, a `drive.yaml` whose marker is the hand mark of `mark` at frame 0 plus a
    click's error, the scale from the project's tape measure; no video file."""
    folder = raw / name
    folder.mkdir(parents=True)
    shutil.copyfile(cups, folder / "tracker.trz")
    project = read_tracker_project(cups)
    click = project.tracks[mark].iloc[0]
    tape = project.tape
    (folder / "drive.yaml").write_text(yaml.safe_dump({
        "robot": "leo_rover",
        "description": f"Tracker's CupsClips example: falling paper cups, {mark} hand-marked",
        "calibration": {"image_points": [[tape["x1"] - 0.5, tape["y1"] - 0.5],
                                         [tape["x2"] - 0.5, tape["y2"] - 0.5]],
                        "world_points": [[0, 0], [float(tape["length_world"]), 0]]},
        "marker": {"frame": int(click.frame),
                   "center_px": [float(click.u_px) + click_error_px[0],
                                 float(click.v_px) + click_error_px[1]], "radius_px": 4},
    }))
    (folder / "wheels.csv").write_text("t_s,FL_rad,FR_rad,RL_rad,RR_rad\n0,0,0,0,0\n1,0,0,0,0\n")
    return folder


def test_cupsclips_image_video_project_as_a_drive(tmp_path, shared_real):
    cups = shared_real / "CupsClips.zip"
    if not cups.is_file():
        pytest.skip("../shared/real/CupsClips.zip not present")
    raw = tmp_path / "raw"
    _cupsclips_drive(raw, cups)
    before = tree_checksums(raw)
    results = tmp_path / "results"
    target = results / "cups7" / "tracker_comparison.json"
    proc = subprocess.run([SNAKEMAKE, "--cores", "1", "--config", f"raw_dir={raw}",
                           f"results_dir={results}", "--", str(target)],
                          cwd=REPO, capture_output=True, text=True, env=snakemake_env(), timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    comparison = json.loads(target.read_text())
    print(f"CupsClips cup 7 via snakemake: {comparison}")
    assert comparison["kind"] == "project" and comparison["track_name"] == "cup 7"
    assert comparison["n_tracker_frames"] == 9
    # Identical cups 12 px apart falling up to 30 px/frame (7 radii): the lost-target tests
    # (the best peaks of the window, the motion prior, ambiguity among look-alikes) keep the
    # track on cup 7. Before them: frame 1 "found" on cup 3, 49 px off, 15 of 17 frames lost.
    # Measured: 8 of the 9 marked frames found, RMSE 0.56 px, max 0.82 px; bounds about twice.
    assert comparison["max_error_px"] <= 1.6
    assert comparison["rmse_px"] <= 1.2
    assert comparison["n_frames"] >= 7
    track = (results / "cups7" / "track.csv").read_text().splitlines()
    assert len(track) == 1 + 17                               # every image is a frame
    assert track[2].split(",")[1] == "0.099"                  # t = frame * delta_t
    assert tree_checksums(raw) == before
