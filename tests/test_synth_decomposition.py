"""The truth decomposition of a synthetic drive's displacement difference (docs/synth.md)."""
import numpy as np
import pandas as pd
import pytest

from pipeline.synth.decomposition import slip_decomposition


def _body(t, v_cmd, v_track, cruise):
    dt = t[1] - t[0]
    body = pd.DataFrame(dict(t_s=t, v_cmd_mps=v_cmd, v_track_mps=v_track, cruise=cruise,
                             s_cmd_m=np.cumsum(v_cmd) * dt, s_track_m=np.cumsum(v_track) * dt))
    for w in ("FL", "FR", "RL", "RR"):
        body[f"{w}_kappa"] = (v_cmd - v_track) / np.maximum(np.abs(v_track), 0.02)
    return body


def test_the_three_shares_add_up_and_come_where_the_slip_is():
    # wheels at 0.4 m/s from t = 1 s; the body reaches it linearly by t = 2 s (spin-up gains
    # 0.4 * 1 / 2 = 0.2 m), cruises 2-6 s with 1 % slip (0.4 * 0.01 * ... gains ~0.016 m),
    # then both stop at 6 s but the body slides 0.5 s more at falling speed (-0.1 m)
    t = np.round(np.arange(0, 8, 0.001), 6)
    v_cmd = np.where((t >= 1) & (t < 6), 0.4, 0.0)
    v_track = np.select([t < 1, t < 2, t < 6, t < 6.5], [0.0, 0.4 * (t - 1), 0.396, 0.396 * (6.5 - t) / 0.5], 0.0)
    cruise = (t >= 2) & (t < 6)
    d = slip_decomposition(_body(t, v_cmd, v_track, cruise))
    assert d["start_m"] + d["cruise_m"] + d["brake_m"] == pytest.approx(d["difference_m"], abs=1e-12)
    assert d["start_m"] == pytest.approx(0.2, abs=0.002)
    assert d["cruise_m"] == pytest.approx(0.004 * 4, abs=0.002)
    assert d["brake_m"] == pytest.approx(-0.396 * 0.25, abs=0.002)
    assert d["wheels_at_speed_s"] == pytest.approx(0.0, abs=0.002)
    assert d["body_at_speed_s"] == pytest.approx(0.97 * 0.396 / 0.4, abs=0.002)
    assert d["body_stops_s"] == pytest.approx(5.0 + 0.5 * (1 - 0.02 / 0.396), abs=0.002)


def test_a_table_without_cruise_is_refused():
    t = np.arange(0, 1, 0.01)
    with pytest.raises(ValueError, match="no cruise"):
        slip_decomposition(_body(t, np.full_like(t, 0.1), np.full_like(t, 0.1), np.zeros_like(t, bool)))
