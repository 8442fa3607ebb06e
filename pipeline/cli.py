"""The thin command-line layer shared by every stage (``python -m pipeline.<stage>``).

Stages parse their own arguments; this module gives them the common ones (drive id,
parameters as JSON) and turns a :class:`PipelineError` into one clear line and exit code 1.
"""
from __future__ import annotations

import argparse
import errno
import json
import logging
import sys
from typing import Callable, Sequence

from pipeline.errors import PipelineError

log = logging.getLogger("slipstudy")


def stage_parser(description: str) -> argparse.ArgumentParser:
    """An argument parser with the arguments every stage takes."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--drive", required=True, help="drive id (the folder name in raw_dir)")
    parser.add_argument("--params", type=json.loads, default={},
                        help="stage parameters as JSON (from the validated config)")
    return parser


# Top-level keys of drive.yaml: an error about one of them is an error in the drive's metadata file.
DRIVE_YAML_KEYS = ("robot", "description", "surface", "video", "calibration", "marker", "encoder", "sync",
                  "motion", "wheels")


def _argument(argv: Sequence[str], name: str) -> str | None:
    for i, arg in enumerate(argv):
        if arg == name and i + 1 < len(argv):
            return argv[i + 1]
        if arg.startswith(name + "="):
            return arg.split("=", 1)[1]
    return None


def fill_context(exc: PipelineError, argv: Sequence[str]) -> PipelineError:
    """Name the drive (``--drive``) and, for a drive.yaml key, the metadata file (``--meta``)."""
    meta = _argument(argv, "--meta")
    about_meta = exc.key is not None and exc.key.split(".")[0] in DRIVE_YAML_KEYS
    return exc.with_context(drive=_argument(argv, "--drive"),
                            file=meta if about_meta and exc.file is None else None)


def run_stage(main: Callable[[Sequence[str] | None], None], argv: Sequence[str] | None = None,
              *, stage: str) -> None:
    """Run a stage's ``main``; report a broken input as one line on stderr and exit 1.

    The line always names the drive, and for problems with a ``drive.yaml`` key, that file.
    """
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {stage} %(levelname)s %(message)s",
                        stream=sys.stderr)
    args = list(sys.argv[1:] if argv is None else argv)
    try:
        main(args)
    except PipelineError as exc:
        print(f"slipstudy {stage} error: {fill_context(exc, args).describe()}", file=sys.stderr)
        sys.exit(1)
    except OSError as exc:
        if exc.errno not in NO_SPACE_ERRNOS:
            raise
        print(f"slipstudy {stage} error: {no_space_message(exc, args)}", file=sys.stderr)
        sys.exit(1)


# A full disk, an exhausted quota, a file-size limit: the same fix (make room, rerun).
NO_SPACE_ERRNOS = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


def no_space_message(exc: OSError, argv: Sequence[str]) -> str:
    """One line for a write that failed for lack of space, naming the drive and the outputs."""
    outputs = [argv[i + 1] for i, a in enumerate(argv[:-1]) if a.startswith("--out-")]
    where = exc.filename or (", ".join(outputs) if outputs else "its outputs")
    drive = _argument(argv, "--drive")
    return (f"{f'drive {drive!r}, ' if drive else ''}cannot write {where}: {exc.strerror} "
            f"(errno {errno.errorcode.get(exc.errno, exc.errno)}); free space on that file system "
            f"(or raise the quota / file-size limit) and run again: finished outputs are kept, "
            f"this job left no partial file")


def not_implemented(stage: str) -> None:
    """Fail loudly for a stage whose issue has not been built yet (never a placeholder output)."""
    raise PipelineError(f"stage '{stage}' is not implemented yet")
