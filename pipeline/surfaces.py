"""Study-level fits across the drives of each robot/surface (study/odometry.json, study/surfaces.json).

Drives with the same ``robot`` and ``surface`` (drive.yaml) share the physical parameters of the floor
and the tyres. Every model of :data:`pipeline.models.MODELS` that is fitted across drives is fitted once
per robot/surface on all of its drives, one job per robot/surface (:mod:`pipeline.surface_fit`,
``study/surfaces/<robot>/<surface>.json``); this stage (``--fits``: those files) joins them into

* ``study/odometry.json``: per ``robot/surface`` the kinematic model's ``effective_radius_m`` and
  ``icr_expansion`` with their ``_stderr``, the drives used, ``n_samples``, and what to set in a LEO
  Rover's firmware (``angular_velocity_multiplier``, also printed);
* ``study/surfaces.json``: per ``robot/surface`` the fitted parameters of every model fitted across
  drives (name, value, ``stderr``, unit), the drives used and the residuals; a model that does not apply
  to the robot or whose fit failed says so (``ok: false`` and ``message``).

This module also holds what the fits across drives share (:mod:`pipeline.surface_fit`,
:mod:`pipeline.fold_fit`, :mod:`pipeline.predict`): the prediction folds, reading the drives, fitting
the models. The inputs of each drive are named in ``--drives-json`` of those stages: ``{drive_id:
{"robot": ..., "surface": ...,
"trajectory": path, "commanded": path, "track": path, "sync": path, "marker": kind, "marker_body_xy_m": [x, y] or null,
"marker_body_xy_uncertainty_m": sd}}``
(``track``: the video's ``track.json``, only for a drive tracked in a video; its calibration's scale
uncertainty is the prior width of the slip model's per-drive calibration scale; ``sync``: the drive's
``sync.json``, whose offset uncertainty is the prior width of the slip model's per-drive clock shift; ``marker``: the tracked
point's kind, :func:`pipeline.drives.marker_kind`, drives with the same marker share its place on the body;
``marker_body_xy_m``: drive.yaml's tape-measured place of it, a Gaussian prior of that width in the fits).
"""
from __future__ import annotations

import json
import logging
import math
from dataclasses import replace
from pathlib import Path
from typing import Collection, Mapping, Sequence

from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError

log = logging.getLogger("slipstudy")


def group_key(robot: str, surface: str) -> str:
    return f"{robot}/{surface}"


def prediction_folds(drive_ids: Sequence[str], max_folds: int) -> list[list[str]]:
    """The prediction folds of one robot/surface's drives (config ``prediction.max_folds``).

    Drive ``i`` of the sorted ids is in fold ``i mod min(n, max_folds)``: up to ``max_folds`` drives
    every fold is one drive (leave one out); beyond, ``max_folds`` folds (k-fold). A drive is predicted
    with parameters fitted on the drives of the other folds, so a surface costs ``min(n, max_folds)``
    fits whatever its size; a lone drive is its own fold, fitted on itself (``in_sample``).
    """
    ids = sorted(drive_ids)
    k = max(1, min(len(ids), int(max_folds)))
    return [ids[f::k] for f in range(k)]


