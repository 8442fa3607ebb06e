"""The torque fit: knots from phases, recovery of known torques from a noisy simulated run, errors."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.signal import savgol_filter

from pipeline import fit as F
from pipeline.models import paper as mdl
from pipeline.errors import PipelineError
from tests.test_model import MODEL, ROBOT

FPS = 30.0
SEGMENTS = [("rest", 0.0, 1.0), ("accelerate", 1.0, 1.6), ("cruise", 1.6, 7.0), ("brake", 7.0, 7.6),
            ("rest", 7.6, 9.15)]


def noisy_run(seed=1, noise_m=1e-3, tl_free=None, tr_free=None):
    """A drive simulated with the model, tracked with position noise and Savitzky-Golay smoothed."""
    t = np.arange(0.0, 9.141, 1 / FPS)
    knots, fitted = F.place_knots(SEGMENTS, 2, 1 / FPS)
    tl = np.zeros(knots.size)
    tr = np.zeros(knots.size)
    tl[fitted] = [0.13, 0.12, 0.10, 0.01, 0.012, 0.011, 0.01, -0.10, -0.12, -0.09] if tl_free is None else tl_free
    tr[fitted] = tl[fitted] if tr_free is None else tr_free
    p = mdl.robot_params_from_config(ROBOT, MODEL)
    truth = mdl.simulate(p, mdl.TorqueProfile(knots, tl, tr), t, np.zeros(6), MODEL["rk4_step_s"])
    rng = np.random.default_rng(seed)
    xn = truth[:, 0] + rng.normal(0, noise_m, t.size)
    yn = truth[:, 1] + rng.normal(0, noise_m, t.size)
    w = 9
    xs, ys = savgol_filter(xn, w, 3), savgol_filter(yn, w, 3)
    vx = savgol_filter(xn, w, 3, deriv=1, delta=1 / FPS)
    vy = savgol_filter(yn, w, 3, deriv=1, delta=1 / FPS)
    ax = savgol_filter(xn, w, 3, deriv=2, delta=1 / FPS)
    s = np.concatenate([[0], np.cumsum(np.hypot(np.diff(xs), np.diff(ys)))])
    traj = pd.DataFrame(dict(t_s=t, x_m=xs, y_m=ys, s_m=s, v_mps=np.hypot(vx, vy), a_mps2=ax))
    phase = np.empty(t.size, dtype=object)
    for name, a, b in SEGMENTS:
        phase[(t >= a) & (t < b + 1e-9)] = name
    slip = pd.DataFrame(dict(t_s=t, phase=phase))
    return traj, slip, knots, fitted, tl, tr, truth


def test_knots_from_phases():
    knots, fitted = F.place_knots(SEGMENTS, 2, 1 / FPS)
    assert np.all(np.diff(knots) > 0)
    free = knots[fitted]
    np.testing.assert_allclose(free, [1.0, 1.2, 1.4, 1.6, 3.4, 5.2, 7.0, 7.2, 7.4, 7.6])
    fixed = knots[~fitted]
    np.testing.assert_allclose(fixed, [1 / FPS, 1.0 - 1 / FPS, 7.6 + 1 / FPS, 9.15 - 1 / FPS])


def test_phase_segments():
    t = np.arange(6.0)
    assert F.phase_segments(t, ["rest", "rest", "accelerate", "cruise", "cruise", "rest"]) == [
        ("rest", 0.0, 2.0), ("accelerate", 2.0, 3.0), ("cruise", 3.0, 5.0), ("rest", 5.0, 5.0)]


def test_fit_recovers_known_torques_from_a_noisy_run():
    traj, slip, knots, fitted, tl, tr, truth = noisy_run()
    res = F.fit_torque(traj, slip, ROBOT, MODEL, F.FitSettings())
    assert res.sides == "symmetric"
    err = res.torque.left_Nm[fitted] - tl[fitted]
    se = res.left_stderr_Nm[fitted]
    assert np.all(se > 0)
    # every knot within 4 standard errors and 0.025 N m (the peak torque is 0.13 N m)
    assert np.all(np.abs(err) <= 4 * se), (err, se)
    assert np.max(np.abs(err)) < 0.025
    # the time-averaged torque of the accelerate phase within 5 %
    true_mean = F._torque_means(mdl.TorqueProfile(knots, tl, tr), SEGMENTS, np.flatnonzero(fitted),
                                int(fitted.sum()), int(fitted.sum()))[0] @ tl[fitted]
    assert res.mean_torque_Nm == pytest.approx(true_mean, rel=0.05)
    assert abs(res.mean_torque_Nm - true_mean) < 4 * res.mean_torque_stderr_Nm
    assert res.residual_rms_mps < 0.01
    assert res.n_samples == len(traj)
    out = res.to_json()
    for key in ("knots_t_s", "torque_left_Nm", "torque_right_Nm", "torque_left_stderr_Nm",
                "torque_right_stderr_Nm", "rolling_resistance", "residual_rms_mps", "n_samples",
                "converged", "mean_torque_Nm", "t_start_s", "t_end_s", "x0_m", "y0_m", "beta0_rad",
                "optimizer_message", "nfev"):
        assert key in out


def test_auto_sides_fits_each_side_when_the_course_turns():
    # a right-hand side pushing harder than the Coulomb turning resistance (mu_p = 0.15: dead zone
    # r M_cap / track = 0.25 N m) during cruise: the tracked course turns, so auto fits each side
    robot = dict(ROBOT, mu_transverse=0.15)
    t = np.arange(0.0, 6.0, 1 / FPS)
    segs = [("rest", 0.0, 0.5), ("accelerate", 0.5, 1.2), ("cruise", 1.2, 5.0), ("brake", 5.0, 5.5),
            ("rest", 5.5, t[-1])]
    knots, fitted = F.place_knots(segs, 1, 1 / FPS)
    tl = np.zeros(knots.size)
    tr = np.zeros(knots.size)
    tl[fitted] = [0.10, 0.08, 0.05, 0.03, 0.0, -0.12, -0.15]
    tr[fitted] = tl[fitted] + np.r_[0, 0, 0, 0.27, 0, 0, 0]
    p = mdl.robot_params_from_config(robot, MODEL)
    truth = mdl.simulate(p, mdl.TorqueProfile(knots, tl, tr), t, np.zeros(6), MODEL["rk4_step_s"])
    assert np.ptp(truth[:, 2]) > 0.1
    v = np.hypot(truth[:, 3], truth[:, 4])
    traj = pd.DataFrame(dict(t_s=t, x_m=truth[:, 0], y_m=truth[:, 1], v_mps=v))
    phase = np.empty(t.size, dtype=object)
    for name, a, b in segs:
        phase[(t >= a) & (t < b + 1e-9)] = name
    slip = pd.DataFrame(dict(t_s=t, phase=phase))
    res = F.fit_torque(traj, slip, robot, MODEL, F.FitSettings(knots_per_phase=1))
    sym = F.fit_torque(traj, slip, robot, MODEL, F.FitSettings(knots_per_phase=1, sides="symmetric"))
    assert res.sides == "independent" and sym.sides == "symmetric"
    assert res.diff_knots_t_s.size >= 1
    assert res.residual_rms_mps + res.yaw_rate_residual_rms_rads * 0.18 < \
        sym.residual_rms_mps + sym.yaw_rate_residual_rms_rads * 0.18


@pytest.mark.parametrize("broken", ["empty", "nan", "no_motion", "no_column", "bad_phase"])
def test_fit_on_nonsense_raises(broken):
    traj, slip, *_ = noisy_run()
    if broken == "empty":
        traj, slip = traj.iloc[:0], slip.iloc[:0]
    elif broken == "nan":
        traj.loc[10:20, "v_mps"] = np.nan
    elif broken == "no_motion":
        traj = traj.assign(x_m=0.0, y_m=0.0, v_mps=0.0)
        slip = slip.assign(phase="rest")
    elif broken == "no_column":
        traj = traj.drop(columns="y_m")
    elif broken == "bad_phase":
        slip.loc[5, "phase"] = "flying"
    with pytest.raises(PipelineError):
        F.fit_torque(traj, slip, ROBOT, MODEL, F.FitSettings())


def test_fit_that_does_not_converge_raises():
    traj, slip, *_ = noisy_run()
    with pytest.raises(PipelineError, match="did not converge"):
        F.fit_torque(traj, slip, ROBOT, MODEL, F.FitSettings(max_nfev=1))


def run_fit_cli(folder, drive):
    """The fit stage's CLI on the noisy run, its inputs written into ``folder``."""
    import json
    traj, slip, *_ = noisy_run()
    traj.to_csv(folder / "trajectory.csv", index=False)
    slip.to_csv(folder / "slip.csv", index=False)
    (folder / "commanded.csv").write_text("t_s,FL_m,FR_m,RL_m,RR_m,s_cmd_m,v_cmd_mps\n0,0,0,0,0,0,0\n")
    params = json.dumps({"fit": {"knots_per_phase": 2}, "model": MODEL, "robot": ROBOT})
    F.main(["--drive", drive, "--params", params, "--trajectory", str(folder / "trajectory.csv"),
            "--commanded", str(folder / "commanded.csv"), "--slip-csv", str(folder / "slip.csv"),
            "--out-fit", str(folder / "fit.json")])


