"""Clock offset between video and wheel log (pipeline.sync)."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import savgol_filter

from pipeline.errors import PipelineError
from pipeline.sync import (SyncParams, coarse_offset, estimate_offset, motion_onset,
                           onset_shape, sync_from_meta, tracked_speed)
from pipeline.wheels import WHEELS, commanded_from_angles

R_NOMINAL = 0.064


def slipping_drive(*, ramp_s=0.8, cruise_s=3.0, brake_s=0.5, v_mps=0.35, t_end_s=7.0,
                   seed=0, mu=0.7, torque_limit_Nm=None):
    """A straight drive with realistic slip, independent of the sync model.

    The wheels follow a trapezoid speed command through a first-order motor lag (30 ms); the
    body is pushed by a saturating tyre force ``mu N tanh(B kappa)`` of the slip
    ``kappa = (omega r_e - v) / max(v, 0.02)`` against rolling resistance, with a loaded rolling
    radius 5.5 % below the nominal one. Returns a dense solution: ``t, theta(t) (rad),
    x_body(t) (m)``.
    """
    m, N, B, f_rr, r_e = 6.2, 61.0, 12.0, 0.03, 0.0605
    wheel_inertia = 4 * 0.003    # kg m^2, four wheels: only with a torque limit
    t0 = 1.0
    knots_t = [0, t0, t0 + ramp_s, t0 + ramp_s + cruise_s, t0 + ramp_s + cruise_s + brake_s, 99]
    knots_v = [0, 0, v_mps, v_mps, 0, 0]

    def rhs(t, y):
        omega, theta, v, x = y
        cmd = np.interp(t, knots_t, knots_v) / R_NOMINAL
        kappa = (omega * r_e - v) / max(abs(v), 0.02)
        traction = mu * N * np.tanh(B * kappa)
        force = traction - f_rr * N * np.tanh(v / 0.005)
        if torque_limit_Nm is None:
            domega = (cmd - omega) / 0.03
        else:   # P controller, saturating motor torque, wheels loaded by the traction force
            torque = np.clip(wheel_inertia * (cmd - omega) / 0.03, -torque_limit_Nm,
                             torque_limit_Nm)
            domega = (torque - traction * r_e) / wheel_inertia
        return [domega, omega, force / m, v]

    sol = solve_ivp(rhs, (0, t_end_s), [0, 0, 0, 0], max_step=0.002, dense_output=True,
                    rtol=1e-9, atol=1e-11)
    return sol


def signals(sol, *, offset_s, noise_m, seed, log_t0=1_700_000_000.0, fps=30.0,
            window_s=0.25, t_end_s=7.0, return_xy=False):
    """Wheel log (20 Hz, jittered, float32 angles) and tracked speed (fps, noisy positions)."""
    rng = np.random.default_rng(seed)
    t_sim_log = np.arange(0.1, t_end_s - 0.1, 0.05)
    t_sim_log = np.sort(t_sim_log + rng.uniform(-0.004, 0.004, t_sim_log.size))
    theta = sol.sol(t_sim_log)[1].astype(np.float32).astype(float)
    log = pd.DataFrame({"t_s": log_t0 + t_sim_log} | {f"{w}_rad": theta for w in WHEELS})
    com = commanded_from_angles(log, R_NOMINAL)
    # video clock: t_log = t_video + offset, with t_log = log_t0 + t_sim
    t_video = np.arange(0.0, 200.0, 1.0 / fps)
    t_sim = t_video + offset_s - log_t0
    keep = (t_sim >= 0.0) & (t_sim <= t_end_s)
    t_video, t_sim = t_video[keep], t_sim[keep]
    x = sol.sol(t_sim)[3] + rng.normal(0, noise_m, t_sim.size)
    y = 0.3 + rng.normal(0, noise_m, t_sim.size)
    n = int(round(window_s * fps)) | 1
    vx = savgol_filter(x, n, 3, deriv=1, delta=1 / fps)
    vy = savgol_filter(y, n, 3, deriv=1, delta=1 / fps)
    if return_xy:
        return t_video, np.hypot(vx, vy), com, x, y
    return t_video, np.hypot(vx, vy), com


@pytest.mark.parametrize("seed", range(4))
def test_recovers_known_offset_with_slip_and_noise(seed):
    rng = np.random.default_rng(100 + seed)
    sol = slipping_drive(ramp_s=rng.uniform(0.4, 1.2), v_mps=rng.uniform(0.2, 0.45))
    offset = 1_700_000_000.0 + rng.uniform(-1.5, 1.5)
    tv, vt, com = signals(sol, offset_s=offset, noise_m=0.0005, seed=seed)
    res = estimate_offset(tv, vt, com["t_s"], com["v_cmd_mps"], s_cmd_m=com["s_cmd_m"],
                          max_offset_s=10.0)
    assert abs(res.offset_s - offset) < 0.005
    assert res.method == "xcorr+slip-lsq"
    assert 0 < res.uncertainty_s < 0.02
    # the constant part of the speed ratio is the rolling-radius error, seen through the slip
    assert 0.9 < res.speed_gain < 0.96


def test_noise_free_bias_is_sub_millisecond():
    sol = slipping_drive()
    offset = 1_700_000_000.0 + 0.4321
    tv, vt, com = signals(sol, offset_s=offset, noise_m=0.0, seed=1)
    res = estimate_offset(tv, vt, com["t_s"], com["v_cmd_mps"], s_cmd_m=com["s_cmd_m"])
    assert abs(res.offset_s - offset) < 0.001


def test_without_displacement_uses_integrated_speed():
    sol = slipping_drive()
    offset = 1_700_000_000.0 - 0.25
    tv, vt, com = signals(sol, offset_s=offset, noise_m=0.0003, seed=2)
    res = estimate_offset(tv, vt, com["t_s"], com["v_cmd_mps"])
    assert abs(res.offset_s - offset) < 0.005


def test_coarse_offset_within_a_grid_step():
    sol = slipping_drive()
    offset = 1_700_000_000.0 + 2.345
    tv, vt, com = signals(sol, offset_s=offset, noise_m=0.0005, seed=3)
    o, corr = coarse_offset(tv, vt, com["t_s"].to_numpy(), com["v_cmd_mps"].to_numpy(),
                            max_offset_s=10.0, step_s=0.01)
    assert abs(o - offset) < 0.03 and corr > 0.9


def test_offset_outside_search_range_is_not_found():
    sol = slipping_drive()
    offset = 1_700_000_000.0 + 0.3
    tv, vt, com = signals(sol, offset_s=offset, noise_m=0.0005, seed=3)
    # the true offset is 0.3 s from the start-aligned one; a 0.05 s range cannot reach it
    res_or_err = None
    try:
        res_or_err = estimate_offset(tv, vt, com["t_s"], com["v_cmd_mps"], max_offset_s=0.05)
    except PipelineError as exc:
        assert "sync.offset_s" in str(exc)
        return
    assert abs(res_or_err.offset_s - offset) > 0.01


def test_no_motion_asks_for_offset():
    t = np.arange(0, 5, 1 / 30)
    tl = np.arange(0, 5, 0.05)
    with pytest.raises(PipelineError, match="sync.offset_s"):
        estimate_offset(t, np.full(t.size, 0.001), tl, np.zeros(tl.size), drive="d")


def test_unrelated_signals_ask_for_offset():
    rng = np.random.default_rng(0)
    t = np.arange(0, 10, 1 / 30)
    tl = np.arange(0, 10, 0.05)
    v_track = np.where((t > 1) & (t < 2), 0.3, 0.0)
    v_cmd = np.where((tl > 0.2) & (tl < 9.5), 0.3, 0.0) * (rng.uniform(size=tl.size) > 0.5)
    with pytest.raises(PipelineError, match="sync.offset_s"):
        estimate_offset(t, v_track, tl, v_cmd, max_offset_s=0.5, min_correlation=0.8)


def test_given_offset_is_used():
    res = sync_from_meta({"sync": {"offset_s": 1.25}})
    assert (res.offset_s, res.method, res.uncertainty_s) == (1.25, "given", 0.0)
    assert sync_from_meta({"sync": {"offset_s": None}}) is None
    assert sync_from_meta({}) is None


def test_cli_given_offset(tmp_path):
    from pipeline.sync import main

    meta = tmp_path / "drive.yaml"
    meta.write_text("robot: leo_rover\nsync:\n  offset_s: -0.5\n")
    out = tmp_path / "sync.json"
    main(["--drive", "d", "--meta", str(meta), "--measured", str(tmp_path / "none.csv"),
          "--commanded", str(tmp_path / "none.csv"), "--out-sync", str(out)])
    assert json.loads(out.read_text()) == {
        "offset_s": -0.5, "method": "given", "uncertainty_s": 0.0, "coarse_offset_s": None,
        "correlation": None, "speed_gain": None, "slip_accel_coef_s": None, "n_samples": None,
        "slip_fit_offset_s": None, "slip_fit_uncertainty_s": None, "onset_offset_s": None,
        "onset_uncertainty_s": None, "onset_window_spread_s": None, "edge_spread_s": None,
        "catch_up_s": None, "twist_spread_s": None,
        "warning": None, "candidates": None, "decision": None, "checks": []}


def test_truth_simulator_drive():
    """The synth helper's truth model (Pacejka tyres, PI motors): another slip model."""
    truth = pytest.importorskip("pipeline.synth.truth")
    p = truth.VehicleParams()
    prof = truth.CommandProfile.trapezoid(1.0, 0.8, 3.0, 0.6, 0.3)
    sol = truth.simulate_truth(p, prof, 7.0)
    rng = np.random.default_rng(5)
    tl = np.arange(0.2, 6.8, 0.05)
    th = sol.state(tl)[10:14].astype(np.float32).astype(float)
    log = pd.DataFrame({"t_s": 50.0 + tl} | {f"{w}_rad": th[k] for k, w in enumerate(WHEELS)})
    com = commanded_from_angles(log, 0.064)
    offset = 50.0 + 0.137
    tv = np.arange(0, 6.8, 1 / 30)
    pw = sol.point_world(tv + offset - 50.0, (0.1, 0.0))
    keep = np.ones(tv.size, bool)
    x = pw["x_m"] + rng.normal(0, 0.0005, tv.size)
    y = pw["y_m"] + rng.normal(0, 0.0005, tv.size)
    vt = np.hypot(savgol_filter(x, 7, 3, deriv=1, delta=1 / 30),
                  savgol_filter(y, 7, 3, deriv=1, delta=1 / 30))
    res = estimate_offset(tv[keep], vt[keep], com["t_s"], com["v_cmd_mps"],
                          s_cmd_m=com["s_cmd_m"], smooth_window_s=7 / 30)
    assert abs(res.offset_s - offset) < 0.005


