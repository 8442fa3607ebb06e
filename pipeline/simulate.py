"""Run the RK4 model with the fitted torque (simulation.csv).

The run starts at ``t_start_s`` of ``fit.json`` from its initial state (``x0_m, y0_m, beta0_rad,
vx0_mps, vy0_mps, omega0_rads``: the tracked point taken as the model's reference point C) and is
written on the trajectory's time grid (``trajectory.csv`` ``t_s`` within ``[t_start_s, t_end_s]``);
the RK4 step is at most ``model.rk4_step_s`` and hits every output time (see
:func:`pipeline.models.rk4.integrate_rk4`). ``s_m`` is the path length of C, ``v_mps`` its speed,
``Fx_*_N`` / ``Fy_*_N`` the longitudinal / transverse ground force of each wheel on the body (body
axes, N).
"""
from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from pipeline.models import paper as mdl
from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError

SIMULATION_COLUMNS = ["t_s", "x_m", "y_m", "beta_rad", "vx_mps", "vy_mps", "omega_rads", "s_m", "v_mps",
                      *(f"Fx_{w}_N" for w in mdl.WHEELS), *(f"Fy_{w}_N" for w in mdl.WHEELS)]


def profile_from_fit(fit: Mapping) -> mdl.TorqueProfile:
    """The fitted torque course of a ``fit.json`` mapping."""
    try:
        return mdl.TorqueProfile(np.asarray(fit["knots_t_s"], float), np.asarray(fit["torque_left_Nm"], float),
                                 np.asarray(fit["torque_right_Nm"], float))
    except KeyError as exc:
        raise PipelineError("fit.json key missing", key=str(exc.args[0])) from None


def initial_state_from_fit(fit: Mapping) -> np.ndarray:
    keys = ("x0_m", "y0_m", "beta0_rad", "vx0_mps", "vy0_mps", "omega0_rads")
    missing = [k for k in keys if fit.get(k) is None]
    if missing:
        raise PipelineError("fit.json has no initial state", key=missing[0])
    return np.array([float(fit[k]) for k in keys])


def simulate_drive(fit: Mapping, t_s: np.ndarray, robot: Mapping, model: Mapping) -> pd.DataFrame:
    """Simulate the fitted drive on the times ``t_s`` (s, increasing; clipped to the fit's span).

    Returns
    -------
    DataFrame
        :data:`SIMULATION_COLUMNS`, one row per output time.
    """
    if not fit.get("converged", False):
        raise PipelineError("fit.json is not a converged fit", key="converged")
    t0, t1 = float(fit["t_start_s"]), float(fit["t_end_s"])
    t = np.asarray(t_s, float)
    t = t[(t >= t0 - 1e-9) & (t <= t1 + 1e-9)]
    if t.size == 0 or abs(t[0] - t0) > 1e-6:
        t = np.concatenate([[t0], t[t > t0 + 1e-9]])
    params = mdl.robot_params_from_config(robot, model,
                                          rolling_resistance=float(fit.get("rolling_resistance") or 0.0))
    torque = profile_from_fit(fit)
    states = mdl.simulate(params, torque, t, initial_state_from_fit(fit), float(model["rk4_step_s"]))
    fx, fy = mdl.wheel_forces(params, torque, t, states)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(states[:, 0]), np.diff(states[:, 1])))])
    out = {"t_s": t, "x_m": states[:, 0], "y_m": states[:, 1], "beta_rad": states[:, 2],
           "vx_mps": states[:, 3], "vy_mps": states[:, 4], "omega_rads": states[:, 5], "s_m": s,
           "v_mps": np.hypot(states[:, 3], states[:, 4])}
    for i, w in enumerate(mdl.WHEELS):
        out[f"Fx_{w}_N"] = fx[:, i]
    for i, w in enumerate(mdl.WHEELS):
        out[f"Fy_{w}_N"] = fy[:, i]
    frame = pd.DataFrame(out, columns=SIMULATION_COLUMNS)
    if not np.all(np.isfinite(frame.to_numpy(float))):
        raise PipelineError("the simulation produced non-finite values", key="model.rk4_step_s")
    return frame


# fit.json keys the simulation needs: numbers, and lists of numbers (one per knot)
FIT_NUMBERS = ("t_start_s", "t_end_s", "x0_m", "y0_m", "beta0_rad", "vx0_mps", "vy0_mps", "omega0_rads")
FIT_LISTS = ("knots_t_s", "torque_left_Nm", "torque_right_Nm")


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--fit", required=True)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--out-simulation", required=True)
    args = parser.parse_args(argv)
    from pipeline.io import read_csv_table, read_json_object, write_csv

    fit = read_json_object(args.fit, drive=args.drive, keys=("converged",), numbers=FIT_NUMBERS,
                           numbers_or_null=("rolling_resistance",))
    for key in FIT_LISTS:
        values = fit.get(key)
        if (not isinstance(values, list) or not values
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)):
            raise PipelineError("expected a non-empty list of numbers", drive=args.drive,
                                file=args.fit, key=key)
    trajectory = read_csv_table(args.trajectory, columns=("t_s",), drive=args.drive)
    try:
        frame = simulate_drive(fit, trajectory["t_s"].to_numpy(float), args.params.get("robot", {}),
                               args.params.get("model", {}))
    except PipelineError as exc:
        raise exc.with_context(drive=args.drive, file=args.fit) from None
    write_csv(args.out_simulation, frame)


if __name__ == "__main__":
    run_stage(main, stage="simulate")
