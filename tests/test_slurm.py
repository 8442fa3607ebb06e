"""The workflow on a real SLURM cluster: a single-node cluster on localhost (scripts/slurm-local.sh),
two tiny drives run with ``--executor slurm`` through profiles/slurm, results equal to a local run.

Opt-in (it installs Debian's slurm-wlm + munge when missing and starts daemons): ``make test-slurm``,
which sets SLIPSTUDY_SLURM_TEST=1. Each drive is three group jobs (measurement + fit, figures + page, recording), the study fits and the summary one each.
"""
from __future__ import annotations

import os
import re
import shutil
import socket
import subprocess
from pathlib import Path

import pytest

from tests.conftest import REPO, SNAKEMAKE, TINY_DRIVE, snakemake_env, tree_checksums

pytestmark = [
    pytest.mark.slow,
    pytest.mark.timeout(1800),  # two drives and the study as three SLURM jobs: ~2 min on an idle machine
    pytest.mark.skipif(os.environ.get("SLIPSTUDY_SLURM_TEST") != "1",
                       reason="opt-in: `make test-slurm` (starts a local SLURM cluster)"),
]

SCRIPT = REPO / "scripts" / "slurm-local.sh"
SECOND_DRIVE = "tiny_turn"
SUBMITTED = re.compile(r"has been submitted with SLURM jobid (\d+)")
# files whose bytes may differ between two runs of the same inputs: logs, timings, the run's lock
NOT_COMPARED = ("logs", "benchmarks")
LOCK_FILE = "slipstudy.lock"


def _free_port_pair() -> int:
    """A port p with p and p + 1 free on the loopback (controller and node daemon)."""
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port < 65000:
            with socket.socket() as s2:
                try:
                    s2.bind(("127.0.0.1", port + 1))
                except OSError:
                    continue
            return port
    raise RuntimeError("no two adjacent free ports on 127.0.0.1")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    state = tmp_path_factory.mktemp("slurm")
    env = dict(os.environ, SLURM_LOCAL_DIR=str(state), SLURM_LOCAL_PORT=str(_free_port_pair()))
    start = subprocess.run(["bash", str(SCRIPT), "start"], env=env, capture_output=True, text=True,
                           timeout=600)
    if start.returncode != 0:
        subprocess.run(["bash", str(SCRIPT), "stop"], env=env, capture_output=True, timeout=60)
        pytest.fail(f"the local SLURM cluster did not start:\n{start.stderr[-3000:]}")
    env["SLURM_CONF"] = str(state / "slurm.conf")
    try:
        yield env
    finally:
        subprocess.run(["bash", str(SCRIPT), "stop"], env=env, capture_output=True, timeout=60)


@pytest.fixture(scope="module")
def two_drives(tmp_path_factory, tiny_drive_source) -> Path:
    from pipeline.synth.write import generate_drive

    raw = tmp_path_factory.mktemp("slurm_raw") / "raw"
    shutil.copytree(tiny_drive_source, raw / TINY_DRIVE)
    generate_drive(raw, "skid_turn", width=320, height=240, duration_s=3.0, drive_id=SECOND_DRIVE)
    return raw


def _snakemake(raw: Path, results: Path, *extra: str, env: dict) -> subprocess.CompletedProcess:
    cmd = [SNAKEMAKE, *extra, "--config", f"raw_dir={raw}", f"results_dir={results}"]
    return subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, env=env, timeout=1500)


def _compared_files(root: Path) -> dict[str, str]:
    return {k: v for k, v in tree_checksums(root).items()
            if not set(k.split("/")[:-1]) & set(NOT_COMPARED) and k != LOCK_FILE}


def _recording_rows(path: Path) -> dict:
    """The recording's logged data: per entity, its rows sorted (chunking and the wall-clock start
    time stored as a recording property are not data)."""
    import rerun.chunk as rrc

    rows: dict = {}
    for chunk in rrc.RrdReader(path).store().stream().to_chunks():
        batch = chunk.to_record_batch().to_pydict()
        names = sorted(k for k in batch if "rowid" not in k.lower().replace("_", "")
                       and k != "RecordingInfo:start_time")
        rows.setdefault((chunk.entity_path, chunk.is_static), []).extend(
            repr(tuple((n, batch[n][i]) for n in names)) for i in range(chunk.num_rows))
    return {k: sorted(v) for k, v in rows.items()}


def test_slurm_run_equals_local_run(cluster, two_drives, tmp_path):
    local = tmp_path / "results_local"
    run = _snakemake(two_drives, local, "--cores", "2", env=snakemake_env())
    assert run.returncode == 0, run.stderr[-3000:]

    slurm = tmp_path / "results_slurm"
    env = dict(snakemake_env(), **{k: cluster[k] for k in ("SLURM_CONF",)})
    run = _snakemake(two_drives, slurm, "--profile", "profiles/slurm", "--jobs", "4",
                     "--default-resources", "slurm_partition=local", "mem_mb=1000", "runtime=10",
                     "--slurm-no-account", "--slurm-status-command", "squeue",
                     "--slurm-init-seconds-before-status-checks", "1",
                     "--slurm-logdir", str(tmp_path / "slurm_logs"), env=env)
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-4000:]

    job_ids = SUBMITTED.findall(log)
    # per drive: its measurement + fit group, its figures + page, its recording (the report group's
    # two connected parts); then the study fits and the summary: 3 * 2 + 2 submissions, not one per stage
    assert len(job_ids) == 3 * 2 + 2, log[-4000:]
    states = subprocess.run(["squeue", "--states=all", "--noheader", "--format=%i|%T",
                             "--jobs", ",".join(job_ids)], env=env, capture_output=True, text=True)
    seen = dict(line.split("|") for line in states.stdout.split())
    assert all(seen.get(j) == "COMPLETED" for j in job_ids), states.stdout + states.stderr
    print(f"SLURM job ids: {' '.join(job_ids)} ({', '.join(f'{j} {seen[j]}' for j in job_ids)})")
    (tmp_path / "slurm_job_ids.txt").write_text(" ".join(job_ids) + "\n")

    a, b = _compared_files(local), _compared_files(slurm)
    assert sorted(a) == sorted(b)
    assert any(k.endswith("/report.html") for k in a) and len(a) > 40
    differ = sorted(k for k in a if a[k] != b[k])
    # the recordings are compared by their logged data when their bytes differ
    for name in [k for k in differ if k.endswith("recording.rrd")]:
        assert _recording_rows(local / name) == _recording_rows(slurm / name), name
    assert [k for k in differ if not k.endswith("recording.rrd")] == []
