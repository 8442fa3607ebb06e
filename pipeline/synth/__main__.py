"""Generate the example drives: ``python -m pipeline.synth --out raw [--only <drive_id>]``.

Not part of the workflow's default target: the drives it writes are committed in ``raw/``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Sequence

from pipeline.synth import tracker_marks
from pipeline.synth.scenarios import SCENARIOS
from pipeline.synth.write import generate_drive

# Drives shipped with simulated Tracker hand marks (tracker.txt), so the study compares with them.
WITH_TRACKER_MARKS = ("paper_straight",)


def _one(job) -> dict:
    out, name, png, overrides = job
    summary = generate_drive(out, name, still_png=png, **overrides)
    if name in WITH_TRACKER_MARKS:
        tracker_marks.main([summary["folder"]])
    return summary


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", required=True, help="raw folder to write the drives into")
    parser.add_argument("--only", action="append", choices=sorted(SCENARIOS),
                        help="generate only this drive (repeatable)")
    parser.add_argument("--frames-dir", default="docs/frames",
                        help="where to save one PNG frame per drive ('' = none)")
    parser.add_argument("--jobs", type=int, default=1, help="drives generated in parallel")
    parser.add_argument("--width", type=int, help="override the video width (px)")
    parser.add_argument("--height", type=int, help="override the video height (px)")
    parser.add_argument("--duration-s", type=float,
                        help="compress the whole timeline to this many seconds (tiny test drives)")
    parser.add_argument("--supersample", type=int, help="override the anti-aliasing factor")
    args = parser.parse_args(argv)
    names = args.only or list(SCENARIOS)
    t0 = time.perf_counter()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)          # --out may name a folder that does not exist yet
    overrides = {k: v for k, v in (("width", args.width), ("height", args.height),
                                   ("duration_s", args.duration_s),
                                   ("supersample", args.supersample)) if v is not None}
    jobs = [(out, name, Path(args.frames_dir) / f"{name}.png" if args.frames_dir else None, overrides)
            for name in names]
    if args.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor
        with ProcessPoolExecutor(args.jobs) as pool:
            summaries = list(pool.map(_one, jobs))
    else:
        summaries = map(_one, jobs)
    for summary in summaries:
        print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in summary.items()}),
              flush=True)
    print(json.dumps({"total_s": round(time.perf_counter() - t0, 2)}), file=sys.stderr)


if __name__ == "__main__":
    main()
