"""The fork server (pipeline.forkserver) and its launcher (pipeline.launch): a job forked from the
server behaves as ``python -m <module>`` (streams, folder, environment, exit status), the launcher
runs the job itself when there is no server, and a workflow run with the server (``fork_server``,
the default) gives the same results as one without, leaving no server file behind."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml

from tests.conftest import REPO, SNAKEMAKE, TINY_DRIVE, snakemake_env, tree_checksums

PROBE = textwrap.dedent("""
    import os, sys
    data = sys.stdin.read()
    print(f"out cwd={os.getcwd()} env={os.environ.get('PROBE_VALUE')} stdin={data!r}")
    print("err line", file=sys.stderr)
    how = sys.argv[1]
    if how == "raise":
        raise ValueError("probe failed")
    if how == "kill":
        os.kill(os.getpid(), 15)
    sys.exit(int(how))
""")


@pytest.fixture(scope="module")
def server():
    from pipeline import forkserver

    proc, path = forkserver.start()
    yield path
    forkserver.stop(proc, path)
    assert not os.path.exists(os.path.dirname(path)), "the server's folder was left behind"


def launch(args, *, socket_path, cwd, input_text="", extra_path=None):
    env = dict(os.environ, PROBE_VALUE="from-the-launcher",
               PYTHONPATH=os.pathsep.join(p for p in (str(REPO), extra_path) if p))
    env.pop("SLIPSTUDY_FORK_SOCKET", None)
    if socket_path:
        env["SLIPSTUDY_FORK_SOCKET"] = socket_path
    return subprocess.run([sys.executable, "-m", "pipeline.launch", *args], cwd=cwd, env=env,
                          input=input_text, capture_output=True, text=True, timeout=120)


@pytest.fixture
def probe_dir(tmp_path):
    (tmp_path / "probe_job.py").write_text(PROBE, encoding="utf-8")
    work = tmp_path / "work"
    work.mkdir()
    return tmp_path, work


@pytest.mark.parametrize("how, status", [("0", 0), ("3", 3), ("raise", 1), ("kill", 128 + 15)])
@pytest.mark.parametrize("with_server", [True, False], ids=["forked", "in-process"])
def test_job_streams_folder_environment_status(server, probe_dir, how, status, with_server):
    mod_dir, work = probe_dir
    r = launch(["probe_job", how], socket_path=server if with_server else None, cwd=work,
               input_text="hello", extra_path=str(mod_dir))
    if how == "kill" and not with_server:
        # in its own process the job kills the launcher itself: the shell's convention is the caller's
        assert r.returncode == -15
    else:
        assert r.returncode == status, r.stderr
    if how != "kill":  # a killed process loses its buffered output either way
        assert r.stdout == f"out cwd={work} env=from-the-launcher stdin='hello'\n"
        assert "err line" in r.stderr
    if how == "raise":
        assert "ValueError: probe failed" in r.stderr
    assert ("forked job: probe_job" in r.stderr) == with_server


def test_server_gone_falls_back_to_the_launchers_process(probe_dir, tmp_path):
    mod_dir, work = probe_dir
    r = launch(["probe_job", "0"], socket_path=str(tmp_path / "no-such-socket"), cwd=work,
               extra_path=str(mod_dir))
    assert r.returncode == 0 and "forked job" not in r.stderr and r.stdout.startswith("out cwd=")


def test_stage_usage_error_is_the_stages_own(server, tmp_path):
    direct = subprocess.run([sys.executable, "-m", "pipeline.wheels", "--bogus"], cwd=REPO,
                            capture_output=True, text=True, timeout=120)
    forked = launch(["pipeline.wheels", "--bogus"], socket_path=server, cwd=REPO)
    assert direct.returncode == forked.returncode == 2
    assert forked.stderr.startswith(direct.stderr)


def test_launcher_imports_nothing_heavy():
    code = ("import sys, pipeline.launch\n"
            "print(sorted(m for m in ('numpy', 'pandas', 'scipy', 'numba', 'cv2', 'matplotlib', 'yaml')"
            " if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]"


#: short fits for the comparison: it is of the processes the stages run in, not of the fits' optima
#: (the full-length fits run through the server in test_e2e and test_example_study)
SHORT_FITS = {"fit": {"max_nfev": 20}, "prediction": {"max_nfev": 5}}


def _study(raw: Path, results: Path, short_fits: Path, tmp: Path, fork_server: bool) -> subprocess.CompletedProcess:
    """The whole workflow on ``raw`` (``tmp``: the run's TMPDIR, where the server makes its folder)."""
    return subprocess.run([SNAKEMAKE, "--cores", "2", "--configfile", "config/config.yaml", str(short_fits),
                           "--config", f"raw_dir={raw}", f"results_dir={results}", f"fork_server={fork_server}"],
                          cwd=REPO, env={**snakemake_env(), "TMPDIR": str(tmp)},
                          capture_output=True, text=True, timeout=900)


def test_workflow_with_the_fork_server_gives_the_same_results(tmp_path, tiny_drive_source):
    """The tiny drive's whole study (every rule once) with and without the server: every result
    file the same bytes (the Rerun recording holds its own recording id and time; logs and
    benchmarks hold times), and the server's folder gone after its run. With ``SHORT_FITS`` the two
    runs took 28 + 13 CPU s user (65 + 34 s wall at load 10); with the full fits 128 CPU s the
    plain run alone."""
    raw = tmp_path / "raw"
    shutil.copytree(tiny_drive_source, raw / TINY_DRIVE)
    short_fits = tmp_path / "short_fits.yaml"
    short_fits.write_text(yaml.safe_dump(SHORT_FITS))
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    plain, forked = tmp_path / "plain", tmp_path / "forked"
    for results, fork_server in ((plain, False), (forked, True)):
        r = _study(raw, results, short_fits, tmp, fork_server)
        assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
        assert not list(tmp.iterdir()), f"left in TMPDIR: {list(tmp.iterdir())}"

    def results_of(root):
        return {k: v for k, v in tree_checksums(root).items()
                if "/logs/" not in k and "/benchmarks/" not in k and not k.endswith(".rrd")
                and not k.startswith(".snakemake") and k != "slipstudy.lock"}

    assert len(results_of(plain)) > 30 and results_of(plain) == results_of(forked)
    for root, forked_jobs in ((plain, False), (forked, True)):
        logs = list(root.glob("*/logs/*.log"))
        assert len(logs) >= 18, logs   # every rule's job: 14 of the drive, 4 of the study
        assert all(("forked job: pipeline." in p.read_text()) == forked_jobs for p in logs), root


def test_server_ends_and_removes_its_folder_when_the_workflow_dies():
    """A workflow killed before onsuccess/onerror: its server notices within a second or so
    (forkserver._POLL_S) and removes its socket and folder; 60 s at most on a busy machine."""
    import time

    code = ("from pipeline import forkserver\nimport os\n"
            "proc, path = forkserver.start()\nprint(path, flush=True)\nos._exit(0)\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True,
                       timeout=300, check=True)
    folder = os.path.dirname(r.stdout.strip())
    deadline = time.monotonic() + 60
    while os.path.exists(folder) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not os.path.exists(folder)
