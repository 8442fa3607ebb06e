"""The stage CLI layer: one clear line naming drive, file and key; exit code 1."""
from __future__ import annotations

import pytest

from pipeline.cli import fill_context, run_stage
from pipeline.errors import PipelineError


def test_drive_yaml_key_gets_the_meta_file_and_drive():
    exc = PipelineError("collinear points", key="calibration.image_points")
    filled = fill_context(exc, ["--drive", "d7", "--meta", "raw/d7/drive.yaml"])
    assert filled.describe() == ("drive 'd7', file raw/d7/drive.yaml, key/column "
                                 "'calibration.image_points': collinear points")


def test_known_file_is_kept():
    exc = PipelineError("missing column", file="raw/d/wheels.csv", key="FL_rad")
    filled = fill_context(exc, ["--drive=d", "--meta", "raw/d/drive.yaml"])
    assert "file raw/d/wheels.csv" in filled.describe() and "drive 'd'" in filled.describe()


def test_run_stage_prints_one_line_and_exits_1(capsys):
    def main(argv):
        raise PipelineError("bad thing", key="marker.center_px")

    with pytest.raises(SystemExit) as stop:
        run_stage(main, ["--drive", "x", "--meta", "m.yaml"], stage="track")
    assert stop.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err == "slipstudy track error: drive 'x', file m.yaml, key/column 'marker.center_px': bad thing"
