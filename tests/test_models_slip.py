"""The dynamic slip model: physics of its kernel, its joint fit, and what it says where it cannot fit."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.models import MODELS, Pose, Settings, drive_data
from pipeline.models.slip import Geometry, Slip, pack

ROBOT = dict(wheel_radius_m=0.064, weight_N=61.0, wheelbase_m=0.305, track_m=0.358, body_length_m=0.414,
             body_width_m=0.438, name="leo_rover")
SETTINGS = Settings(max_nfev=60)
TRUE = {"mu": 0.6, "pacejka_B": 12.0, "pacejka_C": 1.85, "pacejka_E": 0.95, "effective_radius_m": 0.0615,
        "rolling_resistance": 0.03, "point_x_m": -0.04, "point_y_m": 0.0}


def wheel_commanded(left_mps, right_mps, duration_s):
    t_log = np.arange(0.0, duration_s, 0.02)
    left = np.interp(t_log, np.linspace(0, duration_s, len(left_mps)), left_mps)
    right = np.interp(t_log, np.linspace(0, duration_s, len(right_mps)), right_mps)
    speeds = np.column_stack([left, right, left, right])
    wheel_m = np.vstack([np.zeros(4), np.cumsum(0.5 * (speeds[1:] + speeds[:-1]) * 0.02, axis=0)])
    return pd.DataFrame({"t_s": t_log, **{f"{w}_m": wheel_m[:, i] for i, w in enumerate(("FL", "FR", "RL", "RR"))}})


def slip_drive(drive_id, left_mps, right_mps, *, values=TRUE, yaw0=0.4, duration_s=4.0):
    """A drive whose tracked point moves exactly as the slip model says with ``values``."""
    commanded = wheel_commanded(left_mps, right_mps, duration_s)
    t = np.arange(0.1, duration_s - 0.1, 1 / 30)
    zeros = pd.DataFrame({"t_s": t, "x_m": 0 * t, "y_m": 0 * t, "s_m": 0 * t, "v_mps": 0 * t})
    d0 = drive_data(drive_id, zeros, commanded)
    out = type("O", (), {"values": values})
    p = Slip().simulate(out, d0.wheels, Pose(0.3, 0.2, yaw0), t, ROBOT, SETTINGS)
    s = np.r_[0.0, np.cumsum(np.hypot(np.diff(p.x_m), np.diff(p.y_m)))]
    traj = pd.DataFrame({"t_s": t, "x_m": p.x_m, "y_m": p.y_m, "s_m": s, "v_mps": p.v_mps})
    return drive_data(drive_id, traj, commanded)


def test_equal_wheels_drive_straight_at_the_effective_radius():
    d = slip_drive("straight", [0, 0.3, 0.3, 0.3], [0, 0.3, 0.3, 0.3], yaw0=0.0)
    # no yaw, no sideways motion; cruise speed = (r_e / r_nominal) * wheel speed, less the slip that
    # carries the rolling resistance (f / slip stiffness = 0.03 / (B C mu) = 0.23 %)
    assert np.allclose(d.tracked.y_m, 0.2, atol=1e-9)
    v_end = d.tracked.v_mps[-5]
    assert v_end == pytest.approx(0.3 * 0.0615 / 0.064 * (1 - 0.03 / (12 * 1.85 * 0.6)), rel=2e-3)


def test_stiff_tyres_at_low_speed_shrink_the_step_not_the_tyre():
    """A stiff tyre at a small speed floor (slope mu B C N / v0) would make a 1 ms RK4 step blow up;
    the step shrinks there instead (rk4.integrate_inputs_limited): the run stays finite and agrees
    with a run at a step 10x smaller."""
    from dataclasses import replace

    stiff = dict(TRUE, mu=0.7, pacejka_B=60.0, pacejka_C=1.9, pacejka_E=0.97)
    fine = replace(SETTINGS, slip_speed_floor_mps=0.001)
    d = slip_drive("arc", [0, 0.05, 0.15, 0.15, 0], [0, 0.1, 0.4, 0.4, 0], yaw0=0.0)
    out = type("O", (), {"values": stiff})
    p1 = Slip().simulate(out, d.wheels, Pose(0.3, 0.2, 0.0), d.tracked.t_s, ROBOT, fine)
    p2 = Slip().simulate(out, d.wheels, Pose(0.3, 0.2, 0.0), d.tracked.t_s, ROBOT,
                         replace(fine, slip_max_step_s=0.0001))
    assert np.all(np.isfinite(p1[["x_m", "y_m"]].to_numpy()))
    assert np.max(np.hypot(p1.x_m - p2.x_m, p1.y_m - p2.y_m)) < 1e-4
    assert pack(stiff, Geometry(ROBOT), fine).shape == (21,)


def test_the_stiffness_bound_is_the_largest_eigenvalue_of_the_tyres_linear_damping():
    """slip_kernel._rate against numpy's eigenvalues of M^-1 sum_i c_i G_i^T G_i (every tyre at its
    slope at zero slip, c_i = mu B C N_i / V_i, in every direction), at states from rest to a fast
    turn with unequal wheels and an off-centre centre of mass; never above the former bound (the
    translation's and the yaw's rates added) and, symmetric and at rest, the yaw mode's rate."""
    from pipeline.models.slip_kernel import _rate

    rng = np.random.default_rng(3)
    for com_x, com_y in ((0.0, 0.0), (0.04, -0.03)):
        g = Geometry(dict(ROBOT, com_x_m=com_x, com_y_m=com_y))
        p = pack(TRUE, g, SETTINGS)
        M = np.diag([g.mass_kg, g.mass_kg, g.yaw_inertia_kgm2])
        for _ in range(50):
            y = np.r_[0.0, 0.0, 0.0, rng.normal(0.0, 0.2), rng.normal(0.0, 0.05), rng.normal(0.0, 1.0)]
            u = rng.normal(0.0, 5.0, 4)
            A = np.zeros((3, 3))
            c_sum = 0.0
            for i in range(4):
                a, b = g.a_m[i], g.b_m[i]
                vx, w = y[3] - y[5] * b, TRUE["effective_radius_m"] * u[i]
                c = TRUE["mu"] * TRUE["pacejka_B"] * TRUE["pacejka_C"] * g.normal_N[i] / np.sqrt(
                    max(w * w, vx * vx) + SETTINGS.slip_speed_floor_mps ** 2)
                G = np.array([[1.0, 0.0, -b], [0.0, 1.0, a]])
                A += c * G.T @ G
                c_sum += c * (1 / g.mass_kg + (a * a + b * b) / g.yaw_inertia_kgm2)
            lam = np.max(np.linalg.eigvals(np.linalg.solve(M, A)).real)
            assert _rate(0.0, y, u, p) == pytest.approx(lam, rel=1e-12)
            assert _rate(0.0, y, u, p) <= c_sum * (1 + 1e-12)
    g = Geometry(ROBOT)
    at_rest = _rate(0.0, np.r_[0.0, 0.0, 0.0, 1e-9, 0.0, 0.0], np.zeros(4), pack(TRUE, g, SETTINGS))
    yaw = TRUE["mu"] * TRUE["pacejka_B"] * TRUE["pacejka_C"] * np.sum(
        g.normal_N * (g.a_m ** 2 + g.b_m ** 2)) / g.yaw_inertia_kgm2 / SETTINGS.slip_speed_floor_mps
    assert at_rest == pytest.approx(yaw, rel=1e-9)


