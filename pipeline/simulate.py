"""Run the RK4 model with the fitted torque (simulation.csv)."""
from __future__ import annotations

from typing import Sequence

from pipeline.cli import not_implemented, run_stage, stage_parser


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--fit", required=True)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--out-simulation", required=True)
    parser.parse_args(argv)
    not_implemented("simulate")


if __name__ == "__main__":
    run_stage(main, stage="simulate")