def test_cli_estimates_offset_from_track_and_commanded(tmp_path):
    """track.csv (pixels, video clock) + commanded.csv through the calibration and trajectory
    smoothing of the tracking stage, to sync.json."""
    pytest.importorskip("pipeline.calibration")
    from pipeline.sync import main

    sol = slipping_drive()
    offset = 12.3456
    rng = np.random.default_rng(7)
    fps = 30.0
    t_video = np.arange(0, 7.0 - offset + 12.0, 1 / fps)
    t_video = t_video[(t_video + offset - 12.0 >= 0) & (t_video + offset - 12.0 <= 7.0)]
    x = sol.sol(t_video + offset - 12.0)[3]
    scale = 0.002  # m per px
    u = 100 + x / scale + rng.normal(0, 0.25, t_video.size)
    v = 300 + rng.normal(0, 0.25, t_video.size)
    lost = np.zeros(t_video.size, bool)
    lost[50:53] = True
    track = pd.DataFrame({"frame": np.arange(t_video.size), "t_video_s": t_video,
                          "u_px": np.where(lost, np.nan, u), "v_px": np.where(lost, np.nan, v),
                          "score": 0.9, "lost": lost})
    track.to_csv(tmp_path / "track.csv", index=False)
    t_log = np.arange(0.1, 6.9, 0.05)
    theta = sol.sol(t_log)[1]
    log = pd.DataFrame({"t_s": 12.0 + t_log} | {f"{w}_rad": theta for w in WHEELS})
    commanded_from_angles(log, R_NOMINAL).to_csv(tmp_path / "commanded.csv", index=False)
    (tmp_path / "drive.yaml").write_text(
        "robot: leo_rover\ncalibration:\n  image_points: [[0, 0], [500, 0]]\n"
        "  world_points: [[0, 0], [1.0, 0]]\nmarker: {frame: 0, center_px: [100, 300], "
        "radius_px: 8}\n")
    params = {"sync": {"max_offset_s": 10.0, "motion_threshold_mps": 0.03},
              "trajectory": {"savgol_window_s": 0.25, "savgol_polyorder": 3}}
    from pipeline.measured import main as measured_main

    measured_main(["--drive", "d", "--meta", str(tmp_path / "drive.yaml"), "--track",
                   str(tmp_path / "track.csv"), "--out-measured", str(tmp_path / "measured.csv")])
    main(["--drive", "d", "--params", json.dumps(params), "--meta", str(tmp_path / "drive.yaml"),
          "--measured", str(tmp_path / "measured.csv"),
          "--commanded", str(tmp_path / "commanded.csv"), "--out-sync", str(tmp_path / "sync.json")])
    out = json.loads((tmp_path / "sync.json").read_text())
    assert out["method"] == "xcorr+slip-lsq"
    assert abs(out["offset_s"] - offset) < 0.005