def test_joint_fit_recovers_the_surface_and_predicts_a_held_out_turn():
    from dataclasses import replace

    from pipeline.fold_fit import fit_fold
    from pipeline.predict import predict_fold

    tag = dict(TRUE, point_x_m=-0.02, point_y_m=0.01)
    s_curve = slip_drive("s", [0, 0.35, 0.12, 0.35, 0], [0, 0.12, 0.35, 0.12, 0], yaw0=-0.8, values=tag)
    # the S-curve: a tag elsewhere on the robot, and a calibration 0.4 % too large (its prior 0.3 %)
    tr = s_curve.tracked
    big = replace(tr, x_m=tr.x_m[0] + 1.004 * (tr.x_m - tr.x_m[0]), y_m=tr.y_m[0] + 1.004 * (tr.y_m - tr.y_m[0]))
    drives = [slip_drive("arc", [0, 0.15, 0.15, 0.15, 0], [0, 0.4, 0.4, 0.4, 0]),
              replace(s_curve, tracked=big, marker="aruco DICT_4X4_50 7", scale_rel_uncertainty=0.003),
              slip_drive("pivot", [0, -0.3, -0.3, 0], [0, 0.3, 0.3, 0], yaw0=1.0, duration_s=3.0)]
    # 80 evaluations: it converges in 63 (58 were measured with a stale compiled kernel of the step
    # bound h k <= 2, before pipeline.kernel_cache; 60 were not enough at 2.5)
    out = MODELS["slip"].fit(drives, ROBOT, replace(SETTINGS, max_nfev=80))
    assert out.ok, out.message
    # exact data from the model itself: the effective radius comes back to 0.1 % although one drive's
    # scale is 0.4 % off (measured 0.02 %: the drives with an exact scale fix it), each marker's place
    # to 5 mm (measured 2.7 mm sideways), the scale nuisance stays within its prior (measured 0.02 %:
    # these slow drives cannot tell a scale from a stiffer tyre, which the C, E priors favour)
    assert out.values["effective_radius_m"] == pytest.approx(0.0615, rel=1e-3)
    assert out.extra["marker_points"][""] == pytest.approx([-0.04, 0.0], abs=5e-3)
    assert out.extra["marker_points"]["aruco DICT_4X4_50 7"] == pytest.approx([-0.02, 0.01], abs=5e-3)
    assert abs(out.extra["calibration_scale"]["s"]["value"]) < 3 * 0.003
    assert out.residual_rms_m < 1e-4          # measured 0.05 mm
    # converged within the 80 evaluations (63; in mu, B, C and a 1e-8 cost tolerance it did not converge)
    assert out.extra["converged"], out.message
    # the multi-start: every start's cost recorded, the fit continued from the cheapest one
    costs = {s["start"]: s["cost_m2"] for s in out.extra["starts"]}
    assert set(costs) == {"middling", "grippy", "slippery"}
    assert costs[out.extra["best_start"]] == min(costs.values()) >= out.extra["cost_m2"]
    # the pivot predicted from an arc and an S-curve with the pivot's marker and exact scales (two
    # drives that hardly saturate the tyres: with the S-curve's marker and scale free as well, they
    # leave the peak friction, which the pivot needs, undetermined)
    plain_s = slip_drive("s", [0, 0.35, 0.12, 0.35, 0], [0, 0.12, 0.35, 0.12, 0], yaw0=-0.8)
    fold = fit_fold([drives[0], plain_s], [drives[2].drive_id], ROBOT, SETTINGS)
    _, summary = predict_fold(drives[2], fold, ROBOT, SETTINGS)
    # within 1 % of its path (the issue's goal)
    assert summary["slip"]["ok"] and summary["slip"]["path_rmse_pct"] < 1.0


