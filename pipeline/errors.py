"""The project's one exception type for broken inputs.

Expected failures (a lost frame, a drive without truth) are data, not exceptions. A
:class:`PipelineError` means the input cannot be used; its message names the drive,
the file and the key or column, and says what was expected, so that a user can fix it.
"""
from __future__ import annotations

from pathlib import Path


class PipelineError(Exception):
    """An input that cannot be used, described for the person who has to fix it.

    Parameters
    ----------
    problem : str
        What is wrong and what was expected.
    drive : str, optional
        The drive id the input belongs to.
    file : str or Path, optional
        The offending file.
    key : str, optional
        The key path (``marker.center_px``) or column name (``FL_rad``) concerned.
    """

    def __init__(self, problem: str, *, drive: str | None = None,
                 file: str | Path | None = None, key: str | None = None):
        self.problem = problem
        self.drive = drive
        self.file = str(file) if file is not None else None
        self.key = key
        super().__init__(self.describe())

    def describe(self) -> str:
        where = []
        if self.drive:
            where.append(f"drive '{self.drive}'")
        if self.file:
            where.append(f"file {self.file}")
        if self.key:
            where.append(f"key/column '{self.key}'")
        prefix = ", ".join(where)
        return f"{prefix}: {self.problem}" if prefix else self.problem

    def with_context(self, *, drive: str | None = None, file: str | Path | None = None,
                     key: str | None = None) -> "PipelineError":
        """Return a copy with missing context filled in (never overriding what is known)."""
        return PipelineError(self.problem, drive=self.drive or drive,
                             file=self.file or (str(file) if file else None),
                             key=self.key or key)
