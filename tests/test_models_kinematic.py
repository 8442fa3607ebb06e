"""The shared compiled RK4 for input-driven models, the kinematic models and their joint fit."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings, strategies as st
from numba import njit

from pipeline.models import MODELS, Pose, Settings, drive_data
from pipeline.models.kinematic import SkidSteer, integrate_pose, point_path
from pipeline.models.rk4 import _JIT, integrate_inputs

ROBOT = dict(wheel_radius_m=0.064, track_m=0.358, wheelbase_m=0.305, name="leo_rover")
SETTINGS = Settings()


@njit(**_JIT)
def _decay_rhs(t, y, u, p, dy):
    dy[0] = -p[0] * y[0] + u[0]


def test_compiled_rk4_is_fourth_order_with_inputs():
    # dy/dt = -k y + u(t), u linear in t (exactly interpolated): y = exact solution of the linear ODE
    k = 2.0
    t_u = np.array([0.0, 3.0])
    U = np.array([[0.0], [3.0]])           # u(t) = t
    exact = lambda t: (t / k - 1 / k ** 2) + (1.0 + 1 / k ** 2) * np.exp(-k * t)  # noqa: E731
    errs = []
    for h in (0.1, 0.05, 0.025):
        out = np.empty((2, 1))
        integrate_inputs(_decay_rhs, np.array([0.0, 2.0]), np.array([1.0]), h, np.array([k]), t_u, U, out)
        errs.append(abs(out[1, 0] - exact(2.0)))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all(ratios > 14) and np.all(ratios < 19)   # 2^4 = 16 for a fourth-order method


def test_pose_of_a_constant_twist_is_a_circle():
    v, w = 0.3, 0.6
    t = np.linspace(0.0, 5.0, 51)
    pose = integrate_pose(np.array([0.0, 5.0]), np.array([[v, 0.0, w], [v, 0.0, w]]), t, np.zeros(3), 0.01)
    R = v / w
    assert np.allclose(pose[:, 0], R * np.sin(w * t), atol=1e-8)
    assert np.allclose(pose[:, 1], R * (1 - np.cos(w * t)), atol=1e-8)
    assert np.allclose(pose[:, 2], w * t, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(v=st.floats(-1.0, 1.0), chi=st.floats(1.0, 3.0), r=st.floats(0.05, 0.07))
def test_skid_steer_twist_properties(v, chi, r):
    # equal wheel speeds: no yaw, speed scaled by r_eff / r_nominal; opposite: yaw only
    n = 5
    t = np.arange(n, dtype=float)
    same = np.full((n, 4), v)
    wl = lambda s: type("W", (), {"speed_mps": s, "t_s": t})  # noqa: E731
    tw = SkidSteer().twist(np.array([r, chi]), wl(same), ROBOT)
    assert np.allclose(tw[:, 2], 0.0) and np.allclose(tw[:, 0], v * r / 0.064)
    spin = np.tile([-v, v, -v, v], (n, 1))
    tw = SkidSteer().twist(np.array([r, chi]), wl(spin), ROBOT)
    assert np.allclose(tw[:, 0], 0.0) and np.allclose(tw[:, 2], 2 * v / (0.358 * chi))


def synthetic_drive(drive_id, left_mps, right_mps, *, r_eff=0.0615, chi=1.8, point=(-0.04, 0.01),
                    yaw0=0.3, duration_s=4.0, noise_m=0.0, seed=0, walk_m=0.0):
    """A drive whose tracked point moves exactly as the kinematic model says (known parameters)."""
    t_log = np.arange(0.0, duration_s, 0.02)
    left = np.interp(t_log, np.linspace(0, duration_s, len(left_mps)), left_mps)
    right = np.interp(t_log, np.linspace(0, duration_s, len(right_mps)), right_mps)
    speeds = np.column_stack([left, right, left, right])
    wheel_m = np.vstack([np.zeros(4), np.cumsum(0.5 * (speeds[1:] + speeds[:-1]) * 0.02, axis=0)])
    commanded = pd.DataFrame({"t_s": t_log, **{f"{w}_m": wheel_m[:, i] for i, w in enumerate(("FL", "FR", "RL", "RR"))}})
    t_track = np.arange(0.1, duration_s - 0.1, 1 / 30)
    d0 = drive_data(drive_id, pd.DataFrame({"t_s": t_track, "x_m": 0.0 * t_track, "y_m": 0.0 * t_track,
                                            "s_m": 0.0 * t_track, "v_mps": 0.0 * t_track}), commanded)
    p = point_path(SkidSteer(), np.array([r_eff, chi]), np.array(point), d0.wheels, t_track, (0.5, -0.2), yaw0,
                   ROBOT, 0.001)
    rng = np.random.default_rng(seed)
    x = p[:, 0] + rng.normal(0, noise_m, t_track.size) if noise_m else p[:, 0]
    y = p[:, 1] + rng.normal(0, noise_m, t_track.size) if noise_m else p[:, 1]
    if walk_m:      # a slowly drifting error: a random walk of walk_m per sample
        walk = np.cumsum(rng.normal(0, walk_m, (t_track.size, 2)), axis=0)
        x, y = x + walk[:, 0], y + walk[:, 1]
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(x), np.diff(y)))]
    v = np.gradient(s, t_track)
    trajectory = pd.DataFrame({"t_s": t_track, "x_m": x, "y_m": y, "s_m": s, "v_mps": v})
    return drive_data(drive_id, trajectory, commanded)


def test_straight_drives_leave_the_yaw_factor_unidentified():
    # a straight drive (equal sides): the yaw factor has no effect on the path; the fit keeps it
    # nominal with a NaN stderr (null in odometry.json) and names no firmware multiplier to set
    # (a free fit returned 1.455 with a stderr of 0 for the example's one straight wet_ice drive)
    drives = [synthetic_drive("straight", [0, 0.3, 0.3, 0.3, 0], [0, 0.3, 0.3, 0.3, 0])]
    out = MODELS["kinematic"].fit(drives, ROBOT, SETTINGS)
    assert out.ok, out.message
    assert out.values["effective_radius_m"] == pytest.approx(0.0615, rel=1e-3)   # still identified
    assert out.values["icr_expansion"] == 1.0 and np.isnan(out.stderr["icr_expansion"])
    assert out.extra["firmware"]["angular_velocity_multiplier"] is None
    assert out.extra["firmware"]["if_wheel_radius_set_to_effective"]["angular_velocity_multiplier"] is None
    assert SkidSteer().turns(drives, ROBOT) is False
    arc = [synthetic_drive("arc", [0, 0.3, 0.3, 0.3, 0], [0, 0.4, 0.4, 0.4, 0])]
    assert SkidSteer().turns(arc, ROBOT) is True


def test_kinematic_fit_recovers_radius_expansion_and_point():
    drives = [synthetic_drive("arc", [0, 0.3, 0.3, 0.3, 0], [0, 0.4, 0.4, 0.4, 0]),
              synthetic_drive("s", [0, 0.3, 0.15, 0.3, 0.1, 0], [0, 0.15, 0.3, 0.1, 0.3, 0], yaw0=-1.0),
              synthetic_drive("pivot", [0, 0.2, 0.2, -0.2, 0.2, 0], [0, 0.2, 0.2, 0.2, 0.2, 0], yaw0=2.0,
                              noise_m=0.0005)]
    out = MODELS["kinematic"].fit(drives, ROBOT, SETTINGS)
    assert out.ok, out.message
    # noise-free but for 0.5 mm on one drive: the parameters come back to well within 0.1 %
    assert out.values["effective_radius_m"] == pytest.approx(0.0615, rel=1e-3)
    assert out.values["icr_expansion"] == pytest.approx(1.8, rel=1e-3)
    assert out.values["point_x_m"] == pytest.approx(-0.04, abs=1e-3)
    assert out.values["point_y_m"] == pytest.approx(0.01, abs=1e-3)
    assert out.stderr["effective_radius_m"] > 0
    assert out.extra["firmware"]["angular_velocity_multiplier"] == out.values["icr_expansion"]


def test_prediction_of_a_held_out_drive_and_heading_alignment():
    from pipeline.fold_fit import fit_fold
    from pipeline.predict import predict_fold

    fit_on = [synthetic_drive("arc", [0, 0.3, 0.3, 0.3, 0], [0, 0.4, 0.4, 0.4, 0]),
              synthetic_drive("s", [0, 0.3, 0.15, 0.3, 0.1, 0], [0, 0.15, 0.3, 0.1, 0.3, 0], yaw0=-1.0)]
    target = synthetic_drive("pivot", [0, 0.2, 0.2, -0.2, 0.2, 0], [0, 0.2, 0.2, 0.2, 0.2, 0], yaw0=2.0)
    paths, summary = predict_fold(target, fit_fold(fit_on, [target.drive_id], ROBOT, SETTINGS), ROBOT, SETTINGS)
    k = summary["kinematic"]
    assert k["ok"] and not k["in_sample"] and k["fitted_on"] == ["arc", "s"]
    # exact data: the held-out path comes back to a fraction of a millimetre
    assert k["path_rmse_m"] < 1e-3
    assert k["initial_yaw_rad"] == pytest.approx(2.0, abs=0.01)
    # plain odometry has no skid factor: it overshoots the pivot by 80 % and is far off
    assert summary["odometry"]["path_rmse_m"] > 20 * k["path_rmse_m"]
    assert set(paths["model"]) >= {"odometry", "kinematic"}
    assert list(paths.columns) == ["t_s", "model", "x_m", "y_m", "v_mps", "yaw_rad"]


def test_in_sample_only_without_peers():
    from pipeline.fold_fit import fit_fold
    from pipeline.predict import predict_fold

    target = synthetic_drive("arc", [0, 0.3, 0.3, 0.3, 0], [0, 0.4, 0.4, 0.4, 0])
    _, summary = predict_fold(target, fit_fold([target], [target.drive_id], ROBOT, SETTINGS), ROBOT, SETTINGS)
    assert summary["kinematic"]["in_sample"] and summary["kinematic"]["fitted_on"] == ["arc"]


def test_prediction_reports_a_drive_that_never_moves():
    from pipeline.fold_fit import fit_fold
    from pipeline.predict import predict_fold

    still = synthetic_drive("still", [0, 0], [0, 0])
    arc = synthetic_drive("arc", [0, 0.3, 0.3, 0.3, 0], [0, 0.4, 0.4, 0.4, 0])
    _, summary = predict_fold(still, fit_fold([arc], [still.drive_id], ROBOT, SETTINGS), ROBOT, SETTINGS)
    assert not summary["kinematic"]["ok"] and "never moves" in summary["kinematic"]["message"]


def test_initial_pose_uses_measured_yaw():
    d = synthetic_drive("arc", [0, 0.3, 0.3, 0.3, 0], [0, 0.4, 0.4, 0.4, 0])
    tr = d.tracked
    d2 = type(d)(d.drive_id, d.wheels, type(tr)(tr.t_s, tr.x_m, tr.y_m, tr.v_mps, tr.s_m,
                                                 yaw_rad=np.full(tr.t_s.size, 0.7)))
    out = MODELS["odometry"].fit([d2], ROBOT, SETTINGS)
    assert MODELS["odometry"].initial_pose(out, d2, ROBOT, SETTINGS) == Pose(tr.x_m[0], tr.y_m[0], 0.7)


def test_kinematic_stderr_counts_the_residuals_autocorrelation():
    """White tracking noise leaves the standard errors as for independent residuals (factor ~1);
    a slowly drifting error (a random walk, as odometry drift is) makes each residual nearly its
    neighbour's, and the standard errors widen by sqrt((n - p) / (n_eff - p))."""
    legs = ([0, 0.3, 0.3, 0.3, 0], [0, 0.4, 0.4, 0.4, 0])
    white = [synthetic_drive("arc", *legs, noise_m=0.002, seed=1)]
    out_white = MODELS["kinematic"].fit(white, ROBOT, SETTINGS)
    drift = synthetic_drive("arc", *legs, walk_m=0.0005, seed=2)
    out_drift = MODELS["kinematic"].fit([drift], ROBOT, SETTINGS)
    assert out_white.ok and out_drift.ok
    assert out_white.extra["stderr_autocorrelation_factor"] < 1.5
    assert out_drift.extra["stderr_autocorrelation_factor"] > 3.0
    assert out_drift.extra["n_effective_residuals"] < 0.2 * 2 * out_drift.n_samples   # x and y