def spread(drive_ids: Sequence[str], n: int) -> list[str]:
    """``n`` of the drives, evenly spaced in sorted order (the middle drive of each of ``n`` equal
    runs of the sorted ids); all of them when there are no more than ``n``. Chosen by the ids alone,
    never by a drive's data or results."""
    ids = sorted(drive_ids)
    if n >= len(ids):
        return ids
    return [ids[(2 * i + 1) * len(ids) // (2 * n)] for i in range(max(0, n))]


def fold_training(drive_ids: Sequence[str], fold: int, max_folds: int,
                  max_training: int = 0) -> tuple[list[str], list[str]]:
    """``(held out, fitted on)`` of fold ``fold``: its drives, and the drives of the other folds (the
    fold itself where there is no other drive). With ``max_training`` (config
    ``prediction.max_training_drives``; 0: no limit) a fold is fitted on at most that many of them,
    :func:`spread` evenly over them in sorted order, so that a study's folds stop growing with its
    drives. The choice depends on the ids alone, never on a drive's data or fit."""
    folds = prediction_folds(drive_ids, max_folds)
    held = folds[fold]
    train = [d for f, ids in enumerate(folds) if f != fold for d in ids]
    if not train:
        return held, list(held)
    if max_training and len(train) > max_training:
        train = spread(train, int(max_training))
    return held, train


def load_drives(spec: Mapping[str, Mapping]) -> dict:
    """``drive_id -> DriveData`` from the files named in ``spec`` (see the module docstring)."""
    from pipeline.io import read_csv_table
    from pipeline.models import drive_data

    out = {}
    for drive_id, files in sorted(spec.items()):
        trajectory = read_csv_table(files["trajectory"], columns=("t_s", "x_m", "y_m", "s_m", "v_mps"),
                                    drive=drive_id)
        commanded = read_csv_table(files["commanded"], columns=("t_s",), drive=drive_id)
        try:
            d = drive_data(drive_id, trajectory, commanded)
        except PipelineError as exc:
            raise exc.with_context(drive=drive_id, file=files["trajectory"]) from None
        xy = files.get("marker_body_xy_m")
        out[drive_id] = replace(d, scale_rel_uncertainty=calibration_scale_uncertainty(files.get("track"), drive_id),
                                sync_uncertainty_s=sync_uncertainty(files.get("sync"), drive_id),
                                marker=str(files.get("marker") or ""),
                                marker_body_xy_m=None if xy is None else (float(xy[0]), float(xy[1])),
                                marker_body_xy_uncertainty_m=float(files.get("marker_body_xy_uncertainty_m")
                                                                   or d.marker_body_xy_uncertainty_m))
    return out


def calibration_scale_uncertainty(track_json: str | None, drive_id: str) -> float | None:
    """The relative scale uncertainty of a video drive's calibration (``track.json``
    ``calibration.scale_rel_uncertainty``); ``None`` without a video (motion capture: an exact scale)."""
    if not track_json:
        return None
    try:
        cal = json.loads(Path(track_json).read_text(encoding="utf-8")).get("calibration") or {}
    except (OSError, ValueError) as exc:
        raise PipelineError(f"cannot read the calibration's scale uncertainty: {exc}", file=str(track_json),
                            key="calibration.scale_rel_uncertainty", drive=drive_id) from None
    value = cal.get("scale_rel_uncertainty")
    if value is None:
        return None
    value = float(value)
    if not (math.isfinite(value) and value >= 0):
        raise PipelineError(f"calibration.scale_rel_uncertainty must be a number >= 0, got {value!r}",
                            file=str(track_json), key="calibration.scale_rel_uncertainty", drive=drive_id)
    return value or None


def sync_uncertainty(sync_json: str | None, drive_id: str) -> float | None:
    """The standard error of a drive's estimated clock offset (``sync.json`` ``uncertainty_s``);
    ``None`` without the file or for an offset given in drive.yaml (``uncertainty_s`` 0: exact)."""
    if not sync_json:
        return None
    try:
        value = json.loads(Path(sync_json).read_text(encoding="utf-8")).get("uncertainty_s")
    except (OSError, ValueError) as exc:
        raise PipelineError(f"cannot read the clock offset's uncertainty: {exc}", file=str(sync_json),
                            key="uncertainty_s", drive=drive_id) from None
    if value is None:
        return None
    value = float(value)
    if not (math.isfinite(value) and value >= 0):
        raise PipelineError(f"uncertainty_s must be a number >= 0, got {value!r}", file=str(sync_json),
                            key="uncertainty_s", drive=drive_id)
    return value or None


def groups_of(spec: Mapping[str, Mapping]) -> dict[str, list[str]]:
    """``robot/surface -> [drive ids]``, sorted."""
    groups: dict[str, list[str]] = {}
    for drive_id, files in sorted(spec.items()):
        groups.setdefault(group_key(files["robot"], files.get("surface") or "default"), []).append(drive_id)
    return groups


def fit_models(drives: Sequence, robot: Mapping, settings, nominal: bool = False,
               skip: Collection[str] = ()) -> dict:
    """``model name -> FitOutcome`` of every model fitted across drives, on ``drives``; with
    ``nominal`` also the models that fit nothing (plain odometry: its nominal parameters). The
    models named in ``skip`` are left out (a caller that has their fit already)."""
    from pipeline.models import MODELS, FitOutcome

    out = {}
    for name, model in MODELS.items():
        if (not model.fitted and not nominal) or name in skip:
            continue
        why = model.applies(robot)
        if why is not None:
            out[name] = FitOutcome(model=name, ok=False, drives=[d.drive_id for d in drives],
                                   message=f"does not apply: {why}")
            continue
        out[name] = model.fit(drives, robot, settings)
        # the fit's warnings (marker_place_disagrees, clock_shift_disagrees)
        for entry in out[name].extra.get("checks") or []:
            log.warning("check %s %s: %s", entry["name"], name, entry["message"])
    return out


def odometry_entry(robot_name: str, surface: str, outcome) -> dict:
    """The ``study/odometry.json`` entry of one robot/surface from the kinematic model's fit."""
    entry = {"robot": robot_name, "surface": surface, "ok": outcome.ok, "message": outcome.message,
             "drives": list(outcome.drives), "n_samples": int(outcome.n_samples),
             "residual_rms_m": outcome.residual_rms_m if outcome.ok else None}
    for name, value in outcome.values.items():
        entry[name] = value
        entry[f"{name}_stderr"] = outcome.stderr.get(name)
    for key in ("kinematics", "firmware", "lever", "initial_yaw_rad", "n_effective_residuals",
                "stderr_autocorrelation_factor"):
        if key in outcome.extra:
            entry[key] = outcome.extra[key]
    return entry


SURFACE_ENTRY_KEYS = ("robot", "surface", "drives", "models")


def study_files(fits: Sequence[Mapping], names: Sequence[str] | None = None) -> tuple[dict, dict]:
    """The contents of ``study/odometry.json`` and ``study/surfaces.json`` from the fits of the
    robot/surfaces (:mod:`pipeline.surface_fit`'s outputs, in any order; ``names``: their files, for
    the messages). The robot/surfaces come in the order of :func:`groups_of` (by their first drive
    id), so the files do not depend on the order the fits are given in."""
    names = list(names) if names is not None else [f"fit {i}" for i in range(len(fits))]
    checked = []
    for fit, name in zip(fits, names):
        for key in SURFACE_ENTRY_KEYS:
            if key not in fit:
                raise PipelineError("key missing (expected a robot/surface's fit: rerun its surface_fit job)",
                                    file=name, key=key)
        if not fit["drives"]:
            raise PipelineError("a robot/surface's fit names no drive", file=name, key="drives")
        checked.append((min(fit["drives"]), name, fit))
    odometry, surfaces, where = {}, {}, {}
    for _, name, fit in sorted(checked, key=lambda c: c[0]):
        key = group_key(fit["robot"], fit["surface"])
        if key in where:
            raise PipelineError(f"{key} is fitted twice, also in {where[key]}", file=name, key="surface")
        where[key] = name
        if fit.get("odometry") is not None:
            odometry[key] = fit["odometry"]
        surfaces[key] = {k: fit[k] for k in SURFACE_ENTRY_KEYS}
    return odometry, surfaces


#: a fitted angular_velocity_multiplier is advised only when its standard error is below this fraction
#: of it: the firmware's default (1.76) is itself a calibration, and a setting known to tens of percent
#: is no better
MULTIPLIER_REL_STDERR_MAX = 0.05


def firmware_lines(odometry: Mapping) -> list[str]:
    """One line per robot/surface: the LEO Rover firmware setting to use (a multiplier whose standard
    error exceeds :data:`MULTIPLIER_REL_STDERR_MAX` of it is reported, not advised)."""
    lines = []
    for key, e in odometry.items():
        fw = e.get("firmware")
        if e.get("ok") and e.get("lever"):      # a mecanum robot: no LEO firmware key to set
            lv = e["lever"]
            se = lv.get("effective_lever_m_stderr")
            lever = (f"effective l + w {lv['effective_lever_m']:.4f} m" if se is not None and math.isfinite(se)
                     else "effective l + w not identifiable from these drives (no turns)")
            lines.append(f"{key}: effective wheel radius {e['effective_radius_m']:.5f} m, "
                         f"{lever} (nominal {lv['nominal_lever_m']:.4f} m)")
            continue
        if not e.get("ok") or not fw:
            lines.append(f"{key}: no kinematic fit ({e.get('message')})")
            continue
        se = fw.get("angular_velocity_multiplier_stderr")
        radius = f"effective wheel radius {e['effective_radius_m']:.5f} m (nominal {fw['with_wheel_radius_m']} m)"
        mult = fw.get("angular_velocity_multiplier")
        # no turn in the drives: the fit keeps the nominal yaw factor (stderr null)
        if mult is None or se is None or not math.isfinite(se):
            lines.append(f"{key}: angular_velocity_multiplier not identifiable from these drives (no turns; "
                         f"keep the firmware's, default {fw['firmware_default']}); {radius}")
            continue
        if se > MULTIPLIER_REL_STDERR_MAX * abs(mult):
            lines.append(f"{key}: angular_velocity_multiplier poorly determined by these drives ({mult:.3f} +- "
                         f"{se:.3f}, {100 * se / abs(mult):.0f} %); keep the firmware's (default "
                         f"{fw['firmware_default']}) until drives that turn more on this floor narrow it; {radius}")
            continue
        lines.append(f"{key}: set angular_velocity_multiplier to {mult:.3f} (+- {se:.3f}) "
                     f"(firmware default {fw['firmware_default']}); {radius}")
    return lines


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--fits", nargs="+", required=True,
                        help="the robot/surfaces' fits (study/surfaces/<robot>/<surface>.json)")
    parser.add_argument("--out-odometry", required=True)
    parser.add_argument("--out-surfaces", required=True)
    args = parser.parse_args(argv)
    from pipeline.io import read_json_object, write_json

    fits = [read_json_object(path, drive=args.drive) for path in args.fits]
    odometry, surfaces = study_files(fits, args.fits)
    for line in firmware_lines(odometry):
        print(line)
        log.info(line)
    write_json(args.out_odometry, odometry)
    write_json(args.out_surfaces, surfaces)


if __name__ == "__main__":
    run_stage(main, stage="surfaces")