def test_the_tangent_linear_run_is_the_derivative_of_the_discrete_run():
    """The fit's Jacobian of the physical parameters (slip.simulate_tangent) against central finite
    differences of the simulated path, on an S-curve from rest back to rest and a second standing
    with still wheels (the stiffness-limited steps near rest and the rest rule's snap included),
    with the point off the centre; its path is the plain run's, bit for bit (the fit takes its
    residuals from the tangent run, so a fit's figures do not depend on which run gave them)."""
    from pipeline.models.slip import G_MPS2, PARAM_NAMES, simulate_batch, simulate_tangent
    from pipeline.models.slip_kernel import REST_SPEED_FRACTION

    g = Geometry(ROBOT)
    # the wheels stop at 4 s (the knots 1 s apart); the rest rule snaps the body ~30 ms later
    d = slip_drive("s", [0, 0.15, 0.35, 0.15, 0, 0], [0, 0.4, 0.1, 0.4, 0, 0], yaw0=0.0, duration_s=5.0)
    t, h = d.tracked.t_s, SETTINGS.slip_max_step_s
    point = np.array([-0.04, 0.02])
    moving, standing = t < 4.0, t > 4.1
    left_out_m = REST_SPEED_FRACTION * SETTINGS.slip_speed_floor_mps ** 2 / (
        TRUE["mu"] * G_MPS2 * TRUE["pacejka_B"] * TRUE["pacejka_C"])

    def path(values):
        return simulate_batch(pack(values, g, SETTINGS)[None], point[None], d.wheels, t, (0.3, 0.2), 0.3, 0.0, h, g)[0]

    base, dpath = simulate_tangent(pack(TRUE, g, SETTINGS), point, d.wheels, t, (0.3, 0.2), 0.3, 0.0, h, g)
    assert np.array_equal(base, path(TRUE))
    for k, name in enumerate(PARAM_NAMES[:6]):
        step = 1e-6 * max(abs(TRUE[name]), 1e-2)
        up, down = dict(TRUE, **{name: TRUE[name] + step}), dict(TRUE, **{name: TRUE[name] - step})
        fd = (path(up) - path(down)) / (2 * step)
        err, top = np.abs(fd - dpath[k]), np.max(np.abs(dpath[k]))
        # measured at most 3.9e-7 of the largest derivative (pacejka_B; the others 1.9e-7 or less; 8.1e-7
        # with the former stiffness bound and h k <= 2): the central differences' own error (rounding,
        # and a perturbed run's step schedule near rest)
        assert np.max(err[moving]) < 8e-7 * top, name
        # after the stop a perturbed run may snap a step before or after the base run: a jump of at
        # most the travel the snap leaves out (measured 1.4e-7 m per unit mu at h k <= 2, 500x below
        # that bound; 2.8e-9 at 2.5)
        assert np.max(err[~moving]) < 8e-7 * top + left_out_m / (2 * step), name
        # standing, a jump keeps the derivatives: those at the snap, exactly
        assert np.all(dpath[k][standing] == dpath[k][standing][0]), name
        assert top > 0, name


