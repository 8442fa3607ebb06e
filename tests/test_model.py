"""The RK4 model: order, analytic cases, eq. (4) saturation, stick-slip rest, straight/turn, symmetry."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from pipeline.models import paper as mdl
from pipeline.errors import PipelineError

ROBOT = dict(wheel_radius_m=0.064, weight_N=61.0, effective_torque_Nm=0.133, mu_longitudinal=0.7,
             mu_transverse=0.7, rolling_resistance=0.0, wheelbase_m=0.305, track_m=0.358,
             body_length_m=0.414, body_width_m=0.438, name="leo_rover")
MODEL = dict(rk4_step_s=0.001, sign_smoothing_mps=0.001)
H = MODEL["rk4_step_s"]


def params(**robot):
    return mdl.robot_params_from_config({**ROBOT, **robot}, MODEL)


def run(p, torque, t_end=2.0, y0=None, n=201, h=H):
    t = np.linspace(0.0, t_end, n)
    return t, mdl.simulate(p, torque, t, np.zeros(6) if y0 is None else np.asarray(y0, float), h)


# --- RK4 itself -------------------------------------------------------------------------------

def test_rk4_tableau_is_classical():
    assert np.allclose(mdl.RK4_B.sum(), 1.0)
    assert np.allclose(mdl.RK4_A.sum(axis=1), mdl.RK4_C)


def test_rk4_fourth_order_harmonic_oscillator():
    rhs = lambda t, y: np.array([y[1], -y[0]])  # noqa: E731
    errs = []
    for h in (0.1, 0.05, 0.025):
        y = mdl.integrate_rk4(rhs, np.array([0.0, 2.0]), np.array([1.0, 0.0]), h)[-1]
        errs.append(np.hypot(y[0] - np.cos(2.0), y[1] + np.sin(2.0)))
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 14.5) & (ratios < 17.5)), ratios


def test_rk4_fourth_order_on_the_model_in_a_turn():
    # sliding skid-steer turn: every contact velocity far outside the regularisation band, so the
    # right-hand side is smooth (constant-magnitude friction forces rotating with the body). The
    # regularisation scale is fixed above the stability floor of every step tried, so that all steps
    # integrate the same right-hand side.
    p = mdl.robot_params_from_config(ROBOT, dict(MODEL, rk4_step_s=0.005, sign_smoothing_mps=0.05))
    assert p.sign_eps_mps == 0.05
    torque = mdl.TorqueProfile.constant(0.05, 0.15)
    y0 = [0.0, 0.0, 0.3, 0.5 * np.cos(0.3), 0.5 * np.sin(0.3), 6.0]
    t = np.array([0.0, 0.08])
    # every contact slides (|v| >= 0.078 m/s > eps) along the whole run
    dense = np.linspace(0.0, 0.08, 81)
    Y = mdl.simulate(p, torque, dense, y0, 1e-4)
    c, s = np.cos(Y[:, 2]), np.sin(Y[:, 2])
    u, v = c * Y[:, 3] + s * Y[:, 4], -s * Y[:, 3] + c * Y[:, 4]
    assert np.min(np.abs(u[:, None] - Y[:, 5:6] * np.array(p.wheel_y_m))) > p.sign_eps_mps
    assert np.min(np.abs(v[:, None] + Y[:, 5:6] * np.array(p.wheel_x_m))) > p.sign_eps_mps
    ref = mdl.simulate(p, torque, t, y0, 0.0005 / 8)[-1]
    errs = [np.max(np.abs(mdl.simulate(p, torque, t, y0, h)[-1] - ref)) for h in (0.005, 0.0025, 0.00125)]
    ratios = np.array(errs[:-1]) / np.array(errs[1:])
    assert np.all((ratios > 14.5) & (ratios < 17.5)), (errs, ratios)


def test_compiled_step_matches_generic_rk4_step():
    p = params(rolling_resistance=0.05)
    torque = mdl.TorqueProfile(np.array([0.0, 0.3, 0.6]), np.array([0.05, 0.12, -0.03]),
                               np.array([0.1, 0.02, 0.0]))
    t = np.linspace(0.0, 0.6, 31)
    y0 = np.array([0.1, -0.2, 0.4, 0.2, 0.05, 0.3])
    compiled = mdl.simulate(p, torque, t, y0, H)
    generic = mdl.integrate_rk4(mdl.rhs_numpy(p, torque), t, y0, H)
    np.testing.assert_allclose(compiled, generic, rtol=0, atol=1e-12)


def test_a_step_too_large_for_the_regularisation_is_refused():
    p = params()
    with pytest.raises(PipelineError, match="rk4_step_s"):
        mdl.simulate(p, mdl.TorqueProfile.constant(0.1), np.array([0.0, 1.0]), np.zeros(6), 5 * H)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=6, max_size=6), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3),
       st.floats(0, 0.2))
def test_compiled_rhs_matches_numpy_rhs(state, tau_l, tau_r, f):
    p = params(rolling_resistance=f)
    torque = mdl.TorqueProfile.constant(tau_l, tau_r)
    y = np.array(state) * np.array([1, 1, 3, 0.5, 0.5, 3])
    np.testing.assert_allclose(mdl.rhs_compiled(p, torque)(0.0, y), mdl.rhs_numpy(p, torque)(0.0, y),
                               rtol=1e-12, atol=1e-12)


# --- analytic cases ---------------------------------------------------------------------------

def test_constant_torque_gives_uniform_acceleration():
    p = params()
    tau = 0.08
    t, Y = run(p, mdl.TorqueProfile.constant(tau), t_end=1.5)
    a = 4 * tau / ROBOT["wheel_radius_m"] / p.mass_kg
    np.testing.assert_allclose(Y[:, 0], 0.5 * a * t ** 2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(Y[:, 3], a * t, rtol=0, atol=1e-12)
    assert np.all(Y[:, [1, 2, 4, 5]] == 0.0)


def test_constant_torque_with_rolling_resistance_while_moving():
    f = 0.04
    p = params(rolling_resistance=f)
    tau = 0.08
    v0 = 0.2
    t, Y = run(p, mdl.TorqueProfile.constant(tau), t_end=1.0, y0=[0, 0, 0, v0, 0, 0])
    a = (4 * tau / ROBOT["wheel_radius_m"] - f * ROBOT["weight_N"]) / p.mass_kg
    np.testing.assert_allclose(Y[:, 0], v0 * t + 0.5 * a * t ** 2, rtol=0, atol=1e-12)


def test_eq4_active_force_saturates_at_the_friction_limit():
    p = params()
    for tau in (1.0, 5.0):   # far above r mu_w N = 0.68 N m
        t, Y = run(p, mdl.TorqueProfile.constant(tau), t_end=1.0)
        np.testing.assert_allclose(Y[-1, 3], 0.7 * mdl.G_ACCEL_MPS2 * 1.0, rtol=1e-12)
        fx, _ = mdl.wheel_forces(p, mdl.TorqueProfile.constant(tau), t, Y)
        np.testing.assert_allclose(fx, 0.7 * ROBOT["weight_N"] / 4, rtol=1e-12)
    assert p.saturation_torque_Nm() == pytest.approx(0.064 * 0.7 * 61 / 4)


def test_heading_rotates_the_drive_direction():
    p = params()
    beta = 2.0
    t, Y = run(p, mdl.TorqueProfile.constant(0.05), t_end=1.0, y0=[1, 2, beta, 0, 0, 0])
    d = np.hypot(Y[-1, 0] - 1, Y[-1, 1] - 2)
    assert d > 0.1
    assert np.arctan2(Y[-1, 1] - 2, Y[-1, 0] - 1) == pytest.approx(beta, abs=1e-12)


# --- rest stays rest, no chatter --------------------------------------------------------------

@pytest.mark.parametrize("f,tau_l,tau_r", [(0.0, 0.0, 0.0), (0.05, 0.0, 0.0), (0.05, 0.04, 0.04),
                                           (0.05, 0.045, -0.03), (0.05, -0.04, 0.01)])
def test_rest_stays_rest(f, tau_l, tau_r):
    p = params(rolling_resistance=f)
    assert max(abs(tau_l), abs(tau_r)) <= f * ROBOT["weight_N"] / 4 * ROBOT["wheel_radius_m"] + 1e-15
    t, Y = run(p, mdl.TorqueProfile.constant(tau_l, tau_r), t_end=10.0, y0=[0.5, -0.3, 0.7, 0, 0, 0])
    np.testing.assert_array_equal(Y, np.tile([0.5, -0.3, 0.7, 0, 0, 0], (t.size, 1)))


def test_spin_torque_below_the_turning_resistance_holds():
    # opposite torques above the rolling resistance, but their yaw moment is held by transverse friction
    p = params(rolling_resistance=0.02, mu_transverse=0.9)
    t, Y = run(p, mdl.TorqueProfile.constant(0.12, -0.12), t_end=10.0)
    assert np.all(Y == 0.0)


def test_coasting_to_rest_without_chatter():
    p = params(rolling_resistance=0.05)
    t, Y = run(p, mdl.TorqueProfile.constant(0.0), t_end=10.0, y0=[0, 0, 0, 0.3, 0, 0], n=10001)
    v = Y[:, 3]
    assert np.all(np.diff(v) <= 1e-15)            # never speeds up
    assert np.all(v >= 0)                         # never reverses (no chatter about zero)
    assert v[-1] < 1e-9
    # stopping distance of Coulomb resistance v0^2/(2 f g), up to the regularisation band
    assert Y[-1, 0] == pytest.approx(0.3 ** 2 / (2 * 0.05 * mdl.G_ACCEL_MPS2), abs=2e-3)
    # after the stop nothing moves any more
    late = t > 2.0
    assert np.ptp(Y[late, 0]) < 1e-6


def test_regularisation_respects_the_step():
    p = params()
    # eps = max(requested, k h / SIGN_STABILITY_HK): the linear band can never reverse a velocity in a step
    k = 0.7 * (mdl.G_ACCEL_MPS2 + sum(n * (a * a + b * b) for n, a, b in
                                      zip(p.normal_N, p.wheel_x_m, p.wheel_y_m)) / p.yaw_inertia_kgm2)
    assert p.sign_eps_mps == pytest.approx(max(MODEL["sign_smoothing_mps"], k * H / mdl.SIGN_STABILITY_HK))
    big = mdl.robot_params_from_config(ROBOT, dict(MODEL, sign_smoothing_mps=0.05))
    assert big.sign_eps_mps == 0.05


# --- straight line and turns ------------------------------------------------------------------

def test_equal_torques_drive_a_straight_line():
    p = params()
    torque = mdl.TorqueProfile(np.array([0.0, 0.5, 2.0, 2.5]), np.array([0.13, 0.05, 0.0, -0.1]),
                               np.array([0.13, 0.05, 0.0, -0.1]))
    t, Y = run(p, torque, t_end=3.0, y0=[0, 0, 0.5, 0, 0, 0])
    assert np.all(Y[:, 5] == 0.0) and np.all(Y[:, 2] == 0.5)
    lateral = -np.sin(0.5) * Y[:, 0] + np.cos(0.5) * Y[:, 1]
    assert np.max(np.abs(lateral)) < 1e-12
    assert np.hypot(Y[-1, 0], Y[-1, 1]) > 0.5


def test_unequal_torques_below_the_turning_resistance_go_straight():
    # Coulomb transverse friction holds a yaw moment up to sum mu_p N |a_i - a_mean| (6.5 N m here)
    p = params()
    t, Y = run(p, mdl.TorqueProfile.constant(0.02, 0.15), t_end=3.0)
    assert np.max(np.abs(Y[:, [1, 2, 5]])) < 1e-15 and Y[-1, 0] > 1.0


def test_unequal_torques_turn_towards_the_weaker_side():
    p = params(mu_transverse=0.2)   # turning resistance 1.86 N m < the differential moment 2.4 N m
    t, Y = run(p, mdl.TorqueProfile.constant(0.02, 0.45), t_end=3.0)
    assert Y[-1, 2] > 0.3          # right side pushes harder: turns left (counter-clockwise)
    assert Y[-1, 1] > 0.05
    t, Y2 = run(p, mdl.TorqueProfile.constant(0.45, 0.02), t_end=3.0)
    np.testing.assert_allclose(Y2[:, [0, 3]], Y[:, [0, 3]], atol=1e-12)
    np.testing.assert_allclose(Y2[:, [1, 2, 4, 5]], -Y[:, [1, 2, 4, 5]], atol=1e-12)


def test_batch_equals_single_runs():
    p = params()
    knots = np.array([0.0, 1.0, 2.0])
    TL = np.array([[0.1, 0.0, -0.05], [0.02, 0.1, 0.1]])
    TR = np.array([[0.1, 0.02, -0.05], [0.12, 0.0, 0.1]])
    t = np.linspace(0, 2, 61)
    out = mdl.simulate_batch(np.array([p.vector(), p.with_rolling_resistance(0.03).vector()]), knots, TL,
                             TR, t, np.zeros(6), H)
    for b, pp in enumerate((p, p.with_rolling_resistance(0.03))):
        np.testing.assert_array_equal(out[b], mdl.simulate(pp, mdl.TorqueProfile(knots, TL[b], TR[b]),
                                                           t, np.zeros(6), H))


def test_bad_inputs_raise():
    p = params()
    with pytest.raises(PipelineError):
        mdl.simulate(p, mdl.TorqueProfile.constant(0.1), np.array([0.0, 0.0]), np.zeros(6), H)
    with pytest.raises(PipelineError):
        mdl.simulate(p, mdl.TorqueProfile.constant(0.1), np.array([0.0, 1.0]), np.full(6, np.nan), H)
    with pytest.raises(PipelineError):
        mdl.TorqueProfile(np.array([0.0, 0.0]), np.zeros(2), np.zeros(2))
    with pytest.raises(PipelineError):
        mdl.robot_params_from_config({k: v for k, v in ROBOT.items() if k != "weight_N"}, MODEL)


def test_com_offset_shifts_the_loads():
    p = params(com_x_m=0.03)
    assert sum(p.normal_N) == pytest.approx(61.0)
    assert p.normal_N[0] > p.normal_N[2]
    # moment balance about the CoM
    assert sum(n * a for n, a in zip(p.normal_N, p.wheel_x_m)) == pytest.approx(0.0, abs=1e-12)


# --- properties -------------------------------------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-4, 4), st.floats(-3, 3), st.floats(0, 0.2))
def test_kinetic_energy_never_increases_without_torque(vx, vy, w, beta, f):
    p = params(rolling_resistance=f)
    t, Y = run(p, mdl.TorqueProfile.constant(0.0), t_end=1.5, y0=[0, 0, beta, vx, vy, w], n=301)
    e = mdl.kinetic_energy_J(p, Y)
    assert np.all(np.diff(e) <= 1e-12 * max(e[0], 1e-9))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3),
       st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3), st.floats(0, 0.1))
def test_mirrored_torques_give_a_mirrored_path(left, right, f):
    p = params(rolling_resistance=f)
    knots = np.array([0.0, 0.5, 1.0])
    a = run(p, mdl.TorqueProfile(knots, np.array(left), np.array(right)), t_end=1.5)[1]
    b = run(p, mdl.TorqueProfile(knots, np.array(right), np.array(left)), t_end=1.5)[1]
    np.testing.assert_allclose(b[:, [0, 3]], a[:, [0, 3]], atol=1e-9)
    np.testing.assert_allclose(b[:, [1, 2, 4, 5]], -a[:, [1, 2, 4, 5]], atol=1e-9)
