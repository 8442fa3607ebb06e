"""Compare the simulation with the tracked motion (comparison.json).

docs/formats.md, "Definitions", with the simulation interpolated (linearly) onto the trajectory's times over the
span both cover:

* ``velocity_rel_diff_pct`` = 100 RMS(v_sim - v_track) / max(v_track), over the whole drive;
* ``displacement_rel_diff_pct`` = 100 |s_sim(T) - s_track(T)| / s_track(T), path lengths counted from
  the first shared sample, T = the last shared sample;
* ``velocity_rmse_mps``, ``position_rmse_m`` and ``max_position_error_m`` (distance between the
  simulated reference point and the tracked point).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import pandas as pd

from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError


def compare(simulation: pd.DataFrame, trajectory: pd.DataFrame) -> dict:
    """The comparison metrics (see the module docstring) as a dict."""
    for frame, cols, name in ((simulation, ("t_s", "x_m", "y_m", "s_m", "v_mps"), "simulation"),
                              (trajectory, ("t_s", "x_m", "y_m", "s_m", "v_mps"), "trajectory")):
        for c in cols:
            if c not in frame.columns:
                raise PipelineError(f"{name} column missing", key=c)
    ts = simulation["t_s"].to_numpy(float)
    tt = trajectory["t_s"].to_numpy(float)
    sel = (tt >= ts[0] - 1e-9) & (tt <= ts[-1] + 1e-9)
    if sel.sum() < 2:
        raise PipelineError("simulation and trajectory share fewer than 2 samples", key="t_s")
    tt = tt[sel]
    tr = {c: trajectory[c].to_numpy(float)[sel] for c in ("x_m", "y_m", "s_m", "v_mps")}
    sim = {c: np.interp(tt, ts, simulation[c].to_numpy(float)) for c in ("x_m", "y_m", "s_m", "v_mps")}
    dv = sim["v_mps"] - tr["v_mps"]
    dpos = np.hypot(sim["x_m"] - tr["x_m"], sim["y_m"] - tr["y_m"])
    s_track = tr["s_m"][-1] - tr["s_m"][0]
    s_sim = sim["s_m"][-1] - sim["s_m"][0]
    v_max = float(np.max(tr["v_mps"]))
    if not (s_track > 0 and v_max > 0):
        raise PipelineError("the tracked point does not move: relative differences are undefined",
                            key="s_m")
    rmse_v = float(np.sqrt(np.mean(dv ** 2)))
    return {
        "velocity_rel_diff_pct": 100.0 * rmse_v / v_max,
        "displacement_rel_diff_pct": 100.0 * abs(s_sim - s_track) / s_track,
        "velocity_rmse_mps": rmse_v,
        "position_rmse_m": float(np.sqrt(np.mean(dpos ** 2))),
        "max_position_error_m": float(np.max(dpos)),
        "displacement_signed_diff_pct": 100.0 * (s_sim - s_track) / s_track,
        "s_track_m": float(s_track),
        "s_sim_m": float(s_sim),
        "v_track_max_mps": v_max,
        "n_samples": int(tt.size),
        "t_start_s": float(tt[0]),
        "t_end_s": float(tt[-1]),
    }


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--simulation", required=True)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--out-comparison", required=True)
    args = parser.parse_args(argv)
    from pipeline.io import read_csv_table, write_json

    columns = ("t_s", "x_m", "y_m", "s_m", "v_mps")
    frames = [read_csv_table(path, columns=columns, drive=args.drive)
              for path in (args.simulation, args.trajectory)]
    try:
        result = compare(*frames)
    except PipelineError as exc:
        raise exc.with_context(drive=args.drive, file=args.simulation) from None
    result["checks"] = []  # a failed fit fails with the upstream checks named (pipeline.fit)
    write_json(args.out_comparison, result)


if __name__ == "__main__":
    run_stage(main, stage="compare")