@pytest.mark.parametrize("seed", range(3))
def test_strong_spin_up_uses_the_start_of_motion(seed):
    """A slippery floor (mu 0.05) and an abrupt start: the wheels reach speed in ~0.2 s, the
    body needs over a second. The slip model cannot absorb that (it is off by a tenth of a
    second and more); the start of motion, matched in the positions, still gives the offset."""
    rng = np.random.default_rng(300 + seed)
    v = rng.uniform(0.3, 0.45)
    sol = slipping_drive(ramp_s=0.1, cruise_s=4.0, brake_s=0.6, v_mps=v, t_end_s=8.0,
                         mu=0.05, torque_limit_Nm=0.5)
    offset = 1_700_000_000.0 + rng.uniform(-1.5, 1.5)
    tv, vt, com, x, y = signals(sol, offset_s=offset, noise_m=0.0003, seed=seed, t_end_s=8.0,
                                return_xy=True)
    speed_only = estimate_offset(tv, vt, com["t_s"], com["v_cmd_mps"], s_cmd_m=com["s_cmd_m"])
    assert abs(speed_only.offset_s - offset) > 0.05        # the failure this guards against
    res = estimate_offset(tv, vt, com["t_s"], com["v_cmd_mps"], s_cmd_m=com["s_cmd_m"],
                          x_m=x, y_m=y)
    assert res.method == "xcorr+onset"
    # measured over seeds 0..9 (video covering the start): +2.6 .. +15.8 ms with the wheels'
    # acceleration rise fitted (+14 .. +29 ms with an abrupt-start fit of the wheels); the rest
    # is the body's start, fitted some 6 ms early (its rolling resistance builds up with speed)
    assert abs(res.offset_s - offset) < 0.02
    assert res.edge_spread_s > 0.04
    assert abs(res.offset_s - offset) < 2 * res.uncertainty_s
    # the two estimates' spread is part of the uncertainty; the shift is a plausible delay
    assert res.uncertainty_s >= res.edge_spread_s
    assert res.warning is None and res.catch_up_s > res.edge_spread_s


