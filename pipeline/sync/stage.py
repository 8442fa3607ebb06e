"""The sync stage's command line (``python -m pipeline.sync``)."""
from __future__ import annotations

import logging
from dataclasses import replace
from typing import Sequence

import numpy as np

from pipeline.cli import stage_parser
from pipeline.errors import PipelineError
from pipeline.sync.decide import estimate_offset
from pipeline.sync.params import SyncParams, sync_from_meta
from pipeline.sync.speed import tracked_speed
from pipeline.sync.twist import vector_offset

log = logging.getLogger("slipstudy")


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
            # motion capture: the velocity vector too, reported as a candidate beside the others
            vec = vector_offset(measured["t_source_s"], measured["x_m"], measured["y_m"],
                                measured["yaw_rad"], commanded["t_s"],
                                *(commanded[c] for c in body), around_s=result.offset_s)
            if vec is not None:
                result = replace(result, candidates=list(result.candidates or []) + [
                    {"method": "velocity-vector", "offset_s": vec[0], "uncertainty_s": vec[1]}])
    log.info("%s: offset %.4f s (%s, +- %.4f s)", args.drive, result.offset_s, result.method,
             result.uncertainty_s)
    out = result.to_json()
    out["checks"] = checks_json(found := sync_checks(
        out, CheckParams.from_config(args.params.get("checks")), tracked_extent_m=extent,
        wheel_distance_m=wheel_distance))
    log_checks(log, found)
    write_json(args.out_sync, out)


