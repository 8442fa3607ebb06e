"""Benchmarks of the RK4 model (``make bench``): real-time factors of our RK4 and scipy's RK45.

The run: the paper's reference drive, 9.141 s (Table 1), LEO Rover parameters from
``config/config.yaml``, the configured step ``model.rk4_step_s``, a straight drive with the torque
course of the paper's Fig. 10 shape (step up to 0.133 N m, cruise, braking, rest), output at 100 Hz.

* ``rk4_realtime_factor``: simulated seconds per wall second of the compiled RK4 (numba, warmed up
  first; the compile/cache-load time is reported separately as ``rk4_compile_s``).
* ``scipy_rk45_realtime_factor``: ``scipy.integrate.solve_ivp(method="RK45")`` (rtol 1e-6, atol 1e-9,
  ``max_step`` half the shortest torque-knot interval so that it cannot step over the torque input;
  with the defaults it skips the torque step and ends 0.7 m/s off) on
  :func:`pipeline.models.paper.rhs_numpy`, the same model as a pure numpy RHS (the fair peer: what one would
  hand to solve_ivp without a compiler), same run.
* their ratio, scipy's RK45 on the compiled RHS (numba called per evaluation), the batched RK4
  throughput used by the fit's Jacobian, and the largest speed difference between the RK4 and the
  RK45 solutions (so that the two runs are seen to solve the same problem).
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import yaml
from scipy.integrate import solve_ivp

from pipeline.models import paper as mdl

CONFIG = Path(__file__).resolve().parent.parent / "config" / "config.yaml"
RUN_TIME_S = 9.141
REPEATS = 15
RK45_RTOL = 1e-6
RK45_ATOL = 1e-9


def _setup():
    cfg = yaml.safe_load(CONFIG.read_text(encoding="utf-8"))
    robot = cfg["robots"]["leo_rover"]
    model = cfg["model"]
    params = mdl.robot_params_from_config(robot, model)
    tau = float(robot["effective_torque_Nm"])
    torque = mdl.TorqueProfile(np.array([0.0, 0.5, 0.52, 1.5, 7.0, 7.3, 7.8, 7.82]),
                               np.array([0.0, 0.0, tau, 0.02, 0.02, -0.12, -0.05, 0.0]),
                               np.array([0.0, 0.0, tau, 0.02, 0.02, -0.12, -0.05, 0.0]))
    t_out = np.linspace(0.0, RUN_TIME_S, int(round(RUN_TIME_S * 100)) + 1)
    return params, torque, t_out, float(model["rk4_step_s"])


def _best_time(fn, repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run() -> list[dict]:
    params, torque, t_out, h = _setup()
    y0 = np.zeros(mdl.N_STATE)
    t0 = time.perf_counter()
    rk4 = mdl.simulate(params, torque, t_out, y0, h)          # compile (or load the numba cache)
    compile_s = time.perf_counter() - t0
    wall_rk4 = _best_time(lambda: mdl.simulate(params, torque, t_out, y0, h), REPEATS)

    rhs_np = mdl.rhs_numpy(params, torque)
    # RK45 must not step over the torque input: at most half the shortest knot interval
    max_step = 0.5 * float(np.min(np.diff(torque.knots_t_s)))
    sol = {}

    def scipy_run(rhs):
        sol["r"] = solve_ivp(rhs, (t_out[0], t_out[-1]), y0, method="RK45", t_eval=t_out,
                             rtol=RK45_RTOL, atol=RK45_ATOL, max_step=max_step)

    wall_scipy = _best_time(lambda: scipy_run(rhs_np), 3)
    nfev_scipy = int(sol["r"].nfev)
    v_diff = float(np.max(np.abs(np.hypot(sol["r"].y[3], sol["r"].y[4]) - np.hypot(rk4[:, 3], rk4[:, 4]))))
    rhs_nb = mdl.rhs_compiled(params, torque)
    rhs_nb(0.0, y0)
    wall_scipy_nb = _best_time(lambda: scipy_run(rhs_nb), 3)

    nb = 32
    P = np.tile(params.vector(), (nb, 1))
    TL = np.tile(torque.left_Nm, (nb, 1)) * np.linspace(0.9, 1.1, nb)[:, None]
    mdl.simulate_batch(P, torque.knots_t_s, TL, TL, t_out, y0, h)
    wall_batch = _best_time(lambda: mdl.simulate_batch(P, torque.knots_t_s, TL, TL, t_out, y0, h), 3)

    rtf_rk4 = RUN_TIME_S / wall_rk4
    rtf_scipy = RUN_TIME_S / wall_scipy
    n_steps = int(np.ceil(RUN_TIME_S / h - 1e-9))
    return [
        {"name": "rk4_realtime_factor", "value": rtf_rk4, "unit": "x real time",
         "note": f"compiled RK4, step {h} s, {n_steps} steps, 4 RHS/step, paper run {RUN_TIME_S} s"},
        {"name": "scipy_rk45_realtime_factor", "value": rtf_scipy, "unit": "x real time",
         "note": f"solve_ivp RK45 (rtol {RK45_RTOL}, atol {RK45_ATOL}, max_step {max_step:.3g} s) on the "
                 f"pure numpy RHS, {nfev_scipy} RHS evaluations"},
        {"name": "rk4_vs_scipy_rk45_speedup", "value": rtf_rk4 / rtf_scipy, "unit": "ratio",
         "note": "compiled RK4 against RK45 on the plain-numpy RHS: integrator and compilation together"},
        {"name": "scipy_rk45_compiled_rhs_realtime_factor", "value": RUN_TIME_S / wall_scipy_nb,
         "unit": "x real time", "note": "solve_ivp RK45 calling the numba RHS"},
        {"name": "rk4_vs_scipy_rk45_same_rhs_speedup", "value": wall_scipy_nb / wall_rk4, "unit": "ratio",
         "note": "compiled RK4 against RK45 on the same compiled RHS: the integrators alone"},
        {"name": "rk4_batch_realtime_factor", "value": nb * RUN_TIME_S / wall_batch, "unit": "x real time",
         "note": f"{nb} parameter sets in one compiled call (the fit's Jacobian)"},
        {"name": "rk4_compile_s", "value": compile_s, "unit": "s",
         "note": "first call: numba compilation or cache load, excluded from the factors"},
        {"name": "rk4_vs_rk45_max_speed_diff_mps", "value": v_diff, "unit": "m/s"},
    ]


if __name__ == "__main__":
    import json

    for rec in run():
        print(json.dumps(rec))
