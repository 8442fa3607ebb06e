"""The kernels' numba cache folder is named by their sources (pipeline.kernel_cache): a change of a
module a kernel inlines (rk4.py) is compiled afresh, not loaded stale from the cache."""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from kernel_scripts import ARC_SETUP
from pipeline import kernel_cache

ROOT = Path(__file__).resolve().parent.parent

# a slip simulation of a short arc: its path's bytes, printed as a digest
SCRIPT = ARC_SETUP + """
import hashlib
from pipeline import kernel_cache
p = MODELS["slip"].simulate(slip, wheels, Pose(0.0, 0.0, 0.0), t[5:], robot, Settings())
print(kernel_cache.CACHE_DIR.name, hashlib.sha256(p[["x_m", "y_m"]].to_numpy().tobytes()).hexdigest())
"""


def test_every_kernel_module_is_in_the_digest():
    # a module that defines a cached kernel but is missing from KERNEL_SOURCES would be loaded
    # stale after a change of it that its own file's stamp does not show (an inlined helper)
    kernels = sorted(str(p.relative_to(ROOT / "pipeline")) for p in (ROOT / "pipeline").rglob("*.py")
                     if re.search(r"cache=True|\*\*_JIT\)", p.read_text()))
    assert kernels, "no kernel module found: the search pattern is stale"
    assert set(kernels) <= set(kernel_cache.KERNEL_SOURCES), kernels


def test_the_kernels_are_cached_in_the_folder_named_by_their_sources():
    from pipeline.models.slip_kernel import _integrate_batch

    assert kernel_cache.CACHE_DIR.name == f"numba-{kernel_cache.sources_digest()}"
    assert Path(_integrate_batch._cache._cache_path).is_relative_to(kernel_cache.CACHE_DIR)


def test_the_digest_changes_with_any_source_and_the_folder_with_the_users_cache(tmp_path):
    for name in ("a.py", "b.py"):
        (tmp_path / name).write_text("X = 1\n")
    before = kernel_cache.sources_digest(tmp_path, ("a.py", "b.py"))
    (tmp_path / "b.py").write_text("X = 2\n")
    assert kernel_cache.sources_digest(tmp_path, ("a.py", "b.py")) != before
    assert kernel_cache.cache_dir("ab", str(tmp_path)) == tmp_path / "numba-ab"
    assert kernel_cache.cache_dir("ab", None, tmp_path) == tmp_path / "__pycache__" / "numba-ab"


@pytest.mark.slow
def test_a_change_of_an_inlined_module_alone_is_compiled_not_loaded_stale(tmp_path):
    """A copy of the package; the slip kernel is compiled and cached; then only rk4.py changes
    (its step bound, a constant the slip kernel's loop inlines): the next process must see it. With
    numba's own cache alone (no digest) the second run loads the first run's machine code and
    prints the same path."""
    shutil.copytree(ROOT / "pipeline", tmp_path / "pipeline", ignore=shutil.ignore_patterns("__pycache__"))
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = str(tmp_path)

    def run():
        out = subprocess.run([sys.executable, "-c", SCRIPT], cwd=tmp_path, env=env, check=True,
                             capture_output=True, text=True).stdout.split()
        return out[-2], out[-1]

    folder_a, path_a = run()
    rk4 = tmp_path / "pipeline" / "models" / "rk4.py"
    text = rk4.read_text()
    assert "\nSTABILITY_HK = " in text
    rk4.write_text(re.sub(r"\nSTABILITY_HK = [0-9.]+", "\nSTABILITY_HK = 0.25", text, count=1))
    folder_b, path_b = run()
    assert folder_b != folder_a
    assert path_b != path_a, "the slip kernel was loaded stale from the cache"
    # both compiled into their own folders under the copy's __pycache__, nothing elsewhere
    folders = sorted(p.name for p in (tmp_path / "pipeline" / "__pycache__").glob("numba-*"))
    assert folders == sorted([folder_a, folder_b])


# the fork server's preload: every cached kernel loaded before a job runs, which then finds its
# kernel in memory (no cache hit of its own: nothing read from disk, nothing compiled)
PRELOADED = ARC_SETUP + """
from pipeline import forkserver
import pipeline.models.slip_kernel as k
n = forkserver.load_kernels()
hits = dict(k._integrate_batch._cache_hits)
MODELS["slip"].simulate(slip, wheels, Pose(0.0, 0.0, 0.0), t[5:], robot, Settings())
print(n, len(k._integrate_batch.overloads), dict(k._integrate_batch._cache_hits) == hits,
      sum(k._integrate_batch._cache_misses.values()))
"""


def test_the_fork_server_loads_the_cached_kernels_before_a_job_needs_them():
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # the first process fills the cache (or finds it filled)
    subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, env=env, check=True, capture_output=True)
    out = subprocess.run([sys.executable, "-c", PRELOADED], cwd=ROOT, env=env, check=True,
                         capture_output=True, text=True).stdout.split()
    loaded, overloads, no_new_hit, misses = int(out[0]), int(out[1]), out[2], int(out[3])
    assert loaded >= 1 and overloads >= 1   # every signature the cache holds (the tests add some)
    assert no_new_hit == "True", "the simulation read its kernel from the cache again"
    assert misses == 0, "a kernel was compiled"