def _runs_with_and_without_rest(d, values, h_s):
    """The body's states (n, 6) and the RK4 steps of the slip kernel on drive ``d``'s wheels from rest
    at the origin, with its rest rule and with none (``rk4._no_rest``)."""
    from numba import njit

    from pipeline.models.rk4 import _no_rest, integrate_inputs_limited
    from pipeline.models.slip_kernel import _integrate_batch, _rate, _rhs

    @njit(cache=True)
    def without_rest(t_out, y0, h, p, t_u, U, out):
        return integrate_inputs_limited(_rhs, _rate, _no_rest, t_out, y0, h, p, t_u, U, out)

    p = pack(values, Geometry(ROBOT), SETTINGS)
    t, t_u = d.tracked.t_s, np.ascontiguousarray(d.wheels.t_s)
    omega = np.ascontiguousarray(d.wheels.speed_mps / ROBOT["wheel_radius_m"])
    y0 = np.zeros(6)
    ruled, plain = np.empty((t.size, 6)), np.empty((t.size, 6))
    n_ruled = _integrate_batch(t, y0[None], h_s, p[None], t_u, omega, ruled[None])
    n_plain = without_rest(t, y0, h_s, p, t_u, omega, plain)
    return ruled, n_ruled, plain, n_plain


def test_a_robot_standing_with_still_wheels_costs_no_steps_and_stays_exactly_at_rest():
    still = slip_drive("still", [0, 0], [0, 0])
    ruled, n_ruled, plain, n_plain = _runs_with_and_without_rest(still, TRUE, SETTINGS.slip_max_step_s)
    assert n_ruled == 0 and n_plain == 7 * (still.tracked.t_s.size - 1)   # 1/30 s in 5 ms steps
    assert np.array_equal(ruled, plain) and not np.any(ruled)


