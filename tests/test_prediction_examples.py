"""Prediction on the example drives of the lab floor, from their truth marker paths (no tracking).

The kinematic and the slip model are fitted on four lab-floor drives and predict the fifth, the
pivot turn; the slip model's effective radius is compared with the floor's true rolling radius.
Skips when the example drives (raw/, written by the synth generator) are absent.
"""
from __future__ import annotations

import json

import pytest

from pipeline.bench_slip import REPO, _config, _largest_surface_drives

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not (REPO / "raw" / "lab_pivot" / "truth" / "truth.json").is_file(),
                                 reason="example drive raw/lab_pivot not generated")]


def test_pivot_predicted_from_the_other_lab_drives():
    from pipeline.predict import predict_drive

    robot, settings = _config()
    surface, drives = _largest_surface_drives(robot)
    assert surface == "lab_floor" and len(drives) >= 4
    target = next(d for d in drives if d.drive_id == "lab_pivot")
    others = [d for d in drives if d.drive_id != "lab_pivot"]
    _, summary = predict_drive(target, others, robot, settings)
    truth = json.loads((REPO / "raw" / "lab_pivot" / "truth" / "truth.json").read_text())
    kin, slip, odo = summary["kinematic"], summary["slip"], summary["odometry"]
    print({m: (round(e["path_rmse_pct"], 3), round(e["final_position_error_pct"], 3)) for m, e in summary.items()},
          slip["parameters"]["effective_radius_m"], truth["rolling_radius_m"])
    assert kin["ok"] and slip["ok"] and not slip["in_sample"]
    # measured (truth paths, fitted on the six other lab-floor drives incl. the two tag drives):
    # slip 0.90 % path RMSE / 1.67 % final, kinematic 1.44 %, plain odometry 18 % of the distance.
    # (0.10 % with four other drives: the joint slip fit lands in another minimum with six.)
    # Bounds: the goal for the slip model (1 % path, 2 % final; both < 2x the figure),
    # about 2x the kinematic figure.
    assert slip["path_rmse_pct"] < 1.0
    assert slip["final_position_error_pct"] < 2.0
    assert kin["path_rmse_pct"] < 3.0
    assert odo["path_rmse_pct"] > 5 * slip["path_rmse_pct"]
    # the slip model's effective radius against the floor's true rolling radius: the 0.5 %
    r_e = slip["parameters"]["effective_radius_m"]
    assert abs(r_e / truth["rolling_radius_m"] - 1) < 0.005
