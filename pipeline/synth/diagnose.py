"""Why a surface's slip fit misses the truth: the fold of one held-out example drive, refitted with
parts of its training drives' data replaced by the synthetic truth.

Each row fits the slip model (:mod:`pipeline.models.slip`) on the other drives of the held-out drive's
robot/surface, as its prediction fold does (:mod:`pipeline.fold_fit`), from the pipeline's results
(``trajectory.csv``, ``commanded.csv``, ``track.json``, ``sync.json``) with one part swapped:

* ``pipeline``: nothing (the fold's own fit);
* ``floor at the truth``: ``mu, B, C, E, r_e, f`` pinned at the floor's truth (within 1e-7; ``B``
  5e-7, through the fit's box in ``mu B C``, :mod:`pipeline.models.slip_space`), the
  nuisances (headings, scales, clock shifts, marker places) fitted: the cost the truth's tyre has on
  these data;
* ``truth wheel speeds``: every training drive's wheel log replaced by the truth's wheel speeds (1 kHz);
* ``truth marker paths``: every training drive's track replaced by the truth's marker path at the true
  clock (``truth/marker.csv`` at ``t_video_s + offset_s``);
* ``truth paths, pipeline clocks``: the same paths at the pipeline's clocks (``sync.json`` ``offset_s``):
  the sync's errors alone;
* ``pipeline tracks, true clocks``: the pipeline's tracks moved to the true clocks: the tracks' errors
  without the sync's.

Every row predicts the held-out drive from the pipeline's own data (``for_drive``, as
:mod:`pipeline.predict`). The truth is read here only, for the diagnosis: never in the pipeline.

``python -m pipeline.synth.diagnose --results-dir results [--held-out tags_turn]`` prints a markdown table.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Sequence

import numpy as np

#: step of the truth wheel speeds handed to the model, s
INPUT_STEP_S = 0.001
#: relative half-width of a pinned parameter's bounds
PIN_REL = 1e-7
#: the slip model's parameters of the floor (pinned in ``floor at the truth``)
FLOOR_PARAMS = ("mu", "pacejka_B", "pacejka_C", "pacejka_E", "effective_radius_m", "rolling_resistance")


def pinned_slip(values: dict):
    """A slip model whose parameters in ``values`` are pinned (bounds ``value (1 +- PIN_REL)``)."""
    from pipeline.models.slip import PARAM_NAMES, Slip

    class Pinned(Slip):
        def bounds(self, robot):
            lo, hi = super().bounds(robot)
            for k, v in values.items():
                i = PARAM_NAMES.index(k)
                lo[i], hi[i] = v - max(abs(v) * PIN_REL, 1e-12), v + max(abs(v) * PIN_REL, 1e-12)
            return lo, hi

        def starts(self, robot):
            return {n: {**s, **values} for n, s in super().starts(robot).items()}

    return Pinned()


def _truth(raw_dir: Path, drive_id: str) -> dict:
    return json.loads((raw_dir / drive_id / "truth" / "truth.json").read_text(encoding="utf-8"))


def sync_error_s(raw_dir: Path, results_dir: Path, drive_id: str) -> float:
    """The pipeline's clock offset minus the truth's, s (positive: the track runs late)."""
    sync = json.loads((results_dir / drive_id / "sync.json").read_text(encoding="utf-8"))
    return float(sync["offset_s"]) - float(_truth(raw_dir, drive_id)["offset_s"])


def retimed(d, dt_s: float):
    """Drive ``d`` with its track's clock moved by ``dt_s`` (t -> t + dt_s), cut to the wheel log."""
    tr = d.tracked
    t = tr.t_s + dt_s
    ok = (t >= d.wheels.t_s[0]) & (t <= d.wheels.t_s[-1])
    cut = {k: getattr(tr, k)[ok] for k in ("x_m", "y_m", "v_mps", "s_m")}
    return replace(d, tracked=replace(tr, t_s=t[ok], yaw_rad=None if tr.yaw_rad is None else tr.yaw_rad[ok], **cut))


def truth_track(raw_dir: Path, d):
    """Drive ``d`` with the truth's marker path at the true clock (its yaw where ``d`` has one)."""
    import pandas as pd

    from pipeline.models.base import Tracked

    mk = pd.read_csv(raw_dir / d.drive_id / "truth" / "marker.csv")
    t = mk["t_video_s"].to_numpy(float) + float(_truth(raw_dir, d.drive_id)["offset_s"])
    ok = (t >= d.wheels.t_s[0]) & (t <= d.wheels.t_s[-1])
    t, x, y = t[ok], mk["x_m"].to_numpy(float)[ok], mk["y_m"].to_numpy(float)[ok]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    yaw = mk["yaw_rad"].to_numpy(float)[ok] if d.tracked.yaw_rad is not None else None
    return replace(d, tracked=Tracked(t_s=t, x_m=x, y_m=y, v_mps=np.hypot(np.gradient(x, t), np.gradient(y, t)),
                                      s_m=s, yaw_rad=yaw))


def truth_wheels(d, r_nominal_m: float):
    """Drive ``d`` with the truth's wheel speeds (``INPUT_STEP_S``) over its wheel log's span."""
    from pipeline.models.base import WheelLog
    from pipeline.synth.scenarios import scenario
    from pipeline.synth.truth import simulate_truth

    sc = scenario(d.drive_id)
    sol = simulate_truth(sc.vehicle, sc.profile, sc.duration_s, sc.pose)
    t_log = np.arange(d.wheels.t_s[0], d.wheels.t_s[-1], INPUT_STEP_S)
    st = sol.state(np.clip(t_log - sc.log.t0_log_s + sc.log.start_s, 0.0, sol.t_end_s))
    return replace(d, wheels=WheelLog(t_s=t_log, wheel_m=(st[10:14] - st[10:14, :1]).T * r_nominal_m,
                                      speed_mps=st[6:10].T * r_nominal_m))


