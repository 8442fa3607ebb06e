"""comparison.json: the metrics of docs/formats.md, "Definitions", against known differences."""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from pipeline.compare import compare
from pipeline.errors import PipelineError


def path(scale=1.0, dy=0.0, n=301):
    t = np.linspace(0, 3, n)
    v = 0.3 * np.sin(np.pi * t / 3) * scale
    s = np.concatenate([[0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    return pd.DataFrame(dict(t_s=t, x_m=s, y_m=np.full(n, dy), s_m=s, v_mps=v))


def test_identical_motion_gives_zero():
    out = compare(path(), path())
    for k in ("velocity_rel_diff_pct", "displacement_rel_diff_pct", "velocity_rmse_mps", "position_rmse_m",
              "max_position_error_m"):
        assert out[k] == pytest.approx(0.0, abs=1e-12)


def test_known_differences():
    track, sim = path(), path(scale=1.02, dy=0.01)
    out = compare(sim, track)
    dv = sim["v_mps"] - track["v_mps"]
    assert out["velocity_rel_diff_pct"] == pytest.approx(100 * np.sqrt(np.mean(dv ** 2)) / 0.3, rel=1e-6)
    assert out["displacement_rel_diff_pct"] == pytest.approx(2.0, rel=1e-9)
    assert out["max_position_error_m"] >= 0.01 and out["position_rmse_m"] >= 0.01


def test_simulation_is_interpolated_onto_trajectory_times():
    track = path(n=31)
    out = compare(path(n=3001), track)
    assert out["n_samples"] == 31 and out["velocity_rmse_mps"] < 1e-5


def test_no_motion_or_missing_columns_raise():
    still = path(scale=0.0)
    with pytest.raises(PipelineError):
        compare(still, still)
    with pytest.raises(PipelineError):
        compare(path().drop(columns="s_m"), path())
