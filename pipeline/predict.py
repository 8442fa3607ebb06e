"""Validation by prediction: a drive predicted from its wheel log and initial pose (prediction.csv/json).

For every model of :data:`pipeline.models.MODELS`, the parameters are fitted on the **other** drives of
the drive's robot/surface (the drives of the other prediction folds, :mod:`pipeline.fold_fit`: leave one
out up to ``prediction.max_folds`` drives, k-fold beyond; on the drive itself, ``in_sample: true``, only
when no other drive shares the surface), then the drive is predicted from its own wheel log (``commanded.csv``) and
its initial pose (the first tracked point; the heading that aligns the early predicted path with the
tracked one, or the measured ``yaw_rad`` where ``trajectory.csv`` has it), at the tracked samples.

``prediction.csv``: ``t_s, model, x_m, y_m, v_mps, yaw_rad``. ``prediction.json``, per model:

* ``path_rmse_m``: RMS distance between the predicted and the tracked point over the drive;
* ``final_position_error_m``: that distance at the last shared sample;
* ``distance_m``: the tracked path length; ``path_rmse_pct`` and ``final_position_error_pct``: the two
  errors as % of it;
* ``distance_error_pct``: 100 (s_pred(T) - s_track(T)) / s_track(T);
* ``speed_rmse_mps``: RMS of v_pred - v_track;
* ``fitted_on``, ``in_sample``; ``ok: false`` with a ``message`` where the model does not apply or
  its fit failed (then no path and no errors).

and, besides the models, ``checks`` (:mod:`pipeline.checks`: ``prediction_outside_training`` where the
drive drives beyond its training drives' envelope) and ``envelope``: one row per excitation measure of
:mod:`pipeline.prediction_envelope` (``measure, unit, drive_value, training_max, training_drive``; empty
in sample, where there is no other drive to compare with).

The fit comes from the drive's fold (``--fits``, the JSON of :mod:`pipeline.fold_fit`, which must not
contain the drive unless in sample); ``--drives-json`` names this drive's inputs as for
:mod:`pipeline.surfaces`, ``--training-commanded-json`` the ``commanded.csv`` of every drive of the
fold's ``fitted_on`` (``{drive id: path}``: their envelope).
"""
from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError

PREDICTION_COLUMNS = ["t_s", "model", "x_m", "y_m", "v_mps", "yaw_rad"]
log = logging.getLogger("slipstudy")
METRIC_KEYS = ("path_rmse_m", "final_position_error_m", "distance_error_pct", "speed_rmse_mps",
               "path_rmse_pct", "final_position_error_pct", "distance_m")


def prediction_metrics(path: pd.DataFrame, tracked) -> dict:
    """Errors of a predicted path against the tracked motion (see the module docstring)."""
    e = np.hypot(path["x_m"].to_numpy() - tracked.x_m, path["y_m"].to_numpy() - tracked.y_m)
    xp, yp = path["x_m"].to_numpy(), path["y_m"].to_numpy()
    s_pred = float(np.sum(np.hypot(np.diff(xp), np.diff(yp))))
    s_track = float(tracked.s_m[-1] - tracked.s_m[0])
    dist = s_track if s_track > 0 else float("nan")
    rmse = float(np.sqrt(np.mean(e ** 2)))
    return {"path_rmse_m": rmse, "final_position_error_m": float(e[-1]),
            "distance_error_pct": 100.0 * (s_pred - s_track) / dist,
            "speed_rmse_mps": float(np.sqrt(np.mean((path["v_mps"].to_numpy() - tracked.v_mps) ** 2))),
            "path_rmse_pct": 100.0 * rmse / dist, "final_position_error_pct": 100.0 * float(e[-1]) / dist,
            "distance_m": s_track}


def prediction_errors(prediction: pd.DataFrame, trajectory: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """``model -> DataFrame t_s, error_m``: distance between each model's predicted point and the
    tracked one (trajectory interpolated linearly onto the prediction's times)."""
    out = {}
    t_tr = trajectory["t_s"].to_numpy(float)
    for name, g in prediction.groupby("model", sort=False):
        t = g["t_s"].to_numpy(float)
        dx = g["x_m"].to_numpy(float) - np.interp(t, t_tr, trajectory["x_m"].to_numpy(float))
        dy = g["y_m"].to_numpy(float) - np.interp(t, t_tr, trajectory["y_m"].to_numpy(float))
        out[str(name)] = pd.DataFrame({"t_s": t, "error_m": np.hypot(dx, dy)})
    return out


def predict_fold(target, fold: Mapping, robot: Mapping, settings) -> tuple[pd.DataFrame, dict]:
    """Predict ``target`` (DriveData) from its fold's fit (the JSON content of :mod:`pipeline.fold_fit`).

    Returns
    -------
    paths : DataFrame
        :data:`PREDICTION_COLUMNS`, the models one after the other.
    summary : dict
        ``model -> metrics`` (the content of ``prediction.json``).
    """
    from pipeline.models import FitOutcome

    fits = {name: FitOutcome.from_json(e) for name, e in fold["models"].items()}
    return predict_from_fits(target, fits, fold["fitted_on"], bool(fold["in_sample"]), robot, settings)


def predict_from_fits(target, fits: Mapping, fitted_on: Sequence[str], in_sample: bool, robot: Mapping,
                      settings) -> tuple[pd.DataFrame, dict]:
    """Predict ``target`` with the fitted ``fits`` (model name -> FitOutcome, on ``fitted_on``).

    Raises
    ------
    PipelineError
        ``fitted_on`` contains the target but the prediction is not in sample (a leak).
    """
    from pipeline.models import MODELS, FitOutcome

    if not in_sample and target.drive_id in fitted_on:
        raise PipelineError("the fit of a prediction contains the predicted drive", key="fitted_on",
                            drive=target.drive_id)
    frames, summary = [], {}
    for name, model in MODELS.items():
        entry = {"fitted_on": list(fitted_on), "in_sample": bool(in_sample)}
        outcome = fits.get(name)
        if outcome is None:
            outcome = FitOutcome(model=name, ok=False, message="no fit of this model in the fold")
        if not outcome.ok:
            summary[name] = {**entry, "ok": False, "message": outcome.message,
                             **{k: None for k in METRIC_KEYS}}
            continue
        try:
            outcome = model.for_drive(outcome, target)
            pose = model.initial_pose(outcome, target, robot, settings)
            path = model.simulate(outcome, target.wheels, pose, target.tracked.t_s, robot, settings)
        except PipelineError as exc:
            summary[name] = {**entry, "ok": False, "message": f"prediction failed: {exc.describe()}",
                             **{k: None for k in METRIC_KEYS}}
            continue
        if not np.all(np.isfinite(path[["x_m", "y_m", "v_mps"]].to_numpy())):
            summary[name] = {**entry, "ok": False, "message": "the prediction diverged (non-finite path)",
                             **{k: None for k in METRIC_KEYS}}
            continue
        summary[name] = {**entry, "ok": True, "message": "", **prediction_metrics(path, target.tracked),
                         "initial_yaw_rad": pose.yaw_rad,
                         "parameters": {k: float(v) for k, v in outcome.values.items()}}
        frames.append(path.assign(model=name)[PREDICTION_COLUMNS])
    paths = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=PREDICTION_COLUMNS)
    return paths, summary


