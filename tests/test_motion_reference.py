"""A video beside a motion source: the motion capture is the reference and the video track is
measured against it (pipeline.motion.reference, validation.json ``track_rmse_m``, ``sync_error_s``).

Unit tests on a known answer (shift, rotation, clock offset, a dropout), then one snakemake run
on a tiny synthetic drive whose generator wrote a motion-capture stream beside the video.
"""
from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pandas as pd
import pytest
import rerun.chunk as rrc

from pipeline.motion.reference import align_video_to_motion
from tests.conftest import REPO, snakemake_env

SNAKEMAKE = str(REPO / ".venv" / "bin" / "snakemake")


def _path(t):
    """A drive of three legs of different speeds and headings, stops between them (m)."""
    fine = np.linspace(-5.0, 20.0, 25001)
    speed = sum(h * np.exp(-0.5 * ((fine - c) / w) ** 2)
                for c, h, w in ((1.5, 0.4, 0.5), (4.5, 0.25, 0.8), (7.5, 0.5, 0.4)))
    heading = 0.25 * fine + 0.1 * np.sin(fine)
    dx, dy = speed * np.cos(heading) * 1e-3, speed * np.sin(heading) * 1e-3
    return np.interp(t, fine, np.cumsum(dx)), np.interp(t, fine, np.cumsum(dy))


def _speed(t, x, y):
    return np.hypot(np.gradient(x, t), np.gradient(y, t))


def test_align_recovers_offset_rotation_and_skips_the_dropout():
    rng = np.random.default_rng(3)
    true_offset, angle = 30.4213, math.radians(8.0)
    tm = 30.0 + np.arange(0, 12.0, 1 / 120)                  # capture clock, 120 Hz
    xm, ym = _path(tm - 30.0)
    xm, ym = xm + rng.normal(0, 3e-4, tm.size), ym + rng.normal(0, 3e-4, tm.size)
    keep = ~((tm > 34.0) & (tm < 34.4))                      # a 0.4 s dropout
    tv = np.arange(0.5, 10.0, 1 / 30)                        # video clock, 30 fps
    xw, yw = _path(tv + true_offset - 30.0)
    # the video's calibration frame: the capture's rotated by -8 deg and shifted
    c, s = math.cos(-angle), math.sin(-angle)
    xv = c * (xw - 0.1) - s * (yw + 0.2) + rng.normal(0, 2e-3, tv.size)
    yv = s * (xw - 0.1) + c * (yw + 0.2) + rng.normal(0, 2e-3, tv.size)
    al = align_video_to_motion(tv, xv, yv, tm[keep], xm[keep], ym[keep],
                               v_video_mps=_speed(tv, xv, yv),
                               v_motion_mps=_speed(tm[keep], xm[keep], ym[keep]))
    assert al.offset_s == pytest.approx(true_offset, abs=0.004)   # measured 1.7 ms
    assert abs(al.offset_s - true_offset) < 4 * al.uncertainty_s
    assert al.rotation_deg == pytest.approx(8.0, abs=0.3)
    assert al.track_rmse_m == pytest.approx(2e-3 * math.sqrt(2), rel=0.25)   # the video's noise
    # video instants inside the dropout are not compared (nothing invented)
    in_gap = ((tv + true_offset > 34.0) & (tv + true_offset < 34.4)).sum()
    assert in_gap > 10 and al.samples <= tv.size - in_gap


def test_align_refuses_a_video_outside_the_capture():
    tm = np.arange(0, 2.0, 0.01)
    tv = np.arange(0, 2.0, 0.05)
    x, y = _path(tm)
    with pytest.raises(ValueError, match="inside the motion capture"):
        align_video_to_motion(tv, *_path(tv), tm[:5], x[:5], y[:5],
                              v_video_mps=np.ones(tv.size), v_motion_mps=np.ones(5))


