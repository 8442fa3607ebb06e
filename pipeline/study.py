"""Summarise every drive of the study (study/summary.csv, study/report.html)."""
from __future__ import annotations

from typing import Sequence

from pipeline.cli import not_implemented, run_stage, stage_parser


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--results-dir", required=True)
    parser.add_argument("--out-summary", required=True)
    parser.add_argument("--out-report", required=True)
    parser.add_argument("--drives", nargs="*", default=[])
    parser.parse_args(argv)
    not_implemented("study")


if __name__ == "__main__":
    run_stage(main, stage="study")
