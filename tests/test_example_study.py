"""The example study (raw/'s synthetic drives), run once through snakemake for every test here.

One real `snakemake` run builds what the documentation reads (no figures, pages or recordings but
one); the tests read its files back:

- the CI check of ``make docs``: what pipeline.docs would write from these results is what
  README.md and docs/*.md hold;
- the tracker on four example drives (the study's own track.csv) against truth/marker.csv on the
  frames it found, and the tracker run again on them where a setting or the click differs.

Skips when raw/ holds no example drives.
"""
from __future__ import annotations

import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from pipeline.calibration import calibration_from_meta
from pipeline.config import validate_config
from pipeline.tracking import Marker, TrackingParams, track_video
from tests.conftest import REPO, SNAKEMAKE, snakemake_env

# the example study, in the first test that asks for it: 140 s alone on a quiet machine, past 600 s
# at load 10, past 1800 s (457 CPU s by then) at load 22
pytestmark = [pytest.mark.slow, pytest.mark.timeout(3600)]

DOC_INPUTS = ("track.json", "sync.json", "trajectory.json", "slip.json", "fit.json", "comparison.json",
              "prediction.json")
#: study-level files the documentation reads (the README's predictions block: surfaces' fitted parameters)
STUDY_DOC_INPUTS = ("surfaces.json",)
# goal of the issue: <= 0.10 px clean, <= 0.25 px with distortion and occlusion (measured
# 0.055-0.07 px with the alignment in the calibration plane).
DRIVES = {"paper_straight": 0.10, "skid_turn": 0.10, "low_friction": 0.10,
          "occluded_distorted": 0.25}


