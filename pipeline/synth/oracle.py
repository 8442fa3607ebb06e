"""The slip model's structural floor: its prediction at the synthetic floor's **true** parameters.

For an example scenario, the truth simulator (:mod:`pipeline.synth.truth`) gives the wheel speeds and
the marker's path; the slip model (:mod:`pipeline.models.slip`) is run with the floor's true tyre and
radius parameters and the marker's true place on the body, on

* ``truth``: the truth's own wheel speeds (1 kHz) from the truth's state at the first video frame --
  what the model's structure alone costs (tyre law, slip definition, speed floor);
* ``data`` (with ``results_dir``): the pipeline's wheel log and tracked path (``commanded.csv``,
  ``trajectory.csv``), predicted as :mod:`pipeline.predict` does -- what the structure and the
  measurements cost together, without the fit.

If these meet the prediction goals and the leave-one-out prediction does not, the fit is the problem,
not the model. A parameter the model lacks (``pacejka_E`` of a model with the simplified law) is not
passed, so the figures show what leaving it out costs (``--drop pacejka_E``: the simplified law).
``--point X Y`` puts the model's tracked point elsewhere on the body than the marker's true place
(e.g. a round mark's place for a tag drive: what one place for both markers costs).

``python -m pipeline.synth.oracle [--results-dir results] [DRIVE ...]`` prints one line per drive.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

import numpy as np

#: step of the truth wheel speeds handed to the model, s
INPUT_STEP_S = 0.001
#: truth VehicleParams name of each slip-model parameter
TRUTH_NAMES = {"mu": "mu", "pacejka_B": "pacejka_B", "pacejka_C": "pacejka_C", "pacejka_E": "pacejka_E",
               "effective_radius_m": "rolling_radius_m", "rolling_resistance": "rolling_resistance"}


def truth_values(vehicle, marker_xy_m) -> dict:
    """The slip model's parameters at the truth (only those the model has)."""
    from pipeline.models.slip import PARAM_NAMES

    values = {k: float(getattr(vehicle, TRUTH_NAMES[k])) for k in PARAM_NAMES if k in TRUTH_NAMES}
    values.update(point_x_m=float(marker_xy_m[0]), point_y_m=float(marker_xy_m[1]))
    return values


def _errors_pct(x, y, x_ref, y_ref) -> tuple[float, float]:
    e = np.hypot(x - x_ref, y - y_ref)
    s = float(np.sum(np.hypot(np.diff(x_ref), np.diff(y_ref))))
    return 100.0 * float(np.sqrt(np.mean(e ** 2))) / s, 100.0 * float(e[-1]) / s


def oracle(drive_id: str, robot: dict, settings, results_dir: Path | None = None, drop: Sequence[str] = (),
           point_xy_m: tuple[float, float] | None = None) -> dict:
    """``{"truth": (rmse_pct, final_pct), "data": (...)}`` of one example scenario (see the module docstring).

    ``drop``: parameters left out (the model's default then, e.g. ``pacejka_E`` 0: the simplified law).
    ``point_xy_m``: the model's tracked point on the body, m (default: the marker's true place)."""
    from pipeline.models.base import FitOutcome, WheelLog
    from pipeline.models.slip import Geometry, Slip, pack, simulate_batch
    from pipeline.synth.scenarios import scenario
    from pipeline.synth.truth import simulate_truth

    sc = scenario(drive_id)
    v = sc.vehicle
    if v.com_x_m != 0.0:
        raise ValueError(f"{drive_id}: the oracle assumes the centre of mass at the geometric centre")
    sol = simulate_truth(v, sc.profile, sc.duration_s, sc.pose)
    t_f = sc.video_start_s + np.arange(int(np.floor((sc.video_end_s - sc.video_start_s) * sc.render.fps + 1e-9)) + 1) \
        / sc.render.fps
    point = sc.marker.body_xy_m
    truth = sol.point_world(t_f, point)
    model_point = point if point_xy_m is None else tuple(float(c) for c in point_xy_m)
    values = {k: x for k, x in truth_values(v, model_point).items() if k not in drop}
    geom = Geometry(robot)
    # the truth's wheel speeds; the model starts from the truth's state at the first frame (at rest
    # in every example: only the forward speed is carried over)
    t_u = np.arange(sc.video_start_s, sc.video_end_s + INPUT_STEP_S / 2, INPUT_STEP_S)
    omega = sol.state(t_u)[6:10].T
    wheels = WheelLog(t_s=t_u, wheel_m=np.zeros_like(omega), speed_mps=omega * geom.r_nominal_m)
    y0 = sol.state(sc.video_start_s)
    P = pack(values, geom, settings)[None]
    p = simulate_batch(P, np.array([model_point]), wheels, t_f, (truth["x_m"][0], truth["y_m"][0]), float(y0[2]),
                       float(y0[3]), settings.slip_max_step_s, geom)[0]
    out = {"truth": _errors_pct(p[:, 0], p[:, 1], truth["x_m"], truth["y_m"])}
    if results_dir is not None:
        import pandas as pd

        from pipeline.models.base import drive_data
        from pipeline.predict import prediction_metrics

        folder = Path(results_dir) / drive_id
        d = drive_data(drive_id, pd.read_csv(folder / "trajectory.csv"), pd.read_csv(folder / "commanded.csv"))
        model, outcome = Slip(), FitOutcome(model="slip", ok=True, values=values)
        pose = model.initial_pose(outcome, d, robot, settings)
        m = prediction_metrics(model.simulate(outcome, d.wheels, pose, d.tracked.t_s, robot, settings), d.tracked)
        out["data"] = (m["path_rmse_pct"], m["final_position_error_pct"])
    return out


def main(argv: Sequence[str] | None = None) -> int:
    from pipeline.config import read_yaml, validate_config
    from pipeline.docs import REPO
    from pipeline.models import Settings
    from pipeline.synth.scenarios import SCENARIOS

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("drives", nargs="*", default=list(SCENARIOS))
    parser.add_argument("--results-dir", type=Path, help="also predict the pipeline's data at the truth")
    parser.add_argument("--config", type=Path, default=REPO / "config" / "config.yaml")
    parser.add_argument("--drop", action="append", default=[], help="leave this parameter out (its default)")
    parser.add_argument("--point", nargs=2, type=float, metavar=("X_M", "Y_M"),
                        help="the model's tracked point on the body (default: the marker's true place)")
    args = parser.parse_args(argv)
    cfg = validate_config(read_yaml(args.config))
    robot = dict(cfg["robots"]["leo_rover"], name="leo_rover")
    settings = Settings.from_params(cfg["prediction"], cfg["model"])
    for d in args.drives:
        r = oracle(d, robot, settings, args.results_dir, drop=args.drop, point_xy_m=args.point)
        line = f"{d:20s} truth inputs: path RMSE {r['truth'][0]:6.2f} %, final {r['truth'][1]:6.2f} %"
        if "data" in r:
            line += f" | pipeline data: path RMSE {r['data'][0]:6.2f} %, final {r['data'][1]:6.2f} %"
        print(line, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
