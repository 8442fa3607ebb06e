"""The sync stage's command line (``python -m pipeline.sync``)."""
from __future__ import annotations

import logging
from dataclasses import replace
from typing import Sequence

import numpy as np

from pipeline.cli import stage_parser
from pipeline.errors import PipelineError
from pipeline.sync.decide import decide_by_twist, estimate_offset
from pipeline.sync.params import SyncParams, sync_from_meta
from pipeline.sync.speed import tracked_speed
from pipeline.sync.twist import twist_component_offsets, vector_offset

log = logging.getLogger("slipstudy")

WHEEL_COLUMNS = ("FL_m", "FR_m", "RL_m", "RR_m")


def is_motion_capture(meta_path, meta) -> bool:
    """The drive's measured motion is motion capture (``motion.csv`` beside ``drive.yaml``, or
    ``motion.topic``), not a tracked video."""
    from pathlib import Path

    from pipeline.drives import MOTION_NAME

    motion = meta.get("motion") if isinstance(meta, dict) else None
    return (Path(meta_path).parent / MOTION_NAME).is_file() or bool(
        isinstance(motion, dict) and motion.get("topic"))


def turn_lever_m(commanded) -> float | None:
    """Wheel travel per radian of commanded yaw (m/rad) in ``commanded.csv``: the lever the
    wheels' kinematics turned into ``omega_cmd_rads`` (``l + w`` of a mecanum robot, half the
    track of a skid-steer one), the least-squares ratio of the wheels' differential travel
    ``(-FL + FR - RL + RR) / 4`` to the integrated yaw rate; None without those columns or
    without any turn."""
    if "omega_cmd_rads" not in commanded.columns or not all(c in commanded.columns
                                                             for c in WHEEL_COLUMNS):
        return None
    t = commanded["t_s"].to_numpy(float)
    w = commanded[list(WHEEL_COLUMNS)].to_numpy(float)
    turn = np.diff((-w[:, 0] + w[:, 1] - w[:, 2] + w[:, 3]) / 4.0)
    om = commanded["omega_cmd_rads"].to_numpy(float)
    dyaw = 0.5 * (om[1:] + om[:-1]) * np.diff(t)
    ok = np.isfinite(turn) & np.isfinite(dyaw)
    den = float(np.dot(dyaw[ok], dyaw[ok]))
    if den <= 1e-12:
        return None
    lever = float(np.dot(turn[ok], dyaw[ok]) / den)
    return lever if lever > 0 else None


def main(argv: Sequence[str] | None = None) -> None:
    from pipeline.checks import CheckParams, checks_json, log_checks
    from pipeline.io import read_csv_table, read_yaml_object, write_json
    from pipeline.motion_checks import sync_checks

    import pipeline.sync

    parser = stage_parser(pipeline.sync.__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--measured", required=True)
    parser.add_argument("--commanded", required=True)
    parser.add_argument("--wheel-log", help="the drive's raw wheel log, named when it shows no motion")
    parser.add_argument("--out-sync", required=True)
    args = parser.parse_args(argv)
    meta = read_yaml_object(args.meta, drive=args.drive)
    result = sync_from_meta(meta)
    extent = wheel_distance = None
    if result is None:
        p = SyncParams.from_config(args.params)
        measured = read_csv_table(args.measured, columns=("t_source_s", "x_m", "y_m"),
                                  drive=args.drive)
        commanded = read_csv_table(args.commanded, columns=("t_s", "v_cmd_mps"),
                                   drive=args.drive)
        t_video, v_track, x_m, y_m = tracked_speed(measured, window_s=p.smooth_window_s or 0.25,
                                                   polyorder=p.smooth_polyorder,
                                                   max_gap_s=p.smooth_max_gap_s)
        if len(x_m):
            extent = float(np.max(np.hypot(x_m - x_m[0], y_m - y_m[0])))
        if "s_cmd_m" in commanded.columns:
            wheel_distance = float(np.ptp(commanded["s_cmd_m"].to_numpy(float)))
        try:
            result = estimate_offset(
                t_video, v_track, commanded["t_s"].to_numpy(float),
                commanded["v_cmd_mps"].to_numpy(float),
                s_cmd_m=(commanded["s_cmd_m"].to_numpy(float) if "s_cmd_m" in commanded.columns
                         else None),
                max_offset_s=p.max_offset_s,
                motion_threshold_mps=p.motion_threshold_mps, min_correlation=p.min_correlation,
                coarse_step_s=p.coarse_step_s, refine_range_s=p.refine_range_s,
                smooth_window_s=p.smooth_window_s, smooth_polyorder=p.smooth_polyorder,
                x_m=x_m, y_m=y_m, onset_reach_wheels_m=p.onset_reach_wheels_m,
                yaw_rad=(measured["yaw_rad"].to_numpy(float) if "yaw_rad" in measured.columns
                         else None),
                wheels_m=(commanded[list(WHEEL_COLUMNS)].to_numpy(float)
                          if all(c in commanded.columns for c in WHEEL_COLUMNS) else None),
                lever_m=turn_lever_m(commanded),
                onset_max_rise_s=p.onset_max_rise_s,
                onset_reach_body_m=p.onset_reach_body_m, edge_tolerance_s=p.edge_tolerance_s,
                drive=args.drive)
        except PipelineError as exc:
            about_log = exc.key == "FL_rad"          # the wheels show no motion: their log is wrong
            log_file = args.wheel_log or args.commanded
            raise exc.with_context(drive=args.drive,
                                   file=log_file if about_log else args.meta) from None
        body = ("vx_cmd_mps", "vy_cmd_mps", "omega_cmd_rads")
        if "yaw_rad" in measured.columns and all(c in commanded.columns for c in body):
            # with a heading: the velocity vector and each twist component too, as candidates
            pose = [measured[c] for c in ("t_source_s", "x_m", "y_m", "yaw_rad")]
            cmd = [commanded["t_s"]] + [commanded[c] for c in body]
            around = (result.coarse_offset_s if result.coarse_offset_s is not None
                      else result.offset_s)
            vec = vector_offset(*pose, *cmd, around_s=around)
            extra = ([{"method": "velocity-vector", "offset_s": vec[0], "uncertainty_s": vec[1]}]
                     if vec is not None else [])
            components = twist_component_offsets(*pose, *cmd, around_s=around)
            extra += [{"method": f"twist-{k}", "offset_s": o, "uncertainty_s": u}
                      for k, (o, u) in components.items()]
            result = replace(result, candidates=list(result.candidates or []) + extra)
            if is_motion_capture(args.meta, meta):
                result = decide_by_twist(result, components)
    log.info("%s: offset %.4f s (%s, +- %.4f s)", args.drive, result.offset_s, result.method,
             result.uncertainty_s)
    out = result.to_json()
    out["checks"] = checks_json(found := sync_checks(
        out, CheckParams.from_config(args.params.get("checks")), tracked_extent_m=extent,
        wheel_distance_m=wheel_distance))
    log_checks(log, found)
    write_json(args.out_sync, out)


