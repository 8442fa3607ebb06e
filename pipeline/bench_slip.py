"""Benchmarks of the models fitted across drives (``make bench``): the slip model and the joint fit.

* ``slip_rk4_realtime_factor``: simulated seconds per wall second of the slip model on the shared
  compiled RK4 (largest step ``prediction.slip_max_step_s``), a 10 s arc driven by sampled wheel speeds (50 Hz);
  ``slip_scipy_rk45_realtime_factor``: the same model and run as a pure numpy RHS
  (:func:`pipeline.models.slip.rhs_numpy`) in ``scipy.integrate.solve_ivp(method="RK45")`` (rtol 1e-6,
  atol 1e-9, ``max_step`` the log interval so that it sees every wheel-speed sample), and the largest
  distance between the two paths (they solve the same problem).
* ``joint_fit_s``: wall time of the slip model's joint fit on all drives of the largest surface of the
  example study (``raw/``; the drives' wheel logs and their truth paths of the marker, so no tracking
  runs), beside ``kinematic_joint_fit_s``, the kinematic model's fit of the same drives, same run.
"""
from __future__ import annotations

import time
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd
import yaml
from scipy.integrate import solve_ivp

from pipeline.models import MODELS, Pose, Settings, drive_data
from pipeline.models.slip import Slip, rhs_numpy

REPO = Path(__file__).resolve().parent.parent
RUN_TIME_S = 10.0
VALUES = {"mu": 0.6, "pacejka_B": 12.0, "pacejka_C": 1.6, "effective_radius_m": 0.0615,
          "rolling_resistance": 0.03, "point_x_m": -0.04, "point_y_m": 0.0}


def _config():
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text(encoding="utf-8"))
    robot = dict(cfg["robots"]["leo_rover"], name="leo_rover")
    return robot, Settings.from_params(cfg.get("prediction") or {}, cfg["model"])


def _arc_wheels(robot):
    t = np.arange(0.0, RUN_TIME_S + 1e-9, 0.02)
    ramp = np.clip(t / 1.0, 0, 1) * np.clip((RUN_TIME_S - t) / 1.0, 0, 1)
    left, right = 0.2 * ramp, 0.35 * ramp
    speeds = np.column_stack([left, right, left, right])
    wheel_m = np.vstack([np.zeros(4), np.cumsum(0.5 * (speeds[1:] + speeds[:-1]) * 0.02, axis=0)])
    commanded = pd.DataFrame({"t_s": t, **{f"{w}_m": wheel_m[:, i] for i, w in enumerate(("FL", "FR", "RL", "RR"))}})
    t_out = np.arange(0.0, RUN_TIME_S, 1 / 30)
    zeros = pd.DataFrame({"t_s": t_out, "x_m": 0 * t_out, "y_m": 0 * t_out, "s_m": 0 * t_out, "v_mps": 0 * t_out})
    return drive_data("bench_arc", zeros, commanded).wheels, t_out


def _best(fn, repeats):
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _largest_surface_drives(robot):
    """DriveData of every example drive on the most common surface, marker path from its truth."""
    from pipeline.wheels import commanded_from_angles, read_wheel_log

    metas = {}
    for folder in sorted((REPO / "raw").iterdir()):
        if (folder / "drive.yaml").is_file() and (folder / "truth" / "truth.json").is_file():
            metas[folder] = yaml.safe_load((folder / "drive.yaml").read_text(encoding="utf-8"))
    if not metas:
        return "", []
    surface = Counter(m.get("surface", "default") for m in metas.values()).most_common(1)[0][0]
    drives = []
    for folder, meta in metas.items():
        if meta.get("surface", "default") != surface:
            continue
        import json

        truth = json.loads((folder / "truth" / "truth.json").read_text(encoding="utf-8"))
        log = next(p for p in (folder / "wheels.csv", folder / "wheels") if p.exists())
        commanded = commanded_from_angles(read_wheel_log(log, meta), float(robot["wheel_radius_m"]))
        marker = pd.read_csv(folder / "truth" / "marker.csv")
        t = marker["t_video_s"].to_numpy(float) + float(truth["offset_s"])
        x, y = marker["x_m"].to_numpy(float), marker["y_m"].to_numpy(float)
        s = np.r_[0.0, np.cumsum(np.hypot(np.diff(x), np.diff(y)))]
        traj = pd.DataFrame({"t_s": t, "x_m": x, "y_m": y, "s_m": s, "v_mps": np.gradient(s, t)})
        from dataclasses import replace

        from pipeline.drives import marker_kind

        drives.append(replace(drive_data(folder.name, traj, commanded), marker=marker_kind(meta, True)))
    return surface, drives