@pytest.fixture(scope="module")
def example_study(tmp_path_factory) -> Path:
    """The results folder of one snakemake run of the example drives (the docs' inputs; every
    video drive's track.csv comes with its track.json)."""
    from pipeline.config import read_yaml
    from pipeline.docs import RECORDING_SIZE_DRIVE
    from pipeline.drives import discover_drives

    cfg = validate_config(read_yaml(REPO / "config" / "config.yaml"))
    drives = discover_drives(REPO / "raw", robots=cfg["robots"])
    if not drives:
        pytest.skip("no example drives in raw/")
    results = tmp_path_factory.mktemp("example_study") / "results"
    targets = []
    for d, drive in drives.items():
        names = list(DOC_INPUTS)
        if drive.truth_dir is not None:
            names.append("validation.json")
        if drive.tracker_file is not None:
            names.append("tracker_comparison.json")
        targets += [str(results / d / n) for n in names]
    targets += [str(results / "study" / n) for n in STUDY_DOC_INPUTS]
    targets.append(str(results / RECORDING_SIZE_DRIVE / "recording.rrd"))   # docs/reports.md's size
    # through the fork server (config fork_server, the default; tests/test_forkserver.py compares it
    # with a run without): the study, the suite's longest run, costs less (each of its ~150 jobs
    # imports nothing)
    proc = subprocess.run([SNAKEMAKE, *targets, "--cores", "2", "--config", f"results_dir={results}"],
                          cwd=REPO, capture_output=True, text=True, env=snakemake_env(), timeout=3600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    logs = sorted(results.glob("*/logs/track.log"))
    assert logs and all("forked job:" in p.read_text() for p in logs), "the jobs did not run in the fork server"
    return results


def test_committed_docs_match_the_example_drives(example_study):
    """The CI check: what `make docs` would write from the example drives is what is committed."""
    check = subprocess.run([sys.executable, "-m", "pipeline.docs", "--check", "--results-dir",
                            str(example_study), "--raw-dir", str(REPO / "raw")], cwd=REPO,
                           capture_output=True, text=True)
    assert check.returncode == 0, ("README.md/docs differ from the example drives' results; run "
                                   "`make docs`:\n" + check.stdout[-4000:] + check.stderr)


def test_the_example_syncs_agree_with_the_slip_fit(example_study):
    """No clock_shift_disagrees on the example drives (docs/model.md says so): their sync errors are
    within what the syncs report, and the slip fit's clock shifts stay within 3 of those uncertainties
    (measured at 32991c7: at most 2.6, lab_arc's -10.1 ms of 3.8 ms)."""
    import json

    surfaces = json.loads((example_study / "study" / "surfaces.json").read_text())
    shifts = {d: c for e in surfaces.values() for d, c in e["models"]["slip"]["clock_shift_s"].items()}
    assert len(shifts) == 12, sorted(shifts)      # every example drive's offset is estimated
    checks = [c["name"] for e in surfaces.values() for c in e["models"]["slip"]["checks"]]
    assert "clock_shift_disagrees" not in checks, checks


#: prediction_outside_training on the example drives (measured from /tmp/suite-results' commanded.csv at
#: 5f3bd45 and lab_tight_turn's at 2cb8d02, leave one out): the drive -> the measure beyond its training
#: drives' maximum. Without lab_tight_turn, tags_turn was flagged too (turn tightness 1.12, the inner side
#: backing, vs lab_arc's 0.508); lab_tight_turn (1.15) now covers it.
OUTSIDE_TRAINING = {
    # yaw rate 1.19 vs lab_tight_turn's 0.911 rad/s (its pivot is the only spin); acceleration 0.982 vs
    # lab_tight_turn's 0.715 m/s2
    "lab_pivot": ["accel_mps2", "yaw_rate_rads"],
    # speed 0.395 vs slippery_arc's 0.231 m/s, acceleration 0.643 vs 0.242 m/s2 (the slippery arcs are gentler)
    "paper_straight": ["speed_mps", "accel_mps2"],
}


def test_the_example_predictions_outside_their_training_drives(example_study):
    """prediction_outside_training names exactly the example drives that drive beyond the drives they
    are predicted from (OUTSIDE_TRAINING), on the measure named there; the in-sample low_friction has no
    envelope (it is no prediction from other drives); every other example drive is inside (the closest:
    lab_tight_turn's lateral acceleration 0.112 m/s2, 11 % above lab_arc's 0.101 but by less than the
    0.02 m/s2 floor; occluded_distorted's speed 0.330 m/s, 8 % above tags_straight's 0.305)."""
    import json

    known = ("lab_arc", "lab_pivot", "lab_s_curve", "lab_tight_turn", "low_friction", "occluded_distorted",
             "paper_straight", "skid_turn", "slippery_arc", "slippery_s_curve", "tags_straight", "tags_turn")
    flagged, envelopes = {}, {}
    for d in known:
        pred = json.loads((example_study / d / "prediction.json").read_text())
        envelopes[d] = pred["envelope"]
        for c in pred["checks"]:
            if c["name"] == "prediction_outside_training":
                flagged.setdefault(d, []).append(c["figures"]["measure"])
    assert {d: sorted(m) for d, m in flagged.items()} == {d: sorted(m) for d, m in OUTSIDE_TRAINING.items()}, flagged
    assert envelopes["low_friction"] == []
    assert all(len(envelopes[d]) == 5 for d in known if d != "low_friction"), envelopes


def _track(drive, click_error_px=None, **overrides):
    """Track a drive in this process; ``click_error_px`` replaces ``marker.center_px`` by the truth
    moved this far in a direction fixed per drive."""
    folder = REPO / "raw" / drive
    if not (folder / "truth" / "marker.csv").is_file():
        pytest.skip(f"raw/{drive} not generated")
    meta = yaml.safe_load((folder / "drive.yaml").read_text())
    if click_error_px is not None:
        truth = pd.read_csv(folder / "truth" / "marker.csv")
        f = int(meta["marker"]["frame"])
        a = np.random.default_rng(zlib.crc32(drive.encode())).uniform(0, 2 * np.pi)
        meta["marker"]["center_px"] = [float(truth.u_px[f] + click_error_px * np.cos(a)),
                                       float(truth.v_px[f] + click_error_px * np.sin(a))]
    config = validate_config(yaml.safe_load((REPO / "config" / "config.yaml").read_text()))
    cal = meta["calibration"]
    video = next(folder / n for n in ("video.mp4", "video.avi", "video.mov", "video.mkv")
                 if (folder / n).is_file())
    c = calibration_from_meta(meta)
    track = track_video(video, Marker.from_meta(meta),
                        TrackingParams.from_config({**config["tracking"], **overrides}),
                        fps_override=(meta.get("video") or {}).get("fps"),
                        camera_matrix=cal.get("camera_matrix"), dist_coeffs=cal.get("dist_coeffs"),
                        plane_homography=c.H if c.kind == "homography" else None)
    return meta, track


def _study_track(results: Path, drive: str) -> pd.DataFrame:
    """The study's track.csv of ``drive`` (the track stage: committed click, config's settings)."""
    if not (REPO / "raw" / drive / "truth" / "marker.csv").is_file():
        pytest.skip(f"raw/{drive} not generated")
    track = pd.read_csv(results / drive / "track.csv")
    assert track["lost"].dtype == bool, track["lost"].dtype
    return track


def _rmse_px(track, truth):
    m = track.merge(truth, on="frame", suffixes=("", "_true"))
    ok = ~m["lost"]
    return float(np.sqrt(np.mean((m.u_px[ok] - m.u_px_true[ok]) ** 2
                                 + (m.v_px[ok] - m.v_px_true[ok]) ** 2)))


def test_plane_alignment_removes_the_perspective_error_of_the_turn(example_study):
    """skid_turn: the marker crosses the view and turns, so its image ellipse re-orients; an
    affine warp of the image leaves a growing offset (the image of the marker's centre is not
    the centre of its ellipse), the alignment in the calibration plane (the study's track) does not."""
    plane = _study_track(example_study, "skid_turn")
    truth = pd.read_csv(REPO / "raw" / "skid_turn" / "truth" / "marker.csv")
    _, image = _track("skid_turn", lk_plane=False)
    r_plane, r_image = _rmse_px(plane, truth), _rmse_px(image, truth)
    print(f"skid_turn: RMSE {r_plane:.3f} px in the plane, {r_image:.3f} px in the image")
    assert r_plane <= 0.10 < r_image
    assert r_plane < 0.8 * r_image


@pytest.mark.parametrize("drive", sorted(DRIVES))
def test_example_drive_track_rmse(example_study, drive):
    folder = REPO / "raw" / drive
    track = _study_track(example_study, drive)
    meta = yaml.safe_load((folder / "drive.yaml").read_text())
    truth = pd.read_csv(folder / "truth" / "marker.csv")
    m = track.merge(truth, on="frame", suffixes=("", "_true"))
    assert len(m) == len(truth)
    np.testing.assert_allclose(m.t_video_s, m.t_video_s_true, atol=1e-5)
    ok = ~m["lost"]
    e = np.hypot(m.u_px[ok] - m.u_px_true[ok], m.v_px[ok] - m.v_px_true[ok])
    rmse = float(np.sqrt(np.mean(e ** 2)))
    c = calibration_from_meta(meta)
    x, y = c.image_to_world(m.u_px[ok], m.v_px[ok])
    rmse_mm = 1000 * float(np.sqrt(np.mean((x - m.x_m[ok]) ** 2 + (y - m.y_m[ok]) ** 2)))
    print(f"{drive}: RMSE {rmse:.3f} px ({rmse_mm:.2f} mm), {int((~ok).sum())} lost")
    assert rmse <= DRIVES[drive]
    if "visible_fraction" in truth.columns:   # lost only where the marker is partly hidden
        assert (m.visible_fraction[~ok] < 0.95).all()
        assert ok[m.visible_fraction > 0.99].all()


def _errors(track, truth):
    m = track.merge(truth, on="frame", suffixes=("", "_true"))
    ok = ~m["lost"]
    return (m.u_px[ok] - m.u_px_true[ok]).to_numpy(), (m.v_px[ok] - m.v_px_true[ok]).to_numpy()


@pytest.mark.parametrize("drive", sorted(DRIVES))
def test_a_click_2_px_off_changes_nothing(example_study, drive):
    """The track follows the centre of the mark, not the click: a click 2 px off the truth gives
    the same track as the committed click (0.6-1.1 px off the truth; the study's track.csv) within
    0.02 px, the same RMSE goal, and no drift along the path (measured: first vs last third within
    0.045 px; bound twice the 0.05 px goal)."""
    near = _study_track(example_study, drive)
    _, far = _track(drive, click_error_px=2.0)
    truth = pd.read_csv(REPO / "raw" / drive / "truth" / "marker.csv")
    du, dv = _errors(far, truth)
    rmse = float(np.sqrt(np.mean(du ** 2 + dv ** 2)))
    k = len(du) // 3
    drift = float(np.hypot(du[-k:].mean() - du[:k].mean(), dv[-k:].mean() - dv[:k].mean()))
    print(f"{drive}: click 2 px off: RMSE {rmse:.3f} px, drift {drift:.3f} px")
    assert rmse <= DRIVES[drive]
    assert drift <= 0.10
    assert len(near) == len(far) and (near["frame"].to_numpy() == far["frame"].to_numpy()).all()
    both = ~near["lost"].to_numpy() & ~far["lost"].to_numpy()
    assert both.sum() > 0.5 * len(far)
    assert np.abs(near.u_px[both] - far.u_px[both]).max() <= 0.02
    assert np.abs(near.v_px[both] - far.v_px[both]).max() <= 0.02
