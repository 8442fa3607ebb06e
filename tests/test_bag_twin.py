"""The bag drive gives the same figures as its CSV twin (issue 5), through real snakemake runs.

The same tiny skid-steer drive is generated twice, once with its wheel log as a ROS 2 bag folder
(`leo_msgs/msg/WheelStates`, written with rosbags) and once as `wheels.csv`; the sync and slip
figures must agree to the precision of the bag's float32 fields.
"""
from __future__ import annotations

import json
import shutil
import subprocess

import pytest

from tests.conftest import REPO, SNAKEMAKE, snakemake_env

pytestmark = pytest.mark.slow


def test_ros2_bag_and_csv_twin_agree(tmp_path):
    from pipeline.synth.write import generate_drive

    raw, results = tmp_path / "raw", tmp_path / "results"
    for kind, name in (("ros2", "turn_bag"), ("csv_rad", "turn_csv")):
        generate_drive(raw, "skid_turn", width=320, height=240, duration_s=3.0, log_kind=kind,
                       drive_id=name)
    assert (raw / "turn_bag" / "wheels").is_dir() and (raw / "turn_csv" / "wheels.csv").is_file()
    # The renders differ in their noise; give the twins the same video and metadata, so that the
    # wheel log's format is the only difference left.
    for name in ("video.mp4", "drive.yaml"):
        shutil.copyfile(raw / "turn_bag" / name, raw / "turn_csv" / name)
    targets = [str(results / name / "slip.json") for name in ("turn_bag", "turn_csv")]
    proc = subprocess.run([SNAKEMAKE, "--cores", "2", "--config", f"raw_dir={raw}",
                           f"results_dir={results}", "--", *targets],
                          cwd=REPO, capture_output=True, text=True, env=snakemake_env(), timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    bag, csv = (json.loads((results / n / "slip.json").read_text()) for n in ("turn_bag", "turn_csv"))
    sync_bag, sync_csv = (json.loads((results / n / "sync.json").read_text()) for n in ("turn_bag", "turn_csv"))
    assert sync_bag["offset_s"] == pytest.approx(sync_csv["offset_s"], abs=1e-4)
    for key in ("displacement_difference_pct", "velocity_difference_pct"):
        assert bag[key] == pytest.approx(csv[key], abs=0.005), key
