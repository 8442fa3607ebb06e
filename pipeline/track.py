"""Track the marked body point in the video (track.csv, Tracker-importable text)."""
from __future__ import annotations

from typing import Sequence

from pipeline.cli import not_implemented, run_stage, stage_parser


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--video", required=True)
    parser.add_argument("--out-track", required=True)
    parser.add_argument("--out-tracker-text", required=True)
    parser.parse_args(argv)
    not_implemented("track")


if __name__ == "__main__":
    run_stage(main, stage="track")