def test_positions_do_not_change_a_slip_free_start():
    """Without spin-up the slip fit and the start of motion agree; the slip fit stays."""
    sol = slipping_drive()
    offset = 1_700_000_000.0 + 0.4321
    tv, vt, com, x, y = signals(sol, offset_s=offset, noise_m=0.0003, seed=4, return_xy=True)
    res = estimate_offset(tv, vt, com["t_s"], com["v_cmd_mps"], s_cmd_m=com["s_cmd_m"],
                          x_m=x, y_m=y)
    assert res.method == "xcorr+slip-lsq"
    assert abs(res.offset_s - offset) < 0.005
    assert abs(res.onset_offset_s - offset) < 0.02


def test_onset_shape_is_smooth_and_abrupt_without_rise():
    u = np.linspace(-0.1, 0.5, 601)
    assert np.array_equal(onset_shape(u, 0.0), 0.5 * np.clip(u, 0, None) ** 2)
    rise = 0.03
    s = onset_shape(u, rise)
    # position, speed and acceleration continuous at the end of the rise; acceleration 1 after
    for k in (1, 2):
        d = np.diff(s, k) / (u[1] - u[0]) ** k
        assert np.max(np.abs(np.diff(d))) < 0.05 * max(1.0, np.max(np.abs(d)))
    late = u > 0.1
    assert np.allclose(np.gradient(np.gradient(s[late], u[late]), u[late])[2:-2], 1.0, atol=1e-6)


