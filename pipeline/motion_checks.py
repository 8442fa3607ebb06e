"""Checks of the measured motion: the sync (``sync.json``), the trajectory (``trajectory.json``)
and the slip (``slip.json``) stages.

Each function takes a stage's own figures and returns the :class:`pipeline.checks.Check` list
that the stage writes; none reads a file.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np

from pipeline.checks import Check, CheckParams

G_MPS2 = 9.81
RECLICK = ("re-click marker.center_px on the marker's centre in marker.frame (python -m "
           "pipeline.frame shows the candidates)")


def sync_checks(sync: Mapping, params: CheckParams = CheckParams(), *,
                tracked_extent_m: float | None = None,
                wheel_distance_m: float | None = None) -> list[Check]:
    """Checks of ``sync.json``: uncertainty, disagreeing estimates, a marker that does not move.

    Parameters
    ----------
    sync : mapping
        The sync result (``offset_s, method, uncertainty_s``, optionally ``warning``,
        ``slip_fit_offset_s``, ``onset_offset_s``).
    tracked_extent_m : float, optional
        Largest distance of the tracked point from its first position.
    wheel_distance_m : float, optional
        The wheels' commanded distance over the log.
    """
    found: list[Check] = []
    ask = "give sync.offset_s (t_log - t_video, s) in drive.yaml, e.g. from a clapper or a start signal"
    # with the start of motion used, uncertainty_s is the (conservative) spread of the two
    # estimates; the estimate's own standard error is the start of motion's
    unc = sync.get("uncertainty_s")
    used_onset = sync.get("method") == "xcorr+onset" and sync.get("onset_uncertainty_s") is not None
    if used_onset:
        unc = sync["onset_uncertainty_s"]
    if sync.get("method") != "given" and unc is not None and unc > params.sync_uncertainty_s:
        found.append(Check(
            "sync_uncertain", "warning",
            f"clock offset {sync['offset_s']:.3f} s ± {unc:.3f} s (limit {params.sync_uncertainty_s:g} s); "
            f"a timing error of that size moves the slip figures",
            ask, figures={"uncertainty_s": unc}))
    a, b = sync.get("slip_fit_offset_s"), sync.get("onset_offset_s")
    figs = f" (slip fit {a:.3f} s, start of motion {b:.3f} s)" if a is not None and b is not None else ""
    if sync.get("warning"):
        found.append(Check(
            "sync_candidates_disagree", "warning",
            f"the offset estimates disagree{figs}: {sync['warning']}",
            ask, figures={"slip_fit_offset_s": a, "onset_offset_s": b}))
    elif used_onset and a is not None and b is not None:
        found.append(Check(
            "sync_candidates_disagree", "info",
            f"the slip fit and the start of motion disagree by {abs(b - a):.3f} s{figs}, within the "
            f"time the body needs to catch up with spinning wheels: the start of motion is used "
            f"(± {sync['onset_uncertainty_s']:.4f} s); uncertainty_s reports the spread",
            "nothing, unless the drive started with the wheels lifted or the robot pushed; then "
            + ask, figures={"slip_fit_offset_s": a, "onset_offset_s": b}))
    if tracked_extent_m is not None and wheel_distance_m and wheel_distance_m > 0.05:
        frac = tracked_extent_m / wheel_distance_m
        if frac < params.static_fraction:
            found.append(Check(
                "marker_static", "warning",
                f"the tracked point stays within {tracked_extent_m:.3f} m of its start while the "
                f"wheels turn {wheel_distance_m:.3f} m ({100 * frac:.0f} %; limit "
                f"{100 * params.static_fraction:.0f} %): it is on the floor, not the robot",
                RECLICK, figures={"tracked_extent_m": tracked_extent_m,
                                  "wheel_distance_m": wheel_distance_m}))
    return found


def trajectory_checks(v_mps: np.ndarray, a_mps2: np.ndarray, t_s: np.ndarray, robot: Mapping | None,
                      params: CheckParams = CheckParams()) -> tuple[dict, list[Check]]:
    """Speed and acceleration against the robot's limits (``max_speed_mps``, ``max_accel_mps2``).

    ``max_accel_mps2`` defaults to ``mu_longitudinal * g`` (four driven wheels at the friction
    limit). Returns ``(summary, checks)``; the summary has ``max_speed_mps``,
    ``max_accel_mps2`` and the limits used.
    """
    robot = robot or {}
    v, a, t = (np.asarray(x, float) for x in (v_mps, a_mps2, t_s))
    found: list[Check] = []
    iv = int(np.nanargmax(np.abs(v))) if v.size else None
    ia = int(np.nanargmax(np.abs(a))) if a.size else None
    v_max = float(abs(v[iv])) if iv is not None else None
    a_max = float(abs(a[ia])) if ia is not None else None
    v_lim = robot.get("max_speed_mps")
    a_lim = robot.get("max_accel_mps2")
    if a_lim is None and robot.get("mu_longitudinal") is not None:
        a_lim = float(robot["mu_longitudinal"]) * G_MPS2
    summary = {"max_speed_mps": v_max, "max_accel_mps2": a_max, "speed_limit_mps": v_lim,
               "accel_limit_mps2": a_lim}
    scale_hint = ("check calibration.world_points (metres, same order as image_points) and the "
                  "click (track.json's checks)")
    if v_max is not None and v_lim and v_max > v_lim * (1 + params.speed_margin):
        found.append(Check(
            "speed_beyond_limit", "error",
            f"tracked speed {v_max:.2f} m/s at t = {t[iv]:.2f} s, {v_max / v_lim:.1f}× the "
            f"robot's top speed {v_lim:g} m/s", scale_hint,
            figures={"max_speed_mps": v_max, "limit_mps": v_lim, "t_s": float(t[iv])}))
    if a_max is not None and a_lim and a_max > a_lim * (1 + params.accel_margin):
        found.append(Check(
            "acceleration_beyond_limit", "warning",
            f"tracked acceleration {a_max:.1f} m/s² at t = {t[ia]:.2f} s, {a_max / a_lim:.1f}× "
            f"the robot's limit {a_lim:.1f} m/s²", scale_hint + "; lost frames and jumps",
            figures={"max_accel_mps2": a_max, "limit_mps2": a_lim, "t_s": float(t[ia])}))
    return summary, found


def slip_checks(slip_ratio: np.ndarray, v_track_mps: np.ndarray, v_cmd_mps: np.ndarray,
                phase: np.ndarray, params: CheckParams = CheckParams()) -> tuple[dict, list[Check]]:
    """A cruise slip that is constant with a speed gain far from 1: a scale error, not slip.

    On a level floor a robot cruising at constant speed slips little and unevenly; a slip ratio
    that stays at -17 % (body faster than its wheels) or +19 % through the whole cruise, with the
    tracked speed a constant fraction of the wheels' (``speed_gain`` = mean v_track / mean v_cmd),
    is what a calibration scale or wheel radius off by that fraction gives. Returns
    ``(summary, checks)``; the summary has ``cruise_speed_gain``, ``cruise_slip_mean`` and
    ``cruise_slip_std``.
    """
    cruise = np.asarray(phase) == "cruise"
    summary = {"cruise_speed_gain": None, "cruise_slip_mean": None, "cruise_slip_std": None}
    if cruise.sum() < 5:
        return summary, []
    s = np.asarray(slip_ratio, float)[cruise]
    s = s[np.isfinite(s)]                 # a turn on the spot has no ratio
    if s.size < 5:
        return summary, []
    gain = float(np.mean(np.abs(np.asarray(v_track_mps, float)[cruise]))
                 / max(np.mean(np.abs(np.asarray(v_cmd_mps, float)[cruise])), 1e-12))
    mean, std = float(np.mean(s)), float(np.std(s))
    summary.update(cruise_speed_gain=gain, cruise_slip_mean=mean, cruise_slip_std=std)
    found = []
    if (abs(mean) > params.cruise_slip and std < params.cruise_slip_spread * abs(mean)
            and abs(gain - 1) > params.speed_gain_tolerance):
        found.append(Check(
            "cruise_slip_constant", "warning",
            f"cruise slip ratio {100 * mean:+.1f} % ± {100 * std:.1f} % (std) throughout the cruise, "
            f"tracked speed {gain:.3f}× the wheels': a scale or radius error of {100 * (gain - 1):+.0f} %, "
            f"not slip" + (" (the body cannot outrun its wheels while cruising)" if mean < 0 else ""),
            "check the calibration scale or the wheel radius (calibration.world_points are metres; "
            "robots.<robot>.wheel_radius_m in config/config.yaml)",
            figures={"cruise_speed_gain": gain, "cruise_slip_mean": mean, "cruise_slip_std": std}))
    return summary, found


# The body must travel this far before the wheels' distance is compared with it (tracking jitter
# at rest is millimetres); below WHEEL_FRACTION of the body's travel the wheels did not turn.
WHEEL_CHECK_MIN_TRAVEL_M = 0.1
WHEEL_FRACTION = 0.1


def wheel_direction_checks(s_track_m: float, s_cmd_m: float) -> list[Check]:
    """Wheels that contradict the tracked motion: still while the body travels, or backwards.

    ``s_track_m`` is the tracked path length (never negative), ``s_cmd_m`` the wheels' signed
    commanded distance over the same span. A slip ratio computed from either is nonsense, so both
    are ``error`` checks.
    """
    found: list[Check] = []
    if not (np.isfinite(s_track_m) and np.isfinite(s_cmd_m)) or s_track_m < WHEEL_CHECK_MIN_TRAVEL_M:
        return found
    figures = {"s_track_m": float(s_track_m), "s_cmd_m": float(s_cmd_m)}
    if s_cmd_m < -WHEEL_FRACTION * s_track_m:
        found.append(Check(
            "wheels_backwards", "error",
            f"the wheels turn {s_cmd_m:.3f} m (backwards) while the tracked marker travels "
            f"{s_track_m:.3f} m; the slip figures are meaningless",
            "wheel angles are positive forward: negate the wheel columns (or fix the joint "
            "mapping wheels.joints); a robot driven backwards is outside the slip model",
            figures=figures))
    elif abs(s_cmd_m) < WHEEL_FRACTION * s_track_m:
        found.append(Check(
            "wheels_static", "error",
            f"the wheels turn {s_cmd_m:.3f} m while the tracked marker travels {s_track_m:.3f} m "
            f"(less than {100 * WHEEL_FRACTION:.0f} %); the slip figures are meaningless",
            "check that wheels.csv (or the bag topic) is this drive's log, its columns and units "
            "(rad, or ticks with encoder.ticks_per_rev), and sync.offset_s if given",
            figures=figures))
    return found
