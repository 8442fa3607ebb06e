"""Write one drive's Rerun recording (recording.rrd)."""
from __future__ import annotations

from typing import Sequence

from pipeline.cli import not_implemented, run_stage, stage_parser


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--video", required=True)
    parser.add_argument("--track", required=True)
    parser.add_argument("--sync", required=True)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--commanded", required=True)
    parser.add_argument("--slip-csv", required=True)
    parser.add_argument("--fit", required=True)
    parser.add_argument("--simulation", required=True)
    parser.add_argument("--out-recording", required=True)
    parser.parse_args(argv)
    not_implemented("recording")


if __name__ == "__main__":
    run_stage(main, stage="recording")