def drives_spec(raw_dir: Path, results_dir: Path, ids: Sequence[str]) -> dict:
    """``--drives-json`` of :mod:`pipeline.surfaces` for example drives tracked in a video."""
    from pipeline.config import read_yaml
    from pipeline.drives import marker_kind

    out = {}
    for d in ids:
        meta = read_yaml(raw_dir / d / "drive.yaml")
        marker = meta.get("marker") or {}
        out[d] = {"robot": meta["robot"], "surface": meta.get("surface") or "default",
                  "marker": marker_kind(meta, True), "marker_body_xy_m": marker.get("body_xy_m"),
                  "marker_body_xy_uncertainty_m": marker.get("body_xy_uncertainty_m"),
                  **{k: str(results_dir / d / f) for k, f in (("trajectory", "trajectory.csv"),
                                                               ("commanded", "commanded.csv"),
                                                               ("track", "track.json"), ("sync", "sync.json"))}}
    return out


def diagnose(held_out: str, raw_dir: Path, results_dir: Path, robot: dict, settings) -> list[dict]:
    """One row per variant (see the module docstring): the fitted floor, the cost and the held-out
    drive's prediction (``path_rmse_pct``, ``final_position_error_pct``)."""
    from pipeline.config import read_yaml
    from pipeline.models.slip import Slip
    from pipeline.predict import prediction_metrics
    from pipeline.surfaces import load_drives
    from pipeline.synth.oracle import truth_values
    from pipeline.synth.scenarios import scenario

    surface = read_yaml(raw_dir / held_out / "drive.yaml").get("surface")
    ids = sorted(p.name for p in raw_dir.iterdir() if (p / "truth").is_dir() and (results_dir / p.name).is_dir()
                 and read_yaml(p / "drive.yaml").get("surface") == surface)
    data = load_drives(drives_spec(raw_dir, results_dir, ids))
    target = data[held_out]
    train = [data[i] for i in ids if i != held_out]
    r_nom = float(robot["wheel_radius_m"])
    truth = truth_values(scenario(held_out).vehicle, (0.0, 0.0))
    variants = [
        ("pipeline", train, Slip()),
        ("floor at the truth", train, pinned_slip({k: truth[k] for k in FLOOR_PARAMS})),
        ("truth wheel speeds", [truth_wheels(d, r_nom) for d in train], Slip()),
        ("truth marker paths", [truth_track(raw_dir, d) for d in train], Slip()),
        ("truth paths, pipeline clocks", [retimed(truth_track(raw_dir, d), sync_error_s(raw_dir, results_dir, d.drive_id))
                                          for d in train], Slip()),
        ("pipeline tracks, true clocks", [retimed(d, -sync_error_s(raw_dir, results_dir, d.drive_id)) for d in train],
         Slip()),
    ]
    rows = [{"variant": "truth", "values": {k: truth[k] for k in FLOOR_PARAMS}}]
    for name, drives, model in variants:
        out = model.fit(drives, robot, settings)
        row = {"variant": name, "ok": out.ok, "values": {k: out.values.get(k) for k in FLOOR_PARAMS},
               "cost_m2": out.extra.get("cost_m2"), "residual_rms_m": out.residual_rms_m}
        if out.ok:
            o = model.for_drive(out, target)
            pose = model.initial_pose(o, target, robot, settings)
            m = prediction_metrics(model.simulate(o, target.wheels, pose, target.tracked.t_s, robot, settings),
                                   target.tracked)
            row.update(path_rmse_pct=m["path_rmse_pct"], final_position_error_pct=m["final_position_error_pct"])
        rows.append(row)
    return rows


def table(rows: Sequence[dict], held_out: str) -> str:
    """The rows as a markdown table."""
    lines = [f"| training data | μ | B | μ B C | r_e (m) | f | cost (m²) | {held_out} path RMSE / final |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        v = r["values"]
        tyre = (f"{v['mu']:.3f} | {v['pacejka_B']:.2f} | {v['mu'] * v['pacejka_B'] * v['pacejka_C']:.2f} | "
                f"{v['effective_radius_m']:.5f} | {v['rolling_resistance']:.4f}") if v.get("mu") is not None \
            else "— | — | — | — | —"
        cost = f"{r['cost_m2']:.3g}" if r.get("cost_m2") is not None else "—"
        pred = (f"{r['path_rmse_pct']:.2f} % / {r['final_position_error_pct']:.2f} %" if "path_rmse_pct" in r
                else "—")
        lines.append(f"| {r['variant']} | {tyre} | {cost} | {pred} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    from pipeline.config import read_yaml, validate_config
    from pipeline.docs import REPO
    from pipeline.models import Settings

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--results-dir", type=Path, required=True)
    parser.add_argument("--raw-dir", type=Path, default=REPO / "raw")
    parser.add_argument("--held-out", default="tags_turn")
    parser.add_argument("--config", type=Path, default=REPO / "config" / "config.yaml")
    args = parser.parse_args(argv)
    cfg = validate_config(read_yaml(args.config))
    meta = read_yaml(args.raw_dir / args.held_out / "drive.yaml")
    robot = dict(cfg["robots"][meta["robot"]], name=meta["robot"])
    settings = Settings.from_params(cfg["prediction"], cfg["model"])
    print(table(diagnose(args.held_out, args.raw_dir, args.results_dir, robot, settings), args.held_out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
