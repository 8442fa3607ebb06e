"""Speed and acceleration from stamps in bursts and from segments shorter than the window
(pipeline.trajectory), as polimi_omni's pose stream has them."""
from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.trajectory import burst_members, smooth_trajectory


def bursty_pose_stream(*, seed, stall_every_s=0.4, stall_s=0.06, v_mps=0.3, rate_hz=169.0,
                       t_end_s=6.0, noise_m=3e-4):
    """A body at constant speed sampled at ``rate_hz``; every ``stall_every_s`` the bridge
    stalls for ``stall_s`` and then delivers the poses of the stall within 2 ms (their
    positions right, their stamps bunched at the delivery), as bag1/bag2 do."""
    rng = np.random.default_rng(seed)
    t_true = np.arange(0.0, t_end_s, 1 / rate_hz)
    stamp = t_true.copy()
    for t0 in np.arange(0.5, t_end_s - 0.5, stall_every_s):
        inside = (t_true >= t0) & (t_true < t0 + stall_s)
        k = np.flatnonzero(inside)
        stamp[k] = t0 + stall_s + 0.002 * np.arange(k.size) / max(k.size, 1)
    order = np.argsort(stamp, kind="stable")
    stamp, t_true = stamp[order], t_true[order]
    keep = np.concatenate([[True], np.diff(stamp) > 0])
    stamp, t_true = stamp[keep], t_true[keep]
    x = v_mps * t_true + rng.normal(0, noise_m, t_true.size)
    y = rng.normal(0, noise_m, t_true.size)
    return stamp, x, y


def test_burst_members_are_all_but_the_last():
    t = np.array([0.0, 0.006, 0.012, 0.0121, 0.0122, 0.0123, 0.018, 0.024])
    assert burst_members(t).tolist() == [False, False, True, True, True, False, False, False]
    assert not burst_members(np.arange(0, 1, 1 / 30)).any()          # video frames


def test_bursts_do_not_make_acceleration_spikes():
    """At a constant 0.3 m/s the body does not accelerate; differentiated on their bunched
    stamps, the stalls' poses made spikes of over 1 m/s^2. Left out of the fits (a burst's members) and dropped where off the
    path (the catch-up), they do not."""
    for seed in (0, 1):
        t, x, y = bursty_pose_stream(seed=seed)
        tr = smooth_trajectory(t, x, y, window_s=0.25, polyorder=3, max_gap_s=0.2)
        inner = (t > 0.5) & (t < 5.5)
        a = np.abs(tr["a_mps2"].to_numpy()[inner])
        v = tr["v_mps"].to_numpy()[inner]
        # measured max |a| 0.10 and 0.13 m/s^2, speed within 0.009 and 0.012 m/s of 0.3;
        # without the burst handling 1.22 and 1.24 m/s^2, 0.107 m/s
        assert np.nanmax(a) < 0.3
        assert np.max(np.abs(v - 0.3)) < 0.025


@settings(max_examples=25, deadline=None)
@given(n=st.integers(2, 30), v=st.floats(-1.0, 1.0), t0=st.floats(0.0, 100.0))
def test_segment_shorter_than_the_window_has_no_acceleration(n, v, t0):
    """A segment shorter than the window (bag2 has 21 between its dropouts, 3-8 samples) gives
    a speed from a straight line and no acceleration (NaN): a window's polynomial through a few
    samples amplifies their noise into spikes."""
    t = t0 + np.arange(n) * 0.006
    tr = smooth_trajectory(t, v * (t - t0), np.zeros(n), window_s=0.25, polyorder=3)
    assert tr["a_mps2"].isna().all()
    assert np.allclose(tr["v_mps"], abs(v), atol=1e-6)
    assert np.allclose(tr["x_m"], v * (t - t0), atol=1e-9)


def test_a_catch_up_pose_at_rest_is_dropped():
    """At rest the track repeats one position exactly (a robust deviation of 0): the outlier test's
    floor (OUTLIER_FLOOR) keeps the samples off the fit by float rounding from all counting as
    outliers, so the one pose 5 mm off after a burst is dropped and the body stays at rest."""
    t = np.arange(0.0, 4.0, 0.01)
    for k in range(20, t.size - 3, 40):                 # bursts: two poses within 0.2 ms of the third
        t[k + 1], t[k + 2] = t[k] + 1e-4, t[k] + 2e-4
    x, y = np.full(t.size, 0.4123), np.full(t.size, -1.377)
    x[200] += 0.005                                     # the catch-up pose, 5 mm off
    tr = smooth_trajectory(t, x, y, window_s=0.3, polyorder=3)
    # measured 5e-15 m/s; without the floor 6.4e-3 m/s (the refit refused, the pose kept)
    assert np.max(np.abs(tr["v_mps"].to_numpy())) < 1e-6
    assert abs(tr["x_m"].to_numpy()[200] - 0.4123) < 1e-9
