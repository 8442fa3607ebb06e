"""Compare a synthetic drive's results with its ground truth (validation.json).

Truth comes from ``raw/<drive>/truth/`` (written by :mod:`pipeline.synth`): ``marker.csv``
(``frame, t_video_s, u_px, v_px, x_m, y_m`` and optionally ``visible_fraction``) and
``truth.json`` (``offset_s``, ``displacement_difference_pct``, ``velocity_difference_pct``, ...).

Figures (docs/formats.md, "Results"):

* ``track_rmse_px``: RMS distance between the pipeline's marker centre (``track.csv``) and the
  true one, over the frames where the marker is visible in truth and the tracker did not
  report ``lost``.
* ``position_rmse_m``: RMS distance between ``trajectory.csv`` (log clock) and the true marker
  position on the log clock (``t_video + truth offset_s``), linearly interpolated at the
  trajectory's times. It includes the effect of any clock-offset error; the extra
  ``position_rmse_frame_matched_m`` compares at the same video frames instead (recovered with
  the estimated offset), i.e. the position error alone.
* ``track_heading_rmse_deg`` (a tag, whose truth has ``yaw_rad``): RMS heading error of
  ``track.csv``'s ``yaw_rad`` over the same frames, degrees (and its maximum).
* ``sync_error_s`` = estimated ``offset_s`` - true ``offset_s``.
* ``displacement_difference_error_pct`` = estimated - true ``displacement_difference_pct``
  (percentage points); likewise ``velocity_difference_error_pct``.

A drive with a video *and* a motion source (motion capture) is validated against the motion
source, with or without truth (:mod:`pipeline.motion.reference`): ``reference: motion``,
``track_rmse_m`` (video track vs the capture, same instants) and ``sync_error_s`` (the video's
own sync with the wheel log minus the reference's), with the video -> motion clock offset
(``video_motion_offset_s``, its uncertainty), the rigid frame fit and the video's sync. With
truth as well, the truth figures above are added; the pipeline's sync is then the motion
source's, so its error against truth is ``reference_sync_error_s`` (truth ``motion_capture.
motion_offset_s``), and ``video_motion_offset_error_s`` checks the measured video -> motion
offset against the truth.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from pipeline.cli import run_stage, stage_parser
from pipeline.io import read_csv_table, read_json_object, write_json

TRACK_COLUMNS = ("frame", "u_px", "v_px", "lost")
MARKER_COLUMNS = ("frame", "t_video_s", "u_px", "v_px", "x_m", "y_m")
TRAJECTORY_COLUMNS = ("t_s", "x_m", "y_m")


@dataclass(frozen=True)
class ValidationParams:
    """Tunables of the comparison."""

    visible_min_fraction: float = 0.999   # truth marker counts as visible from this fraction on
    frame_match_tol_frac: float = 0.25    # frame matching tolerance, in frame periods


def _as_bool(series: pd.Series) -> np.ndarray:
    if series.dtype == bool:
        return series.to_numpy()
    text = series.astype(str).str.strip().str.lower()
    return text.isin(("true", "1", "1.0", "yes")).to_numpy()


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values ** 2))) if values.size else math.nan


def track_errors(track: pd.DataFrame, marker: pd.DataFrame,
                 params: ValidationParams = ValidationParams()) -> dict:
    """Pixel errors of the tracked marker centre against truth.

    Parameters
    ----------
    track : DataFrame
        ``track.csv``: ``frame, u_px, v_px, lost`` (others ignored).
    marker : DataFrame
        truth ``marker.csv``: ``frame, u_px, v_px`` (+ optional ``visible_fraction``).

    Returns
    -------
    dict
        ``track_rmse_px``, ``track_max_error_px``, ``track_frames_compared``,
        ``track_frames_visible``, ``track_lost_fraction_visible`` (visible frames the tracker
        reported lost) and ``track_reported_while_hidden`` (frames fully hidden in truth for
        which the tracker still reported a position).
    """
    m = marker[["frame", "u_px", "v_px"]].copy()
    m["vis"] = (marker["visible_fraction"].to_numpy() if "visible_fraction" in marker.columns
                else np.ones(len(marker)))
    t = pd.DataFrame({"frame": track["frame"].to_numpy(), "tu": pd.to_numeric(track["u_px"]),
                      "tv": pd.to_numeric(track["v_px"]), "lost": _as_bool(track["lost"])})
    j = m.merge(t, on="frame", how="inner")
    reported = ~j["lost"].to_numpy() & j["tu"].notna().to_numpy() & j["tv"].notna().to_numpy()
    visible = j["vis"].to_numpy() >= params.visible_min_fraction
    use = visible & reported
    err = np.hypot(j["tu"].to_numpy()[use] - j["u_px"].to_numpy()[use],
                   j["tv"].to_numpy()[use] - j["v_px"].to_numpy()[use])
    n_vis = int(visible.sum())
    out = {"track_rmse_px": _rms(err),
           "track_max_error_px": float(err.max()) if err.size else math.nan,
           "track_frames_compared": int(use.sum()), "track_frames_visible": n_vis,
           "track_lost_fraction_visible": float((visible & ~reported).sum() / n_vis) if n_vis else math.nan,
           "track_reported_while_hidden": int((reported & (j["vis"].to_numpy() <= 0.0)).sum())}
    if "yaw_rad" in track.columns and "yaw_rad" in marker.columns:   # a tag: its heading too
        y = marker[["frame", "yaw_rad"]].merge(
            pd.DataFrame({"frame": track["frame"].to_numpy(),
                          "ty": pd.to_numeric(track["yaw_rad"])}), on="frame", how="inner")
        y = y.set_index("frame").reindex(j["frame"])
        d = np.angle(np.exp(1j * (y["ty"].to_numpy()[use] - y["yaw_rad"].to_numpy()[use])))
        out["track_heading_rmse_deg"] = math.degrees(_rms(d))
        out["track_heading_max_error_deg"] = math.degrees(float(np.abs(d).max())) if d.size else math.nan
    return out


def position_errors(trajectory: pd.DataFrame, marker: pd.DataFrame, *, truth_offset_s: float,
                    estimated_offset_s: float | None,
                    params: ValidationParams = ValidationParams()) -> dict:
    """World-position errors of ``trajectory.csv`` against the true marker path.

    Parameters
    ----------
    trajectory : DataFrame
        ``t_s`` (log clock, s), ``x_m``, ``y_m``.
    marker : DataFrame
        truth ``t_video_s, x_m, y_m`` per frame.
    truth_offset_s, estimated_offset_s : float
        True and estimated ``t_log - t_video`` (s).

    Returns
    -------
    dict
        ``position_rmse_m`` and ``position_max_error_m`` (log clock, truth mapped with the true
        offset, interpolated at the trajectory's times inside the truth's span),
        ``position_samples``, and ``position_rmse_frame_matched_m`` (same video frames).
    """
    tt = marker["t_video_s"].to_numpy() + truth_offset_s
    ts = trajectory["t_s"].to_numpy(dtype=float)
    inside = (ts >= tt[0]) & (ts <= tt[-1]) & trajectory["x_m"].notna().to_numpy() \
        & trajectory["y_m"].notna().to_numpy()
    ex = trajectory["x_m"].to_numpy(float)[inside] - np.interp(ts[inside], tt, marker["x_m"].to_numpy())
    ey = trajectory["y_m"].to_numpy(float)[inside] - np.interp(ts[inside], tt, marker["y_m"].to_numpy())
    err = np.hypot(ex, ey)
    out = {"position_rmse_m": _rms(err), "position_max_error_m": float(err.max()) if err.size else math.nan,
           "position_samples": int(inside.sum()), "position_rmse_frame_matched_m": math.nan}
    if estimated_offset_s is not None and len(marker) > 1:
        tv = ts - estimated_offset_s
        period = float(np.median(np.diff(marker["t_video_s"].to_numpy())))
        idx = np.clip(np.searchsorted(marker["t_video_s"].to_numpy(), tv), 1, len(marker) - 1)
        tvm = marker["t_video_s"].to_numpy()
        near = np.where(np.abs(tvm[idx - 1] - tv) < np.abs(tvm[idx] - tv), idx - 1, idx)
        ok = (np.abs(tvm[near] - tv) <= params.frame_match_tol_frac * period) \
            & trajectory["x_m"].notna().to_numpy()
        e2 = np.hypot(trajectory["x_m"].to_numpy(float)[ok] - marker["x_m"].to_numpy()[near[ok]],
                      trajectory["y_m"].to_numpy(float)[ok] - marker["y_m"].to_numpy()[near[ok]])
        out["position_rmse_frame_matched_m"] = _rms(e2)
    return out


def _difference(estimated, true) -> float:
    if estimated is None or true is None:
        return math.nan
    return float(estimated) - float(true)


def validate(track: pd.DataFrame, trajectory: pd.DataFrame, sync: dict, slip: dict,
             marker: pd.DataFrame, truth: dict,
             params: ValidationParams = ValidationParams()) -> dict:
    """All ``validation.json`` figures of one drive (see the module docstring)."""
    out = {}
    out.update(track_errors(track, marker, params))
    out.update(position_errors(trajectory, marker, truth_offset_s=float(truth["offset_s"]),
                               estimated_offset_s=sync.get("offset_s"), params=params))
    out["sync_error_s"] = _difference(sync.get("offset_s"), truth["offset_s"])
    out["displacement_difference_error_pct"] = _difference(slip.get("displacement_difference_pct"),
                                                           truth.get("displacement_difference_pct"))
    out["velocity_difference_error_pct"] = _difference(slip.get("velocity_difference_pct"),
                                                       truth.get("velocity_difference_pct"))
    out["truth"] = {k: truth.get(k) for k in ("offset_s", "displacement_difference_pct",
                                               "velocity_difference_pct", "rolling_radius_m")}
    out["estimated"] = {"offset_s": sync.get("offset_s"),
                        "displacement_difference_pct": slip.get("displacement_difference_pct"),
                        "velocity_difference_pct": slip.get("velocity_difference_pct")}
    order = ["track_rmse_px", "position_rmse_m", "sync_error_s", "displacement_difference_error_pct"]
    return {**{k: out[k] for k in order}, **{k: v for k, v in out.items() if k not in order}}


def against_motion(video: pd.DataFrame, measured: pd.DataFrame, commanded: pd.DataFrame,
                   sync: dict, sync_params, *, drive: str | None = None) -> dict:
    """The video track measured against the motion source (module docstring).

    Parameters
    ----------
    video : DataFrame
        The video's measured motion (``t_source_s, x_m, y_m``: the track through the
        calibration, video clock).
    measured : DataFrame
        ``measured.csv`` of the motion source (its clock).
    commanded : DataFrame
        ``commanded.csv`` (``t_s, v_cmd_mps``, ``s_cmd_m``).
    sync : dict
        ``sync.json`` (the motion source's offset to the log clock).
    sync_params : pipeline.sync.SyncParams
        How the sync stage would have synchronised the video on its own.
    """
    from pipeline.errors import PipelineError
    from pipeline.motion.reference import align_video_to_motion
    from pipeline.sync import estimate_offset, tracked_speed

    p = sync_params
    speed = dict(window_s=p.smooth_window_s or 0.25, polyorder=p.smooth_polyorder,
                 max_gap_s=p.smooth_max_gap_s)
    tv, vv, xv, yv = tracked_speed(video, **speed)
    tm, vm, xm, ym = tracked_speed(measured, **speed)
    try:
        al = align_video_to_motion(tv, xv, yv, tm, xm, ym, v_video_mps=vv, v_motion_mps=vm,
                                   max_offset_s=p.max_offset_s)
    except ValueError as exc:
        raise PipelineError(f"the video track cannot be measured against the motion source: "
                            f"{exc}", drive=drive, key="t_source_s") from None
    out = {"reference": "motion", "track_rmse_m": al.track_rmse_m, "sync_error_s": math.nan,
           "video_motion_offset_s": al.offset_s,
           "video_motion_offset_uncertainty_s": al.uncertainty_s,
           "video_motion_coarse_offset_s": al.coarse_offset_s,
           "track_max_error_m": al.track_max_error_m, "track_samples_compared": al.samples,
           "video_frame_rotation_deg": al.rotation_deg, "video_frame_shift_m": list(al.shift_m),
           "reference_offset_s": None, "video_sync": None}
    if sync.get("offset_s") is None:
        return out
    reference = al.offset_s + float(sync["offset_s"])      # video -> motion -> log
    out["reference_offset_s"] = reference
    try:          # the video on its own, as the sync stage would have synchronised it
        own = estimate_offset(
            tv, vv, commanded["t_s"].to_numpy(float), commanded["v_cmd_mps"].to_numpy(float),
            s_cmd_m=(commanded["s_cmd_m"].to_numpy(float) if "s_cmd_m" in commanded.columns
                     else None), max_offset_s=p.max_offset_s,
            motion_threshold_mps=p.motion_threshold_mps, min_correlation=p.min_correlation,
            coarse_step_s=p.coarse_step_s, refine_range_s=p.refine_range_s,
            smooth_window_s=p.smooth_window_s, smooth_polyorder=p.smooth_polyorder,
            x_m=xv, y_m=yv, onset_reach_wheels_m=p.onset_reach_wheels_m,
            onset_max_rise_s=p.onset_max_rise_s, onset_reach_body_m=p.onset_reach_body_m,
            edge_tolerance_s=p.edge_tolerance_s, drive=drive)
    except PipelineError as exc:
        out["video_sync"] = {"error": str(exc)}
        return out
    out["video_sync"] = {"offset_s": own.offset_s, "method": own.method,
                         "uncertainty_s": own.uncertainty_s}
    out["sync_error_s"] = own.offset_s - reference
    return out


def main(argv: Sequence[str] | None = None) -> None:
    from pipeline.sync import SyncParams

    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--truth", help="the truth/ folder of a synthetic drive")
    parser.add_argument("--track", required=True)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--sync", required=True)
    parser.add_argument("--slip-json", required=True)
    parser.add_argument("--measured", help="measured.csv of the motion source (with a video)")
    parser.add_argument("--commanded", help="commanded.csv (with --measured)")
    parser.add_argument("--out-validation", required=True)
    args = parser.parse_args(argv)
    d = args.drive
    if not args.truth and not args.measured:
        parser.error("give --truth, --measured (a motion source beside the video) or both")
    if bool(args.measured) != bool(args.commanded):
        parser.error("--measured and --commanded go together")
    p = args.params.get("validate", {}) if isinstance(args.params, dict) else {}
    params = ValidationParams(**{k: v for k, v in p.items() if k in ValidationParams.__dataclass_fields__})
    differences = ("displacement_difference_pct", "velocity_difference_pct")
    track = read_csv_table(args.track, columns=TRACK_COLUMNS, drive=d)
    trajectory = read_csv_table(args.trajectory, columns=TRAJECTORY_COLUMNS, drive=d)
    sync = read_json_object(args.sync, keys=("offset_s",), numbers_or_null=("offset_s",), drive=d)
    slip = read_json_object(args.slip_json, keys=("displacement_difference_pct",),
                            numbers_or_null=differences, drive=d)
    out = {}
    if args.measured:
        from pipeline.io import read_yaml_object
        from pipeline.motion.video import measured_from_track

        meta = read_yaml_object(args.meta, drive=d)
        video = measured_from_track(track.assign(lost=_as_bool(track["lost"])), meta, drive=d,
                                    file=args.meta)
        measured = read_csv_table(args.measured, columns=("t_source_s", "x_m", "y_m"), drive=d)
        commanded = read_csv_table(args.commanded, columns=("t_s", "v_cmd_mps"), drive=d)
        out = against_motion(video, measured, commanded, sync, SyncParams.from_config(args.params),
                             drive=d)
    if args.truth:
        truth_dir = Path(args.truth)
        marker = read_csv_table(truth_dir / "marker.csv", columns=MARKER_COLUMNS, drive=d)
        truth = read_json_object(truth_dir / "truth.json", keys=("displacement_difference_pct",),
                                 numbers=("offset_s",), numbers_or_null=differences, drive=d)
        # with a motion source, the video frames sit on the log clock through the capture
        video_sync = sync if not args.measured else dict(sync, offset_s=out["reference_offset_s"])
        against_truth = validate(track, trajectory, video_sync, slip, marker, truth, params)
        capture = truth.get("motion_capture") if isinstance(truth.get("motion_capture"), dict) else None
        if args.measured:
            # the pipeline's sync is the motion source's: its truth is the capture's offset
            sync_truth = capture.get("motion_offset_s") if capture else None
            against_truth["reference_sync_error_s"] = _difference(sync.get("offset_s"), sync_truth)
            own = (out.get("video_sync") or {}).get("offset_s")
            against_truth["video_sync_error_truth_s"] = _difference(own, truth["offset_s"])
            against_truth["reference_video_sync_error_truth_s"] = against_truth["sync_error_s"]
            against_truth["video_motion_offset_error_s"] = _difference(
                out["video_motion_offset_s"], capture.get("video_motion_offset_s") if capture else None)
            del against_truth["sync_error_s"]       # the top-level one is the video's (above)
            against_truth["estimated"]["offset_s"] = sync.get("offset_s")
        out.update(against_truth)
    write_json(args.out_validation, out)


if __name__ == "__main__":
    run_stage(main, stage="validate")
