"""simulation.csv: the fitted drive re-simulated on the trajectory grid."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from pipeline import fit as F
from pipeline.models import paper as mdl
from pipeline import simulate as S
from pipeline.errors import PipelineError
from tests.test_fit import noisy_run
from tests.test_model import MODEL, ROBOT


@pytest.fixture(scope="module")
def fitted():
    traj, slip, knots, fitted, tl, tr, truth = noisy_run()
    res = F.fit_torque(traj, slip, ROBOT, MODEL, F.FitSettings())
    return traj, json.loads(json.dumps(res.to_json(), default=lambda o: o.tolist())), truth


def test_simulation_columns_and_consistency(fitted):
    traj, fit, truth = fitted
    sim = S.simulate_drive(fit, traj["t_s"].to_numpy(), ROBOT, MODEL)
    assert list(sim.columns[:13]) == ["t_s", "x_m", "y_m", "beta_rad", "vx_mps", "vy_mps", "omega_rads", "s_m",
                                      "v_mps", "Fx_FL_N", "Fx_FR_N", "Fx_RL_N", "Fx_RR_N"]
    np.testing.assert_allclose(sim["t_s"], traj["t_s"])
    np.testing.assert_allclose(sim["v_mps"], np.hypot(sim["vx_mps"], sim["vy_mps"]))
    assert sim["s_m"].iloc[0] == 0 and np.all(np.diff(sim["s_m"]) >= 0)
    # Newton: the summed longitudinal forces give the acceleration of this straight drive
    fx = sim[["Fx_FL_N", "Fx_FR_N", "Fx_RL_N", "Fx_RR_N"]].sum(axis=1).to_numpy()
    p = mdl.robot_params_from_config(ROBOT, MODEL)
    acc = np.gradient(sim["v_mps"].to_numpy(), sim["t_s"].to_numpy())
    moving = (sim["t_s"] > 1.7) & (sim["t_s"] < 6.9)
    np.testing.assert_allclose(acc[moving], fx[moving] / p.mass_kg, atol=0.01)
    # the re-simulated drive follows the truth it was fitted to
    assert np.max(np.abs(sim["x_m"] - truth[:, 0])) < 0.03


def test_simulate_refuses_unconverged_or_incomplete_fit(fitted):
    traj, fit, _ = fitted
    with pytest.raises(PipelineError):
        S.simulate_drive(dict(fit, converged=False), traj["t_s"].to_numpy(), ROBOT, MODEL)
    with pytest.raises(PipelineError):
        S.simulate_drive({k: v for k, v in fit.items() if k != "x0_m"}, traj["t_s"].to_numpy(), ROBOT, MODEL)


def test_cli_writes_simulation_csv(fitted, tmp_path):
    traj, fit, _ = fitted
    (tmp_path / "fit.json").write_text(json.dumps(fit))
    traj.to_csv(tmp_path / "trajectory.csv", index=False)
    S.main(["--drive", "d1", "--params", json.dumps({"model": MODEL, "robot": ROBOT}), "--fit",
            str(tmp_path / "fit.json"), "--trajectory", str(tmp_path / "trajectory.csv"), "--out-simulation",
            str(tmp_path / "simulation.csv")])
    sim = pd.read_csv(tmp_path / "simulation.csv")
    assert len(sim) == len(traj) and np.all(np.isfinite(sim.to_numpy()))