def test_a_tape_measured_place_is_the_kinematic_point_where_no_drive_turns_and_a_prior_where_they_do():
    from dataclasses import replace

    straight = replace(synthetic_drive("straight", [0, 0.3, 0.3, 0.3, 0], [0, 0.3, 0.3, 0.3, 0]),
                       marker_body_xy_m=(-0.035, 0.012))
    out = MODELS["kinematic"].fit([straight], ROBOT, SETTINGS)
    assert out.ok, out.message
    # no turn: the place cannot be fitted; held at the tape's, not at the centre
    assert (out.values["point_x_m"], out.values["point_y_m"]) == pytest.approx((-0.035, 0.012), abs=1e-9)
    # a pivot places the point (truth -0.04, 0.01 to 1 mm, test above); a tape 5 cm off with 0.1 mm
    # pulls it toward the tape, by at least 1 mm (the prior row weighs 1000 tracked samples 2 mm off)
    pivot = synthetic_drive("pivot", [0, 0.2, 0.2, -0.2, 0.2, 0], [0, 0.2, 0.2, 0.2, 0.2, 0], yaw0=2.0)
    free = MODELS["kinematic"].fit([pivot], ROBOT, SETTINGS)
    told = MODELS["kinematic"].fit([replace(pivot, marker_body_xy_m=(0.01, 0.01), marker_body_xy_uncertainty_m=1e-4)],
                                   ROBOT, SETTINGS)
    assert told.ok, told.message
    assert told.values["point_x_m"] - free.values["point_x_m"] > 1e-3