def run() -> list[dict]:
    robot, settings = _config()
    wheels, t_out = _arc_wheels(robot)
    model = Slip()
    outcome = type("O", (), {"values": VALUES})
    pose = Pose(0.0, 0.0, 0.0)
    t0 = time.perf_counter()
    path = model.simulate(outcome, wheels, pose, t_out, robot, settings)
    compile_s = time.perf_counter() - t0
    wall_rk4 = _best(lambda: model.simulate(outcome, wheels, pose, t_out, robot, settings), 10)
    rhs = rhs_numpy(VALUES, robot, settings, wheels.t_s, wheels.speed_mps / float(robot["wheel_radius_m"]))
    y0 = np.array([-VALUES["point_x_m"], 0.0, 0.0, 0.0, 0.0, 0.0])   # the point starts at the origin
    sol = {}

    def scipy_run():
        sol["r"] = solve_ivp(rhs, (t_out[0], t_out[-1]), y0, method="RK45", t_eval=t_out, rtol=1e-6, atol=1e-9,
                             max_step=0.02)

    wall_scipy = _best(scipy_run, 1)
    r = sol["r"]
    px = r.y[0] + np.cos(r.y[2]) * VALUES["point_x_m"]
    py = r.y[1] + np.sin(r.y[2]) * VALUES["point_x_m"]
    diff = float(np.max(np.hypot(px - path["x_m"].to_numpy(), py - path["y_m"].to_numpy())))
    records = [
        {"name": "slip_rk4_realtime_factor", "value": RUN_TIME_S / wall_rk4, "unit": "x real time",
         "note": f"slip model on the shared compiled RK4, largest step {settings.slip_max_step_s} s, {RUN_TIME_S} s arc"},
        {"name": "slip_scipy_rk45_realtime_factor", "value": RUN_TIME_S / wall_scipy, "unit": "x real time",
         "note": f"solve_ivp RK45 (rtol 1e-6, atol 1e-9, max_step 0.02 s) on the numpy RHS, {r.nfev} RHS evaluations"},
        {"name": "slip_rk4_vs_rk45_max_position_diff_m", "value": diff, "unit": "m"},
        {"name": "slip_compile_s", "value": compile_s, "unit": "s", "note": "first call (numba compile or cache load)"},
    ]
    surface, drives = _largest_surface_drives(robot)
    if drives:
        names = ", ".join(d.drive_id for d in drives)
        t0 = time.perf_counter()
        fit = MODELS["slip"].fit(drives, robot, settings)
        joint_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        MODELS["kinematic"].fit(drives, robot, settings)
        kin_s = time.perf_counter() - t0
        records += [
            {"name": "joint_fit_s", "value": joint_s, "unit": "s",
             "note": f"slip model fitted on the {len(drives)} drives of surface {surface} ({names}), truth paths; "
                     f"{fit.extra.get('nfev')} evaluations, ok={fit.ok}"},
            {"name": "kinematic_joint_fit_s", "value": kin_s, "unit": "s", "note": "the same drives, same run"},
        ]
    return records


if __name__ == "__main__":
    import json

    for rec in run():
        print(json.dumps(rec))
