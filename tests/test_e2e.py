"""End to end: real `snakemake` runs on a tiny synthetic drive in a temp folder.

One module-scoped drive and one uninterrupted run are shared by the tests: the SPEC outputs and their
columns, accuracy against the drive's truth, raw/ untouched, and a run killed with SIGKILL mid-way
then rerun, whose results must equal the uninterrupted run's. The drive has truth/ and a Tracker file
(every optional argument is used), and every run reads from and writes into folders whose names hold
``$(touch FILE)``, spaces and both kinds of quote: FILE must never be created.
"""
from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.conftest import (REPO, SNAKEMAKE, TINY_DRIVE, hostile_name, run_snakemake, snakemake_cmd,
                            snakemake_env, tree_checksums)

# the full run happens in the first test: 113 CPU s, 583 s wall at load 15-22 (2 cores), past the
# 600 s default once; the sigkill test 149 CPU s, 411 s wall at that load
pytestmark = [pytest.mark.slow, pytest.mark.timeout(1800)]

DRIVE = TINY_DRIVE
SPEC_COLUMNS = {
    "track.csv": ["frame", "t_video_s", "u_px", "v_px", "score", "lost"],
    "trajectory.csv": ["t_s", "x_m", "y_m", "s_m", "v_mps", "a_mps2"],
    "commanded.csv": ["t_s", "FL_m", "FR_m", "RL_m", "RR_m", "s_cmd_m", "v_cmd_mps"],
    "slip.csv": ["t_s", "s_track_m", "s_cmd_m", "v_track_mps", "v_cmd_mps", "slip_ratio", "phase"],
    "simulation.csv": ["t_s", "x_m", "y_m", "beta_rad", "vx_mps", "vy_mps", "omega_rads", "s_m", "v_mps"],
    "prediction.csv": ["t_s", "model", "x_m", "y_m", "v_mps", "yaw_rad"],
}
SPEC_KEYS = {
    "sync.json": ["offset_s", "method", "uncertainty_s"],
    "slip.json": ["displacement_difference_pct", "velocity_difference_pct", "phases"],
    "comparison.json": ["velocity_rel_diff_pct", "displacement_rel_diff_pct", "velocity_rmse_mps",
                        "position_rmse_m", "max_position_error_m"],
    "validation.json": ["track_rmse_px", "position_rmse_m", "sync_error_s",
                        "displacement_difference_error_pct"],
    "prediction.json": ["odometry", "kinematic"],
}


def snakemake(raw: Path, results: Path, *extra: str, **popen):
    return run_snakemake(raw, results, *extra, **popen)


@pytest.fixture(scope="module")
def pwned(tmp_path_factory) -> Path:
    """The file a shell that saw one of the hostile folder names unquoted would create."""
    return tmp_path_factory.mktemp("e2e") / "PWNED"


@pytest.fixture(scope="module")
def tiny_raw(pwned, tiny_drive_source) -> Path:
    """The tiny drive with a Tracker file, in ``<hostile name>/raw dir``."""
    from pipeline.synth.tracker_marks import simulated_hand_marks, tracker_export_text

    raw = pwned.parent / hostile_name(pwned) / "raw dir"
    shutil.copytree(tiny_drive_source, raw / DRIVE)          # its files read-only, as in the source
    marks = simulated_hand_marks(pd.read_csv(raw / DRIVE / "truth" / "marker.csv"))
    (raw / DRIVE / "tracker.txt").write_text(tracker_export_text(marks), encoding="utf-8")
    return raw


@pytest.fixture(scope="module")
def full_run(tiny_raw) -> Path:
    before = tree_checksums(tiny_raw)
    results = tiny_raw.parent / "results 'dir\""
    proc = snakemake(tiny_raw, results)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert tree_checksums(tiny_raw) == before, "the run wrote into raw_dir"
    return results


def test_every_spec_output_exists_with_its_columns(full_run):
    out = full_run / DRIVE
    for name, columns in SPEC_COLUMNS.items():
        frame = pd.read_csv(out / name)
        assert list(frame.columns[: len(columns)]) == columns, name
        assert len(frame) > 10, name
    for name, keys in SPEC_KEYS.items():
        data = json.loads((out / name).read_text())
        assert set(keys) <= set(data), name
    for name in ("fit.json", "report.html", "recording.rrd", "track_tracker.txt", "tracker_comparison.json"):
        assert (out / name).stat().st_size > 0
    assert len(list((out / "plots").glob("*.png"))) == 11
    for rule in ("track", "commanded", "sync", "trajectory", "slip", "fit", "simulate", "compare",
                 "plots", "report", "recording", "validate", "predict"):
        assert (out / "logs" / f"{rule}.log").exists(), rule
        assert (out / "benchmarks" / f"{rule}.tsv").exists(), rule
    odometry = json.loads((full_run / "study" / "odometry.json").read_text())
    assert [e["drives"] for e in odometry.values()] == [[DRIVE]]
    summary = pd.read_csv(full_run / "study" / "summary.csv")
    assert list(summary["drive_id"]) == [DRIVE]
    assert f"../{DRIVE}/report.html" in (full_run / "study" / "report.html").read_text()


