"""docs/formats.md's output tables, read as the user reads them, checked against a real run.

Each row ``| `file` | ... |`` of the results tables names a file; its code spans name the
columns or keys. The check: a CSV's first code span is the first columns of the file, in order;
a JSON's first code span lists keys the file has; and every column and top-level key the file
has (for the study files: those of each ``robot/surface`` or model entry) is named somewhere in
its row (a wheel name stands for all four: ``FL_vel_rads`` documents ``FR_vel_rads``...; a key
``x_stderr`` is documented by ``x`` and ``_stderr``).
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import pandas as pd

ROW = re.compile(r"^\| `([^`|]+)` \| (.*) \|$")
CODE = re.compile(r"`([^`]+)`")
WORD = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
WHEELS = ("FL", "FR", "RL", "RR")


def output_rows(text: str) -> dict[str, str]:
    """``{file: row}`` of the tables between '## Results' and '## Definitions'."""
    body = text[text.index("## Results"):text.index("## Definitions")]
    return {m.group(1): m.group(2) for m in map(ROW.match, body.splitlines())
            if m and m.group(1).endswith((".csv", ".json"))}


def first_list(row: str) -> list[str]:
    """The names of the row's first code span (a comma-separated list)."""
    return [w.strip() for w in CODE.findall(row)[0].split(",") if WORD.fullmatch(w.strip())]


def named(row: str) -> set[str]:
    """Every identifier in the row's code spans, wheel names expanded to all four wheels."""
    words = {w for span in CODE.findall(row) for w in WORD.findall(span)}
    for w in list(words):
        for a in WHEELS:
            if a in w.split("_"):
                words |= {w.replace(a, b) for b in WHEELS}
    return words


def documented(name: str, words: set[str]) -> bool:
    return name in words or (name.endswith("_stderr") and name[:-7] in words and "_stderr" in words)


def disagreements(formats_md: Path, drive_dir: Path, study_dir: Path) -> list[str]:
    """What the files of one drive (and the study) do that formats.md does not say, or the reverse."""
    rows = output_rows(formats_md.read_text(encoding="utf-8"))
    out = []
    for name, row in rows.items():
        base = study_dir if name.startswith("study/") else drive_dir
        path = base / name.split("/", 1)[1] if "/" in name else base / name
        if not path.is_file():
            continue
        words = named(row)
        if name.endswith(".csv"):
            cols = list(pd.read_csv(path, nrows=0).columns)
            want = first_list(row)
            if cols[:len(want)] != want:
                out.append(f"{name}: columns start {cols[:len(want)]}, formats.md says {want}")
            out += [f"{name}: column {c} not in formats.md" for c in cols if not documented(c, words)]
            continue
        data = json.loads(path.read_text(encoding="utf-8"))
        if name.startswith("study/") or name == "<id>/prediction.json":
            entries = [e for e in data.values() if isinstance(e, dict)]   # prediction.json: checks, envelope lists
            if name == "study/surfaces.json":
                entries += [m for e in entries for m in e.get("models", {}).values()]
        else:
            entries = [data]
            out += [f"{name}: key {k} of formats.md missing" for k in first_list(row) if k not in data]
        out += [f"{name}: key {k} not in formats.md" for e in entries for k in e
                if not documented(k, words)]
    return sorted(set(out))
