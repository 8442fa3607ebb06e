"""Slip table, phases and summary (pipeline.slip)."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from pipeline.errors import PipelineError
from pipeline.slip import (SlipParams, classify_phases, phase_intervals, slip_ratio,
                           slip_summary, slip_table)


def trapezoid(t, t0=1.0, ramp=1.0, cruise=3.0, brake=0.8, v=0.4):
    knots = [0, t0, t0 + ramp, t0 + ramp + cruise, t0 + ramp + cruise + brake, 1e3]
    return np.interp(t, knots, [0, 0, v, v, 0, 0])


def integrate(t, v):
    return np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])


def drive(ratio_accel=0.1, ratio_brake=0.1, radius_gain=1.05, t_end=8.0):
    """Commanded (log, 20 Hz) and tracked (30 fps) motion with known slip.

    The body speed is the wheel speed divided by ``radius_gain`` (wheels ahead everywhere),
    reduced by ``ratio_accel`` while accelerating and raised by ``ratio_brake`` while braking.
    """
    t_fine = np.arange(0.0, t_end, 0.0005)
    v_w = trapezoid(t_fine)
    acc = np.gradient(v_w, t_fine)
    v_b = v_w / radius_gain * np.where(acc > 1e-6, 1 - ratio_accel,
                                       np.where(acc < -1e-6, 1 + ratio_brake, 1.0))
    s_w, s_b = integrate(t_fine, v_w), integrate(t_fine, v_b)
    t_log = np.arange(0.0, t_end - 0.01, 0.05)
    from pipeline.wheels import rate_of
    s_cmd = np.interp(t_log, t_fine, s_w)
    commanded = pd.DataFrame({"t_s": t_log, "s_cmd_m": s_cmd, "v_cmd_mps": rate_of(t_log, s_cmd)})
    t_traj = np.arange(0.3, t_end - 0.3, 1 / 30)
    trajectory = pd.DataFrame({"t_s": t_traj, "s_m": 0.123 + np.interp(t_traj, t_fine, s_b),
                               "v_mps": np.interp(t_traj, t_fine, v_b)})
    truth_pct = 100 * ((np.interp(t_traj[-1], t_fine, s_w) - np.interp(t_traj[0], t_fine, s_w))
                       / (np.interp(t_traj[-1], t_fine, s_b) - np.interp(t_traj[0], t_fine, s_b))
                       - 1)
    return trajectory, commanded, truth_pct


def test_columns_and_start_at_zero():
    traj, com, _ = drive()
    table = slip_table(traj, com)
    assert list(table.columns) == ["t_s", "s_track_m", "s_cmd_m", "v_track_mps", "v_cmd_mps",
                                   "slip_ratio", "phase"]
    assert table["s_track_m"].iloc[0] == 0.0 and table["s_cmd_m"].iloc[0] == 0.0
    assert set(table["phase"]) <= {"rest", "accelerate", "cruise", "brake"}


def test_trapezoid_phase_segmentation():
    traj, com, _ = drive()
    table = slip_table(traj, com)
    intervals = phase_intervals(table)
    assert [p for p, _, _ in intervals] == ["rest", "accelerate", "cruise", "brake", "rest"]
    bounds = {p: (a, b) for p, a, b in intervals[1:4]}
    # true phase changes at 1.0, 2.0, 5.0, 5.8 s; the edges are found within 0.1 s, except the
    # start of cruise: this drive's body speed jumps by 10 % at 2.0 s (the accelerating slip
    # ends at once), and cruise needs a steady tracked speed over the rate window (0.5 s)
    assert bounds["accelerate"][0] == pytest.approx(1.0, abs=0.1)
    assert 1.95 <= bounds["cruise"][0] <= 2.0 + SlipParams().track_accel_window_s / 2 + 0.05
    assert bounds["brake"][0] == pytest.approx(5.0, abs=0.1)
    assert bounds["brake"][1] == pytest.approx(5.8, abs=0.1)
    # the intervals tile the span
    assert all(b1 == a2 for (_, _, b1), (_, a2, _) in zip(intervals[:-1], intervals[1:]))


def test_slip_sign_accelerating_and_braking():
    traj, com, _ = drive(radius_gain=1.0, ratio_accel=0.15, ratio_brake=0.15)
    table = slip_table(traj, com)
    mid = lambda a, b: table[(table.t_s > a) & (table.t_s < b)]["slip_ratio"]
    assert (mid(1.3, 1.8) > 0.1).all()         # wheels ahead while accelerating
    assert (mid(5.2, 5.6) < -0.1).all()        # body ahead while braking
    assert mid(2.5, 4.5).abs().max() < 0.01    # pure rolling at cruise
    assert (mid(0.3, 0.9) == 0).all()          # rest
    summary = slip_summary(table)
    assert summary["phases"]["accelerate"]["mean_slip_ratio"] > 0.1
    assert summary["phases"]["brake"]["mean_slip_ratio"] < -0.1


def test_slip_ratio_definition():
    r = slip_ratio(np.array([1.0, 0.5, 0.01, -1.0]), np.array([0.5, 1.0, 0.005, 0.5]), 0.02)
    np.testing.assert_allclose(r, [0.5, -0.5, 0.0, 0.5])


def test_summary_against_known_truth():
    traj, com, truth_pct = drive(radius_gain=1.0658)
    summary = slip_summary(slip_table(traj, com))
    assert summary["displacement_difference_pct"] == pytest.approx(truth_pct, abs=0.02)
    # cruise: wheels 6.58 % faster than the body
    assert summary["velocity_difference_pct"] == pytest.approx(6.58, abs=0.05)
    phases = summary["phases"]
    assert set(phases) == {"rest", "accelerate", "cruise", "brake"}
    total = sum(p["duration_s"] for p in phases.values())
    assert total == pytest.approx(summary["span_s"], abs=1e-9)
    diff = sum(p["displacement_difference_m"] for p in phases.values())
    assert diff == pytest.approx(summary["s_cmd_m"] - summary["s_track_m"], abs=1e-9)
    assert phases["rest"]["displacement_difference_m"] == pytest.approx(0.0, abs=1e-3)


def test_flicker_is_merged():
    t = np.arange(0, 4, 0.05)
    v = np.full(t.size, 0.3)
    dv = np.zeros(t.size)
    dv[20] = 0.5      # one noisy sample
    dv[40:44] = 0.5   # 0.2 s: kept
    labels = classify_phases(t, v, dv, v, SlipParams(min_phase_s=0.2))
    assert labels[20] == "cruise"
    assert list(labels[40:44]) == ["accelerate"] * 4


def test_no_shared_span():
    traj, com, _ = drive()
    traj = traj.assign(t_s=traj.t_s + 100)
    with pytest.raises(PipelineError, match="share fewer than two samples"):
        slip_table(traj, com, drive="d")


def test_cli(tmp_path):
    from pipeline.slip import main

    traj, com, truth = drive()
    traj.to_csv(tmp_path / "trajectory.csv", index=False)
    com.to_csv(tmp_path / "commanded.csv", index=False)
    main(["--drive", "d", "--params", json.dumps({"slip": {"rest_speed_mps": 0.02}}),
          "--trajectory", str(tmp_path / "trajectory.csv"),
          "--commanded", str(tmp_path / "commanded.csv"),
          "--out-slip-csv", str(tmp_path / "slip.csv"),
          "--out-slip-json", str(tmp_path / "slip.json")])
    summary = json.loads((tmp_path / "slip.json").read_text())
    assert summary["displacement_difference_pct"] == pytest.approx(truth, abs=0.02)
    assert pd.read_csv(tmp_path / "slip.csv").shape[1] == 7


def test_cli_missing_column(tmp_path):
    from pipeline.slip import main

    traj, com, _ = drive()
    traj.drop(columns=["s_m"]).to_csv(tmp_path / "trajectory.csv", index=False)
    com.to_csv(tmp_path / "commanded.csv", index=False)
    with pytest.raises(PipelineError, match="s_m"):
        main(["--drive", "d", "--trajectory", str(tmp_path / "trajectory.csv"),
              "--commanded", str(tmp_path / "commanded.csv"),
              "--out-slip-csv", str(tmp_path / "slip.csv"),
              "--out-slip-json", str(tmp_path / "slip.json")])
    assert not (tmp_path / "slip.csv").exists()


def test_s_track_is_the_trajectory_path_length():
    """docs/formats.md, "Definitions": s is the path length on the smoothed positions, i.e. trajectory.csv's
    ``s_m`` (compare.py and Fig. 12 use it too): one definition, whatever the x/y columns.

    Here the body creeps on at 6 mm/s for 2 s after the wheels stop, on footage with 0.3 mm
    of position noise: a jitter gate (2.5 x the median tracked speed at rest, 8-9 mm/s here)
    would drop most of that real creep (12 mm)."""
    from pipeline.trajectory import smooth_trajectory

    fps, t_end = 30.0, 12.0
    t_fine = np.arange(0.0, t_end, 0.0005)
    v_w = trapezoid(t_fine)                                      # wheels stop at 5.8 s
    v_b = v_w + np.where((t_fine >= 5.8) & (t_fine < 7.8), 0.006, 0.0)   # creep 5.8 .. 7.8 s
    s_w, s_b = integrate(t_fine, v_w), integrate(t_fine, v_b)
    from pipeline.wheels import rate_of
    t_log = np.arange(0.0, t_end - 0.01, 0.05)
    s_cmd = np.interp(t_log, t_fine, s_w)
    com = pd.DataFrame({"t_s": t_log, "s_cmd_m": s_cmd, "v_cmd_mps": rate_of(t_log, s_cmd)})
    rng = np.random.default_rng(3)
    t = np.arange(0.3, t_end - 0.3, 1 / fps)
    x = np.interp(t, t_fine, s_b) + rng.normal(0, 0.0003, t.size)
    y = 0.2 + rng.normal(0, 0.0003, t.size)
    traj = smooth_trajectory(t, x, y, window_s=0.25, polyorder=3, max_gap_s=0.2)
    table = slip_table(traj, com)
    s_m = traj["s_m"].to_numpy()
    assert np.array_equal(table["s_track_m"].to_numpy(), s_m - s_m[0])
    # the creep is counted: the path gained over 5.8 .. 7.8 s is at least the real 12 mm
    i0, i1 = np.searchsorted(table["t_s"], [5.8, 7.8])
    gained = table["s_track_m"].iloc[i1] - table["s_track_m"].iloc[i0]
    assert gained > 0.011


def spin_up_drive(catch_up_s=1.2, slide_s=0.15, t_end=9.0, gain=1.01):
    """Wheels reach 0.4 m/s within 0.2 s of 1.0 s; the body, friction-limited, needs
    ``catch_up_s`` to follow (constant acceleration), cruises at ``0.4 / gain``, and slides
    on for ``slide_s`` after the wheels stop braking at 6.0 .. 6.6 s."""
    t_fine = np.arange(0.0, t_end, 0.0005)
    v_w = np.interp(t_fine, [0, 1.0, 1.2, 6.0, 6.6, 99], [0, 0, 0.4, 0.4, 0, 0])
    v_c = 0.4 / gain
    v_b = np.interp(t_fine, [0, 1.0, 1.0 + catch_up_s, 6.0, 6.6 + slide_s, 99],
                    [0, 0, v_c, v_c, 0, 0])
    s_w, s_b = integrate(t_fine, v_w), integrate(t_fine, v_b)
    from pipeline.wheels import rate_of
    t_log = np.arange(0.0, t_end - 0.01, 0.02)
    s_cmd = np.interp(t_log, t_fine, s_w)
    commanded = pd.DataFrame({"t_s": t_log, "s_cmd_m": s_cmd, "v_cmd_mps": rate_of(t_log, s_cmd)})
    t_traj = np.arange(0.3, t_end - 0.3, 1 / 30)
    trajectory = pd.DataFrame({"t_s": t_traj, "s_m": np.interp(t_traj, t_fine, s_b),
                               "v_mps": np.interp(t_traj, t_fine, v_b)})
    return trajectory, commanded


def test_cruise_waits_for_the_body_to_catch_up():
    """Spin-up: the commanded speed is steady from 1.2 s, the body only from 2.2 s; cruise
    starts when the body has caught up, and the velocity difference over cruise is the
    steady ratio (1 %), not inflated by the catch-up."""
    traj, com = spin_up_drive(catch_up_s=1.2, gain=1.01)
    table = slip_table(traj, com)
    intervals = phase_intervals(table)
    assert [p for p, _, _ in intervals] == ["rest", "accelerate", "cruise", "brake", "rest"]
    bounds = {p: (a, b) for p, a, b in intervals[1:4]}
    assert bounds["cruise"][0] == pytest.approx(2.2, abs=0.1)
    # a kink is seen up to half a rate window early
    assert 6.0 - SlipParams().track_accel_window_s / 2 <= bounds["cruise"][1] <= 6.05
    # the body's slide after the wheels stopped (6.6 .. 6.75 s) is braking, not cruise or rest
    assert bounds["brake"][1] == pytest.approx(6.75, abs=0.1)
    summary = slip_summary(table)
    assert summary["velocity_difference_pct"] == pytest.approx(1.0, abs=0.05)
    # the commanded-only rule would put the catch-up into cruise
    dv = np.gradient(np.abs(table["v_cmd_mps"].to_numpy()), table["t_s"].to_numpy())
    old = classify_phases(table["t_s"].to_numpy(), table["v_cmd_mps"].to_numpy(), dv,
                          table["v_track_mps"].to_numpy())
    sel = old == "cruise"
    vc, vt = table["v_cmd_mps"].to_numpy()[sel], table["v_track_mps"].to_numpy()[sel]
    assert 100 * (vc.mean() - vt.mean()) / vt.mean() > 2.0
