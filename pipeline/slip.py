"""Slip between wheel-commanded and tracked motion, per phase (slip.csv, slip.json)."""
from __future__ import annotations

from typing import Sequence

from pipeline.cli import not_implemented, run_stage, stage_parser


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--commanded", required=True)
    parser.add_argument("--out-slip-csv", required=True)
    parser.add_argument("--out-slip-json", required=True)
    parser.parse_args(argv)
    not_implemented("slip")


if __name__ == "__main__":
    run_stage(main, stage="slip")
