"""The excitation envelope of a drive and the check prediction_outside_training
(pipeline/prediction_envelope.py), on wheel logs with known sides' speeds."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.prediction_envelope import MOVING_SPEED_MPS, drive_envelope, envelope_rows, outside_training

TRACK_M = 0.358      # the LEO Rover's (config/config.yaml)


def wheel_log(left_mps: float, right_mps: float, *, duration_s: float = 4.0, rest_s: float = 1.0,
              dt_s: float = 0.02, noise_m: float = 0.0, seed: int = 0):
    """``(t_s, wheel_m)``: at rest for ``rest_s``, then each side at its speed (FL = RL, FR = RR),
    wheel displacements with optional white noise (an encoder's), m."""
    t = np.arange(0.0, duration_s + rest_s, dt_s)
    moving = np.clip(t - rest_s, 0.0, None)
    left, right = left_mps * moving, right_mps * moving
    wheel = np.column_stack([left, right, left, right])
    if noise_m:
        wheel = wheel + np.random.default_rng(seed).normal(0.0, noise_m, wheel.shape)
    return t, wheel


def envelope(left_mps, right_mps, **kw):
    return drive_envelope(*wheel_log(left_mps, right_mps, **kw), TRACK_M)


def test_the_measures_of_known_sides():
    """Straight, an arc, a turn with the inner side backing and a pivot give the measures the module
    docstring defines (the 95th percentile is the steady value: 80 % of the samples move)."""
    straight = envelope(0.3, 0.3)
    assert straight == pytest.approx({"speed_mps": 0.3, "accel_mps2": 0.0, "yaw_rate_rads": 0.0,
                                      "turn_tightness": 0.0, "lateral_accel_mps2": 0.0}, abs=1e-9)
    arc = envelope(0.12, 0.36)      # lab_arc's sides: ICR outside the track
    assert arc["speed_mps"] == pytest.approx(0.24)
    assert arc["yaw_rate_rads"] == pytest.approx(0.24 / TRACK_M)
    assert arc["turn_tightness"] == pytest.approx(1 - 0.12 / 0.36)
    assert arc["lateral_accel_mps2"] == pytest.approx(0.24 * 0.24 / TRACK_M)
    backing = envelope(-0.05, 0.35)     # the inner side backing: ICR inside the track
    assert backing["turn_tightness"] == pytest.approx(1 + 0.05 / 0.35)
    assert envelope(0.35, -0.05)["turn_tightness"] == pytest.approx(1 + 0.05 / 0.35)   # a right turn
    pivot = envelope(-0.2, 0.2)     # on the spot: no radius, the yaw rate is its measure
    assert pivot["speed_mps"] == pytest.approx(0.0, abs=1e-9)
    assert pivot["turn_tightness"] == 0.0
    assert pivot["yaw_rate_rads"] == pytest.approx(0.4 / TRACK_M)


def test_the_acceleration_of_a_uniformly_accelerating_drive():
    """s = a t^2 / 2 has the second difference a exactly (at every sample 0.1 s from the ends): 0.2
    m/s2; against a faster cruise's 0 (its start a kink seen by fewer than 5 % of the samples) it is
    flagged, on the acceleration only (its speed reaches 0.6 m/s, the cruise's 0.6)."""
    t = np.arange(0.0, 3.0, 0.02)
    s = 0.5 * 0.2 * t ** 2
    accelerating = drive_envelope(t, np.column_stack([s, s, s, s]), TRACK_M)
    assert accelerating["accel_mps2"] == pytest.approx(0.2)
    cruise = envelope(0.6, 0.6)
    assert cruise["accel_mps2"] == pytest.approx(0.0, abs=1e-9)
    found = outside_training(accelerating, {"cruise": cruise})
    assert [c.figures["measure"] for c in found] == ["accel_mps2"] and "0.2 m/s2" in found[0].message


def test_turn_tightness_only_while_the_body_moves():
    """Below MOVING_SPEED_MPS the body does not count as moving: a creeping turn with the inner side
    backing (body 0.04 m/s) has no tightness, the same turn at 0.06 m/s has."""
    assert MOVING_SPEED_MPS == 0.05
    assert envelope(-0.02, 0.10)["turn_tightness"] == 0.0
    assert envelope(-0.02, 0.14)["turn_tightness"] == pytest.approx(1 + 0.02 / 0.14)


def test_a_drive_inside_its_training_envelope_is_not_flagged():
    """An arc held out from a straight, a tighter arc and a pivot: every measure within their maximum."""
    training = {"straight": envelope(0.3, 0.3), "tight_arc": envelope(0.05, 0.35), "pivot": envelope(-0.3, 0.3)}
    assert outside_training(envelope(0.12, 0.36), training) == []
    rows = {r["measure"]: r for r in envelope_rows(envelope(0.12, 0.36), training)}
    assert rows["speed_mps"]["training_drive"] == "straight"
    assert rows["turn_tightness"]["training_drive"] == "tight_arc"
    assert rows["yaw_rate_rads"]["training_drive"] == "pivot"


def test_a_sharp_turn_beyond_its_training_arcs_is_flagged():
    """tags_turn's case: the inner side backing, held out from arcs, a straight and a pivot (whose turn
    on the spot does not count as a driving turn): one warning, on the turn tightness, naming the
    figures, the training drive and the fix."""
    training = {"straight": envelope(0.3, 0.3), "arc": envelope(0.12, 0.36), "pivot": envelope(-0.3, 0.3)}
    found = outside_training(envelope(-0.02, 0.30), training)
    assert [c.name for c in found] == ["prediction_outside_training"]
    check = found[0]
    assert check.severity == "warning" and check.stage == "predict"
    assert check.figures["measure"] == "turn_tightness" and check.figures["training_drive"] == "arc"
    assert check.figures["drive_value"] == pytest.approx(1 + 0.02 / 0.30)
    assert check.figures["training_max"] == pytest.approx(1 - 0.12 / 0.36)
    assert "1.07" in check.message and "0.667" in check.message and "(arc, +60 %)" in check.message
    assert "add a training drive" in check.hint and "inner side backing" in check.hint


def test_the_margin_and_the_floor():
    """A speed 5 % above the training maximum is within the margin (0.1), 20 % above is not; a straight
    drive's encoder noise (0.2 mm per sample: 0.064 m/s2, 0.036 rad/s, 0.042, 0.011 m/s2) against exact
    straights is below every floor (0.1 m/s2, 0.05 rad/s, 0.05, 0.02 m/s2)."""
    training = {"slow": envelope(0.30, 0.30)}
    assert outside_training(envelope(0.315, 0.315), training) == []
    found = outside_training(envelope(0.36, 0.36), training)
    assert [c.figures["measure"] for c in found] == ["speed_mps"]
    assert "0.36 m/s" in found[0].message and "speeds up to 0.36 m/s" in found[0].hint
    assert outside_training(envelope(0.36, 0.36), training, margin=0.25) == []
    noisy = envelope(0.3, 0.3, noise_m=2e-4)
    assert noisy["yaw_rate_rads"] > 0 and noisy["accel_mps2"] > 0.03       # the noise is there...
    assert outside_training(noisy, {"straight": envelope(0.3, 0.3)}) == []   # ...and is no regime


def test_no_training_drive_no_check_and_bad_input():
    assert outside_training(envelope(0.3, 0.3), {}) == []
    t, wheel = wheel_log(0.1, 0.1)
    with pytest.raises(ValueError, match="wheel_m"):
        drive_envelope(t, wheel[:, :2], TRACK_M)
    with pytest.raises(ValueError, match="track_m"):
        drive_envelope(t, wheel, 0.0)


def test_the_prediction_stage_compares_with_its_training_drives_only_out_of_sample():
    """pipeline.predict.envelope_checks: a sharp turn against an arc's wheel log is flagged (its yaw rate
    0.89 rad/s vs 0.67, its tightness 1.07 vs 0.67), with one envelope row per measure; in sample (the
    drive its own training drive) nothing is compared."""
    import pandas as pd

    from pipeline.models import drive_data
    from pipeline.predict import envelope_checks

    def commanded(left_mps, right_mps):
        t, wheel = wheel_log(left_mps, right_mps)
        return pd.DataFrame({"t_s": t, **{f"{w}_m": wheel[:, i] for i, w in enumerate(("FL", "FR", "RL", "RR"))}})

    turn = commanded(-0.02, 0.30)
    trajectory = pd.DataFrame({"t_s": turn["t_s"], "x_m": 0.0, "y_m": 0.0, "s_m": 0.0, "v_mps": 0.0})
    target = drive_data("turn", trajectory, turn)
    checks, rows = envelope_checks(target, {"arc": commanded(0.12, 0.36)}, TRACK_M, in_sample=False, margin=0.1)
    assert [c.figures["measure"] for c in checks] == ["yaw_rate_rads", "turn_tightness"]
    assert [r["measure"] for r in rows] == ["speed_mps", "accel_mps2", "yaw_rate_rads", "turn_tightness",
                                            "lateral_accel_mps2"]
    assert envelope_checks(target, {"turn": turn}, TRACK_M, in_sample=True, margin=0.1) == ([], [])