def test_the_rest_rules_snap_after_a_stop_moves_the_path_by_less_than_its_bound():
    """A run, a stop at 3 s and a second standing with the wheels still: without the rule the body's
    velocities decay by RK4 at the stiffness bound, a factor 2-3 a step down to the last denormal;
    the rule snaps them to 0 within REST_SPEED_FRACTION v0 and skips ahead. The travel left out is at
    most REST_SPEED_FRACTION v0^2 / (mu g B C) (slip_kernel; 7.7e-11 m here)."""
    from pipeline.models.slip import G_MPS2
    from pipeline.models.slip_kernel import REST_SPEED_FRACTION

    d = slip_drive("stop", [0, 0.3, 0.3, 0, 0], [0, 0.15, 0.3, 0, 0], duration_s=4.0)
    ruled, n_ruled, plain, n_plain = _runs_with_and_without_rest(d, TRUE, SETTINGS.slip_max_step_s)
    standing = d.tracked.t_s > 3.1
    assert not np.any(ruled[standing, 3:])      # snapped (the plain run's decay underflows to 0 as well)
    bound = REST_SPEED_FRACTION * SETTINGS.slip_speed_floor_mps ** 2 / (
        TRUE["mu"] * G_MPS2 * TRUE["pacejka_B"] * TRUE["pacejka_C"])
    # measured 6.9e-11 m (the travel left out); the bound with a factor 2 for rounding
    assert np.max(np.hypot(ruled[:, 0] - plain[:, 0], ruled[:, 1] - plain[:, 1])) < 2 * bound
    assert np.max(np.abs(ruled[:, 2] - plain[:, 2])) < 2 * bound / 0.2
    # measured 11154 steps without the rule, 3053 with it (the decay after the stop, and standing
    # wheels whose speed is np.gradient's float noise, 1.8e-15 m/s)
    assert n_plain > 2 * n_ruled


def test_the_rest_rule_needs_still_wheels_and_a_finite_body_within_its_band():
    from pipeline.models.slip_kernel import REST_SPEED_FRACTION, _rest

    p, keep = pack(TRUE, Geometry(ROBOT), SETTINGS), np.ones(6)
    lim = REST_SPEED_FRACTION * SETTINGS.slip_speed_floor_mps
    assert _rest(np.r_[1.0, 2.0, 3.0, 0.5 * lim, 0.0, 0.0], np.zeros(4), p, keep)
    assert list(keep) == [1, 1, 1, 0, 0, 0]
    assert not _rest(np.r_[0.0, 0.0, 0.0, 2 * lim, 0.0, 0.0], np.zeros(4), p, keep)
    assert not _rest(np.r_[0.0, 0.0, 0.0, 0.0, 0.0, 2 * lim / 0.15], np.zeros(4), p, keep)   # yaw: the wheels' arm
    assert _rest(np.zeros(6), np.r_[0.0, 0.0, 1e-11, 0.0], p, keep)         # float noise of a standing wheel
    assert not _rest(np.zeros(6), np.r_[0.0, 0.0, 1e-7, 0.0], p, keep)      # a wheel creeping at 6 nm/s is not
    assert not _rest(np.r_[0.0, 0.0, 0.0, np.nan, 0.0, 0.0], np.zeros(4), p, keep)


def test_mecanum_robot_is_not_applicable():
    d = slip_drive("arc", [0, 0.15, 0.15, 0], [0, 0.4, 0.4, 0])
    out = MODELS["slip"].fit([d], dict(ROBOT, kinematics="mecanum"), SETTINGS)
    assert not out.ok and out.message.startswith("does not apply")


def test_a_drive_that_never_moves_is_reported_not_raised():
    still = slip_drive("still", [0, 0], [0, 0])
    out = MODELS["slip"].fit([still], ROBOT, SETTINGS)
    assert not out.ok and "never moves" in out.message


