"""The model stages on the synthetic example drive paper_straight, from its truth marker track.

Skips when the example drive (raw/paper_straight, written by the synth generator) is absent.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
DRIVE = ROOT / "raw" / "paper_straight"

pytestmark = pytest.mark.skipif(not (DRIVE / "truth" / "marker.csv").exists(),
                                reason="example drive raw/paper_straight not generated")


def test_paper_straight_from_truth_meets_the_goal():
    from pipeline import compare as C
    from pipeline import fit as F
    from pipeline import simulate as S
    from pipeline.drives import discover_drives
    from pipeline.slip import SlipParams, slip_table
    from pipeline.trajectory import smooth_trajectory
    from pipeline.wheels import commanded_from_angles, read_wheel_log

    cfg = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    robot = dict(cfg["robots"]["leo_rover"], name="leo_rover")
    model = cfg["model"]
    truth = json.loads((DRIVE / "truth" / "truth.json").read_text())
    marker = pd.read_csv(DRIVE / "truth" / "marker.csv")
    traj = smooth_trajectory(marker["t_video_s"].to_numpy() + truth["offset_s"], marker["x_m"].to_numpy(),
                             marker["y_m"].to_numpy(), window_s=cfg["trajectory"]["savgol_window_s"],
                             polyorder=cfg["trajectory"]["savgol_polyorder"])
    drive = discover_drives(ROOT / "raw", robots=cfg["robots"])["paper_straight"]
    meta = yaml.safe_load(drive.meta_path.read_text())
    cmd = commanded_from_angles(read_wheel_log(drive.wheel_log, meta), robot["wheel_radius_m"])
    slip = slip_table(traj, cmd, SlipParams.from_config(cfg))
    res = F.fit_torque(traj, slip, robot, model, F.FitSettings.from_params(cfg["fit"], model))
    fit = json.loads(json.dumps(res.to_json(), default=lambda o: o.tolist()))
    cmp_ = C.compare(S.simulate_drive(fit, traj["t_s"].to_numpy(), robot, model), traj)
    # Bounds at about twice the figures measured on the example drive as generated now (the model
    # from the truth track; raw/paper_straight after the click-noise regeneration):
    # velocity 0.38 %, distance 0.011 %, position 0.69 mm, torque 0.1176 +- 0.0001 N m (4 wheels).
    # Issue 6's goal (<= 2 %) and the paper's 0.133 N m are not what this test guards.
    assert cmp_["velocity_rel_diff_pct"] < 0.8
    assert cmp_["displacement_rel_diff_pct"] < 0.025
    assert cmp_["position_rmse_m"] < 0.0015
    # the effective torque (excess over resistance, all four wheels): +-2 % (0.0024 N m), about
    # the pipeline fit's standard error of +-0.002 N m on this drive; its own stderr is 1e-4
    assert 0.1152 < fit["mean_torque_total_Nm"] < 0.1200
    assert np.isfinite(fit["mean_torque_total_stderr_Nm"]) and fit["mean_torque_total_stderr_Nm"] < 0.0002
