"""Slip between wheel-commanded and tracked motion, per phase (slip.csv, slip.json).

Everything is evaluated on the trajectory's time samples (log clock) inside the span the video
and the log share, ``[t_start, T]``:

* ``s_track_m``: the tracked path length from ``t_start``: the trajectory's ``s_m``
  (docs/formats.md, "Definitions": the path length on the smoothed positions, the one definition compare.py and the
  distance plot use too) minus its value at the first shared sample;
* ``s_cmd_m``: the commanded displacement (``commanded.csv``, cubic-spline interpolated) minus its
  value at ``t_start``;
* ``v_track_mps``: the tracked speed; ``v_cmd_mps``: the commanded speed (linear interpolation of
  ``commanded.csv``);
* ``slip_ratio = (|v_cmd| - v_track) / max(|v_cmd|, v_track)``, 0 where both are below
  ``rest_speed_mps`` (docs/formats.md, "Definitions"; ``|v_cmd|`` so that reversing drives keep the sign rule:
  positive when the wheels run ahead, negative when the body runs ahead);
* ``phase``: see :func:`classify_phases`.

``slip.json`` holds ``displacement_difference_pct = 100 (s_cmd(T) - s_track(T)) / s_track(T)``,
``velocity_difference_pct = 100 (mean |v_cmd| - mean v_track) / mean v_track`` over the
``cruise`` samples, the span used, and per phase its ``duration_s``, ``mean_slip_ratio`` and
``displacement_difference_m`` (the phase's share of ``s_cmd(T) - s_track(T)``; the four add
up to the total).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from scipy.interpolate import CubicSpline

from pipeline.cli import run_stage, stage_parser
from pipeline.config import params_from_section
from pipeline.errors import PipelineError
from pipeline.wheels import rate_of

log = logging.getLogger("slipstudy")

PHASES = ("rest", "accelerate", "cruise", "brake")
SLIP_COLUMNS = ["t_s", "s_track_m", "s_cmd_m", "v_track_mps", "v_cmd_mps", "slip_ratio", "phase"]


@dataclass(frozen=True)
class SlipParams:
    """Tunables of the slip stage (config ``slip:`` section)."""

    rest_speed_mps: float = 0.02     # both speeds below this: rest, slip ratio 0
    cruise_accel_mps2: float = 0.08  # |d|v_cmd|/dt| below this while moving: cruise
    min_phase_s: float = 0.2         # shorter phase segments are merged into a neighbour
    accel_window_s: float = 0.2      # window of the local fit giving d|v_cmd|/dt
    track_accel_window_s: float = 0.5  # window of the local fit giving dv_track/dt

    @staticmethod
    def from_config(params: Mapping) -> "SlipParams":
        return params_from_section(SlipParams, params.get("slip"))


# --------------------------------------------------------------------------------------------
# Phases


def _segments(labels: Sequence[str]) -> list[list]:
    """Runs of equal labels as ``[label, first_index, last_index_exclusive]``."""
    out: list[list] = []
    for i, lab in enumerate(labels):
        if out and out[-1][0] == lab:
            out[-1][2] = i + 1
        else:
            out.append([lab, i, i + 1])
    return out


def _segment_duration(seg, t: np.ndarray) -> float:
    end = t[seg[2]] if seg[2] < t.size else t[-1]
    return float(end - t[seg[1]])


def classify_phases(t_s: np.ndarray, v_cmd_mps: np.ndarray, dv_cmd_mps2: np.ndarray,
                    v_track_mps: np.ndarray, params: SlipParams = SlipParams(),
                    dv_track_mps2: np.ndarray | None = None) -> np.ndarray:
    """Label each sample ``rest``, ``accelerate``, ``cruise`` or ``brake``.

    ``cruise`` is where *both* speeds are steady: the body has caught up with the wheels. The
    rule:

    1. ``rest`` where ``|v_cmd|`` and ``v_track`` are both below ``rest_speed_mps``;
    2. otherwise, from the rate of the commanded speed magnitude ``d|v_cmd|/dt``:
       ``accelerate`` above ``+cruise_accel_mps2``, ``brake`` below ``-cruise_accel_mps2``,
       ``cruise`` in between;
    3. a sample still ``cruise`` whose tracked speed is changing, ``dv_track/dt`` above
       ``+cruise_accel_mps2`` (below ``-cruise_accel_mps2``), becomes ``accelerate``
       (``brake``): the body still catching up after a spin-up, or sliding on after the wheels
       have stopped (without ``dv_track_mps2`` this step is skipped);
    4. against flicker, the shortest segment lasting less than ``min_phase_s`` is merged into
       its neighbours (both, when they carry the same label, else the longer one), repeatedly,
       until every segment lasts at least ``min_phase_s`` (or one segment is left).

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Sample times (s), increasing.
    v_cmd_mps, dv_cmd_mps2 : ndarray, shape (n,)
        Commanded speed (m/s, signed) and the rate of its magnitude (m/s^2).
    v_track_mps : ndarray, shape (n,)
        Tracked speed (m/s).

    Returns
    -------
    ndarray of str, shape (n,)
    """
    t = np.asarray(t_s, dtype=float)
    vc = np.abs(np.asarray(v_cmd_mps, dtype=float))
    dv = np.asarray(dv_cmd_mps2, dtype=float)
    vt = np.asarray(v_track_mps, dtype=float)
    labels = np.where(dv > params.cruise_accel_mps2, "accelerate",
                      np.where(dv < -params.cruise_accel_mps2, "brake", "cruise")).astype(object)
    if dv_track_mps2 is not None:
        dvt = np.asarray(dv_track_mps2, dtype=float)
        steady_cmd = labels == "cruise"
        labels[steady_cmd & (dvt > params.cruise_accel_mps2)] = "accelerate"
        labels[steady_cmd & (dvt < -params.cruise_accel_mps2)] = "brake"
    labels[(vc < params.rest_speed_mps) & ~(vt >= params.rest_speed_mps)] = "rest"
    segs = _segments(list(labels))
    while len(segs) > 1:
        durations = [_segment_duration(s, t) for s in segs]
        k = int(np.argmin(durations))
        if durations[k] >= params.min_phase_s:
            break
        left = segs[k - 1] if k > 0 else None
        right = segs[k + 1] if k + 1 < len(segs) else None
        if left is not None and right is not None and left[0] == right[0]:
            left[2] = right[2]
            del segs[k:k + 2]
            continue
        if right is None or (left is not None
                             and durations[k - 1] >= durations[k + 1]):
            left[2] = segs[k][2]
        else:
            right[1] = segs[k][1]
        del segs[k]
    out = np.empty(t.size, dtype=object)
    for lab, a, b in segs:
        out[a:b] = lab
    return out


def phase_intervals(slip: pd.DataFrame) -> list[tuple[str, float, float]]:
    """The phases of a ``slip.csv`` table as ``[(phase, t_start_s, t_end_s), ...]``.

    A segment ends where the next begins (the last one at the last sample), so the intervals
    tile the shared span without gaps; the model fit places its torque knots inside them.
    """
    t = slip["t_s"].to_numpy(dtype=float)
    out = []
    for lab, a, b in _segments(list(slip["phase"].astype(str))):
        end = t[b] if b < t.size else t[-1]
        out.append((lab, float(t[a]), float(end)))
    return out


# --------------------------------------------------------------------------------------------
# Slip table and summary


def slip_ratio(v_cmd_mps: np.ndarray, v_track_mps: np.ndarray, rest_speed_mps: float) -> np.ndarray:
    """``(|v_cmd| - v_track) / max(|v_cmd|, v_track)``, 0 where both are below ``rest_speed_mps``."""
    vc = np.abs(np.asarray(v_cmd_mps, dtype=float))
    vt = np.abs(np.asarray(v_track_mps, dtype=float))
    den = np.maximum(vc, vt)
    moving = den >= rest_speed_mps
    return np.where(moving, (vc - vt) / np.where(moving, den, 1.0), 0.0)


def along_path_commanded(trajectory: pd.DataFrame, commanded: pd.DataFrame,
                         params: SlipParams) -> np.ndarray | None:
    """The commanded velocity's component along the measured path, at the trajectory's samples.

    For a robot that can drive sideways (``commanded.csv`` ``vy_cmd_mps`` not all 0: mecanum)
    and a motion source with a heading (``trajectory.csv`` ``yaw_rad``): the commanded body
    velocity turned into the world at the measured heading, projected on the measured direction
    of travel (where the body moves faster than ``rest_speed_mps``; elsewhere the commanded
    speed). Slip is then measured on the velocity vector: a body that drifts off the commanded
    direction is slower *along its path* than the wheels drive it. ``None`` for a robot that
    only drives ahead or a source without a heading (the commanded speed is used as it is).
    """
    need = ("vx_cmd_mps", "vy_cmd_mps")
    if "yaw_rad" not in trajectory.columns or not all(c in commanded.columns for c in need):
        return None
    if not np.any(commanded["vy_cmd_mps"].to_numpy(float) != 0.0):
        return None
    t = trajectory["t_s"].to_numpy(float)
    t_log = commanded["t_s"].to_numpy(float)
    vx_b = np.interp(t, t_log, commanded["vx_cmd_mps"].to_numpy(float))
    vy_b = np.interp(t, t_log, commanded["vy_cmd_mps"].to_numpy(float))
    yaw = trajectory["yaw_rad"].to_numpy(float)
    c, s_ = np.cos(yaw), np.sin(yaw)
    vx_w, vy_w = c * vx_b - s_ * vy_b, s_ * vx_b + c * vy_b
    mx = rate_of(t, trajectory["x_m"].to_numpy(float), window_s=params.accel_window_s)
    my = rate_of(t, trajectory["y_m"].to_numpy(float), window_s=params.accel_window_s)
    speed = np.hypot(mx, my)
    moving = speed > params.rest_speed_mps
    out = np.hypot(vx_w, vy_w)
    with np.errstate(invalid="ignore", divide="ignore"):
        proj = (vx_w * mx + vy_w * my) / speed
    out[moving] = proj[moving]
    return out


TURN_ON_SPOT_RADS = 0.1   # commanded yaw rate of a turn on the spot (no translation): no ratio


def slip_table(trajectory: pd.DataFrame, commanded: pd.DataFrame,
               params: SlipParams = SlipParams(), *, drive: str | None = None) -> pd.DataFrame:
    """Tracked and commanded motion side by side on the trajectory's samples (slip.csv).

    Parameters
    ----------
    trajectory : DataFrame
        ``trajectory.csv``: ``t_s`` (log clock), ``s_m``, ``v_mps`` (other columns unused).
    commanded : DataFrame
        ``commanded.csv``: ``t_s``, ``s_cmd_m``, ``v_cmd_mps``.
    params : SlipParams

    Returns
    -------
    DataFrame
        ``t_s, s_track_m, s_cmd_m, v_track_mps, v_cmd_mps, slip_ratio, phase``, one row per
        trajectory sample inside the shared span.

    Raises
    ------
    PipelineError
        When video and log share fewer than two samples.
    """
    t_traj = trajectory["t_s"].to_numpy(dtype=float)
    t_log = commanded["t_s"].to_numpy(dtype=float)
    inside = (t_traj >= t_log[0]) & (t_traj <= t_log[-1])
    if inside.sum() < 2:
        raise PipelineError(
            f"the trajectory ({t_traj.min() if t_traj.size else float('nan'):.3f} .. "
            f"{t_traj.max() if t_traj.size else float('nan'):.3f} s on the log clock) and the "
            f"wheel log ({t_log[0]:.3f} .. {t_log[-1]:.3f} s) share fewer than two samples; "
            f"check sync.offset_s", drive=drive, key="t_s")
    tr = trajectory.loc[inside]
    t = tr["t_s"].to_numpy(dtype=float)
    v_track = tr["v_mps"].to_numpy(dtype=float)
    s_spline = CubicSpline(t_log, commanded["s_cmd_m"].to_numpy(dtype=float))
    v_log = commanded["v_cmd_mps"].to_numpy(dtype=float)
    v_cmd = np.interp(t, t_log, v_log)
    s_track = tr["s_m"].to_numpy(dtype=float)
    s_cmd = s_spline(t)
    along = along_path_commanded(tr, commanded, params)
    if along is not None:       # a sideways-driving robot with a measured heading
        v_cmd = along
        s_cmd = np.concatenate([[0.0], np.cumsum(0.5 * (along[1:] + along[:-1]) * np.diff(t))])
    # rate of the commanded speed magnitude, on the log grid, for the phase rule
    dv_log = rate_of(t_log, np.abs(v_log), window_s=params.accel_window_s)
    dv_cmd = np.interp(t, t_log, dv_log)
    # rate of the tracked speed (over a longer window: the tracked speed is the noisier one)
    dv_track = rate_of(t, v_track, window_s=params.track_accel_window_s)
    phase = classify_phases(t, v_cmd, dv_cmd, v_track, params, dv_track_mps2=dv_track)
    ratio = slip_ratio(v_cmd, v_track, params.rest_speed_mps)
    if along is not None and "omega_cmd_rads" in commanded.columns:
        # a turn on the spot commands no translation: the tracked point's few cm/s (off the
        # turn's centre) made the ratio +-1 there; it is not measured (NaN), not a slip of 100 %
        omega = np.interp(t, t_log, np.abs(commanded["omega_cmd_rads"].to_numpy(dtype=float)))
        ratio = np.where((np.abs(v_cmd) < params.rest_speed_mps) & (omega >= TURN_ON_SPOT_RADS),
                         np.nan, ratio)
    return pd.DataFrame({
        "t_s": t,
        "s_track_m": s_track - s_track[0],
        "s_cmd_m": s_cmd - s_cmd[0],
        "v_track_mps": v_track,
        "v_cmd_mps": v_cmd,
        "slip_ratio": ratio,
        "phase": phase.astype(str),
    })


def _pct(num: float, den: float) -> float | None:
    return None if den == 0 or not np.isfinite(den) else float(100.0 * num / den)


def slip_summary(slip: pd.DataFrame) -> dict:
    """The headline figures of a slip table (slip.json).

    Returns
    -------
    dict
        ``displacement_difference_pct``, ``velocity_difference_pct`` (over ``cruise``; None
        without cruise), ``t_start_s``, ``t_end_s`` (T), ``span_s``, ``s_track_m`` and
        ``s_cmd_m`` at T, ``phases: {phase: {duration_s, mean_slip_ratio,
        displacement_difference_m, n_samples}}`` for all four phases, and ``phase_intervals``.
    """
    t = slip["t_s"].to_numpy(dtype=float)
    s_track = slip["s_track_m"].to_numpy(dtype=float)
    s_cmd = np.abs(slip["s_cmd_m"].to_numpy(dtype=float))
    vc = np.abs(slip["v_cmd_mps"].to_numpy(dtype=float))
    vt = slip["v_track_mps"].to_numpy(dtype=float)
    labels = slip["phase"].astype(str).to_numpy()
    cruise = labels == "cruise"
    velocity_pct = (_pct(vc[cruise].mean() - vt[cruise].mean(), vt[cruise].mean())
                    if cruise.any() else None)
    phases = {p: {"duration_s": 0.0, "mean_slip_ratio": None, "displacement_difference_m": 0.0,
                  "n_samples": 0} for p in PHASES}
    index_of = {float(v): i for i, v in enumerate(t)}
    for lab, t0, t1 in phase_intervals(slip):
        i0, i1 = index_of[t0], index_of[t1]
        entry = phases.setdefault(lab, {"duration_s": 0.0, "mean_slip_ratio": None,
                                        "displacement_difference_m": 0.0, "n_samples": 0})
        entry["duration_s"] += t1 - t0
        entry["displacement_difference_m"] += float((s_cmd[i1] - s_cmd[i0])
                                                    - (s_track[i1] - s_track[i0]))
    ratios = slip["slip_ratio"].to_numpy(dtype=float)
    for p, entry in phases.items():
        sel = labels == p
        entry["n_samples"] = int(sel.sum())
        measured = sel & np.isfinite(ratios)
        entry["mean_slip_ratio"] = float(ratios[measured].mean()) if measured.any() else None
    return {
        "displacement_difference_pct": _pct(s_cmd[-1] - s_track[-1], s_track[-1]),
        "velocity_difference_pct": velocity_pct,
        "t_start_s": float(t[0]),
        "t_end_s": float(t[-1]),
        "span_s": float(t[-1] - t[0]),
        "s_track_m": float(s_track[-1]),
        "s_cmd_m": float(s_cmd[-1]),
        "phases": phases,
        "phase_intervals": [{"phase": p, "t_start_s": a, "t_end_s": b}
                            for p, a, b in phase_intervals(slip)],
    }


UNCERTAIN_KEYS = ("displacement_difference_pct", "velocity_difference_pct")


def slip_uncertainty(trajectory: pd.DataFrame, commanded: pd.DataFrame, params: SlipParams, *,
                     sync_uncertainty_s: float | None, scale_rel_uncertainty: float | None,
                     drive: str | None = None) -> dict:
    """Standard uncertainties of the headline slip figures from the sync and the calibration scale.

    Each source is propagated by recomputing the figures with the trajectory shifted in time by
    ``± sync_uncertainty_s`` and with its lengths and speeds scaled by ``1 ± scale_rel_uncertainty``
    (half the difference of the two); ``total`` adds the two in quadrature.

    Returns
    -------
    dict
        ``{key: {"sync": ..., "calibration_scale": ..., "total": ...}}`` for
        ``displacement_difference_pct`` and ``velocity_difference_pct`` (percentage points; None
        where a figure or a source is missing).
    """
    def figures(traj):
        try:
            return slip_summary(slip_table(traj, commanded, params, drive=drive))
        except PipelineError:
            return {}

    def spread(make):
        lo, hi = figures(make(-1.0)), figures(make(+1.0))
        return {k: (abs(hi[k] - lo[k]) / 2 if hi.get(k) is not None and lo.get(k) is not None else None)
                for k in UNCERTAIN_KEYS}

    sources = {}
    if sync_uncertainty_s:
        sources["sync"] = spread(lambda sign: trajectory.assign(
            t_s=trajectory["t_s"] + sign * sync_uncertainty_s))
    if scale_rel_uncertainty:
        sources["calibration_scale"] = spread(lambda sign: trajectory.assign(
            s_m=trajectory["s_m"] * (1 + sign * scale_rel_uncertainty),
            v_mps=trajectory["v_mps"] * (1 + sign * scale_rel_uncertainty)))
    out = {}
    for k in UNCERTAIN_KEYS:
        parts = {name: vals.get(k) for name, vals in sources.items()}
        known = [v for v in parts.values() if v is not None]
        out[k] = {"sync": parts.get("sync"), "calibration_scale": parts.get("calibration_scale"),
                  "total": float(np.hypot.reduce(known)) if known else None}
    return out


def _require(frame: pd.DataFrame, columns: Sequence[str], *, drive, file) -> None:
    for col in columns:
        if col not in frame.columns:
            raise PipelineError(f"missing column (expected {', '.join(columns)})", drive=drive,
                                file=file, key=col)


def main(argv: Sequence[str] | None = None) -> None:
    from pipeline.io import write_csv, write_json
    from pipeline.checks import CheckParams, checks_json, log_checks
    from pipeline.motion_checks import slip_checks, wheel_direction_checks

    parser = stage_parser(__doc__)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--commanded", required=True)
    parser.add_argument("--out-slip-csv", required=True)
    parser.add_argument("--out-slip-json", required=True)
    parser.add_argument("--sync", help="sync.json: its uncertainty_s is propagated into the figures")
    parser.add_argument("--track-json", help="track.json: its calibration scale uncertainty is "
                        "propagated into the figures")
    args = parser.parse_args(argv)
    params = SlipParams.from_config(args.params)
    trajectory = pd.read_csv(args.trajectory)
    commanded = pd.read_csv(args.commanded)
    _require(trajectory, ("t_s", "s_m", "v_mps"), drive=args.drive, file=args.trajectory)
    _require(commanded, ("t_s", "s_cmd_m", "v_cmd_mps"), drive=args.drive, file=args.commanded)
    try:
        table = slip_table(trajectory, commanded, params, drive=args.drive)
    except PipelineError as exc:
        raise exc.with_context(drive=args.drive, file=args.trajectory) from None
    summary = slip_summary(table)
    log.info("%s: displacement difference %.3f %%, velocity difference %s %%", args.drive,
             summary["displacement_difference_pct"] or float("nan"),
             summary["velocity_difference_pct"])
    from pipeline.io import read_json_object

    sync_unc = scale_unc = None
    if args.sync:
        sync = read_json_object(args.sync, drive=args.drive)
        # with the start of motion used, uncertainty_s is the spread of two estimates; the
        # estimate's own standard error is the start of motion's
        sync_unc = (sync.get("onset_uncertainty_s") if sync.get("method") == "xcorr+onset"
                    else sync.get("uncertainty_s"))
    if args.track_json:
        cal = read_json_object(args.track_json, drive=args.drive).get("calibration") or {}
        scale_unc = cal.get("scale_rel_uncertainty")
    summary["uncertainty"] = slip_uncertainty(trajectory, commanded, params,
                                              sync_uncertainty_s=sync_unc,
                                              scale_rel_uncertainty=scale_unc, drive=args.drive)
    summary["uncertainty_sources"] = {"sync_uncertainty_s": sync_unc,
                                      "calibration_scale_rel_uncertainty": scale_unc}
    checks_summary, found = slip_checks(table["slip_ratio"], table["v_track_mps"],
                                        table["v_cmd_mps"], table["phase"].astype(str),
                                        CheckParams.from_config(args.params.get("checks")))
    found += wheel_direction_checks(float(table["s_track_m"].iloc[-1]),
                                    float(table["s_cmd_m"].iloc[-1]))
    summary.update(checks_summary)
    summary["checks"] = checks_json(found)
    log_checks(log, found)
    write_csv(args.out_slip_csv, table)
    write_json(args.out_slip_json, summary)


if __name__ == "__main__":
    run_stage(main, stage="slip")
