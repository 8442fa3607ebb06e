"""Fit the effective drive torque course of the RK4 model (fit.json)."""
from __future__ import annotations

from typing import Sequence

from pipeline.cli import not_implemented, run_stage, stage_parser


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--commanded", required=True)
    parser.add_argument("--slip-csv", required=True)
    parser.add_argument("--out-fit", required=True)
    parser.parse_args(argv)
    not_implemented("fit")


if __name__ == "__main__":
    run_stage(main, stage="fit")
