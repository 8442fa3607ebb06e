"""``make scale``: the study's cost as the number of drives grows.

Generates the largest N of short synthetic drives once (small frames, a few seconds, the example
scenarios in turn with their own random seeds) into a temporary raw folder, then for each N runs
the whole study on the first N of them (a fresh results folder each, ``--cores`` as given) and
prints, per N: the wall time, the wall time per drive, the marginal wall time of each drive added
since the previous N, the CPU time of every process of the run (and what the machine's other users took
meanwhile: the machine may be shared), and the time of the study-level
joint fits (rule ``surface_fit``, the fit of each robot/surface on its drives, ``surfaces``, which
joins them, ``fold_fit``, the fit of each prediction fold on the other folds' drives, and ``predict``:
they grow with the number of drives sharing a robot and surface). Nothing is written outside the
temporary folders, which are removed at the end.

``python -m pipeline.bench_scale --n 1 8 32 100 [--cores 2]``; ``make bench``
runs :func:`run` (N = 1 and 4) as one of its families.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Sequence

REPO = Path(__file__).resolve().parent.parent
#: a scaled drive: small frames and a few seconds (the tests' tiny drives are the same size)
WIDTH, HEIGHT, DURATION_S = 320, 240, 3.0
JOINT_RULES = ("surface_fit", "surfaces", "fold_fit", "predict")
#: committed run records, the source of README's scale table (pipeline.docs ``scale_runs``)
RECORD_DIR = REPO / "docs" / "scale"
RECORD_KEYS = ("record", "date", "commit", "machine", "note")
#: what a record's row measures (its ``kind``): the example drives of raw/, or N scaled drives
ROW_KINDS = ("examples", "scaled")


def drive_plan(n: int) -> list[tuple[str, str, int]]:
    """``(drive_id, scenario, seed)`` of the first ``n`` scaled drives: the example scenarios in
    turn, each drive with its own seed (sensor noise, clicks, floor texture)."""
    from pipeline.synth.scenarios import SCENARIOS

    names = sorted(SCENARIOS)
    return [(f"scale_{i:03d}_{names[i % len(names)]}", names[i % len(names)], 1000 + i)
            for i in range(n)]


def _generate(job: tuple[str, str, str, int]) -> str:
    from pipeline.synth.scenarios import scenario
    from pipeline.synth.write import generate_drive

    raw, drive_id, name, seed = job
    sc = replace(scenario(name), seed=seed)
    generate_drive(raw, sc, width=WIDTH, height=HEIGHT, duration_s=DURATION_S, drive_id=drive_id)
    return drive_id


def generate(raw: Path, n: int, jobs: int) -> float:
    """Generate the first ``n`` scaled drives into ``raw``; return the seconds it took."""
    t0 = time.perf_counter()
    todo = [(str(raw), d, name, seed) for d, name, seed in drive_plan(n)]
    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(jobs) as pool:
            list(pool.map(_generate, todo))
    else:
        list(map(_generate, todo))
    return time.perf_counter() - t0


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _machine_busy_s() -> float | None:
    """CPU seconds the whole machine has spent busy since boot (every user; Linux /proc/stat)."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            fields = [int(v) for v in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    return (sum(fields) - fields[3] - fields[4]) / os.sysconf("SC_CLK_TCK")   # minus idle, iowait


def _seconds_by_rule(results: Path) -> dict[str, float]:
    """Job seconds (the ``s`` column of the benchmark files) summed per rule: a drive's
    ``<id>/benchmarks/<rule>.tsv`` and the study's ``study/benchmarks/<rule>[_<wildcards>].tsv``
    (the study-level rules named by :data:`JOINT_RULES` and ``study``)."""
    study_rules = sorted((*JOINT_RULES, "study"), key=len, reverse=True)
    out: dict[str, float] = {}
    for path in results.glob("*/benchmarks/*.tsv"):
        rule = path.stem
        if path.parent.parent.name == "study":
            rule = next((r for r in study_rules if rule == r or rule.startswith(f"{r}_")), rule)
        with open(path, newline="", encoding="utf-8") as fh:
            out[rule] = out.get(rule, 0.0) + sum(float(row["s"]) for row in csv.DictReader(fh, delimiter="\t"))
    return {r: out[r] for r in sorted(out)}


def run_study(raw: Path, results: Path, *, cores: int, fork_server: bool = True) -> dict:
    """One study run; its wall time, CPU time (every process) and joint-fit time. With
    ``fork_server`` the jobs are forked from the workflow's fork server (pipeline.forkserver):
    their CPU is still in the CPU of the snakemake process's children, which waits for it."""
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join((str(Path(sys.executable).parent), env.get("PATH", "")))
    cmd = [str(Path(sys.executable).parent / "snakemake"), "--cores", str(cores), "--config",
           f"raw_dir={raw}", f"results_dir={results}", f"fork_server={fork_server}"]
    load0, busy0 = os.getloadavg()[0], _machine_busy_s()
    cpu0, t0 = _children_cpu_s(), time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    cpu = _children_cpu_s() - cpu0
    busy1, load1 = _machine_busy_s(), os.getloadavg()[0]
    # what the machine's other users took meanwhile (a shared machine: the wall time depends on it)
    others = None if busy0 is None or busy1 is None else max(0.0, busy1 - busy0 - cpu)
    if proc.returncode != 0:
        tail = (proc.stdout + proc.stderr)[-3000:]
        raise RuntimeError(f"the study on {raw} failed (exit {proc.returncode}):\n{tail}")
    by_rule = _seconds_by_rule(results)
    return {"fork_server": fork_server, "wall_s": wall, "cpu_s": cpu, "load_1min": (load0 + load1) / 2, "others_cpu_s": others,
            **{f"{r}_s": by_rule.get(r, 0.0) for r in JOINT_RULES}, "rule_s": {r: round(v, 2) for r, v in by_rule.items()}}


