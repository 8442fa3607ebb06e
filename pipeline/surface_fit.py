"""The fit of one robot/surface across its drives (``study/surfaces/<robot>/<surface>.json``).

Every model of :data:`pipeline.models.MODELS` that is fitted across drives is fitted on all the
drives of one robot/surface (one job per robot/surface, so that the surfaces are fitted in parallel
and a surface's folds and predictions wait for its own fit only). ``--drives-json`` names the inputs
of the robot/surface's drives (as for :mod:`pipeline.fold_fit`, see :mod:`pipeline.surfaces`),
``--params`` carries ``prediction``, ``model`` and ``robot`` (the robot's config, ``name``
included). Output::

    {"robot", "surface", "drives": [ids], "models": {name: FitOutcome.to_json()},
     "odometry": {...} or null}

``robot`` to ``models`` are the robot/surface's entry of ``study/surfaces.json``, ``odometry`` its
entry of ``study/odometry.json`` (``null`` without a kinematic fit): :mod:`pipeline.surfaces` joins
the robot/surfaces' files into those two.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Mapping, Sequence

from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError

log = logging.getLogger("slipstudy")


def fit_surface(drives: Sequence, robot: Mapping, surface: str, settings) -> dict:
    """The content of a robot/surface's JSON (see the module docstring) from its drives
    (:class:`pipeline.models.DriveData`, in memory); ``robot``: its config with ``name``."""
    from pipeline.surfaces import fit_models, odometry_entry

    drives = sorted(drives, key=lambda d: d.drive_id)
    if not drives:
        raise PipelineError("a robot/surface needs at least one drive to fit on", key="--drives-json")
    fits = fit_models(drives, robot, settings)
    odometry = odometry_entry(robot["name"], surface, fits["kinematic"]) if "kinematic" in fits else None
    return {"robot": robot["name"], "surface": surface, "drives": [d.drive_id for d in drives],
            "models": {name: f.to_json() for name, f in fits.items()}, "odometry": odometry}


def surface_fit(spec: Mapping[str, Mapping], robot: Mapping, settings) -> dict:
    """The content of a robot/surface's JSON from the files named in ``spec`` (its drives, all of
    one robot and surface)."""
    from pipeline.surfaces import groups_of, load_drives

    groups = groups_of(spec)
    if len(groups) != 1:
        raise PipelineError(f"the drives are of {len(groups)} robot/surfaces ({', '.join(groups) or 'none'}), "
                            "expected one", key="--drives-json")
    (key,) = groups
    robot_name, surface = key.split("/", 1)
    if robot.get("name") != robot_name:
        raise PipelineError(f"the drives are of robot {robot_name!r}, the parameters of {robot.get('name')!r}",
                            key="--params")
    return fit_surface(list(load_drives(spec).values()), robot, surface, settings)


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--drives-json", type=json.loads, required=True, help="the robot/surface's drives")
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    from pipeline.checks import explain_drives
    from pipeline.io import write_json
    from pipeline.models import Settings
    from pipeline.surfaces import firmware_lines, group_key

    settings = Settings.from_params(args.params.get("prediction", {}), args.params.get("model", {}))
    try:
        out = surface_fit(args.drives_json, args.params.get("robot", {}), settings)
    except PipelineError as exc:
        folders = {d: Path(f["trajectory"]).parent for d, f in args.drives_json.items()}
        raise PipelineError(explain_drives(exc.problem, folders), drive=exc.drive or args.drive,
                            file=exc.file, key=exc.key) from None
    if out["odometry"] is not None:
        for line in firmware_lines({group_key(out["robot"], out["surface"]): out["odometry"]}):
            log.info(line)
    write_json(args.out, out)


if __name__ == "__main__":
    run_stage(main, stage="surface_fit")
