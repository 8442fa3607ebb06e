"""Sync with a heading (motion capture): a start of motion that sees turns, the twist
components matched one by one, and the decision of a motion-capture drive (pipeline.sync)."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import cumulative_trapezoid

from pipeline.sync.onset import along_path, onset_offset
from pipeline.sync.decide import decide_by_twist
from pipeline.sync.onset import dequantise_travel, onset_window_spread
from pipeline.sync.params import SyncResult
from pipeline.sync.stage import is_motion_capture, turn_lever_m
from pipeline.sync.twist import twist_component_offsets
from tests.test_mecanum import synthetic_drive

TICK_M = 2 * math.pi * 0.075 / 210      # polimi_omni: 210 ticks a turn, r_eff 0.075 m


@settings(max_examples=40, deadline=None)
@given(direction=st.lists(st.floats(-1, 1), min_size=3, max_size=3).filter(
           lambda v: math.hypot(*v) > 0.1),
       speed=st.floats(0.05, 1.0), t0=st.floats(0.5, 2.0))
def test_along_path_is_the_distance_of_a_straight_start(direction, speed, t0):
    """Any straight motion from rest, in any direction of the space (x, y, lever * yaw), is
    its distance along the path: the projection is exact, whatever the direction."""
    u = np.asarray(direction) / math.hypot(*direction)
    t = np.arange(0.0, 4.0, 0.01)
    d = speed * np.clip(t - t0, 0.0, None)
    s = along_path(t, d[:, None] * u[None, :] + np.array([0.3, -1.0, 2.0]), 0.01)
    assert np.allclose(s, d, atol=1e-12)


def turn_on_the_spot(*, offset_s, seed, yaw_noise_rad=0.008, lever_m=0.369):
    """bag2's first motion: a turn on the spot (left wheels forward, right back) from rest at
    2 s, the wheels' travel in ticks at 49 Hz, the pose at 169 Hz with bag1's yaw noise, on a
    pose clock ``offset_s`` behind the wheels'."""
    rng = np.random.default_rng(seed)
    t_log = np.arange(0.0, 5.0, 1 / 49)
    omega_max, alpha = 0.8, 4.0                       # rad/s, rad/s^2
    u = np.clip(t_log - 2.0, 0.0, None)
    t_acc = omega_max / alpha
    theta = np.where(u < t_acc, 0.5 * alpha * u ** 2, 0.5 * alpha * t_acc ** 2
                     + omega_max * (u - t_acc))
    travel = np.floor(lever_m * theta / TICK_M) * TICK_M
    wheels = np.stack([-travel, travel, -travel, travel], axis=1)
    t_pose = np.arange(0.02, 5.0, 1 / 169)
    yaw = np.interp(t_pose + offset_s, t_log, theta) + rng.normal(0, yaw_noise_rad, t_pose.size)
    x = rng.normal(0, 3e-4, t_pose.size)
    y = rng.normal(0, 3e-4, t_pose.size)
    return t_pose, x, y, yaw, t_log, wheels


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_start_of_motion_sees_a_turn_on_the_spot(seed):
    """The wheels' mean travel and the body's position do not move in a turn on the spot: the
    old start of motion found no start there (bag2 matched a later one, 2.56 s off). With the
    heading and all four wheels, the turn's start gives the offset."""
    offset = 0.009
    t_pose, x, y, yaw, t_log, wheels = turn_on_the_spot(offset_s=offset, seed=seed,
                                                        yaw_noise_rad=0.0005)
    assert onset_offset(t_pose, x, y, t_log, wheels.mean(axis=1)) is None
    got = onset_offset(t_pose, x, y, t_log, wheels.mean(axis=1), wheels_m=wheels, yaw_rad=yaw,
                       lever_m=0.369)
    # measured -1.8 to +1.0 ms on seeds 0-5 with the counts moved to their middle
    # (dequantise_travel; +9.5 to +12.3 ms without: the first count comes 55 ms late)
    assert got is not None and abs(got[0] - offset) < 0.004


@pytest.mark.parametrize("seed", [0, 2, 5])
def test_turn_start_error_is_honest_with_a_noisy_yaw(seed):
    """With bag1's yaw noise (0.008 rad at 169 Hz) the turn's start is off by up to 20 ms, and
    its stated error says so (measured errors -15.5 to +20.2 ms on seeds 0-5 at stated
    9.5-11.9 ms, at most 1.9 of them; the bound is 3 of them)."""
    offset = 0.009
    t_pose, x, y, yaw, t_log, wheels = turn_on_the_spot(offset_s=offset, seed=seed)
    got = onset_offset(t_pose, x, y, t_log, wheels.mean(axis=1), wheels_m=wheels, yaw_rad=yaw,
                       lever_m=0.369)
    assert got is not None and abs(got[0] - offset) < 3 * got[1]
    spread = onset_window_spread(t_pose, x, y, t_log, wheels.mean(axis=1), offset_s=got[0],
                                 wheels_m=wheels, yaw_rad=yaw, lever_m=0.369)
    assert spread is not None and spread < 0.025      # measured 4-12 ms


