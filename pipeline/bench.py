"""``make bench``: one JSON object a line, ``{"name": ..., "value": ..., "unit": ...}``.

Each benchmark family lives beside the code it measures and returns a list of such records;
every figure is put next to a peer or limit measured in the same run.
"""
from __future__ import annotations

import json
import sys


def main() -> None:
    from pipeline import bench_model, bench_scale, bench_slip, bench_tracking

    failures = 0
    for family in (bench_tracking, bench_model, bench_slip, bench_scale):
        try:
            records = family.run()
        except Exception as exc:  # report and go on: one broken family must not hide the others
            print(json.dumps({"name": family.__name__, "error": str(exc)}), flush=True)
            failures += 1
            continue
        for record in records:
            print(json.dumps(record), flush=True)
    sys.exit(1 if failures else 0)


if __name__ == "__main__":
    main()