def test_compiled_kernel_agrees_with_the_numpy_rhs():
    from scipy.integrate import solve_ivp

    from pipeline.models.slip import rhs_numpy

    d = slip_drive("arc", [0, 0.15, 0.15, 0.15, 0], [0, 0.4, 0.4, 0.4, 0], yaw0=0.0)
    w = d.wheels
    rhs = rhs_numpy(TRUE, ROBOT, SETTINGS, w.t_s, w.speed_mps / 0.064)
    t = d.tracked.t_s
    y0 = np.array([0.3 - TRUE["point_x_m"], 0.2, 0.0, 0.0, 0.0, 0.0])
    sol = solve_ivp(rhs, (t[0], t[-1]), y0, t_eval=t, rtol=1e-9, atol=1e-11, max_step=0.02)
    x = sol.y[0] + np.cos(sol.y[2]) * TRUE["point_x_m"]
    y = sol.y[1] + np.sin(sol.y[2]) * TRUE["point_x_m"]
    # two independent implementations of the same model, RK4 at 1 ms against a tight RK45: < 0.1 mm
    assert np.max(np.hypot(x - d.tracked.x_m, y - d.tracked.y_m)) < 1e-4


def test_a_tape_measured_marker_place_is_a_prior_on_its_place():
    """drive.yaml marker.body_xy_m: where the drives cannot tell where a marker sits (a straight drive
    of a tag), the fit takes the measured place; where they can (an arc), a measured place 5 cm off
    with a tight uncertainty pulls the fit toward it and is named by a marker_place_disagrees warning."""
    from dataclasses import replace

    tag_kind = "aruco DICT_4X4_50 7"
    tag = dict(TRUE, point_x_m=-0.02, point_y_m=0.01)
    arc = slip_drive("arc", [0, 0.15, 0.15, 0.15, 0], [0, 0.4, 0.4, 0.4, 0])
    straight = replace(slip_drive("straight", [0, 0.3, 0.3, 0.3, 0], [0, 0.3, 0.3, 0.3, 0], values=tag,
                                  duration_s=3.0), marker=tag_kind)
    # a straight drive cannot place its tag: without a measurement it sits at the arc's round mark
    # (the deviation's prior), 2.2 cm from the truth; with the measured true place within 2 mm of it
    # (measured: 0.1 mm)
    plain = MODELS["slip"].fit([arc, straight], ROBOT, SETTINGS)
    assert np.hypot(*(np.subtract(plain.extra["marker_points"][tag_kind], [-0.02, 0.01]))) > 0.015
    told = MODELS["slip"].fit([arc, replace(straight, marker_body_xy_m=(-0.02, 0.01))], ROBOT, SETTINGS)
    assert told.ok, told.message
    assert told.extra["marker_points"][tag_kind] == pytest.approx([-0.02, 0.01], abs=2e-3)
    assert told.extra["marker_measured"]["straight"]["sigmas"] < 1.0
    assert told.extra["checks"] == []
    # a tape 5 cm off with 1 mm uncertainty: the fit moves there (measured: all the way, 0.01 m; an arc
    # of constant curvature hardly tells where a point sits on the body, the path of a point off the
    # centre is an arc too, turned and scaled)
    wrong = MODELS["slip"].fit([replace(arc, marker_body_xy_m=(0.01, 0.0), marker_body_xy_uncertainty_m=0.001),
                                straight], ROBOT, SETTINGS)
    x_plain, x_wrong = plain.extra["marker_points"][""][0], wrong.extra["marker_points"][""][0]
    assert x_wrong - x_plain > 0.025           # at least half of the 5 cm
    # a pivot turn does place it (measured: 0.039 m, its mirror about the centre, 5.8 sigmas from a tape
    # 5 cm off with the default 5 mm): the tape is named by a warning
    pivot = slip_drive("pivot", [0, -0.3, -0.3, 0], [0, 0.3, 0.3, 0], yaw0=1.0, duration_s=3.0)
    far = MODELS["slip"].fit([replace(pivot, marker_body_xy_m=(0.01, 0.0))], ROBOT, SETTINGS)
    assert far.extra["marker_measured"]["pivot"]["sigmas"] > 3
    (check,) = far.extra["checks"]
    assert check["name"] == "marker_place_disagrees" and check["severity"] == "warning"
    assert "drive pivot" in check["message"] and "marker.body_xy_m" in check["message"]


