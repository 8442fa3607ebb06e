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

``in_sample`` is true only for a lone drive (fitted on itself).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError


def fit_fold(drives: Sequence, held_out: Sequence[str], robot: dict, settings) -> dict:
    """The content of a fold's JSON (see the module docstring) from the drives fitted on
    (:class:`pipeline.models.DriveData`, in memory): the outcome of every model, plain odometry's
    nominal parameters included, so that a prediction reads everything from the fold."""
    from pipeline.surfaces import fit_models

    drives = sorted(drives, key=lambda d: d.drive_id)
    fitted_on = [d.drive_id for d in drives]
    if not fitted_on:
        raise PipelineError("a fold needs at least one drive to fit on", key="--drives-json")
    in_sample = set(fitted_on) == set(held_out)
    if not in_sample and set(fitted_on) & set(held_out):
        raise PipelineError("a fold's fit must not contain its held-out drives "
                            f"({', '.join(sorted(set(fitted_on) & set(held_out)))})", key="--held-out")
    fits = fit_models(drives, robot, settings, nominal=True)
    return {"held_out": sorted(held_out), "fitted_on": fitted_on, "in_sample": in_sample,
            "models": {name: f.to_json() for name, f in fits.items()}}


def fold_fit(spec: dict, held_out: Sequence[str], robot: dict, settings) -> dict:
    """The content of a fold's JSON from the files named in ``spec`` (the drives fitted on)."""
    from pipeline.surfaces import load_drives

    data = load_drives(spec)
    first = spec[sorted(spec)[0]]
    return {"robot": first["robot"], "surface": first.get("surface") or "default",
            **fit_fold(list(data.values()), held_out, robot, settings)}


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--drives-json", type=json.loads, required=True, help="the drives fitted on")
    parser.add_argument("--held-out", type=json.loads, required=True, help="the fold's drives (JSON list)")
    parser.add_argument("--fold", type=int, required=True)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    from pipeline.checks import explain_drives
    from pipeline.io import write_json
    from pipeline.models import Settings

    settings = Settings.from_params(args.params.get("prediction", {}), args.params.get("model", {}))
    folders = {d: Path(f["trajectory"]).parent for d, f in args.drives_json.items()}
    try:
        out = fold_fit(args.drives_json, args.held_out, args.params.get("robot", {}), settings)
    except PipelineError as exc:
        raise PipelineError(explain_drives(exc.problem, folders), drive=exc.drive or args.drive,
                            file=exc.file, key=exc.key) from None
    write_json(args.out, {**out, "fold": args.fold})


if __name__ == "__main__":
    run_stage(main, stage="fold_fit")
