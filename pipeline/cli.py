"""The thin command-line layer shared by every stage (``python -m pipeline.<stage>``).

Stages parse their own arguments; this module gives them the common ones (drive id,
parameters as JSON) and turns a :class:`PipelineError` into one clear line and exit code 1.
"""
from __future__ import annotations

import argparse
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


def run_stage(main: Callable[[Sequence[str] | None], None], argv: Sequence[str] | None = None,
              *, stage: str) -> None:
    """Run a stage's ``main``; report a broken input as one line on stderr and exit 1."""
    logging.basicConfig(level=logging.INFO, format=f"%(asctime)s {stage} %(levelname)s %(message)s",
                        stream=sys.stderr)
    try:
        main(argv)
    except PipelineError as exc:
        print(f"slipstudy {stage} error: {exc.describe()}", file=sys.stderr)
        sys.exit(1)


def not_implemented(stage: str) -> None:
    """Fail loudly for a stage whose issue has not been built yet (never a placeholder output)."""
    raise PipelineError(f"stage '{stage}' is not implemented yet")
