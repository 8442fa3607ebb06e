"""One run at a time per ``results_dir``, and the leftovers of a killed run removed.

Snakemake locks its working directory, not the results: two checkouts (two working directories)
pointed at one ``results_dir`` would write the same files at once. :func:`claim_results_dir` takes an
exclusive ``flock`` on ``results_dir/slipstudy.lock`` for the life of the Snakemake process (the
kernel releases it when the process ends, even by ``kill -9``, so a stale lock cannot block anyone)
and, holding it, removes the temporary outputs an interrupted run left behind.
"""
from __future__ import annotations

import fcntl
import os
import re
import shutil
import socket
import sys
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.errors import PipelineError
from pipeline.io import PARTIAL_MARK

LOCK_NAME = "slipstudy.lock"
# Temporary outputs of versions before the ``.partial-`` mark: ``.<name>.<8 mkstemp chars>[.ext]``.
_LEGACY_TEMP = re.compile(r"\.[A-Za-z0-9_.-]+\.[a-z0-9_]{8}(\.[A-Za-z0-9]+)?")


@dataclass
class Claim:
    """The held lock (its file descriptor) and what was cleaned when it was taken."""

    path: Path
    fd: int
    removed: list[Path] = field(default_factory=list)


def is_partial(name: str) -> bool:
    """Whether ``name`` is a temporary output of ours (current or legacy naming)."""
    return name.startswith(".") and (PARTIAL_MARK in name or bool(_LEGACY_TEMP.fullmatch(name)))


def sweep_partials(results_dir: str | Path) -> list[Path]:
    """Remove temporary outputs (files and folders) left in ``results_dir`` by a killed run.

    Looks where outputs are written: ``results_dir/``, ``results_dir/<drive>/`` and one level below
    (``plots/``). Only names of the form :func:`is_partial` are touched.
    """
    root = Path(results_dir)
    removed: list[Path] = []
    if not root.is_dir():
        return removed
    folders = [root]
    for child in root.iterdir():
        if child.is_dir() and not child.name.startswith(".") and not child.is_symlink():
            folders.append(child)
            folders += [g for g in child.iterdir()
                        if g.is_dir() and not g.name.startswith(".") and not g.is_symlink()]
    for folder in folders:
        for entry in folder.iterdir():
            if not is_partial(entry.name):
                continue
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)
            removed.append(entry)
    return removed


def claim_results_dir(results_dir: str | Path) -> Claim:
    """Lock ``results_dir`` for this process and clean what a killed run left there.

    Raises
    ------
    PipelineError
        If another process holds the lock (naming it), or the folder cannot be created or written.
    """
    root = Path(results_dir)
    path = root / LOCK_NAME
    try:
        root.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
    except OSError as exc:
        raise PipelineError(f"cannot create the results folder or its lock file ({exc.strerror})",
                            file=path, key="results_dir") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        holder = os.pread(fd, 400, 0).decode("utf-8", "replace").strip() or "unknown process"
        os.close(fd)
        raise PipelineError(
            f"another run is using this results_dir ({holder}); wait for it to finish, or set "
            f"results_dir to another folder", file=root, key="results_dir") from None
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"snakemake pid {os.getpid()} on {socket.gethostname()}\n".encode(), 0)
        removed = sweep_partials(root)
    except OSError as exc:
        os.close(fd)
        raise PipelineError(f"cannot write in the results folder ({exc.strerror})", file=root,
                            key="results_dir") from None
    if removed:
        print(f"slipstudy: removed {len(removed)} temporary output(s) of an interrupted run: "
              + ", ".join(str(p.relative_to(root)) for p in removed[:5])
              + (" ..." if len(removed) > 5 else ""), file=sys.stderr)
    return Claim(path, fd, removed)
