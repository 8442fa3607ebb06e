"""Mecanum kinematics (pipeline.kinematics), the mecanum variant of the models' kinematic family
(pipeline.models.kinematic.Mecanum) and the per-drive kinematic calibration (kinematic.json)."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.kinematics import (body_from_wheels, fit_kinematic, integrate_body, odometry_error,
                                 wheels_from_body, yaw_lever_m)
from pipeline.models import MODELS, Settings, drive_data
from pipeline.models.kinematic import Mecanum
from pipeline.wheels import commanded_from_angles

ROBOT = dict(kinematics="mecanum", wheel_radius_m=0.07, wheelbase_m=0.400, track_m=0.338,
             name="polimi_omni")
L_NOM = 0.369
finite = st.floats(-2.0, 2.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(vx=finite, vy=finite, w=finite, kind=st.sampled_from(["mecanum", "skid_steer"]))
def test_wheels_and_body_are_inverse(vx, vy, w, kind):
    vy = vy if kind == "mecanum" else 0.0
    wheels = wheels_from_body(vx, vy, w, kinematics=kind, lever_m=L_NOM)
    back = body_from_wheels(*wheels, kinematics=kind, lever_m=L_NOM)
    assert np.allclose(back, (vx, vy, w), atol=1e-12)


def test_pure_motions_of_the_x_configuration():
    # sideways to the left: front-left and rear-right backwards, the others forwards
    fl, fr, rl, rr = wheels_from_body(0.0, 0.2, 0.0, kinematics="mecanum", lever_m=L_NOM)
    assert fl < 0 and rr < 0 and fr > 0 and rl > 0
    # turning left in place: the left wheels backwards
    fl, fr, rl, rr = wheels_from_body(0.0, 0.0, 1.0, kinematics="mecanum", lever_m=L_NOM)
    assert fl == rl == -L_NOM and fr == rr == L_NOM
    assert yaw_lever_m(ROBOT) == pytest.approx(L_NOM)


def synthetic_drive(r_eff=0.0754, lever_eff=0.355, seed=0, t_end=40.0):
    """A mecanum drive (forward, sideways, diagonal legs and turns in place) with an effective
    radius and l + w that differ from the nominal ones; encoder ticks at 210 per turn, a
    motion capture at 120 Hz with 0.3 mm noise."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, t_end, 0.02)
    legs = [(0.3, 0.0, 0.0), (0.0, 0.25, 0.0), (0.2, -0.2, 0.0), (0.0, 0.0, 0.8),
            (-0.25, 0.0, 0.0), (0.0, 0.0, -0.8), (0.15, 0.15, 0.3)]
    seg = (t // 4.0).astype(int) % len(legs)
    on = (t % 4.0) > 0.6          # rest between legs
    body = np.array([legs[k] for k in seg]) * on[:, None]
    wheels = np.stack(wheels_from_body(body[:, 0], body[:, 1], body[:, 2], kinematics="mecanum",
                                       lever_m=lever_eff), axis=1)          # m/s at the ground
    angle = np.cumsum(wheels * 0.02, axis=0) / r_eff                          # rad
    ticks = np.floor(angle * 210 / (2 * np.pi))
    log = pd.DataFrame({"t_s": t} | {f"{w}_rad": ticks[:, k] * 2 * np.pi / 210
                                     for k, w in enumerate(("FL", "FR", "RL", "RR"))})
    commanded = commanded_from_angles(log, 0.07, kinematics="mecanum", lever_m=L_NOM)
    x, y, yaw = integrate_body(t, body[:, 0] * 0.02, body[:, 1] * 0.02, body[:, 2] * 0.02)
    tm = np.arange(0.0, t_end, 1 / 120)
    xm = np.interp(tm, t, x) + rng.normal(0, 3e-4, tm.size)
    ym = np.interp(tm, t, y) + rng.normal(0, 3e-4, tm.size)
    s = np.concatenate([[0], np.cumsum(np.hypot(np.diff(xm), np.diff(ym)))])
    traj = pd.DataFrame({"t_s": tm, "x_m": xm, "y_m": ym, "s_m": s, "v_mps": 0.0,
                         "yaw_rad": np.interp(tm, t, yaw)})
    return commanded, traj


def test_per_drive_calibration_recovers_radius_and_lever():
    commanded, traj = synthetic_drive()
    fit = fit_kinematic(commanded, traj, ROBOT)
    # tick quantisation (2.1 mm per tick) and 0.3 mm noise: measured within 0.3 % and 1 %
    assert fit["effective_radius_m"] == pytest.approx(0.0754, rel=0.006)
    assert fit["effective_lever_m"] == pytest.approx(0.355, rel=0.02)
    assert fit["effective_radius_m_stderr"] < 0.001
    before = odometry_error(commanded, traj, ROBOT)
    after = odometry_error(commanded, traj, ROBOT, radius_m=fit["effective_radius_m"],
                           lever_m=fit["effective_lever_m"])
    assert after["path_rmse_m"] < 0.3 * before["path_rmse_m"]


def test_models_family_fits_mecanum_across_drives():
    """The models' kinematic model with the mecanum variant: fitted on two drives, it recovers the
    effective radius and the yaw factor (effective / nominal l + w)."""
    d = [drive_data(f"m{k}", *synthetic_drive(seed=k, t_end=30.0)[::-1]) for k in range(2)]
    out = MODELS["kinematic"].fit(d, ROBOT, Settings(rk4_step_s=0.005, max_nfev=60))
    assert out.ok, out.message
    assert out.values["effective_radius_m"] == pytest.approx(0.0754, rel=0.01)
    assert out.values["icr_expansion"] * L_NOM == pytest.approx(0.355, rel=0.03)
    assert out.extra["kinematics"] == "mecanum"
    assert out.extra["lever"]["effective_lever_m"] == pytest.approx(0.355, rel=0.03)


def test_mecanum_twist_scales_with_the_radius():
    n = 4
    v = np.tile([0.1, 0.3, 0.3, 0.1], (n, 1))       # forward + sideways left
    wl = type("W", (), {"speed_mps": v, "t_s": np.arange(n, dtype=float)})
    tw = Mecanum().twist(np.array([0.077, 1.0]), wl, ROBOT)
    assert np.allclose(tw[:, 0], 1.1 * 0.2) and np.allclose(tw[:, 1], 1.1 * 0.1)
    assert np.allclose(tw[:, 2], 0.0)


def test_velocity_vector_sync_candidate():
    """Motion capture with a heading: the velocity-vector match finds a known clock offset from
    the changes of direction and turning alone (scale-free: the radius error does not bias it)."""
    from pipeline.sync import vector_offset

    commanded, traj = synthetic_drive(seed=3, t_end=30.0)
    offset = 0.0237                       # t_log = t_motion + offset
    t_motion = traj["t_s"].to_numpy() - offset
    got = vector_offset(t_motion, traj["x_m"], traj["y_m"], traj["yaw_rad"], commanded["t_s"],
                        commanded["vx_cmd_mps"], commanded["vy_cmd_mps"],
                        commanded["omega_cmd_rads"], around_s=0.0)
    assert got is not None
    o, se = got
    # measured +1.3 ms off on seeds 0-2 (the encoder's floor delays the wheels by half a tick,
    # ~3 ms at 0.3 m/s, partly), stated error 0.5 ms (it does not count that bias)
    assert abs(o - offset) < 0.003
    assert se < 0.001


def test_slip_along_the_measured_path():
    """A mecanum body commanded sideways at 0.2 m/s that drifts 30 degrees off that direction at
    the same speed moves only cos(30) of it along its path: slip is on the velocity vector."""
    from pipeline.slip import SlipParams, along_path_commanded

    t = np.arange(0.0, 5.0, 0.01)
    drift = np.radians(30.0)
    heading = 0.4                                    # the body faces 0.4 rad; +y body = left
    d = heading + np.pi / 2 + drift                  # measured direction of travel
    traj = pd.DataFrame({"t_s": t, "x_m": 0.2 * t * np.cos(d), "y_m": 0.2 * t * np.sin(d),
                         "yaw_rad": heading})
    commanded = pd.DataFrame({"t_s": t, "vx_cmd_mps": 0.0, "vy_cmd_mps": 0.2})
    along = along_path_commanded(traj, commanded, SlipParams())
    assert np.allclose(along[5:-5], 0.2 * np.cos(drift), atol=1e-9)
    # a robot that only drives ahead (vy all 0): the commanded speed stays as it is
    assert along_path_commanded(traj, commanded.assign(vy_cmd_mps=0.0), SlipParams()) is None


def test_turn_on_the_spot_has_no_slip_ratio():
    """A turn on the spot commands no translation: the slip ratio there is not measured (NaN;
    bag2's turns gave +-1 from the pose's few cm/s off the turn's centre), the phase means
    leave it out."""
    from pipeline.slip import SlipParams, slip_summary, slip_table
    from pipeline.trajectory import smooth_trajectory

    commanded, traj = synthetic_drive(seed=1, t_end=28.0)
    tr = smooth_trajectory(traj["t_s"], traj["x_m"], traj["y_m"], window_s=0.25, polyorder=3,
                           yaw_rad=traj["yaw_rad"])
    slip = slip_table(tr, commanded, SlipParams())
    t = slip["t_s"].to_numpy()
    turning = ((t // 4.0).astype(int) % 7 == 3) & ((t % 4.0) > 1.0) & ((t % 4.0) < 3.9)  # leg 4
    assert slip["slip_ratio"][turning].isna().mean() > 0.95
    straight = ((t // 4.0).astype(int) % 7 == 0) & ((t % 4.0) > 1.0)
    assert slip["slip_ratio"][straight].notna().all()
    phases = slip_summary(slip)["phases"]
    assert all(p["mean_slip_ratio"] is None or np.isfinite(p["mean_slip_ratio"])
               for p in phases.values())
