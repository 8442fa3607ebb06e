"""Hostile input: folder names that try to reach the shell, results_dir overlapping raw_dir.

The full run from and into folders whose names hold ``$(touch FILE)``, spaces and both kinds of
quote (FILE must never be created) is tests/test_e2e.py's: every run there uses such names.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from pipeline.config import check_directories
from pipeline.errors import PipelineError
from tests.conftest import run_snakemake, tree_checksums, write_drive_folder


@pytest.mark.parametrize("layout", ["same", "results_inside_raw", "raw_inside_results",
                                    "same_via_symlink"])
def test_results_dir_overlapping_raw_dir_is_refused_before_any_job(tmp_path, layout):
    raw = tmp_path / "raw"
    write_drive_folder(raw, "d1")
    before = tree_checksums(raw)
    if layout == "same":
        results = raw
    elif layout == "results_inside_raw":
        results = raw / "d1" / "results"
    elif layout == "raw_inside_results":
        results = tmp_path
    else:
        results = tmp_path / "link"
        results.symlink_to(raw, target_is_directory=True)
    proc = run_snakemake(raw, results, "-n", timeout=120)
    assert proc.returncode != 0
    text = proc.stdout + proc.stderr
    assert "results_dir" in text and ("inside" in text or "same folder" in text), text[-2000:]
    assert "Traceback" not in text
    assert tree_checksums(raw) == before
    assert not (raw / "d1" / "results").exists()


@pytest.mark.parametrize("raw, results, key", [
    ("raw", "res{x}", "results_dir"), ("r{a}w", "results", "raw_dir"), ("", "results", "raw_dir"),
])
def test_folder_names_snakemake_cannot_take_are_refused(tmp_path, raw, results, key):
    with pytest.raises(PipelineError) as err:
        check_directories(tmp_path / raw if raw else "", tmp_path / results)
    assert err.value.key == key


def test_sibling_folders_with_a_common_prefix_are_fine(tmp_path):
    check_directories(tmp_path / "raw", tmp_path / "raw_results")
    check_directories(tmp_path / "data" / "raw", tmp_path / "data" / "results")


# ----------------------------------------------------------------------------- discovery

def test_folders_that_look_like_drives_are_named(tmp_path):
    from pipeline.drives import discover_drives

    write_drive_folder(tmp_path, "good")
    misnamed = write_drive_folder(tmp_path, "misnamed")
    (misnamed / "drive.yaml").rename(misnamed / "drive.yml")
    dangling = write_drive_folder(tmp_path, "dangling")
    (dangling / "drive.yaml").unlink()
    (dangling / "drive.yaml").symlink_to(tmp_path / "elsewhere" / "drive.yaml")
    folder_meta = write_drive_folder(tmp_path, "folder_meta")
    (folder_meta / "drive.yaml").unlink()
    (folder_meta / "drive.yaml").mkdir()
    no_meta = write_drive_folder(tmp_path, "no_meta")
    (no_meta / "drive.yaml").unlink()
    (tmp_path / "notes").mkdir()                   # a folder with nothing of a drive: not reported
    (tmp_path / "notes" / "todo.txt").write_text("x")
    with pytest.raises(PipelineError) as err:
        discover_drives(tmp_path)
    text = str(err.value)
    assert "4 metadata problem(s)" in text, text
    assert f"{misnamed}: no drive.yaml, but drive.yml; the metadata file must be named exactly drive.yaml" in text
    assert f"{dangling / 'drive.yaml'}: a symbolic link to {tmp_path / 'elsewhere' / 'drive.yaml'}, which does not exist" in text
    assert f"{folder_meta / 'drive.yaml'}: expected a file, found a folder" in text
    assert f"{no_meta}: holds video.mp4, wheels.csv but no drive.yaml" in text
    assert "notes" not in text


@pytest.mark.parametrize("content", ["empty", "unrelated_folder"])
def test_an_empty_study_is_refused(tmp_path, content):
    raw = tmp_path / "raw"
    raw.mkdir()
    if content == "unrelated_folder":
        (raw / "notes").mkdir()
    proc = run_snakemake(raw, tmp_path / "results", "-n", timeout=120)
    assert proc.returncode != 0
    text = proc.stdout + proc.stderr
    assert "no drives found" in text and str(raw) in text, text[-2000:]
    assert not (tmp_path / "results").exists()


# ----------------------------------------------------------------------------- wheels vs tracked motion

def test_wheel_direction_checks():
    from pipeline.motion_checks import wheel_direction_checks

    assert [c.name for c in wheel_direction_checks(1.2, -1.1)] == ["wheels_backwards"]
    assert [c.name for c in wheel_direction_checks(1.2, 0.01)] == ["wheels_static"]
    assert wheel_direction_checks(1.2, 1.25) == []
    assert wheel_direction_checks(0.05, 0.0) == [], "a body that hardly moves is not compared"
    c = wheel_direction_checks(1.2, -1.1)[0]
    assert c.severity == "error" and "-1.100 m (backwards)" in c.message and "negate" in c.hint


def _edit_wheels(folder: Path, change) -> None:
    import pandas as pd

    path = folder / "wheels.csv"
    log = pd.read_csv(path)
    change(log)
    path.chmod(0o644)
    log.to_csv(path, index=False)


@pytest.mark.slow
def test_wheels_backwards_or_still_while_the_body_moves_are_named(tmp_path, tiny_drive_source):
    import json

    raw, results = tmp_path / "raw", tmp_path / "results"
    for name in ("backwards", "still"):
        shutil.copytree(tiny_drive_source, raw / name)
    wheel_cols = lambda log: [c for c in log.columns if c != "t_s"]   # noqa: E731

    def negate(log):
        log[wheel_cols(log)] = -log[wheel_cols(log)]

    def freeze(log):
        log[wheel_cols(log)] = 0.0

    _edit_wheels(raw / "backwards", negate)
    _edit_wheels(raw / "still", freeze)
    proc = run_snakemake(raw, results, "--keep-going", str(results / "backwards" / "slip.json"),
                         str(results / "still" / "sync.json"))
    assert proc.returncode != 0          # the still drive cannot be synchronised
    checks = {c["name"]: c for c in json.loads((results / "backwards" / "slip.json").read_text())["checks"]}
    assert checks["wheels_backwards"]["severity"] == "error", checks
    log = (results / "still" / "logs" / "sync.log").read_text()
    assert "the wheels never turn faster than" in log and "the wheel log shows no motion" in log, log[-2000:]
    assert "set sync.offset_s" not in log
    assert not (results / "still" / "sync.json").exists()