def scale(ns: Sequence[int], *, cores: int = 2, jobs: int = 2,
          keep: str | None = None, on_row=None, fork_server: bool = True) -> list[dict]:
    """Measure the study for every N in ``ns``; one row per N, each also passed to ``on_row`` as
    soon as it is measured (a long run stopped at N = 32 keeps the rows of the smaller N)."""
    ns = sorted(set(ns))
    work = Path(keep) if keep else Path(tempfile.mkdtemp(prefix="slipstudy-scale-"))
    try:
        source = work / "drives"
        source.mkdir(parents=True, exist_ok=True)
        have = {p.name for p in source.iterdir() if p.is_dir()}
        missing = [d for d, _, _ in drive_plan(ns[-1]) if d not in have]
        gen_s = generate(source, ns[-1], jobs) if missing else 0.0
        rows, prev = [], None
        for n in ns:
            raw = work / f"raw_{n}"
            shutil.rmtree(raw, ignore_errors=True)
            raw.mkdir()
            for d, _, _ in drive_plan(n):
                (raw / d).symlink_to(source / d, target_is_directory=True)
            results = work / f"results_{n}"
            shutil.rmtree(results, ignore_errors=True)
            row = {"n_drives": n, **run_study(raw, results, cores=cores, fork_server=fork_server)}
            row["per_drive_s"] = row["wall_s"] / n
            row["marginal_s"] = (None if prev is None else
                                 (row["wall_s"] - prev["wall_s"]) / (n - prev["n_drives"]))
            row["cpu_per_drive_s"] = row["cpu_s"] / n
            row["marginal_cpu_s"] = (None if prev is None else
                                     (row["cpu_s"] - prev["cpu_s"]) / (n - prev["n_drives"]))
            row["generation_s"] = gen_s
            rows.append(row)
            if on_row is not None:
                on_row(row)
            prev = row
            shutil.rmtree(results, ignore_errors=True)
            shutil.rmtree(raw, ignore_errors=True)
        return rows
    finally:
        if not keep:
            shutil.rmtree(work, ignore_errors=True)


def table(rows: Sequence[dict], *, cores: int) -> str:
    """The rows as a Markdown table."""
    head = ("| N | wall s | per drive s | marginal s/drive | CPU s | CPU s per drive | marginal CPU s/drive "
            "| joint fits s (surface_fit + surfaces + fold_fit + predict) | load (1 min) |\n"
            "|---|---|---|---|---|---|---|---|---|\n")

    def opt(v):
        return "" if v is None else format(v, ".2f")

    body = "".join(
        f"| {r['n_drives']} | {r['wall_s']:.1f} | {r['per_drive_s']:.2f} | {opt(r['marginal_s'])} "
        f"| {r['cpu_s']:.1f} | {r['cpu_s'] / r['n_drives']:.2f} | {opt(r.get('marginal_cpu_s'))} | "
        f"{sum(r.get(f'{rule}_s', 0.0) for rule in JOINT_RULES):.1f} | "
        f"{r['load_1min']:.1f} |\n"
        for r in rows)
    return (f"{head}{body}\n{cores} cores, drives {WIDTH}x{HEIGHT} px, "
            f"{DURATION_S:g} s each")


def projection(rows: Sequence[dict], n: int, *, cores: int) -> dict | None:
    """What ``n`` drives would cost, extended from the CPU time of the two largest measured runs
    (their CPU seconds per added drive; the CPU time, unlike the wall time, hardly depends on what
    the machine's other users do). ``None`` when fewer than two runs were measured or ``n`` was.

    The joint fits grow faster than linearly with the drives of a surface, so this is a lower
    bound; the wall time is at least the CPU time over ``cores`` (an otherwise idle machine).
    """
    done = sorted(rows, key=lambda r: r["n_drives"])
    if len(done) < 2 or any(r["n_drives"] == n for r in done):
        return None
    a, b = done[-2], done[-1]
    per_added = (b["cpu_s"] - a["cpu_s"]) / (b["n_drives"] - a["n_drives"])
    cpu = b["cpu_s"] + per_added * (n - b["n_drives"])
    return {"n_drives": n, "cpu_s": cpu, "min_wall_s": cpu / cores, "cpu_per_added_drive_s": per_added,
            "from_n": [a["n_drives"], b["n_drives"]]}