@pytest.fixture(scope="module")
def mocap_run(tmp_path_factory):
    """A tiny drive (320x240, 3 s) with a video and motion.csv (120 Hz, 0.3 mm, a dropout)."""
    from pipeline.synth.write import generate_drive

    tmp = tmp_path_factory.mktemp("mocap")
    summary = generate_drive(tmp / "raw", "paper_straight", width=320, height=240, duration_s=3.0,
                             drive_id="tiny_mocap", mocap=True)
    results = tmp / "results"
    proc = subprocess.run([SNAKEMAKE, "--cores", "2", "--config", f"raw_dir={tmp / 'raw'}",
                           f"results_dir={results}"], cwd=REPO, capture_output=True, text=True,
                          env=snakemake_env(), timeout=900)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return tmp / "raw" / "tiny_mocap", results / "tiny_mocap", summary


@pytest.mark.slow
def test_video_is_validated_against_the_motion_capture(mocap_run):
    raw, res, _ = mocap_run
    truth = json.loads((raw / "truth" / "truth.json").read_text())["motion_capture"]
    motion = pd.read_csv(raw / "motion.csv")
    assert 100 <= truth["rate_hz"] <= 240 and truth["dropout_samples"] > 5
    assert motion["x_m"].isna().sum() == truth["dropout_samples"]
    v = json.loads((res / "validation.json").read_text())
    assert v["reference"] == "motion"
    # downstream stages use the capture: measured.csv is motion.csv's samples (dropout as a gap)
    measured = pd.read_csv(res / "measured.csv")
    assert len(measured) == len(motion) - truth["dropout_samples"]
    # the video track against the capture: measured 2.6 mm (the track's own error at 320x240)
    assert v["track_rmse_m"] < 0.006
    # the video -> motion clock from the positions: measured 0.4-0.8 ms from the truth
    assert abs(v["video_motion_offset_error_s"]) < 0.002
    # sync_error_s is the video's own sync minus the reference, both from the data; it is the
    # difference of the two errors against the truth, so both halves are honest. The video's own
    # sync of this 3 s spin-up start is loose (measured -2 to -20 ms over runs, +-30-45 ms):
    # within twice its uncertainty
    assert v["sync_error_s"] == pytest.approx(
        v["video_sync_error_truth_s"] - v["reference_video_sync_error_truth_s"], abs=1e-9)
    assert abs(v["sync_error_s"]) < 2 * v["video_sync"]["uncertainty_s"]
    assert abs(v["reference_video_sync_error_truth_s"]) < 0.012   # through the capture: 6 ms
    assert abs(v["reference_sync_error_s"]) < 0.013     # the capture's own sync: measured 6.6 ms
    assert abs(v["video_frame_rotation_deg"]) < 1.5      # one world frame: measured 0.66 deg
    html = (res / "report.html").read_text()
    assert "The video track against the motion capture" in html and "sync_error_s" in html


@pytest.mark.slow
def test_recording_places_the_frames_through_the_capture_clock(mocap_run):
    _, res, summary = mocap_run
    v = json.loads((res / "validation.json").read_text())
    store = rrc.RrdReader(res / "recording.rrd").store()
    t = []
    for chunk in store.stream().to_chunks():
        if chunk.entity_path == "/video/frame" and not chunk.is_static:
            t += [x.total_seconds() for x in chunk.to_record_batch().to_pydict()["t_s"]]
    track = pd.read_csv(res / "track.csv")
    t = np.sort(np.array(t))
    # first frame at t_video + (video -> motion) + (motion -> log), not at the capture's offset
    assert t[0] == pytest.approx(track["t_video_s"].iloc[0] + v["reference_offset_s"], abs=1e-3)
    assert abs(t[0] - (track["t_video_s"].iloc[0] + summary["offset_s"])) < 0.02


@pytest.mark.slow
def test_formats_md_names_what_a_video_and_capture_drive_writes(mocap_run):
    """docs/formats.md's tables against this drive's files: every key of validation.json with
    a motion reference (and every other file of the drive) is documented."""
    from tests.formats_tables import disagreements

    _, res, _ = mocap_run
    problems = disagreements(REPO / "docs" / "formats.md", res, res.parent / "study")
    assert not problems, problems
