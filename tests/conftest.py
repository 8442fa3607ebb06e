"""Shared test helpers: paths of the repo, a minimal valid drive folder, checksums of raw/."""
from __future__ import annotations

import hashlib
import os
import sys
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


def pytest_collection_modifyitems(config, items):
    """Modules with a ``slow`` test (end-to-end snakemake runs) first, each module's tests kept
    together and in order: with ``make test``'s two workers (``--dist loadfile``) the long files
    start at once instead of last, where one of them would leave the other worker idle."""
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    items.sort(key=lambda item: item.path not in slow)
