"""Prediction on the example drives of the lab floor, from their truth marker paths (no tracking).

The kinematic and the slip model are fitted on the other lab-floor drives and predict one, the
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
    from pipeline.fold_fit import fit_fold
    from pipeline.predict import predict_fold

    robot, settings = _config()
    surface, drives = _largest_surface_drives(robot)
    assert surface == "lab_floor" and len(drives) >= 4
    target = next(d for d in drives if d.drive_id == "lab_pivot")
    others = [d for d in drives if d.drive_id != "lab_pivot"]
    _, summary = predict_fold(target, fit_fold(others, [target.drive_id], robot, settings), robot, settings)
    truth = json.loads((REPO / "raw" / "lab_pivot" / "truth" / "truth.json").read_text())
    kin, slip, odo = summary["kinematic"], summary["slip"], summary["odometry"]
    print({m: (round(e["path_rmse_pct"], 3), round(e["final_position_error_pct"], 3)) for m, e in summary.items()},
          slip["parameters"]["effective_radius_m"], truth["rolling_radius_m"])
    assert kin["ok"] and slip["ok"] and not slip["in_sample"]
    # measured (truth paths, fitted on the seven other lab-floor drives incl. the two tag drives and
    # lab_tight_turn, each marker its own place, Pacejka with E): slip 0.116 % path RMSE / 0.093 % final
    # (0.081 / 0.031 % on the six drives before lab_tight_turn: mu 0.710 -> 0.684, truth 0.7), its
    # effective radius 0.061503 m against the truth's 0.0615 m; kinematic 1.33 % / 1.14 %; plain
    # odometry 18 %. Bounds about 2x the figures.
    assert slip["path_rmse_pct"] < 0.23
    assert slip["final_position_error_pct"] < 0.19
    assert kin["path_rmse_pct"] < 3.0
    assert odo["path_rmse_pct"] > 5 * kin["path_rmse_pct"]
    # the slip model's effective radius against the floor's true rolling radius: the issue asks 0.5 %;
    # measured 0.005 %, bound 0.01 %
    r_e = slip["parameters"]["effective_radius_m"]
    assert abs(r_e / truth["rolling_radius_m"] - 1) < 0.0001
