"""Where numba keeps the compiled kernels: a folder named by the kernels' sources.

numba's on-disk cache (``cache=True``) checks only the file that defines a cached function. A
kernel that inlines a helper of another module (every model kernel inlines the RK4 loop of
:mod:`pipeline.models.rk4`) would load its old machine code after only that module changed, and a
module-level constant is frozen at compile time (numba issue #1833, and the caching notes of its
documentation). So every kernel module imports this one before it defines a kernel, and the cache
folder is named by a digest of all kernel source files (:data:`KERNEL_SOURCES`): a change of any
of them compiles afresh into a folder of its own; an unchanged checkout keeps loading its cache.

The folder is ``pipeline/__pycache__/numba-<digest>`` (ignored by git, like Python's own caches),
or ``$NUMBA_CACHE_DIR/numba-<digest>`` where the user set that variable for numba. Where neither is
writable numba falls back to its own user-wide cache and then to compiling in memory.
"""
from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numba

#: the package whose kernels are cached
PACKAGE_DIR = Path(__file__).resolve().parent
#: every source file that defines a cached kernel or a function or constant a kernel inlines,
#: relative to :data:`PACKAGE_DIR` (tests/test_kernel_cache.py checks that no kernel module is missing)
KERNEL_SOURCES = (
    "kernel_cache.py",
    "models/rk4.py",
    "models/slip_kernel.py",
    "models/kinematic.py",
    "models/paper.py",
    "tracking/subpixel.py",
)


def sources_digest(package_dir: Path = PACKAGE_DIR, sources: tuple[str, ...] = KERNEL_SOURCES) -> str:
    """The first 16 hex digits of the SHA-256 of the kernel sources (their names and bytes, in order)."""
    h = hashlib.sha256()
    for name in sources:
        h.update(name.encode() + b"\0" + (package_dir / name).read_bytes() + b"\0")
    return h.hexdigest()[:16]


def cache_dir(digest: str, user_dir: str | None = None, package_dir: Path = PACKAGE_DIR) -> Path:
    """The cache folder of the kernels whose sources have ``digest``: under ``user_dir`` (the
    user's ``NUMBA_CACHE_DIR``) when given, else under the package's ``__pycache__``."""
    base = Path(user_dir) if user_dir else package_dir / "__pycache__"
    return base / f"numba-{digest}"


#: this checkout's kernel cache folder, set for numba at import (before any kernel is defined)
CACHE_DIR = cache_dir(sources_digest(), os.environ.get("NUMBA_CACHE_DIR") or None)
numba.config.CACHE_DIR = str(CACHE_DIR)
