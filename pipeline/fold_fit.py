"""The fit of one prediction fold (``study/folds/<robot>/<surface>/fold<k>.json``).

Every model of :data:`pipeline.models.MODELS` is fitted on the drives of the other folds of the
robot/surface (:func:`pipeline.surfaces.prediction_folds`; ``prediction.max_folds``): up to that many
drives each fold is one drive (leave one out), beyond it drive ``i`` of the sorted ids is in fold
``i mod max_folds``. :mod:`pipeline.predict` then predicts each drive of the fold from this fit, so a
fold's drives share one fit and a surface costs ``min(n, max_folds)`` fits.

``--drives-json`` names the inputs of the drives fitted on (as for :mod:`pipeline.surfaces`),
``--held-out`` the fold's drives (JSON list). Output::

    {"robot", "surface", "fold", "held_out": [ids], "fitted_on": [ids], "in_sample": bool,
     "models": {name: FitOutcome.to_json()}}

``in_sample`` is true only for a lone drive (fitted on itself). Its fit is then the fit of the
robot/surface (:mod:`pipeline.surface_fit`, the same drives, robot and settings): with
``--surface-fit`` (``study/surfaces/<robot>/<surface>.json``) the fitted models are taken from there
instead of being fitted a second time, and only the nominal ones (plain odometry) are computed here.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Mapping, Sequence

from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError


def fit_fold(drives: Sequence, held_out: Sequence[str], robot: dict, settings, *,
             surface_fit: Mapping | None = None) -> dict:
    """The content of a fold's JSON (see the module docstring) from the drives fitted on
    (:class:`pipeline.models.DriveData`, in memory): the outcome of every model, plain odometry's
    nominal parameters included, so that a prediction reads everything from the fold.

    ``surface_fit``: the robot/surface's fit (:mod:`pipeline.surface_fit`, its entry of
    ``study/surfaces.json``); an in-sample fold (a lone drive) takes its fitted models from it when
    it was fitted on the same drives."""
    from pipeline.models import MODELS
    from pipeline.surfaces import fit_models

    drives = sorted(drives, key=lambda d: d.drive_id)
    fitted_on = [d.drive_id for d in drives]
    if not fitted_on:
        raise PipelineError("a fold needs at least one drive to fit on", key="--drives-json")
    in_sample = set(fitted_on) == set(held_out)
    if not in_sample and set(fitted_on) & set(held_out):
        raise PipelineError("a fold's fit must not contain its held-out drives "
                            f"({', '.join(sorted(set(fitted_on) & set(held_out)))})", key="--held-out")
    reused = {}
    if in_sample and surface_fit is not None:
        if sorted(surface_fit.get("drives") or []) != fitted_on:
            raise PipelineError(f"the surface's fit is of drives {surface_fit.get('drives')}, "
                                f"the fold's of {fitted_on}: rerun its surface_fit job", key="--surface-fit")
        reused = dict(surface_fit["models"])
    fits = fit_models(drives, robot, settings, nominal=True, skip=reused)
    models = {name: reused[name] if name in reused else fits[name].to_json()
              for name in MODELS if name in reused or name in fits}
    return {"held_out": sorted(held_out), "fitted_on": fitted_on, "in_sample": in_sample, "models": models}


def fold_fit(spec: dict, held_out: Sequence[str], robot: dict, settings, *,
             surface_fit: Mapping | None = None) -> dict:
    """The content of a fold's JSON from the files named in ``spec`` (the drives fitted on);
    ``surface_fit``: the content of the robot/surface's ``study/surfaces/<robot>/<surface>.json``,
    for an in-sample fold (:func:`fit_fold`)."""
    from pipeline.surfaces import group_key, load_drives

    data = load_drives(spec)
    first = spec[sorted(spec)[0]]
    surface = first.get("surface") or "default"
    if surface_fit is not None and (surface_fit.get("robot"), surface_fit.get("surface")) != (first["robot"], surface):
        raise PipelineError(f"the fit is of {group_key(surface_fit.get('robot'), surface_fit.get('surface'))}, "
                            f"the fold of {group_key(first['robot'], surface)}", key="--surface-fit")
    return {"robot": first["robot"], "surface": surface,
            **fit_fold(list(data.values()), held_out, robot, settings, surface_fit=surface_fit)}


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--drives-json", type=json.loads, required=True, help="the drives fitted on")
    parser.add_argument("--held-out", type=json.loads, required=True, help="the fold's drives (JSON list)")
    parser.add_argument("--fold", type=int, required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--surface-fit", help="study/surfaces/<robot>/<surface>.json: an in-sample fold's "
                                              "fit is taken from it")
    args = parser.parse_args(argv)
    from pipeline.checks import explain_drives
    from pipeline.io import read_json_object, write_json
    from pipeline.models import Settings

    settings = Settings.from_params(args.params.get("prediction", {}), args.params.get("model", {}))
    folders = {d: Path(f["trajectory"]).parent for d, f in args.drives_json.items()}
    try:
        surface_fit = None if args.surface_fit is None else read_json_object(args.surface_fit, drive=args.drive)
        out = fold_fit(args.drives_json, args.held_out, args.params.get("robot", {}), settings,
                       surface_fit=surface_fit)
    except PipelineError as exc:
        raise PipelineError(explain_drives(exc.problem, folders), drive=exc.drive or args.drive,
                            file=exc.file or (args.surface_fit if exc.key == "--surface-fit" else None),
                            key=exc.key) from None
    if surface_fit is not None and out["in_sample"]:
        print(f"fold {args.fold}: in sample, the fitted models taken from {args.surface_fit}", file=sys.stderr)
    write_json(args.out, {**out, "fold": args.fold})


if __name__ == "__main__":
    run_stage(main, stage="fold_fit")