def write_record(rows: Sequence[dict], path: Path, *, commit: str, machine: str, day: str,
                 note: str = "") -> Path:
    """A run record: a header line, then one JSON line per measured row (``kind`` (:data:`ROW_KINDS`),
    ``label``, ``n_drives``, ``wall_s``, ``cpu_s``, ``load_1min``, optionally ``fork_server``,
    ``others_cpu_s`` and the joint-fit times)."""
    from pipeline.errors import PipelineError

    for r in rows:
        if r.get("kind") not in ROW_KINDS:
            raise PipelineError(f"a record's row needs 'kind', one of {', '.join(ROW_KINDS)}; got {r.get('kind')!r}",
                                file=path)
    header = {"record": "study scale", "date": day, "commit": commit, "machine": machine, "note": note}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("".join(json.dumps(r) + "\n" for r in [header, *rows]), encoding="utf-8")
    tmp.replace(path)
    return path


def read_records(record_dir: Path = RECORD_DIR) -> list[tuple[dict, list[dict]]]:
    """Every record of ``record_dir`` (sorted by file name): its header and its rows."""
    from pipeline.errors import PipelineError

    out = []
    for path in sorted(Path(record_dir).glob("*.jsonl")):
        lines = [json.loads(x) for x in path.read_text(encoding="utf-8").splitlines() if x.strip()]
        head = lines[0] if lines else {}
        missing = [k for k in RECORD_KEYS if k not in head]
        if head.get("record") != "study scale" or missing:
            raise PipelineError(f"the first line must be the record's header with keys "
                                f"{', '.join(RECORD_KEYS)} (missing: {', '.join(missing) or 'record'})",
                                file=path)
        for i, r in enumerate(lines[1:], start=2):
            if r.get("kind") not in ROW_KINDS:
                raise PipelineError(f"line {i}: key 'kind' must be one of {', '.join(ROW_KINDS)} (got "
                                    f"{r.get('kind')!r}): 'examples' for a run on the example drives, 'scaled' "
                                    "for pipeline.bench_scale's scaled drives", file=path)
        rel = path.relative_to(REPO).as_posix() if path.is_relative_to(REPO) else str(path)
        out.append((dict(head, file=rel), lines[1:]))
    return out


def run() -> list[dict]:
    """``make bench`` family: N = 1 and 4, two cores."""
    records = []
    for r in scale([1, 4], cores=2):
        n = r["n_drives"]
        records += [
            {"name": f"scale_wall_n{n}", "value": round(r["wall_s"], 2), "unit": "s",
             "note": f"whole study on {n} drive(s) of {WIDTH}x{HEIGHT} px, {DURATION_S:g} s, 2 cores"},
            {"name": f"scale_per_drive_n{n}", "value": round(r["per_drive_s"], 2), "unit": "s/drive",
             "note": f"load {r['load_1min']:.1f} at the start"},
        ]
    return records


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--n", type=int, nargs="+", default=[1, 8, 32, 100],
                        help="numbers of drives to run the study on")
    parser.add_argument("--cores", type=int, default=2)
    parser.add_argument("--jobs", type=int, default=2, help="drives generated in parallel")
    parser.add_argument("--fork-server", action=argparse.BooleanOptionalAction, default=True,
                        help="run the jobs through the workflow's fork server (config fork_server, on by "
                        "default as in the workflow; --no-fork-server: every job its own process)")
    parser.add_argument("--keep", help="work folder to keep (and reuse) instead of a temporary one")
    parser.add_argument("--record", help="also write the rows as a run record (docs/scale/<name>.jsonl, "
                        "README's scale table: then python -m pipeline.docs --only scale_runs)")
    parser.add_argument("--commit", default="", help="with --record: the commit measured")
    parser.add_argument("--machine", default="", help="with --record: cores, CPU, shared or not")
    parser.add_argument("--note", default="", help="with --record: anything else the figures depend on")
    args = parser.parse_args(argv)
    if args.record and not (args.commit and args.machine):
        parser.error("--record needs --commit and --machine")
    if min(args.n) < 1:
        parser.error("--n: every number of drives must be at least 1")
    def show(r: dict) -> None:
        print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()}),
              flush=True)

    rows = scale(args.n, cores=args.cores, jobs=args.jobs, keep=args.keep, on_row=show,
                 fork_server=args.fork_server)
    print(table(rows, cores=args.cores))
    for n in (100,):
        p = projection(rows, n, cores=args.cores)
        if p is not None:
            print(f"N = {n} not measured; from N = {p['from_n'][0]} -> {p['from_n'][1]} "
                  f"({p['cpu_per_added_drive_s']:.1f} CPU s per added drive): at least "
                  f"{p['cpu_s']:.0f} CPU s, at least {p['min_wall_s'] / 60:.1f} min wall on "
                  f"{args.cores} cores")
    if args.record:
        from datetime import date

        labelled = [dict(r, kind="scaled", label=f"{r['n_drives']} scaled drive(s)") for r in rows]
        print(write_record(labelled, Path(args.record), commit=args.commit, machine=args.machine,
                           day=date.today().isoformat(), note=args.note))


if __name__ == "__main__":
    main()