def test_a_held_out_drive_with_a_marker_the_fit_never_saw_is_predicted_at_its_measured_place():
    from dataclasses import replace

    from pipeline.models import FitOutcome

    out = FitOutcome(model="slip", ok=True, values=dict(TRUE), extra={"marker_points": {"": [-0.04, 0.0]}})
    d = replace(slip_drive("s", [0, 0.3, 0.3, 0], [0, 0.3, 0.3, 0], duration_s=2.0), marker="aruco DICT_4X4_50 7")
    assert MODELS["slip"].for_drive(out, d).values["point_x_m"] == -0.04
    told = MODELS["slip"].for_drive(out, replace(d, marker_body_xy_m=(-0.031, 0.002)))
    assert (told.values["point_x_m"], told.values["point_y_m"]) == (-0.031, 0.002)


def test_a_held_out_drives_own_tape_and_the_folds_place_are_averaged_by_their_uncertainties():
    """The fold's place of a marker and the held-out drive's own tape measure the same place: the
    prediction uses their inverse-variance mean; a drive the fit already used keeps the fit's place
    (its tape is in the fit); a fit that did not determine the place (standard error 0: the
    pseudo-inverse's null space) gives way to the tape."""
    from dataclasses import replace

    from pipeline.models import FitOutcome
    from pipeline.models.slip import combine_measurements

    tag = "aruco DICT_4X4_50 7"
    extra = {"marker_points": {tag: [-0.037, 0.004]}, "marker_points_stderr": {tag: [0.005, 0.0025]}}
    out = FitOutcome(model="slip", ok=True, values=dict(TRUE), drives=["other"], extra=extra)
    d = replace(slip_drive("held", [0, 0.3, 0.3, 0], [0, 0.3, 0.3, 0], duration_s=2.0), marker=tag,
                marker_body_xy_m=(-0.027, 0.0), marker_body_xy_uncertainty_m=0.005)
    v = MODELS["slip"].for_drive(out, d).values
    # x: equal uncertainties, the midpoint; y: the fit's variance is a quarter of the tape's, 4:1
    assert v["point_x_m"] == pytest.approx(-0.032, abs=1e-12)
    assert v["point_y_m"] == pytest.approx(0.8 * 0.004, abs=1e-12)
    in_fit = MODELS["slip"].for_drive(replace(out, drives=["held"]), d).values
    assert (in_fit["point_x_m"], in_fit["point_y_m"]) == (-0.037, 0.004)
    assert combine_measurements(-0.037, 0.0, -0.027, 0.005) == -0.027
    assert combine_measurements(-0.037, 0.005, -0.027, float("nan")) == -0.037


def test_a_drives_clock_error_is_a_nuisance_of_the_fit_not_a_softer_tyre():
    """A track whose clock is late (the sync's error, within its uncertainty) makes the body seem to lag
    the wheels, as a soft tyre does (issue 11). With the sync's uncertainty as the prior of a per-drive
    clock shift the fit finds most of the shift and keeps the tyre near the truth; taken as exact, the
    tyre goes soft."""
    from dataclasses import replace

    late_s = 0.015
    arc = slip_drive("arc", [0, 0.15, 0.15, 0.15, 0], [0, 0.4, 0.4, 0.4, 0])
    s_curve = slip_drive("s", [0, 0.35, 0.12, 0.35, 0], [0, 0.12, 0.35, 0.12, 0], yaw0=-0.8)
    pivot = slip_drive("pivot", [0, -0.3, -0.3, 0], [0, 0.3, 0.3, 0], yaw0=1.0, duration_s=3.0)
    late = replace(arc, tracked=replace(arc.tracked, t_s=arc.tracked.t_s + late_s))
    stiffness = TRUE["mu"] * TRUE["pacejka_B"] * TRUE["pacejka_C"]      # 13.3 per unit load

    def stiffness_of(out):
        return out.values["mu"] * out.values["pacejka_B"] * out.values["pacejka_C"]

    out = MODELS["slip"].fit([replace(late, sync_uncertainty_s=0.01), s_curve, pivot], ROBOT, SETTINGS)
    assert out.ok, out.message
    shift = out.extra["clock_shift_s"]
    assert set(shift) == {"arc"} and shift["arc"]["prior_sd"] == 0.01
    # measured -12.7 ms (the prior shrinks it toward 0) and a slip stiffness of 10.1 (-24 %)
    assert shift["arc"]["value"] == pytest.approx(-late_s, abs=5e-3)
    assert stiffness_of(out) == pytest.approx(stiffness, rel=0.45)
    assert out.extra["checks"] == [], "1.3 of the sync's uncertainties: no clock_shift_disagrees"
    exact = MODELS["slip"].fit([late, s_curve, pivot], ROBOT, SETTINGS)
    assert exact.extra["clock_shift_s"] == {}
    # measured: a slip stiffness of 5.9 (0.44 of the truth's) and 9.2 times the residual
    assert stiffness_of(exact) < 0.7 * stiffness
    assert exact.residual_rms_m > 4 * out.residual_rms_m


