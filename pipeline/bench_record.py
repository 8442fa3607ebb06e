"""Committed records of ``make bench`` runs (``docs/bench/<date>.jsonl``), the source of the
documentation's timing figures.

Timings depend on the machine and its load: CI cannot measure them again and get the same
numbers. So one run's output is committed with the facts it depends on (a first line
``{"record": "make bench", "date", "commit", "machine", "load_1min", "note"}``, then the run's
lines as ``make bench`` printed them), ``pipeline.docs`` renders the ``bench_*`` blocks of the
docs from the newest record, and the tests check that the docs equal that rendering.

``python -m pipeline.bench_record BENCH_OUTPUT.jsonl --commit REV --machine TEXT --load LOAD
[--date YYYY-MM-DD] [--note TEXT]`` writes ``docs/bench/<date>.jsonl``; then
``python -m pipeline.docs --only bench_model bench_tracking`` (no study needed).
"""
from __future__ import annotations

import argparse
import json
from datetime import date as _date
from pathlib import Path
from typing import Sequence

from pipeline.errors import PipelineError

REPO = Path(__file__).resolve().parent.parent
RECORD_DIR = REPO / "docs" / "bench"
HEADER_KEYS = ("record", "date", "commit", "machine", "load_1min", "note")


def write_record(bench_lines: Sequence[str], out_dir: Path, *, commit: str, machine: str,
                 load_1min: float, day: str, note: str = "") -> Path:
    """Write one record (header + the run's JSON lines) to ``out_dir/<day>.jsonl``."""
    records = []
    for i, line in enumerate(bench_lines, 1):
        if line.strip():
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise PipelineError(f"line {i} is not JSON ({exc.msg}); expected make bench's output",
                                    key=f"line {i}") from None
    if not records:
        raise PipelineError("no bench record in the file; expected make bench's output")
    header = {"record": "make bench", "date": day, "commit": commit, "machine": machine,
              "load_1min": load_1min, "note": note}
    out = Path(out_dir) / f"{day}.jsonl"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in [header, *records]), encoding="utf-8")
    tmp.replace(out)
    return out


def latest_record(record_dir: Path = RECORD_DIR) -> tuple[dict, dict[str, dict]]:
    """The newest record: its header and its figures by name."""
    files = sorted(Path(record_dir).glob("*.jsonl"))
    if not files:
        raise PipelineError(f"no bench record in {record_dir}; run `make bench` and "
                            "`python -m pipeline.bench_record` (see its --help)")
    path = files[-1]
    lines = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    header = lines[0]
    missing = [k for k in HEADER_KEYS if k not in header]
    if header.get("record") != "make bench" or missing:
        raise PipelineError(f"{path}: the first line must be the record's header with keys "
                            f"{', '.join(HEADER_KEYS)} (missing: {', '.join(missing) or 'record'})")
    return dict(header, file=path.relative_to(REPO).as_posix() if path.is_relative_to(REPO) else str(path)), \
        {r["name"]: r for r in lines[1:] if "name" in r}


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("bench_output", help="what `make bench` printed (one JSON object a line)")
    parser.add_argument("--commit", required=True, help="the commit the run was made at")
    parser.add_argument("--machine", required=True, help="cores, CPU, shared or not")
    parser.add_argument("--load", type=float, required=True, help="1-minute load average during the run")
    parser.add_argument("--date", default=_date.today().isoformat())
    parser.add_argument("--note", default="")
    parser.add_argument("--out-dir", default=str(RECORD_DIR))
    args = parser.parse_args(argv)
    lines = Path(args.bench_output).read_text(encoding="utf-8").splitlines()
    print(write_record(lines, Path(args.out_dir), commit=args.commit, machine=args.machine,
                       load_1min=args.load, day=args.date, note=args.note))


if __name__ == "__main__":
    main()
