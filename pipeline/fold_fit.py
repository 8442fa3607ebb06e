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


def fold_fit(spec: dict, held_out: Sequence[str], robot: dict, settings) -> dict:
    """The content of a fold's JSON (see the module docstring)."""
    from pipeline.surfaces import fit_models, load_drives

    fitted_on = sorted(spec)
    in_sample = set(fitted_on) == set(held_out)
    if not in_sample and set(fitted_on) & set(held_out):
        raise PipelineError("a fold's fit must not contain its held-out drives "
                            f"({', '.join(sorted(set(fitted_on) & set(held_out)))})", key="--held-out")
    data = load_drives(spec)
    fits = fit_models([data[i] for i in fitted_on], robot, settings)
    first = spec[fitted_on[0]]
    return {"robot": first["robot"], "surface": first.get("surface") or "default", "held_out": sorted(held_out),
            "fitted_on": fitted_on, "in_sample": in_sample,
            "models": {name: f.to_json() for name, f in fits.items()}}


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
