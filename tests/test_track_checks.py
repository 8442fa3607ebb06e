"""Unit tests of the set-up checks (pipeline.track_checks, pipeline.motion_checks) on made-up inputs."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.calibration import calibration_from_meta
from pipeline.checks import CheckParams
from pipeline.motion_checks import slip_checks, sync_checks, trajectory_checks
from pipeline.track_checks import calibration_checks, point_order_conflicts, track_checks

ROBOT = {"body_length_m": 0.414, "body_width_m": 0.438, "max_speed_mps": 0.4, "mu_longitudinal": 0.7}
# a floor grid seen obliquely (rows nearer the camera lower in the image and wider)
WORLD = [[0, 0], [1, 0], [2, 0], [0, 1], [1, 1], [2, 1]]
IMAGE = [[100, 400], [300, 400], [500, 400], [150, 300], [300, 300], [450, 300]]


def _meta(image, world, center=(300, 350), radius=6.0):
    return {"calibration": {"image_points": image, "world_points": world},
            "marker": {"frame": 0, "center_px": list(center), "radius_px": radius}}


def _names(checks):
    return [c.name for c in checks]


def test_point_order_correct_and_mirrored_lists_agree():
    assert point_order_conflicts(np.array(IMAGE), np.array(WORLD))[0] == 0
    mirrored = [[x, -y] for x, y in WORLD]   # y up in the world, v down in the image
    assert point_order_conflicts(np.array(IMAGE), np.array(mirrored))[0] == 0


@pytest.mark.parametrize("i, j", [(0, 1), (1, 4), (2, 3)])
def test_swapped_world_points_are_named(i, j):
    world = [list(p) for p in WORLD]
    world[i], world[j] = world[j], world[i]
    n_bad, n_tri, per_point = point_order_conflicts(np.array(IMAGE), np.array(world))
    assert n_bad > 0 and n_tri > 0
    meta = _meta(IMAGE, world)
    _, found = calibration_checks(calibration_from_meta(meta), meta, ROBOT, (640, 480))
    check = next(c for c in found if c.name == "calibration_point_order")
    assert check.severity == "error"
    assert check.figures["suspect_points"] == [i + 1, j + 1]
    assert f"swapping world points {i + 1} and {j + 1}" in check.message


def test_four_point_bowtie_gives_order_and_scale_errors():
    """Four corners with two world points swapped: a homography still fits them exactly (zero
    residual), folding the plane; the scale at the marker is then off by orders of magnitude."""
    image = [[100, 400], [500, 400], [450, 300], [150, 300]]
    world = [[0, 0], [2, 0], [0, 1], [2, 1]]   # the last two swapped (a bowtie)
    meta = _meta(image, world, center=(300, 330))
    summary, found = calibration_checks(calibration_from_meta(meta), meta, ROBOT, (640, 480))
    assert summary["residual_px"] < 1e-6
    assert "calibration_point_order" in _names(found)
    good = _meta(image, [[0, 0], [2, 0], [2, 1], [0, 1]], center=(300, 330))
    s_good, f_good = calibration_checks(calibration_from_meta(good), good, ROBOT, (640, 480))
    assert f_good == []
    # the folded plane's scale at the marker is not the correct one's
    assert abs(np.log(summary["m_per_px_at_marker"] / s_good["m_per_px_at_marker"])) > np.log(1.5)


def test_scale_implausible_for_the_robot():
    # world points in centimetres given as metres: the 0.4 m robot would be 1 px... the other way:
    # millimetres as metres make it thousands of px long; kilometres make the marker huge.
    for factor in (1000.0, 0.001):
        world = [[factor * x, factor * y] for x, y in WORLD]
        meta = _meta(IMAGE, world)
        _, found = calibration_checks(calibration_from_meta(meta), meta, ROBOT, (640, 480))
        assert _names(found) == ["calibration_scale_implausible"], factor


def test_calibration_residual():
    image = [list(p) for p in IMAGE]
    image[5] = [470, 330]   # one point clicked 36 px off
    meta = _meta(image, WORLD)
    summary, found = calibration_checks(calibration_from_meta(meta), meta, ROBOT, (640, 480))
    assert summary["residual_px"] > 2.0
    assert "calibration_residual" in _names(found)


def _track(n=90, fps=30.0, lost=(), jump_at=None):
    t = np.arange(n) / fps
    u, v = 100 + 2.0 * np.arange(n), np.full(n, 200.0)
    if jump_at is not None:
        u[jump_at:] += 40.0
    lost_mask = np.zeros(n, bool)
    lost_mask[list(lost)] = True
    u[lost_mask] = np.nan
    v[lost_mask] = np.nan
    return pd.DataFrame({"frame": np.arange(n), "t_video_s": t, "u_px": u, "v_px": v,
                         "score": 0.9, "lost": lost_mask})


def test_track_checks():
    summary, found = track_checks(_track(), 5.0)
    assert found == [] and summary["lost_frames"] == 0 and summary["max_step_px"] == pytest.approx(2.0)
    summary, found = track_checks(_track(lost=range(10, 40)), 5.0)   # 1.0 s, 33 %
    assert sorted(_names(found)) == ["marker_lost_fraction", "marker_lost_run"]
    assert summary["longest_lost_run_s"] == pytest.approx(1.0)
    assert summary["longest_lost_run_frames"] == 30
    _, found = track_checks(_track(lost=range(10, 20)), 5.0)          # 0.33 s, 11 %: fine
    assert found == []
    _, found = track_checks(_track(jump_at=50), 5.0)
    assert _names(found) == ["marker_jump"] and found[0].figures["frame"] == 50


def test_sync_checks():
    ok = {"offset_s": 1.0, "method": "xcorr+slip-lsq", "uncertainty_s": 0.01}
    assert sync_checks(ok, tracked_extent_m=0.8, wheel_distance_m=0.9) == []
    assert _names(sync_checks({**ok, "uncertainty_s": 0.1})) == ["sync_uncertain"]
    assert _names(sync_checks({**ok, "method": "given", "uncertainty_s": 0.1})) == []
    assert _names(sync_checks({**ok, "warning": "start of motion far off"})) == ["sync_candidates_disagree"]
    assert _names(sync_checks(ok, tracked_extent_m=0.03, wheel_distance_m=0.9)) == ["marker_static"]
    # the start of motion used (spin-up): its own error counts; the spread is information
    onset = {**ok, "method": "xcorr+onset", "uncertainty_s": 0.21, "slip_fit_offset_s": 0.79,
             "onset_offset_s": 1.0, "onset_uncertainty_s": 0.003}
    found = sync_checks(onset)
    assert [(c.name, c.severity) for c in found] == [("sync_candidates_disagree", "info")]
    assert "0.210 s" in found[0].message


def test_trajectory_checks():
    t = np.linspace(0, 3, 91)
    v = 0.4 * np.sin(np.pi * t / 3)
    a = np.gradient(v, t)
    assert trajectory_checks(v, a, t, ROBOT)[1] == []
    _, found = trajectory_checks(3.4 * v / 0.4, a, t, ROBOT)
    assert _names(found) == ["speed_beyond_limit"]
    _, found = trajectory_checks(v, a * 30, t, ROBOT)      # 12.6 m/s^2 > 1.5 * 0.7 g
    assert _names(found) == ["acceleration_beyond_limit"]


def test_slip_checks_constant_cruise_slip():
    n = 100
    phase = np.array(["accelerate"] * 20 + ["cruise"] * 60 + ["brake"] * 20)
    rng = np.random.default_rng(1)
    v_cmd = np.full(n, 0.4)
    for gain, fires in ((0.81, True), (1.2, True), (0.97, False)):
        v_track = gain * v_cmd * (1 + 0.01 * rng.standard_normal(n))
        ratio = (v_cmd - v_track) / np.maximum(v_cmd, v_track)
        summary, found = slip_checks(ratio, v_track, v_cmd, phase)
        assert summary["cruise_speed_gain"] == pytest.approx(gain, abs=0.01)
        assert (_names(found) == ["cruise_slip_constant"]) is fires, gain
    # slip that varies through the cruise (a slippery patch) is slip, not a scale error
    v_track = v_cmd * np.where(np.arange(n) % 20 < 10, 0.98, 0.6)
    ratio = (v_cmd - v_track) / np.maximum(v_cmd, v_track)
    assert slip_checks(ratio, v_track, v_cmd, phase, CheckParams())[1] == []


def test_scale_uncertainty_formula():
    from pipeline.track_checks import scale_rel_uncertainty

    square = np.array([[0, 0], [100, 0], [100, 100], [0, 100]], float)   # R = 70.7 px, n = 4
    assert scale_rel_uncertainty(square, 0.1) == pytest.approx(0.5 / (np.sqrt(5000) * 2))  # a click
    assert scale_rel_uncertainty(square, 2.0) == pytest.approx(2.0 / (np.sqrt(5000) * 2))


def test_slip_uncertainty_from_scale_and_sync():
    """A 1 % scale error moves a 5 % displacement difference by 1.05 percentage points
    (s_cmd / (s_track (1 + e)) - 1); a sync error matters only where the speeds change."""
    from pipeline.slip import SlipParams, slip_summary, slip_table, slip_uncertainty

    t = np.arange(0, 10, 0.02)
    v = np.clip(np.minimum(t - 1, 8 - t), 0, 0.4)          # ramp up, cruise, ramp down
    s = np.concatenate([[0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    traj = pd.DataFrame({"t_s": t, "x_m": s, "y_m": 0 * s, "s_m": s, "v_mps": v, "a_mps2": np.gradient(v, t)})
    cmd = pd.DataFrame({"t_s": t, "s_cmd_m": 1.05 * s, "v_cmd_mps": 1.05 * v})
    base = slip_summary(slip_table(traj, cmd, SlipParams()))
    assert base["displacement_difference_pct"] == pytest.approx(5.0, abs=0.01)
    u = slip_uncertainty(traj, cmd, SlipParams(), sync_uncertainty_s=0.01, scale_rel_uncertainty=0.01)
    d = u["displacement_difference_pct"]
    assert d["calibration_scale"] == pytest.approx(1.05, rel=0.01)
    assert d["sync"] < 0.05                                  # the end of the drive is at rest
    assert d["total"] == pytest.approx(np.hypot(d["sync"], d["calibration_scale"]))
    none = slip_uncertainty(traj, cmd, SlipParams(), sync_uncertainty_s=None, scale_rel_uncertainty=None)
    assert none["displacement_difference_pct"]["total"] is None
