"""The fit of one half of a robot/surface's prediction folds (``study/folds/<robot>/<surface>/half<h>.json``).

The models whose fit is an expensive search (:attr:`pipeline.models.Model.warm_starts`: the slip
model's multi-start) are fitted on the drives of half ``h`` of the folds
(:func:`pipeline.surfaces.fold_halves`). A fold of the other half starts its search from this fit
(:mod:`pipeline.fold_fit` ``--start``): these drives are all among its training drives, none is held
out. The robot/surface's own fit (:mod:`pipeline.surface_fit` ``--start``) starts from the larger
half's (:func:`pipeline.surfaces.surface_start_half`).
Nothing here is a prediction or a figure of the study: it is where the searches start.

``--drives-json`` names the inputs of the half's drives (as for :mod:`pipeline.surfaces`). Output::

    {"robot", "surface", "half", "drives": [ids], "models": {name: FitOutcome.to_json()}}
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError


def fit_half(drives: Sequence, robot: dict, settings) -> dict:
    """The content of a half's JSON (without ``robot``, ``surface`` and ``half``) from its drives
    (:class:`pipeline.models.DriveData`, in memory)."""
    from pipeline.surfaces import fit_models

    drives = sorted(drives, key=lambda d: d.drive_id)
    if not drives:
        raise PipelineError("a half of the folds needs at least one drive to fit on", key="--drives-json")
    fits = fit_models(drives, robot, settings, warm_only=True)
    return {"drives": [d.drive_id for d in drives], "models": {name: f.to_json() for name, f in fits.items()}}


def half_fit(spec: dict, robot: dict, settings) -> dict:
    """The content of a half's JSON (without ``half``) from the files named in ``spec``."""
    from pipeline.surfaces import load_drives, one_group

    robot_name, surface = one_group(spec, robot)
    return {"robot": robot_name, "surface": surface,
            **fit_half(list(load_drives(spec).values()), robot, settings)}


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--drives-json", type=json.loads, required=True, help="the half's drives")
    parser.add_argument("--half", type=int, choices=(0, 1), required=True)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    from pipeline.checks import explain_drives
    from pipeline.io import write_json
    from pipeline.models import Settings

    settings = Settings.from_params(args.params.get("prediction", {}), args.params.get("model", {}))
    try:
        out = half_fit(args.drives_json, args.params.get("robot", {}), settings)
    except PipelineError as exc:
        folders = {d: Path(f["trajectory"]).parent for d, f in args.drives_json.items()}
        raise PipelineError(explain_drives(exc.problem, folders), drive=exc.drive or args.drive,
                            file=exc.file, key=exc.key) from None
    write_json(args.out, {**out, "half": args.half})


if __name__ == "__main__":
    run_stage(main, stage="half_fit")