def test_a_clock_shift_beyond_the_syncs_uncertainty_or_at_the_bound_is_named():
    """clock_shift_disagrees (docs/formats.md): the fit across the drives moves a drive's clock by more
    than 3 of its sync's uncertainties, or to the fit's bound: the sync and the wheels disagree."""
    from pipeline.models.slip import MAX_CLOCK_SHIFT_S
    from pipeline.models.slip_checks import clock_shift_checks

    shifts = {"fine": {"value": -0.0087, "prior_sd": 0.0038},        # 2.3 sigmas (lab_arc's in the examples)
              "off": {"value": 0.012, "prior_sd": 0.003},            # 4 sigmas
              "bound": {"value": -MAX_CLOCK_SHIFT_S, "prior_sd": 0.3}}   # a spin-up drive's wide sync
    checks = clock_shift_checks(shifts, MAX_CLOCK_SHIFT_S)
    assert [c.figures["drive_id"] for c in checks] == ["bound", "off"]
    bound, off = checks
    assert off.name == "clock_shift_disagrees" and off.severity == "warning"
    assert "drive off" in off.message and "+12.0 ms" in off.message and "4.0 times" in off.message
    assert "sync.offset_s" in off.hint and off.figures["sigmas"] == pytest.approx(4.0)
    assert bound.figures["at_bound"] and "bound of +-50 ms" in bound.message


def test_the_largest_step_moves_a_soft_tyre_path_by_a_tenth_of_a_micrometre():
    """docs/model.md: the largest step ``prediction.slip_max_step_s`` (5 ms) on a soft tyre (the
    lab floor's fitted one, where the step is that bound) against a 0.2 ms step. Prints the path
    difference and the CPU time per run (`pytest -s -k largest_step`)."""
    import time
    from dataclasses import replace

    soft = dict(TRUE, mu=0.46, pacejka_B=8.4, pacejka_C=1.92, pacejka_E=0.97, rolling_resistance=0.022)
    d = slip_drive("arc", [0, 0.1, 0.3, 0.3, 0], [0, 0.15, 0.4, 0.4, 0], yaw0=0.0, values=soft)
    out = type("O", (), {"values": soft})
    runs = {}
    for h in (0.0002, SETTINGS.slip_max_step_s, 0.01):
        st = replace(SETTINGS, slip_max_step_s=h)
        Slip().simulate(out, d.wheels, Pose(0.3, 0.2, 0.0), d.tracked.t_s, ROBOT, st)   # compiled
        t0 = time.process_time()
        p = Slip().simulate(out, d.wheels, Pose(0.3, 0.2, 0.0), d.tracked.t_s, ROBOT, st)
        runs[h] = (p, time.process_time() - t0)
    ref = runs[0.0002][0]
    diff_m = {h: float(np.max(np.hypot(p.x_m - ref.x_m, p.y_m - ref.y_m))) for h, (p, _) in runs.items()}
    print("largest step: " + ", ".join(f"{1e3 * h:g} ms: {1e6 * diff_m[h]:.3f} um, {1e3 * cpu:.1f} CPU ms"
                                       for h, (_, cpu) in runs.items()))
    assert SETTINGS.slip_max_step_s == 0.005          # what docs/model.md names
    # measured 0.084 um at 5 ms (0.110 um at 10 ms); the bound is twice that
    assert diff_m[0.005] < 0.17e-6