def test_lost_frames_have_no_invented_positions(full_run, tmp_path):
    """On a tiny drive where a pole hides the marker, the hidden frames are `lost` with empty
    positions, the visible ones are tracked, and the track re-acquires after the pole."""
    from pipeline.synth.write import generate_drive

    summary = generate_drive(tmp_path / "raw", "occluded_distorted", width=320, height=240,
                             duration_s=3.0, drive_id="tiny_occluded")
    assert summary["frames_occluded"] > 5
    drive = tmp_path / "raw" / "tiny_occluded"
    out = tmp_path / "track.csv"
    proc = subprocess.run(
        [str(Path(SNAKEMAKE).parent / "python"), "-m", "pipeline.track", "--drive", "tiny_occluded",
         "--params", "{}", "--meta", str(drive / "drive.yaml"), "--video", str(drive / "video.mp4"),
         "--out-track", str(out), "--out-tracker-text", str(tmp_path / "track.txt")],
        cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    track = pd.read_csv(out)
    truth = pd.read_csv(drive / "truth" / "marker.csv")
    lost = track["lost"].astype(str).str.lower() == "true"
    # Where between half and a quarter visible the tracker lets go depends on the frame's noise:
    # here it holds a 41 % visible marker (to 0.2 px) and lets go at 31 %. The generator's video
    # used to differ run to run (test_synth's same-bytes test), and with it that frame: a bound at
    # 50 % failed now and then (once at load 12). A marker under a quarter visible must be lost;
    # whatever is reported found must be on the marker (the 1 px bound below, every found frame).
    hidden = truth["visible_fraction"].to_numpy() < 0.25
    assert hidden.sum() > 5, "the pole no longer hides the marker"
    assert lost.any() and lost[hidden].all(), "a mostly hidden marker was reported as found"
    assert track.loc[lost, ["u_px", "v_px"]].isna().all().all()
    assert track.loc[~lost, ["u_px", "v_px"]].notna().all().all()
    assert track["score"].between(0, 1).all()
    fully_visible = truth["visible_fraction"].to_numpy() >= 0.98
    assert not lost[fully_visible].any(), "a fully visible marker was lost (not re-acquired)"
    err = np.hypot(track["u_px"] - truth["u_px"], track["v_px"] - truth["v_px"])[~lost]
    assert err.max() < 1.0, "a position far from the marker was reported as found"
    # the pipeline's own tiny run has no occluder: nothing lost there
    assert not (pd.read_csv(full_run / DRIVE / "track.csv")["lost"].astype(str).str.lower() == "true").any()


def test_accuracy_against_truth(full_run):
    """Loose bounds: the tiny drive squeezes the paper's run into 3 s (three times the accelerations,
    a 320x240 view). The issue goals are measured on the full-size example drives (`make study`)."""
    validation = json.loads((full_run / DRIVE / "validation.json").read_text())
    assert validation["track_rmse_px"] < 0.25
    assert abs(validation["sync_error_s"]) < 0.040
    # measured -1.00 % with the sync's start of motion (sync error -1.4 ms; -0.93 % with the slip
    # fit's -26 ms before the spin-up rule): about 1.5 times that
    assert abs(validation["displacement_difference_error_pct"]) < 1.5
    comparison = json.loads((full_run / DRIVE / "comparison.json").read_text())
    assert comparison["velocity_rel_diff_pct"] < 3.0


def test_second_run_has_nothing_to_do(tiny_raw, full_run):
    proc = snakemake(tiny_raw, full_run, "-n")
    assert proc.returncode == 0
    assert "Nothing to be done" in proc.stdout + proc.stderr


# Outputs that are byte-identical run to run: everything but the logs, the benchmarks, the lock file and
# recording.rrd (whose Rerun row and chunk ids are time-based; its content is compared read back).
NOT_BYTE_IDENTICAL = ("logs", "benchmarks")
NOT_BYTE_IDENTICAL_FILES = ("recording.rrd", "slipstudy.lock")
# (stage, log file under results/, the temporary output it leaves when killed mid-write, if reliably)
KILL_POINTS = [
    ("track", f"{DRIVE}/logs/track.log", None),
    ("commanded", f"{DRIVE}/logs/commanded.log", None),
    ("sync", f"{DRIVE}/logs/sync.log", None),
    ("trajectory", f"{DRIVE}/logs/trajectory.log", None),
    ("slip", f"{DRIVE}/logs/slip.log", None),
    ("fit", f"{DRIVE}/logs/fit.log", None),
    ("simulate", f"{DRIVE}/logs/simulate.log", None),
    ("compare", f"{DRIVE}/logs/compare.log", None),
    ("validate", f"{DRIVE}/logs/validate.log", None),
    ("plots", f"{DRIVE}/logs/plots.log", ".plots.partial-*"),
    ("report", f"{DRIVE}/logs/report.log", None),
    ("recording", f"{DRIVE}/logs/recording.log", ".recording.rrd.partial-*"),
    ("study", "study/logs/study.log", None),
]


def output_files(results: Path) -> dict[str, Path]:
    return {str(p.relative_to(results)): p for p in sorted(results.rglob("*")) if p.is_file()}


def recording_content(path: Path) -> dict:
    """Every row of a recording read back, per entity (chunk boundaries and Rerun's time-based row
    ids left out: they are storage details that differ run to run)."""
    import rerun.chunk as rrc

    rows: dict = {}
    for chunk in rrc.RrdReader(path).store().stream().to_chunks():
        columns = {k: v for k, v in chunk.to_record_batch().to_pydict().items()
                   if k != "rerun.controls.RowId"}
        n = len(next(iter(columns.values()))) if columns else 0
        rows.setdefault((chunk.entity_path, chunk.is_static), []).extend(
            repr(sorted((k, repr(v[i])) for k, v in columns.items())) for i in range(n))
    return {key: sorted(values) for key, values in rows.items()}


def start_and_kill_in_a_stage(tiny_raw: Path, results: Path, stages: dict, tmp: Path) -> dict:
    """Start a run and SIGKILL its process group as soon as one of ``stages`` (name -> (log, partial))
    has (re)written its log and, where given, has its temporary output; return what was seen.
    ``tmp``: the run's TMPDIR (the fork server, killed with the group, leaves its folder there)."""
    t0 = time.time_ns()
    cmd = snakemake_cmd(tiny_raw, results, "--nolock", cores="1",
                        overrides=results.parent / "kill-overrides.yaml")
    proc = subprocess.Popen(cmd, cwd=REPO, env={**snakemake_env(), "TMPDIR": str(tmp)}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 300

    def started():
        for stage, (log, partial) in stages.items():
            log_path = results / log
            if log_path.exists() and log_path.stat().st_mtime_ns >= t0 and (
                    partial is None or list(log_path.parent.parent.glob(partial))):
                return stage
        return None

    stage = None
    while stage is None and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
        stage = started()
    alive = proc.poll() is None
    if alive:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    return {"stage": stage if alive else None,
            "leftovers": [str(p.relative_to(results)) for p in results.rglob(".*")]}


def test_sigkill_in_every_stage_then_rerun_leaves_no_hidden_file_and_identical_results(tiny_raw, full_run):
    """Runs killed in each stage in turn (each next run sweeps the previous one's leftovers and
    redoes the interrupted job), then `snakemake --unlock` and a last run: no hidden file anywhere,
    every output byte-identical to the uninterrupted run's (recording.rrd: identical content)."""
    results = tiny_raw.parent / "results_killed 'x\""
    remaining = {stage: (log, partial) for stage, log, partial in KILL_POINTS}
    seen = {}
    # a short private TMPDIR: the socket's path must fit a Unix socket's 108 bytes
    tmp = Path(tempfile.mkdtemp(prefix="e2e-kill-"))
    try:
        while remaining:
            got = start_and_kill_in_a_stage(tiny_raw, results, remaining, tmp)
            assert got["stage"] is not None, f"a run finished with stages never killed: {sorted(remaining)}"
            seen[got["stage"]] = got
            del remaining[got["stage"]]
    finally:
        shutil.rmtree(tmp)
    # the temporary outputs of the two multi-second writers were there when the kill came
    assert any(".plots.partial-" in p for p in seen["plots"]["leftovers"]), seen["plots"]
    assert any(".recording.rrd.partial-" in p for p in seen["recording"]["leftovers"]), seen["recording"]
    unlock = snakemake(tiny_raw, results, "--unlock")
    assert unlock.returncode == 0, unlock.stderr
    rerun = snakemake(tiny_raw, results)
    assert rerun.returncode == 0, rerun.stdout[-3000:] + rerun.stderr[-3000:]
    assert not list(results.rglob(".*")), "hidden (temporary) files left behind"
    ours, clean = output_files(results), output_files(full_run)
    assert set(ours) == set(clean)
    for name, path in ours.items():
        parts = Path(name).parts
        if parts[-1] in NOT_BYTE_IDENTICAL_FILES or any(p in NOT_BYTE_IDENTICAL for p in parts):
            continue
        assert path.read_bytes() == clean[name].read_bytes(), name
    assert recording_content(results / DRIVE / "recording.rrd") == \
        recording_content(full_run / DRIVE / "recording.rrd")


def test_formats_md_tables_match_the_outputs(full_run, tmp_path):
    """docs/formats.md is the user's copy of the data contract: every column and key its results
    tables name is in the real outputs, and every column and top-level key the outputs have is in
    its table (tests/formats_tables.py)."""
    from tests.formats_tables import disagreements, output_rows

    formats = REPO / "docs" / "formats.md"
    assert len(output_rows(formats.read_text(encoding="utf-8"))) >= 20
    assert disagreements(formats, full_run / DRIVE, full_run / "study") == []
    # the check can fail: a renamed column and an undocumented key are both reported
    broken = tmp_path / "formats.md"
    broken.write_text(formats.read_text(encoding="utf-8")
                      .replace("`frame, t_video_s, u_px, v_px, score, lost`", "`frame, t_video_s, u_px, v_px, lost`")
                      .replace("`velocity_rmse_mps`, `position_rmse_m`", "`position_rmse_m`"), encoding="utf-8")
    found = disagreements(broken, full_run / DRIVE, full_run / "study")
    assert any(x.startswith("track.csv: columns start") for x in found)
    assert "comparison.json: key velocity_rmse_mps not in formats.md" in found


def test_fit_records_its_knot_reduction_and_the_report_shows_it(full_run):
    fit = json.loads((full_run / DRIVE / "fit.json").read_text())
    red = fit["knot_reduction"]
    assert red["knots_used"] == sum(fit["knot_fitted"]) <= red["knots_placed"]
    assert red["side_differences_used"] == len(fit["side_difference_knots_t_s"])
    assert red["jacobian_singular_value_ratio"] > red["min_singular_value_ratio"]
    assert {d["reason"] for d in red["dropped"]} <= {"unsupported", "unidentifiable", "not_converging"}
    names = [c["name"] for c in fit["checks"]]
    assert names == (["torque_knots_reduced"] if red["dropped"] else [])
    report = (full_run / DRIVE / "report.html").read_text(encoding="utf-8")
    assert ("torque_knots_reduced" in report) == bool(red["dropped"])


def test_hostile_folder_names_never_reach_a_shell(pwned, full_run):
    """Last in the module: after every run above (the full one, the killed ones and their reruns),
    no shell has seen a folder name unquoted."""
    assert (full_run / DRIVE / "tracker_comparison.json").stat().st_size > 0   # the Tracker file's job ran
    assert not pwned.exists(), "a folder name was executed by a shell"
    assert not list(pwned.parent.rglob("PWNED")), "a folder name was executed by a shell"


def test_report_shows_the_slip_fits_clock_shift_with_the_sync(full_run):
    """The drive's page (sync section) and the study page (clocks) show the clock shift the slip fit
    applied to the drive: a lone drive on its surface, so its surface fit and its in-sample fold."""
    from pipeline.report_tables import format_shift_ms, format_sigmas

    (entry,) = json.loads((full_run / "study" / "surfaces.json").read_text()).values()
    slip = entry["models"]["slip"]
    assert slip["ok"], slip["message"]
    shift = slip["clock_shift_s"][DRIVE]          # the tiny drive's offset is estimated
    page = (full_run / DRIVE / "report.html").read_text(encoding="utf-8")
    section = page[page.index('<section id="sync">'):]
    section = section[:section.index("</section>")]
    assert "<td>surface fit<br><code>study/surfaces/" in section and "(in sample)" in section
    assert section.count(f">{format_shift_ms(shift['value'])}<") == 2           # ms, both fits
    assert section.count(f">{format_sigmas(abs(shift['value']) / shift['prior_sd'])}<") == 2
    study_page = (full_run / "study" / "report.html").read_text(encoding="utf-8")
    assert '<section id="clocks">' in study_page and f"<td><b>{DRIVE}</b></td>" in study_page
