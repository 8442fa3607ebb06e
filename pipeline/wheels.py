"""Wheel log (CSV or ROS bag) to commanded displacement (commanded.csv)."""
from __future__ import annotations

from typing import Sequence

from pipeline.cli import not_implemented, run_stage, stage_parser


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--wheel-log", required=True)
    parser.add_argument("--out-commanded", required=True)
    parser.parse_args(argv)
    not_implemented("wheels")


if __name__ == "__main__":
    run_stage(main, stage="wheels")
