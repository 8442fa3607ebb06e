"""Shared test helpers: paths of the repo, a minimal valid drive folder, checksums of raw/."""
from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parent.parent
# The real footage: beside the repo (../shared/real), or at /work/shared/real (git worktrees).
SHARED_REAL = next((p.resolve() for p in (REPO.parent / "shared" / "real", Path("/work/shared/real"))
                    if p.is_dir()), (REPO.parent / "shared" / "real").resolve())
VENV_BIN = Path(sys.executable).parent
SNAKEMAKE = str(VENV_BIN / "snakemake")

MINIMAL_META = {
    "robot": "leo_rover",
    "description": "minimal drive for tests",
    "calibration": {"image_points": [[0, 0], [100, 0]], "world_points": [[0, 0], [1, 0]]},
    "marker": {"frame": 0, "center_px": [10, 10], "radius_px": 5},
}


def write_drive_folder(raw: Path, name: str, meta: dict | None = None, *, video: str = "video.mp4",
                       wheel_log: str = "wheels.csv") -> Path:
    """A drive folder with placeholder video and log files (enough for discovery and dry runs)."""
    folder = raw / name
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "drive.yaml").write_text(yaml.safe_dump(meta if meta is not None else MINIMAL_META))
    if video:
        (folder / video).write_bytes(b"")
    if wheel_log:
        (folder / wheel_log).write_text("t_s,FL_rad,FR_rad,RL_rad,RR_rad\n")
    return folder


def tree_checksums(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` (relative path -> digest), to prove nothing was written."""
    sums = {}
    for path in sorted(Path(root).rglob("*")):
        if path.is_file():
            sums[str(path.relative_to(root))] = hashlib.sha256(path.read_bytes()).hexdigest()
    return sums


@pytest.fixture
def shared_real() -> Path:
    if not SHARED_REAL.is_dir():
        pytest.skip("../shared/real is not present on this machine")
    return SHARED_REAL


def snakemake_env() -> dict:
    env = dict(os.environ)
    env["PATH"] = f"{VENV_BIN}{os.pathsep}{env.get('PATH', '')}"
    return env


def snakemake_cmd(raw: Path, results: Path, *extra: str, overrides: Path, cores: str = "2") -> list[str]:
    """The workflow's command line on ``raw``/``results``; the folders go in through the config file
    ``overrides`` (written here), so that no command line parsing (``--config`` values are read as
    YAML) changes a hostile name before the workflow sees it."""
    overrides.write_text(yaml.safe_dump({"raw_dir": str(raw), "results_dir": str(results)}))
    return [SNAKEMAKE, *extra, "--cores", cores, "--configfile", "config/config.yaml", str(overrides)]


def run_snakemake(raw: Path, results: Path, *extra: str, timeout: float = 900, **popen):
    """Run the workflow to its end (:func:`snakemake_cmd`, the config file a temporary one)."""
    fd, name = tempfile.mkstemp(prefix="overrides-", suffix=".yaml")
    os.close(fd)
    overrides = Path(name)
    try:
        return subprocess.run(snakemake_cmd(raw, results, *extra, overrides=overrides), cwd=REPO,
                              capture_output=True, text=True, env=snakemake_env(), timeout=timeout, **popen)
    finally:
        overrides.unlink()


def hostile_name(pwned: Path) -> str:
    """A folder name that runs ``touch pwned`` if any shell sees it unquoted."""
    return f"h $(touch {pwned}) `touch {pwned}` 'q\" x"


TINY_DRIVE = "tiny_straight"


@pytest.fixture(scope="session")
def tiny_drive_source(tmp_path_factory) -> Path:
    """A tiny synthetic straight drive (320x240, 3 s), generated once per session; copy, never modify."""
    from pipeline.synth.write import generate_drive

    raw = tmp_path_factory.mktemp("tiny_source")
    generate_drive(raw, "paper_straight", width=320, height=240, duration_s=3.0, drive_id=TINY_DRIVE)
    for path in (raw / TINY_DRIVE).rglob("*"):
        if path.is_file():
            path.chmod(0o444)
    return raw / TINY_DRIVE


#: the dearest modules, dearest first (CPU s of the module, tests/conftest.py's SLIPSTUDY_TEST_CPU
#: record of a full run): the example study alone is about 43 % of the suite's CPU (522 of 1199 CPU s
#: on a fresh clone at 7fc0d10, load 5-8; test_e2e 140 next), so it starts first and the other
#: worker takes everything else meanwhile
DEAREST_FIRST = ("test_example_study.py", "test_e2e.py")


def pytest_collection_modifyitems(config, items):
    """The dearest modules first (``DEAREST_FIRST``), then the other modules with a ``slow`` test
    (end-to-end snakemake runs), each module's tests kept together and in order: with ``make
    test``'s two workers (``--dist loadfile``) the long files start at once instead of last, where
    one of them would leave the other worker idle."""
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    rank = {name: i for i, name in enumerate(DEAREST_FIRST)}
    items.sort(key=lambda item: (rank.get(item.path.name, len(rank)), item.path not in slow))


# Opt-in cost record: SLIPSTUDY_TEST_CPU=FILE appends "nodeid<TAB>cpu_s<TAB>wall_s" per test (this
# process's and its finished subprocesses' user+system CPU, fixtures' setup included) to FILE.<worker>.
_CPU_RECORD = os.environ.get("SLIPSTUDY_TEST_CPU")


if _CPU_RECORD:
    import resource
    import time

    def _cpu_s() -> float:
        return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                     resource.getrusage(resource.RUSAGE_CHILDREN)))

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        cpu0, wall0 = _cpu_s(), time.perf_counter()
        yield
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        with open(f"{_CPU_RECORD}.{worker}", "a", encoding="utf-8") as f:
            f.write(f"{item.nodeid}\t{_cpu_s() - cpu0:.2f}\t{time.perf_counter() - wall0:.2f}\n")
