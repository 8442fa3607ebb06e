"""Compare a synthetic drive's results with its ground truth (validation.json).

Truth comes from ``raw/<drive>/truth/`` (written by :mod:`pipeline.synth`): ``marker.csv``
(``frame, t_video_s, u_px, v_px, x_m, y_m`` and optionally ``visible_fraction``) and
``truth.json`` (``offset_s``, ``displacement_difference_pct``, ``velocity_difference_pct``, ...).

Figures (SPEC section 3):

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


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--truth", required=True)
    parser.add_argument("--track", required=True)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--sync", required=True)
    parser.add_argument("--slip-json", required=True)
    parser.add_argument("--out-validation", required=True)
    args = parser.parse_args(argv)
    d = args.drive
    truth_dir = Path(args.truth)
    p = args.params.get("validate", {}) if isinstance(args.params, dict) else {}
    params = ValidationParams(**{k: v for k, v in p.items() if k in ValidationParams.__dataclass_fields__})
    marker = read_csv_table(truth_dir / "marker.csv", columns=MARKER_COLUMNS, drive=d)
    differences = ("displacement_difference_pct", "velocity_difference_pct")
    truth = read_json_object(truth_dir / "truth.json", keys=("displacement_difference_pct",),
                             numbers=("offset_s",), numbers_or_null=differences, drive=d)
    track = read_csv_table(args.track, columns=TRACK_COLUMNS, drive=d)
    trajectory = read_csv_table(args.trajectory, columns=TRAJECTORY_COLUMNS, drive=d)
    sync = read_json_object(args.sync, keys=("offset_s",), numbers_or_null=("offset_s",), drive=d)
    slip = read_json_object(args.slip_json, keys=("displacement_difference_pct",),
                            numbers_or_null=differences, drive=d)
    write_json(args.out_validation, validate(track, trajectory, sync, slip, marker, truth, params))


if __name__ == "__main__":
    run_stage(main, stage="validate")
