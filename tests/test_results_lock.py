"""One run per results_dir (a real flock held by another process), the leftovers of a killed run
removed by the next, and a full disk reported as one line."""
from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys

import pytest

from pipeline.io import atomic_path
from pipeline.results_lock import LOCK_NAME, claim_results_dir, is_partial, sweep_partials
from tests.conftest import REPO, SNAKEMAKE, VENV_BIN, snakemake_env, write_drive_folder

HOLDER = """
import sys, time
from pipeline.results_lock import claim_results_dir
claim = claim_results_dir(sys.argv[1])
print("held", flush=True)
time.sleep(120)
"""


def run_dry(raw, results):
    return subprocess.run([SNAKEMAKE, "-n", "--config", f"raw_dir={raw}", f"results_dir={results}"],
                          cwd=REPO, capture_output=True, text=True, env=snakemake_env(), timeout=120)


def test_the_temporary_names_of_our_writers_are_recognised(tmp_path):
    with atomic_path(tmp_path / "recording.rrd") as tmp:
        assert is_partial(tmp.name), tmp.name
        assert tmp.name.startswith(".recording.rrd.partial-")
    for name in (".plots.partial-x1y2z3a4", ".track.csv.partial-abcd1234.csv",
                 ".recording.rrd.k2j3h4g5.rrd", ".plots.a1b2c3d4"):
        assert is_partial(name), name
    for name in (".keepme", ".snakemake_timestamp", "recording.rrd", ".git", "plots.partial-x"):
        assert not is_partial(name), name


def test_sweep_removes_only_leftovers_where_outputs_are_written(tmp_path):
    drive = tmp_path / "d1"
    (drive / "plots").mkdir(parents=True)
    leftovers = [drive / ".recording.rrd.partial-abc.rrd", drive / ".track.csv.k2j3h4g5.csv",
                 drive / "plots" / ".x.png.partial-1", tmp_path / "study" / ".summary.csv.partial-q"]
    (tmp_path / "study").mkdir()
    for path in leftovers:
        path.write_text("partial")
    (drive / ".plots.partial-xyz").mkdir()
    (drive / ".plots.partial-xyz" / "fig.png").write_text("partial")
    kept = [drive / ".keepme", drive / "track.csv", drive / "plots" / "fig.png", tmp_path / ".hidden"]
    for path in kept:
        path.write_text("keep")
    removed = sweep_partials(tmp_path)
    assert sorted(map(str, removed)) == sorted(map(str, leftovers + [drive / ".plots.partial-xyz"]))
    assert all(not p.exists() for p in leftovers) and not (drive / ".plots.partial-xyz").exists()
    assert all(p.read_text() == "keep" for p in kept)


def test_claim_cleans_leftovers_and_a_second_claim_in_another_process_is_refused(tmp_path):
    (tmp_path / "d1").mkdir()
    (tmp_path / "d1" / ".fit.json.partial-abc.json").write_text("{")
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(tmp_path)], cwd=REPO,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert not (tmp_path / "d1" / ".fit.json.partial-abc.json").exists()
        from pipeline.errors import PipelineError
        with pytest.raises(PipelineError, match=f"another run is using this results_dir .*pid {holder.pid}"):
            claim_results_dir(tmp_path)
    finally:
        holder.kill()
        holder.wait()
    # killed with SIGKILL: the kernel released the lock; the file stays, harmless
    claim = claim_results_dir(tmp_path)
    assert (tmp_path / LOCK_NAME).is_file()
    os.close(claim.fd)


def test_snakemake_refuses_a_results_dir_another_run_holds(tmp_path):
    raw, results = tmp_path / "raw", tmp_path / "results"
    write_drive_folder(raw, "d1")
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(results)], cwd=REPO,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        proc = run_dry(raw, results)
        assert proc.returncode != 0
        text = proc.stdout + proc.stderr
        assert "another run is using this results_dir" in text and "Traceback" not in text
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait()
    assert run_dry(raw, results).returncode == 0


def test_disk_full_is_one_line(tmp_path):
    """/dev/full answers every write with ENOSPC, as a full disk does."""
    code = ("from pipeline.cli import run_stage\n"
            "def main(argv):\n"
            "    with open('/dev/full', 'w') as fh:\n"
            "        fh.write('x' * 100000)\n"
            "run_stage(main, ['--drive', 'd1', '--out-fit', 'results/d1/fit.json'], stage='fit')\n")
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full on this system")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "slipstudy fit error: drive 'd1', cannot write" in lines[0]
    assert "No space left on device" in lines[0] and "ENOSPC" in lines[0]


def _limit_file_size():
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (2000, 2000))


def test_a_stage_over_the_file_size_limit_fails_in_one_line_and_leaves_nothing(tmp_path, tiny_drive_source):
    out = tmp_path / "results" / "commanded.csv"
    import json
    import yaml

    config = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    params = json.dumps({"robot": dict(config["robots"]["leo_rover"], name="leo_rover")})
    proc = subprocess.run(
        [str(VENV_BIN / "python"), "-m", "pipeline.wheels", "--drive", "d1", "--params", params,
         "--meta", str(tiny_drive_source / "drive.yaml"),
         "--wheel-log", str(tiny_drive_source / "wheels.csv"), "--out-commanded", str(out)],
        cwd=REPO, capture_output=True, text=True, preexec_fn=_limit_file_size, timeout=120)
    assert proc.returncode == 1, proc.stderr[-2000:]
    errors = [line for line in proc.stderr.splitlines() if "error" in line]
    assert len(errors) == 1 and "Traceback" not in proc.stderr, proc.stderr[-2000:]
    assert "slipstudy wheels error: drive 'd1', cannot write" in errors[0] and "EFBIG" in errors[0]
    assert not out.exists() and list(out.parent.iterdir()) == []