def test_counts_move_to_their_middle():
    tick = 0.0022
    w = np.array([0, 0, 1, 1, 2, 4, 3, -1, -2]) * tick
    smooth = np.cumsum(np.random.default_rng(0).uniform(0.001, 0.002, w.size))
    got = dequantise_travel(np.stack([w, smooth], axis=1))
    assert np.allclose(got[:, 0] / tick, [0, 0, 1.5, 1.5, 2.5, 4.5, 3.5, -1.5, -2.5])
    assert np.allclose(got[:, 1], smooth)               # not counts: unchanged


def lagged(t, v, tau_s):
    """``v`` through a first-order lag of time constant ``tau_s`` (explicit Euler)."""
    out = np.empty_like(v)
    out[0] = v[0]
    for i in range(1, v.size):
        dt = t[i] - t[i - 1]
        out[i] = out[i - 1] + dt / tau_s * (v[i] - out[i - 1])
    return out


def test_twist_components_show_their_own_lags():
    """The body follows its wheels' sideways motion through a 30 ms lag (the rollers slip),
    the forward motion without: the sideways match lands about 30 ms early, the forward one on
    the offset. The motion-capture decision takes the forward component and counts the
    spread in its uncertainty."""
    commanded, traj = synthetic_drive(seed=4, t_end=30.0)
    t = traj["t_s"].to_numpy()
    yaw = traj["yaw_rad"].to_numpy()
    vx_w, vy_w = np.gradient(traj["x_m"].to_numpy(), t), np.gradient(traj["y_m"].to_numpy(), t)
    c, s = np.cos(yaw), np.sin(yaw)
    vx_b, vy_b = c * vx_w + s * vy_w, -s * vx_w + c * vy_w
    vy_b = lagged(t, vy_b, 0.03)
    x = cumulative_trapezoid(c * vx_b - s * vy_b, t, initial=0.0)
    y = cumulative_trapezoid(s * vx_b + c * vy_b, t, initial=0.0)
    offset = 0.012
    args = (t - offset, x, y, yaw, commanded["t_s"], commanded["vx_cmd_mps"],
            commanded["vy_cmd_mps"], commanded["omega_cmd_rads"])
    comps = twist_component_offsets(*args, around_s=0.0)
    assert {"vx", "vy", "omega"} <= set(comps)
    # measured on seeds 4-5: forward +1.9 and +2.1 ms off (the encoder counts trail by half a
    # count), sideways -22.3 ms (-1.5 ms without the lag)
    assert abs(comps["vx"][0] - offset) < 0.004
    assert comps["vy"][0] - offset < -0.015
    chosen = decide_by_twist(SyncResult(offset_s=0.5, method="xcorr+slip-lsq",
                                        uncertainty_s=0.001, decision="slip fit"), comps)
    assert chosen.method == "twist-forward" and chosen.offset_s == comps["vx"][0]
    assert chosen.uncertainty_s >= abs(comps["vy"][0] - comps["vx"][0])
    assert "forward" in chosen.decision and "slip fit" in chosen.decision


def test_decision_without_a_forward_component_stays():
    before = SyncResult(offset_s=0.01, method="xcorr+slip-lsq", uncertainty_s=0.002)
    assert decide_by_twist(before, {"omega": (0.02, 0.003)}) is before


def test_turn_lever_is_read_from_the_commanded_twist():
    commanded, _ = synthetic_drive(seed=0, t_end=30.0)
    # L_NOM of the robot; measured 0.3698 (the trapezoid yaw against the sampled travel)
    assert turn_lever_m(commanded) == pytest.approx(0.369, rel=0.005)
    assert turn_lever_m(commanded.drop(columns="omega_cmd_rads")) is None
    still = commanded.assign(omega_cmd_rads=0.0)
    assert turn_lever_m(still) is None


def test_motion_capture_is_told_by_the_drive_folder(tmp_path):
    meta = tmp_path / "drive.yaml"
    assert not is_motion_capture(meta, {"robot": "r"})
    assert is_motion_capture(meta, {"motion": {"topic": "/robot/pose"}})
    (tmp_path / "motion.csv").write_text("t_s,x_m,y_m\n")
    assert is_motion_capture(meta, {})
    assert not is_motion_capture(tmp_path / "other" / "drive.yaml", pd.Series(dtype=float).to_dict())


def test_a_start_of_motion_well_after_the_forward_match_stays():
    """A spin-up on a slippery floor delays the body by far more than the start of motion's
    error (the synthetic motion-capture drive: 74 ms): the start of motion, which has no lag,
    stays; one within three of its errors of the forward match (the real bags: 30 and 63 ms at
    28 and 32 ms) does not resolve a lag, and the forward match decides."""
    def result(onset_s, onset_se):
        return SyncResult(offset_s=onset_s, method="xcorr+onset", uncertainty_s=0.02,
                          decision="start of motion",
                          candidates=[{"method": "start-of-motion", "offset_s": onset_s,
                                       "uncertainty_s": onset_se}])
    comps = {"vx": (0.0, 0.005)}
    kept = decide_by_twist(result(0.068, 0.0062), comps)
    assert kept.method == "xcorr+onset" and kept.offset_s == 0.068
    assert "lag" in kept.decision and "evident" in kept.decision
    chosen = decide_by_twist(result(0.063, 0.0325), comps)
    assert chosen.method == "twist-forward" and chosen.offset_s == 0.0
    assert "does not resolve a lag" in chosen.decision
