"""Compare a Tracker export/project with the pipeline's track (tracker_comparison.json)."""
from __future__ import annotations

from typing import Sequence

from pipeline.cli import not_implemented, run_stage, stage_parser


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--track", required=True)
    parser.add_argument("--tracker", required=True)
    parser.add_argument("--out-comparison", required=True)
    parser.parse_args(argv)
    not_implemented("tracker_io")


if __name__ == "__main__":
    run_stage(main, stage="tracker_io")
