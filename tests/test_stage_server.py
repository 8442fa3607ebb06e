"""The stage server: stage commands handed to it behave as if run on their own (output, exit code,
working folder, environment), it stops with its parent, and without it the command runs itself."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pipeline import stage_server
from tests.conftest import REPO


def test_requested_module():
    py = "/venv/bin/python"
    assert stage_server.requested_module([py, "-m", "pipeline.track", "--drive", "a"]) == "pipeline.track"
    assert stage_server.requested_module([py, "-X", "importtime", "-m", "pipeline.fit"]) is None  # -X takes a value
    assert stage_server.requested_module([py, "-u", "-m", "pipeline.fit"]) == "pipeline.fit"
    assert stage_server.requested_module([py, "-m", "pytest"]) is None
    assert stage_server.requested_module([py, "-m", "pipeline.stage_server", "--socket", "s"]) is None
    assert stage_server.requested_module([py, "script.py", "-m", "pipeline.fit"]) is None
    assert stage_server.requested_module([py]) is None


@pytest.fixture
def server(tmp_path):
    """A server whose parent is a `sleep` we end at the close; yields (env, stats file)."""
    parent = subprocess.Popen(["sleep", "300"])
    stats = tmp_path / "stats.jsonl"
    os.environ[stage_server.STATS_ENV] = str(stats)
    try:
        path = stage_server.start(parent.pid)
    finally:
        del os.environ[stage_server.STATS_ENV]
    assert os.path.exists(path)
    # the thread counts Snakemake gives a `threads: 1` job
    env = dict(os.environ, PYTHONPATH=str(REPO), **{stage_server.ENV: path},
               **{v: "1" for v in stage_server.THREAD_VARS})
    yield env, stats, parent, path
    parent.kill()
    parent.wait()


def _run(args, env, **kw):
    return subprocess.run([sys.executable, "-m", *args], env=env, capture_output=True, text=True,
                          timeout=120, **kw)


def _stop(parent, path, stats) -> dict:
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 20
    while (os.path.exists(path) or not stats.exists()) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not os.path.exists(path), "the server did not stop with its parent"
    return json.loads(stats.read_text().splitlines()[-1])


def test_served_commands_behave_as_their_own(server, tmp_path):
    env, stats, parent, path = server
    alone = dict(env, **{stage_server.ENV: "off"})
    cases = [
        ["pipeline.trajectory", "--help"],                                       # exit 0, stdout
        ["pipeline.trajectory", "--no-such-option"],                             # argparse: exit 2
    ]
    for args in cases:
        served, own = _run(args, env, cwd=tmp_path), _run(args, alone, cwd=tmp_path)
        assert served.returncode == own.returncode, args
        assert served.stdout == own.stdout, args
        # log lines carry a timestamp; compare the messages
        strip = [line.split(" ", 2)[-1] for line in served.stderr.splitlines()]
        assert strip == [line.split(" ", 2)[-1] for line in own.stderr.splitlines()], args
    # another thread count: the command runs on its own, with the same result
    two = _run(cases[0], dict(env, OPENBLAS_NUM_THREADS="2"), cwd=tmp_path)
    assert (two.returncode, two.stdout) == (0, _run(cases[0], alone, cwd=tmp_path).stdout)
    usage = _stop(parent, path, stats)
    assert usage["stages"] == len(cases), "the commands did not go through the server"


def test_environment_and_working_folder_are_the_commands(server, tmp_path):
    env, stats, parent, path = server
    # argparse wraps its help to $COLUMNS: the child must see the command's environment
    narrow = _run(["pipeline.trajectory", "--help"], dict(env, COLUMNS="40"), cwd=tmp_path)
    wide = _run(["pipeline.trajectory", "--help"], dict(env, COLUMNS="200"), cwd=tmp_path)
    assert narrow.returncode == wide.returncode == 0
    assert len(narrow.stdout.splitlines()) > len(wide.stdout.splitlines())
    assert narrow.stdout == _run(["pipeline.trajectory", "--help"],
                                 dict(env, COLUMNS="40", **{stage_server.ENV: "off"})).stdout
    # a relative input path is read from the command's folder: an empty file there, not a missing one
    (tmp_path / "empty.csv").write_text("")
    args = ["pipeline.compare", "--drive", "d1", "--params", "{}", "--simulation", "empty.csv",
            "--trajectory", "empty.csv", "--out-comparison", "a.json"]
    served = _run(args, env, cwd=tmp_path)
    own = _run(args, dict(env, **{stage_server.ENV: "off"}), cwd=tmp_path)
    assert served.returncode == own.returncode == 1
    assert served.stderr == own.stderr and "empty" in served.stderr, served.stderr
    usage = _stop(parent, path, stats)
    assert usage["stages"] == 3


def test_without_a_server_the_command_runs_itself(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(REPO), **{stage_server.ENV: str(tmp_path / "no-socket")})
    run = _run(["pipeline.trajectory", "--help"], env)
    assert run.returncode == 0 and "--out-trajectory" in run.stdout