@pytest.mark.parametrize("seed", range(4))
def test_wheel_onset_fits_the_motor_lag(seed):
    """Torque-limited P-controlled wheels: their acceleration builds over ~30 ms. With the rise
    fitted, the onset is the command's start; an abrupt-start fit lands half the rise late."""
    rng = np.random.default_rng(300 + seed)
    sol = slipping_drive(ramp_s=0.1, cruise_s=4.0, brake_s=0.6, v_mps=rng.uniform(0.3, 0.45),
                         t_end_s=8.0, mu=0.05, torque_limit_Nm=0.5)
    tv, vt, com = signals(sol, offset_s=0.0, noise_m=0.0, seed=seed, log_t0=0.0, t_end_s=8.0)
    t, s = com["t_s"].to_numpy(), com["s_cmd_m"].to_numpy()
    fitted = motion_onset(t, s, reach_m=0.01, rise_s=None)
    abrupt = motion_onset(t, s, reach_m=0.005, rise_s=0.0)
    # the command starts at 1.0 s; measured (seeds 0..9): rise fitted +0.8 .. +1.5 ms
    # (rise 24-34 ms), abrupt start +12 .. +16.5 ms
    assert abs(fitted.t_s - 1.0) < 0.004
    assert 0.015 < fitted.rise_s < 0.05
    assert abrupt.t_s - 1.0 > 0.008


def _bump(t, t0_s, duration_s):
    """0 before ``t0_s``, a half-cosine rise to 1 over ``duration_s``, 1 after."""
    u = np.clip((np.asarray(t, float) - t0_s) / duration_s, 0.0, 1.0)
    return 0.5 * (1.0 - np.cos(np.pi * u))


def nudged_signals(sol, *, offset_s, seed, nudge_in, t_end_s, noise_m=0.0003, fps=30.0,
                   log_t0=1_700_000_000.0, window_s=0.25):
    """Like :func:`signals`, both recordings from 3 s before the drive's own start (t = 1 s),
    with a spurious short start 2 s before it at t = -2 s: in the log (the wheels turned
    0.25 rad, 16 mm, while the body stayed: robot lifted), or in the video (the robot moved
    50 mm by hand, the wheels still)."""
    rng = np.random.default_rng(seed)
    t_sim_log = np.arange(-3.0, t_end_s - 0.1, 0.05)
    t_sim_log = np.sort(t_sim_log + rng.uniform(-0.004, 0.004, t_sim_log.size))
    theta = np.where(t_sim_log >= 0, sol.sol(np.clip(t_sim_log, 0, None))[1], 0.0)
    if nudge_in == "log":
        theta = theta + 0.25 * _bump(t_sim_log, -2.0, 0.3)
    theta = theta.astype(np.float32).astype(float)
    log = pd.DataFrame({"t_s": log_t0 + t_sim_log} | {f"{w}_rad": theta for w in WHEELS})
    com = commanded_from_angles(log, R_NOMINAL)
    t_sim = np.arange(-3.0, t_end_s, 1.0 / fps)
    t_video = t_sim + log_t0 - offset_s
    x = np.where(t_sim >= 0, sol.sol(np.clip(t_sim, 0, None))[3], 0.0)
    if nudge_in == "video":
        x = x - 0.05 + 0.05 * _bump(t_sim, -2.0, 0.3)
    x = x + rng.normal(0, noise_m, t_sim.size)
    y = 0.3 + rng.normal(0, noise_m, t_sim.size)
    n = int(round(window_s * fps)) | 1
    vt = np.hypot(savgol_filter(x, n, 3, deriv=1, delta=1 / fps),
                  savgol_filter(y, n, 3, deriv=1, delta=1 / fps))
    return t_video, vt, com, x, y


@pytest.mark.parametrize("floor", ["grip", "spin-up"])
@pytest.mark.parametrize("nudge_in", ["log", "video"])
def test_spurious_start_does_not_move_the_offset_by_seconds(floor, nudge_in):
    """A short nudge 3 s before the real start is a start of motion in one recording only: the
    onset match lands 3 s off. It lies outside what a spin-up can explain (the body starts with
    the wheels and is at their speed within the catch-up time), so the slip fit is kept, with
    a warning in sync.json."""
    if floor == "grip":
        sol, t_end = slipping_drive(), 7.0
    else:
        sol, t_end = slipping_drive(ramp_s=0.1, cruise_s=4.0, brake_s=0.6, v_mps=0.4,
                                    t_end_s=8.0, mu=0.05, torque_limit_Nm=0.5), 8.0
    offset = 1_700_000_000.0 + 0.4321
    tv, vt, com, x, y = nudged_signals(sol, offset_s=offset, seed=11, nudge_in=nudge_in,
                                       t_end_s=t_end)
    res = estimate_offset(tv, vt, com["t_s"], com["v_cmd_mps"], s_cmd_m=com["s_cmd_m"],
                          x_m=x, y_m=y)
    # the onset match did see the nudge (else this test would test nothing)
    assert abs(abs(res.onset_offset_s - offset) - 3.0) < 0.1
    assert res.method == "xcorr+slip-lsq"
    assert res.offset_s == res.slip_fit_offset_s
    assert res.warning is not None and "spurious" in res.warning
    # the slip fit: within 5 ms with grip, a spin-up's ~0.2 s early, never seconds
    assert abs(res.offset_s - offset) < (0.005 if floor == "grip" else 0.3)