def test_cli_writes_fit_json(tmp_path):
    import json
    run_fit_cli(tmp_path, "d1")
    out = json.loads((tmp_path / "fit.json").read_text())
    assert out["converged"] is True and len(out["knots_t_s"]) == len(out["torque_left_Nm"])


def test_knots_over_a_gap_in_the_track_are_dropped():
    from pipeline.fit import drop_unsupported_knots

    t = np.r_[np.arange(0.0, 2.0, 0.033), np.arange(2.8, 4.0, 0.033)]   # 0.8 s occlusion
    knots = np.array([0.0, 0.5, 1.0, 1.5, 2.2, 2.4, 2.6, 3.0, 3.5, 4.0])
    fitted = np.ones(knots.size, bool)
    kept, free = drop_unsupported_knots(knots, fitted, t)
    assert 2.4 not in kept.tolist()                 # its hat (2.2 .. 2.6) holds no sample at all
    lo, hi = np.r_[-np.inf, kept[:-1]], np.r_[kept[1:], np.inf]
    under_hat = np.searchsorted(t, hi) - np.searchsorted(t, lo, "right")
    assert (under_hat >= 4).all()
    assert {0.0, 0.5, 1.0, 1.5, 3.0, 3.5, 4.0} <= set(kept.tolist())
    assert free.all()


