"""Atomic outputs: all or nothing, with normal permissions."""
from __future__ import annotations

import os
import stat

import pandas as pd
import pytest

from pipeline.io import atomic_path, read_json, write_csv, write_json


def test_failed_write_leaves_nothing(tmp_path):
    target = tmp_path / "out.csv"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("half")
            raise RuntimeError("killed")
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_the_previous_file(tmp_path):
    target = tmp_path / "out.json"
    write_json(target, {"a": 1})
    with pytest.raises(ValueError):
        with atomic_path(target) as tmp:
            tmp.write_text("{broken")
            raise ValueError
    assert read_json(target) == {"a": 1}


def test_outputs_get_umask_permissions(tmp_path):
    old = os.umask(0o022)
    try:
        write_csv(tmp_path / "t.csv", pd.DataFrame({"t_s": [0.0, 1.0]}))
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "t.csv").stat().st_mode) == 0o644


def test_json_nan_becomes_null(tmp_path):
    write_json(tmp_path / "x.json", {"v": float("nan"), "w": [1.0, float("inf")]})
    assert read_json(tmp_path / "x.json") == {"v": None, "w": [1.0, None]}
