"""The excitation envelope of a drive, and the check that a prediction leaves its training drives'.

A prediction fits the models' parameters on the other drives of a robot/surface (its fold's training
drives, :mod:`pipeline.fold_fit`) and runs them on the held-out drive's wheel log. Where the held-out
drive drives in a regime the training drives never reached (sharper turns, a higher yaw rate, speed or
acceleration, more lateral acceleration), the prediction is an extrapolation: its errors say how well the models
extrapolate, not how well they fit the surface. On a real drive there is no truth to tell the two
apart, so :func:`outside_training` says so as the check ``prediction_outside_training``.

The measures come from the wheel log alone (``commanded.csv``'s wheel displacements, which every drive
has, video or motion capture): the models' input, the same for the held-out and the training drives.
The tracked motion is what a prediction is judged against, and half the drives (video) have no
heading, so a yaw rate or lateral acceleration from it would not compare across drives. Each side's
speed is the mean of its two wheels' (nominal radius), the body's speed ``v = (v_left + v_right) / 2``
and its yaw rate from the wheels ``omega = (v_right - v_left) / track_m`` (skid-steer kinematics at the
nominal track; for a mecanum robot it is a fixed multiple of its yaw rate, so drives of one robot still
compare). Each measure is the 95th percentile of its samples (:data:`PERCENTILE`): a drive's regime,
not one noisy sample's:

* ``speed_mps``: ``|v|``;
* ``accel_mps2``: ``|dv/dt|``, the second difference of the wheels' mean displacement over
  :data:`ACCEL_WINDOW_S` either side of each sample (linearly interpolated between the log's samples):
  that window smooths a wheel log's noise (0.2 mm per sample at 50 Hz reads 0.064 m/s2) and still sees
  a 0.1 s start-up ramp;
* ``yaw_rate_rads``: ``|omega|``;
* ``turn_tightness``: ``1 - v_inner / v_outer`` (the sides' signed speed ratio) while the body moves
  (``|v|`` above :data:`MOVING_SPEED_MPS`): 0 straight, 1 with the inner side stopped (the turn's
  instantaneous centre of rotation on the inner wheels), above 1 with the inner side backing (the centre
  inside the track), 2 on the spot. A turn on the spot has no radius: its regime is the yaw rate's,
  and it is left out here so that a pivot does not stand for a driving turn with the inner side backing;
* ``lateral_accel_mps2``: ``|v omega|``, the centripetal acceleration the tyres must hold.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from pipeline.checks import Check

#: the percentile of a measure's samples that stands for the drive
PERCENTILE = 95.0
#: the body moves (for the turn tightness) above this speed from the wheels, m/s (the slip fits'
#: course rate likewise enters above 0.05 m/s: below, the sides' ratio is start-up noise)
MOVING_SPEED_MPS = 0.05

#: the acceleration from the wheels is a second difference over this much either side of a sample, s
ACCEL_WINDOW_S = 0.1

#: measure -> (unit, what it is, what a training drive must cover, an absolute floor of the excess).
#: The floor keeps a straight drive's wheel noise (training maximum ~0) from counting as a regime:
#: encoder noise of 0.2 mm per sample at 50 Hz (two ticks of a 4000-count encoder on a 64 mm wheel) reads
#: 0.064 m/s2, 0.036 rad/s, 0.042 and 0.011 m/s2 on a straight at 0.3 m/s (tests/test_prediction_envelope.py);
#: the lateral floor is the yaw rate's at the LEO Rover's top speed 0.4 m/s.
MEASURES: dict[str, tuple[str, str, str, float]] = {
    "speed_mps": ("m/s", "speed from the wheels", "speeds up to {value:.2f} m/s", 0.02),
    "accel_mps2": ("m/s2", "acceleration from the wheels", "accelerations up to {value:.2f} m/s2", 0.1),
    "yaw_rate_rads": ("rad/s", "yaw rate from the wheels", "yaw rates up to {value:.2f} rad/s", 0.05),
    "turn_tightness": ("", "turn tightness while moving (1 - inner/outer side speed)",
                       "turns as tight as {value:.2f} while moving (inner/outer side speed ratio down to "
                       "{ratio:.2f}{backing})", 0.05),
    "lateral_accel_mps2": ("m/s2", "lateral acceleration from the wheels (|v omega|)",
                           "lateral accelerations up to {value:.3f} m/s2 (faster or tighter arcs)", 0.02),
}


def side_speeds_mps(t_s: np.ndarray, wheel_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left and right side speeds, m/s: the rate of the mean of FL, RL (left) and FR, RR (right).

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Increasing times of the wheel log, s.
    wheel_m : ndarray, shape (n, 4)
        Wheel displacements FL, FR, RL, RR at the nominal radius, m (``commanded.csv``).
    """
    left = np.gradient((wheel_m[:, 0] + wheel_m[:, 2]) / 2.0, t_s)
    right = np.gradient((wheel_m[:, 1] + wheel_m[:, 3]) / 2.0, t_s)
    return left, right