def test_weakest_parameters_finds_the_dependent_column():
    rng = np.random.default_rng(3)
    J = rng.normal(size=(40, 4))
    J[:, 2] = 0.5 * J[:, 0] - 2.0 * J[:, 3] + 1e-12 * rng.normal(size=40)   # column 2: no information
    weak = F.weakest_parameters(J, 1e-9)
    assert len(weak) == 1 and weak[0][1] < 1e-9
    # the dependent set is {0, 2, 3}: QR keeps the two with the largest norms, drops the third
    assert weak[0][0] in (0, 2, 3)
    assert F.weakest_parameters(rng.normal(size=(40, 4)), 1e-9, at_least_one=False) == []


def test_parameters_the_drive_does_not_determine_are_dropped_and_recorded(monkeypatch):
    # The noisy run's Jacobian has a smallest/largest singular value ratio of 3.1e-3: with the
    # threshold raised to 1e-2 the rank-revealing step must drop the least determined knots
    # (the phase-end knots, whose hats share most samples with their neighbours) until it passes.
    traj, slip, *_ = noisy_run()
    monkeypatch.setattr(F, "MIN_SINGULAR_RATIO", 1e-2)
    res = F.fit_torque(traj, slip, ROBOT, MODEL, F.FitSettings())
    red = res.knot_reduction
    dropped = [d for d in red["dropped"] if d["reason"] == "unidentifiable"]
    assert dropped and red["knots_used"] == red["knots_placed"] - len(dropped) == res.knot_fitted.sum()
    assert red["jacobian_singular_value_ratio"] > 1e-2
    assert not set(d["t_s"] for d in dropped) & set(res.torque.knots_t_s.tolist())
    # the QR pivot estimates the singular value: the least determined column goes, even when its
    # pivot (0.013 measured) is just above the threshold
    assert all(d["relative_pivot"] < 0.05 for d in dropped)
    # still a fit of the drive: 0.014 m/s measured (0.0088 m/s with every knot)
    assert res.residual_rms_mps < 0.03
    (check,) = F.knot_reduction_checks(red, knots_per_phase=2)
    assert check.name == "torque_knots_reduced" and check.severity == "info"
    assert f"{red['knots_used']} torque knots used ({red['knots_placed']} placed" in check.message


def test_a_drive_that_stays_unidentifiable_fails_naming_drive_file_and_fix(tmp_path, monkeypatch):
    # no Jacobian passes a threshold of 1 (not even a single column): every knot is dropped in turn
    monkeypatch.setattr(F, "MIN_SINGULAR_RATIO", 1.0)
    with pytest.raises(PipelineError) as exc:
        run_fit_cli(tmp_path, "d7")
    text = str(exc.value)
    assert "d7" in text and "trajectory.csv" in text and "fit.knots_per_phase" in text
    assert "not identifiable" in text and "even after dropping" in text
    assert not (tmp_path / "fit.json").exists()
