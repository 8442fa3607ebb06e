"""Kinematic calibration of one drive against its measured motion (kinematic.json).

For a drive whose motion source measures the heading (motion capture), the wheels' effective
radius and yaw lever (mecanum: the effective ``l + w``; skid-steer: half the effective track)
are fitted (:func:`pipeline.kinematics.fit_kinematic`), and the wheel odometry over the whole
drive is scored with the nominal and with the fitted values
(:func:`pipeline.kinematics.odometry_error`: final position error in m and in % of the
measured path length, path RMSE).
"""
from __future__ import annotations

import logging
from typing import Sequence

from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError

log = logging.getLogger("slipstudy.odometry")


def kinematic_summary(commanded, trajectory, robot) -> dict:
    """The fit and the odometry scores with the nominal and the fitted parameters."""
    from pipeline.kinematics import fit_kinematic, odometry_error

    fit = fit_kinematic(commanded, trajectory, robot)
    out = dict(fit)
    out["odometry_nominal"] = odometry_error(commanded, trajectory, robot)
    out["odometry_fitted"] = odometry_error(commanded, trajectory, robot,
                                            radius_m=fit["effective_radius_m"],
                                            lever_m=fit["effective_lever_m"])
    return out


def main(argv: Sequence[str] | None = None) -> None:
    from pipeline.io import read_csv_table, write_json

    parser = stage_parser(__doc__)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--commanded", required=True)
    parser.add_argument("--out-kinematic", required=True)
    args = parser.parse_args(argv)
    robot = args.params.get("robot") or {}
    trajectory = read_csv_table(args.trajectory, columns=("t_s", "x_m", "y_m", "s_m"),
                                drive=args.drive)
    if "yaw_rad" not in trajectory.columns:
        raise PipelineError("the kinematic calibration needs the measured heading (yaw_rad), "
                            "which this drive's motion source does not give",
                            drive=args.drive, file=args.trajectory, key="yaw_rad")
    commanded = read_csv_table(args.commanded, columns=("t_s", "FL_m", "FR_m", "RL_m", "RR_m"),
                               drive=args.drive)
    out = kinematic_summary(commanded, trajectory, robot)
    out["robot"] = robot.get("name")
    log.info("%s: effective radius %s m, effective lever %s m; odometry final error %.2f %% "
             "(nominal) -> %.2f %% (fitted)", args.drive, out["effective_radius_m"],
             out["effective_lever_m"], out["odometry_nominal"]["final_position_error_pct"],
             out["odometry_fitted"]["final_position_error_pct"])
    write_json(args.out_kinematic, out)


if __name__ == "__main__":
    run_stage(main, stage="odometry")