def drive_envelope(t_s: np.ndarray, wheel_m: np.ndarray, track_m: float) -> dict[str, float]:
    """A drive's excitation measures (:data:`MEASURES`; the module docstring defines them).

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Increasing times of the wheel log, s (n >= 3).
    wheel_m : ndarray, shape (n, 4)
        Wheel displacements FL, FR, RL, RR, m.
    track_m : float
        The robot's track (distance between the sides' wheels), m.

    Returns
    -------
    dict
        ``measure -> value`` (``turn_tightness`` 0 where the body never moves).
    """
    t_s, wheel_m = np.asarray(t_s, float), np.asarray(wheel_m, float)
    if t_s.ndim != 1 or wheel_m.shape != (t_s.size, 4) or t_s.size < 3:
        raise ValueError(f"expected t_s (n,) and wheel_m (n, 4) with n >= 3, got {t_s.shape}, {wheel_m.shape}")
    if not track_m > 0:
        raise ValueError(f"track_m must be positive, got {track_m}")
    left, right = side_speeds_mps(t_s, wheel_m)
    v = (left + right) / 2.0
    omega = (right - left) / track_m
    outer = np.maximum(np.abs(left), np.abs(right))
    moving = np.abs(v) > MOVING_SPEED_MPS          # then outer >= |v| > 0
    tightness = np.abs(right - left)[moving] / outer[moving]
    pct = lambda x: float(np.percentile(np.abs(x), PERCENTILE)) if x.size else 0.0  # noqa: E731
    return {"speed_mps": pct(v), "accel_mps2": pct(acceleration_mps2(t_s, wheel_m.mean(axis=1))),
            "yaw_rate_rads": pct(omega), "turn_tightness": pct(tightness), "lateral_accel_mps2": pct(v * omega)}


def acceleration_mps2(t_s: np.ndarray, s_m: np.ndarray, window_s: float = ACCEL_WINDOW_S) -> np.ndarray:
    """``(s(t + w) - 2 s(t) + s(t - w)) / w^2`` at the samples ``t`` at least ``w`` from either end,
    ``s`` interpolated linearly (``w = window_s``; empty where the log is shorter than ``2 w``).

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Increasing times, s.
    s_m : ndarray, shape (n,)
        Displacement, m.
    """
    t = t_s[(t_s >= t_s[0] + window_s) & (t_s <= t_s[-1] - window_s)]
    return (np.interp(t + window_s, t_s, s_m) - 2.0 * np.interp(t, t_s, s_m)
            + np.interp(t - window_s, t_s, s_m)) / window_s ** 2


def envelope_rows(envelope: Mapping[str, float], training: Mapping[str, Mapping[str, float]]) -> list[dict]:
    """One row per measure: the drive's value, the training drives' maximum and the drive reaching it.

    ``training``: ``drive id -> envelope`` of the fold's training drives (not empty)."""
    rows = []
    for name, (unit, _, _, _) in MEASURES.items():
        best = max(sorted(training), key=lambda d: training[d][name])
        rows.append({"measure": name, "unit": unit, "drive_value": float(envelope[name]),
                     "training_max": float(training[best][name]), "training_drive": best})
    return rows


def outside_training(envelope: Mapping[str, float], training: Mapping[str, Mapping[str, float]], *,
                     margin: float = 0.1) -> list[Check]:
    """``prediction_outside_training`` checks: a measure of the held-out drive beyond its training
    drives' maximum by more than ``margin`` of that maximum and by more than the measure's floor.

    Parameters
    ----------
    envelope : dict
        The held-out drive's :func:`drive_envelope`.
    training : dict
        ``drive id -> envelope`` of the drives its models were fitted on (not the drive itself).
    margin : float
        Relative excess that counts (config ``checks.envelope_margin``): 0.1, three times the spread
        of a steady arc's 95th percentiles between its two halves (lab_arc, slippery_arc: < 1 %;
        the s-curves 2-3 %).

    Returns
    -------
    list of Check
        One warning per measure beyond the envelope (none with no training drive).
    """
    if not training:
        return []
    found = []
    for row in envelope_rows(envelope, training):
        name, value, top = row["measure"], row["drive_value"], row["training_max"]
        unit, what, cover, floor = MEASURES[name]
        if value <= top * (1.0 + margin) or value - top <= floor:
            continue
        u = f" {unit}" if unit else ""
        by = f", +{100.0 * (value / top - 1.0):.0f} %" if top > 0 else ""
        ratio = 1.0 - value
        need = cover.format(value=value, ratio=ratio, backing=": the inner side backing" if ratio < 0 else "")
        found.append(Check(
            "prediction_outside_training", "warning",
            f"{what} {value:.3g}{u} is beyond the training drives' maximum {top:.3g}{u} "
            f"({row['training_drive']}{by}): the prediction extrapolates the fitted models",
            f"add a training drive on this robot/surface that covers {need}; until then read this "
            "prediction's errors as an extrapolation, not a validation",
            figures={"measure": name, "unit": unit, "drive_value": value, "training_max": top,
                     "training_drive": row["training_drive"], "margin": margin}))
    return found
