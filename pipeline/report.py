"""Write one drive's self-contained HTML report (report.html)."""
from __future__ import annotations

from typing import Sequence

from pipeline.cli import not_implemented, run_stage, stage_parser


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--plots-dir", required=True)
    parser.add_argument("--sync", required=True)
    parser.add_argument("--slip-json", required=True)
    parser.add_argument("--fit", required=True)
    parser.add_argument("--comparison", required=True)
    parser.add_argument("--out-report", required=True)
    parser.add_argument("--validation")
    parser.add_argument("--tracker-comparison")
    parser.parse_args(argv)
    not_implemented("report")


if __name__ == "__main__":
    run_stage(main, stage="report")
