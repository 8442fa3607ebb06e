"""Compare a synthetic drive's results with its ground truth (validation.json)."""
from __future__ import annotations

from typing import Sequence

from pipeline.cli import not_implemented, run_stage, stage_parser


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--truth", required=True)
    parser.add_argument("--track", required=True)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--sync", required=True)
    parser.add_argument("--slip-json", required=True)
    parser.add_argument("--out-validation", required=True)
    parser.parse_args(argv)
    not_implemented("validate")


if __name__ == "__main__":
    run_stage(main, stage="validate")