def test_sync_params_carry_the_trajectory_gap_rule():
    p = SyncParams.from_config({"sync": {}, "trajectory": {"savgol_window_s": 0.25,
                                                           "savgol_polyorder": 3,
                                                           "max_gap_s": 0.2}})
    assert p.smooth_max_gap_s == 0.2


def test_tracked_speed_splits_at_the_trajectory_gap():
    """A 0.233 s loss (6 frames at 30 fps): longer than trajectory.max_gap_s (0.2 s), shorter
    than the window (0.25 s). The trajectory stage splits the smoothing there; the speed the
    sync stage matches must be that same speed."""
    pytest.importorskip("pipeline.calibration")
    from pipeline.calibration import calibration_from_meta
    from pipeline.trajectory import smooth_trajectory, track_to_world

    sol = slipping_drive()
    fps = 30.0
    t = np.arange(0, 7.0, 1 / fps)
    u = 100 + sol.sol(t)[3] / 0.002
    lost = np.zeros(t.size, bool)
    lost[60:66] = True     # 1.0 s after the start: accelerating, the split changes the speed
    track = pd.DataFrame({"frame": np.arange(t.size), "t_video_s": t,
                          "u_px": np.where(lost, np.nan, u),
                          "v_px": np.where(lost, np.nan, 300.0), "score": 0.9, "lost": lost})
    meta = {"calibration": {"image_points": [[0, 0], [500, 0]],
                            "world_points": [[0, 0], [1.0, 0]]}}
    from pipeline.motion.video import measured_from_track

    tv, v, _, _ = tracked_speed(measured_from_track(track, meta), window_s=0.25, polyorder=3,
                                max_gap_s=0.2)
    world = track_to_world(track, calibration_from_meta(meta))
    stage = smooth_trajectory(world["t_video_s"], world["x_m"], world["y_m"], window_s=0.25,
                              polyorder=3, max_gap_s=0.2)
    bridged = smooth_trajectory(world["t_video_s"], world["x_m"], world["y_m"], window_s=0.25,
                                polyorder=3)
    assert np.array_equal(tv, stage["t_s"].to_numpy())
    assert np.array_equal(v, stage["v_mps"].to_numpy())
    assert not np.allclose(v, bridged["v_mps"].to_numpy(), atol=1e-4)   # the rule matters


@pytest.mark.parametrize("seed", [1, 2])
def test_moderate_spin_up_inside_the_edge_tolerance(seed):
    """mu 0.08: the slip fit lands 23-36 ms early (inside the 40 ms edge tolerance, which used
    to keep it), the start of motion 4-6 ms off. The physics decides: a start of motion later
    than the slip fit, within the catch-up time, is what a spin-up does, so it is used; every
    candidate is reported."""
    rng = np.random.default_rng(500 + seed)
    v = rng.uniform(0.3, 0.45)
    sol = slipping_drive(ramp_s=0.1, cruise_s=4.0, brake_s=0.6, v_mps=v, t_end_s=8.0,
                         mu=0.08, torque_limit_Nm=0.5)
    offset = 1_700_000_000.0 + rng.uniform(-1.5, 1.5)
    tv, vt, com, x, y = signals(sol, offset_s=offset, noise_m=0.0003, seed=seed, t_end_s=8.0,
                                return_xy=True)
    res = estimate_offset(tv, vt, com["t_s"], com["v_cmd_mps"], s_cmd_m=com["s_cmd_m"],
                          x_m=x, y_m=y)
    assert 0.015 < offset - res.slip_fit_offset_s < 0.04     # the failure guarded against
    assert res.method == "xcorr+onset"
    assert abs(res.offset_s - offset) < 0.012                # measured 6.0 and 4.4 ms
    methods = [c["method"] for c in res.candidates]
    assert methods == ["xcorr", "slip-fit", "start-of-motion"]
    assert "start of motion" in res.decision
