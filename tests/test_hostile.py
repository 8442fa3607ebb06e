"""Hostile input: folder names that try to reach the shell, results_dir overlapping raw_dir.

The path test runs the real workflow on a tiny drive (with truth/ and a Tracker file, so every
optional argument is used) from a raw_dir and into a results_dir whose names hold ``$(touch FILE)``,
spaces and both kinds of quote; FILE must never be created.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest
import yaml

from pipeline.config import check_directories
from pipeline.errors import PipelineError
from tests.conftest import REPO, SNAKEMAKE, TINY_DRIVE, snakemake_env, tree_checksums, write_drive_folder


def run_snakemake(raw: Path, results: Path, *extra: str, timeout: float = 900):
    """Run the workflow; the folders go in through a config file, so that no command line parsing
    (``--config`` values are read as YAML) changes the hostile names before the workflow sees them."""
    fd, name = tempfile.mkstemp(prefix="overrides-", suffix=".yaml")
    os.close(fd)
    overrides = Path(name)
    overrides.write_text(yaml.safe_dump({"raw_dir": str(raw), "results_dir": str(results)}))
    cmd = [SNAKEMAKE, *extra, "--cores", "2", "--configfile", "config/config.yaml", str(overrides)]
    try:
        return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, env=snakemake_env(),
                              timeout=timeout)
    finally:
        overrides.unlink()


def hostile_name(pwned: Path) -> str:
    """A folder name that runs ``touch pwned`` if any shell sees it unquoted."""
    return f"h $(touch {pwned}) `touch {pwned}` 'q\" x"


@pytest.mark.slow
def test_hostile_folder_names_never_reach_a_shell(tmp_path, tiny_drive_source):
    from pipeline.synth.tracker_marks import simulated_hand_marks, tracker_export_text
    import pandas as pd

    pwned = tmp_path / "PWNED"
    base = tmp_path / hostile_name(pwned)
    raw, results = base / "raw dir", base / "results 'dir\""
    drive = raw / TINY_DRIVE
    shutil.copytree(tiny_drive_source, drive)
    for path in [drive, *drive.rglob("*")]:
        path.chmod(0o755 if path.is_dir() else 0o644)
    marks = simulated_hand_marks(pd.read_csv(drive / "truth" / "marker.csv"))
    (drive / "tracker.txt").write_text(tracker_export_text(marks), encoding="utf-8")
    before = tree_checksums(raw)

    proc = run_snakemake(raw, results)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert not pwned.exists(), "a folder name was executed by a shell"
    assert not list(tmp_path.rglob("PWNED")), "a folder name was executed by a shell"
    out = results / TINY_DRIVE
    for name in ("report.html", "validation.json", "tracker_comparison.json", "recording.rrd"):
        assert (out / name).stat().st_size > 0, name
    assert (results / "study" / "report.html").is_file()
    assert tree_checksums(raw) == before, "the run wrote into raw_dir"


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