def envelope_checks(target, training: Mapping[str, pd.DataFrame], track_m: float, *, in_sample: bool,
                    margin: float) -> tuple[list, list[dict]]:
    """``(checks, envelope rows)`` of a prediction (:mod:`pipeline.prediction_envelope`): ``target``
    (DriveData) against the wheel logs of its training drives (``drive id -> commanded.csv``); none in
    sample (the drive is its own training drive)."""
    from pipeline.models.base import WHEELS
    from pipeline.prediction_envelope import drive_envelope, envelope_rows, outside_training

    if in_sample or not training:
        return [], []
    own = drive_envelope(target.wheels.t_s, target.wheels.wheel_m, track_m)
    others = {d: drive_envelope(c["t_s"].to_numpy(float), c[[f"{w}_m" for w in WHEELS]].to_numpy(float), track_m)
              for d, c in training.items()}
    return outside_training(own, others, margin=margin), envelope_rows(own, others)


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--drives-json", type=json.loads, required=True, help="this drive's inputs")
    parser.add_argument("--fits", required=True, help="the fold's fit (pipeline.fold_fit)")
    parser.add_argument("--training-commanded-json", type=json.loads, default={},
                        help="{drive id: commanded.csv} of the fold's training drives (their envelope)")
    parser.add_argument("--out-prediction-csv", required=True)
    parser.add_argument("--out-prediction-json", required=True)
    args = parser.parse_args(argv)
    from pipeline.checks import CheckParams, checks_json, log_checks
    from pipeline.io import read_csv_table, write_csv, write_json
    from pipeline.models import Settings
    from pipeline.models.base import WHEELS
    from pipeline.surfaces import load_drives

    settings = Settings.from_params(args.params.get("prediction", {}), args.params.get("model", {}))
    spec = args.drives_json
    if args.drive not in spec:
        raise PipelineError("--drives-json does not name this drive", key=args.drive)
    target = load_drives({args.drive: spec[args.drive]})[args.drive]
    robot = args.params.get("robot", {})
    fold = json.loads(Path(args.fits).read_text(encoding="utf-8"))
    if args.drive not in fold.get("held_out", []):
        raise PipelineError(f"{args.fits} is not the fit of this drive's fold", key="held_out", file=args.fits)
    from pipeline.checks import explain_drives

    folders = {d: Path(f["trajectory"]).parent for d, f in spec.items()}
    folders.update({d: Path(spec[args.drive]["trajectory"]).parent.parent / d for d in fold["fitted_on"]})
    try:
        paths, summary = predict_fold(target, fold, robot, settings)
    except PipelineError as exc:
        raise PipelineError(explain_drives(exc.problem, folders), drive=exc.drive or args.drive,
                            file=exc.file, key=exc.key) from None
    for entry in summary.values():   # a failed fit or prediction names the checks that may explain it
        if isinstance(entry, dict) and entry.get("ok") is False \
                and not str(entry.get("message", "")).startswith("does not apply"):
            entry["message"] = explain_drives(str(entry["message"]), folders)
    in_sample = bool(fold.get("in_sample"))
    missing = [d for d in fold["fitted_on"] if d not in args.training_commanded_json]
    if missing and not in_sample:
        raise PipelineError(f"--training-commanded-json lacks the fold's training drives {missing} "
                            "(their commanded.csv gives the training envelope)", key="fitted_on", file=args.fits)
    training = {} if in_sample else {
        d: read_csv_table(args.training_commanded_json[d], columns=("t_s", *(f"{w}_m" for w in WHEELS)), drive=d)
        for d in fold["fitted_on"]}
    if "track_m" not in robot:
        raise PipelineError("the robot has no track_m (the yaw rate from the wheels needs it)", key="robot.track_m")
    checks, rows = envelope_checks(target, training, float(robot["track_m"]), in_sample=in_sample,
                                   margin=CheckParams.from_config(args.params.get("checks")).envelope_margin)
    log_checks(log, checks)
    summary["checks"] = checks_json(checks)
    summary["envelope"] = rows
    write_csv(args.out_prediction_csv, paths)
    write_json(args.out_prediction_json, summary)


if __name__ == "__main__":
    run_stage(main, stage="predict")
