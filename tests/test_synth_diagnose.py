"""The diagnosis of a surface's slip fit (pipeline.synth.diagnose): its pieces, on model-generated drives."""
from __future__ import annotations

import numpy as np
import pytest

from test_models_slip import ROBOT, SETTINGS, TRUE, slip_drive


def test_a_retimed_track_keeps_its_points_and_moves_its_clock():
    from pipeline.synth.diagnose import retimed

    d = slip_drive("arc", [0, 0.15, 0.15, 0.15, 0], [0, 0.4, 0.4, 0.4, 0])
    late = retimed(d, 0.02)
    # the points are the same, 20 ms later; the samples past the wheel log's end are cut
    assert np.allclose(late.tracked.t_s, d.tracked.t_s[:late.tracked.t_s.size] + 0.02)
    assert np.array_equal(late.tracked.x_m, d.tracked.x_m[:late.tracked.t_s.size])
    assert late.tracked.t_s[-1] <= d.wheels.t_s[-1]


def test_a_pinned_slip_fit_keeps_the_pinned_floor_and_fits_the_rest():
    from pipeline.synth.diagnose import FLOOR_PARAMS, PIN_REL, pinned_slip

    drives = [slip_drive("arc", [0, 0.15, 0.15, 0.15, 0], [0, 0.4, 0.4, 0.4, 0]),
              slip_drive("pivot", [0, -0.3, -0.3, 0], [0, 0.3, 0.3, 0], yaw0=1.0, duration_s=3.0)]
    off = {k: TRUE[k] * (1.2 if k == "mu" else 1.0) for k in FLOOR_PARAMS}     # mu 20 % off the data's
    out = pinned_slip(off).fit(drives, ROBOT, SETTINGS)
    assert out.ok, out.message
    for k in FLOOR_PARAMS:
        # B is pinned through the fit's box (slip_space: log(mu B C), log mu, C): B = K / (mu C) within
        # (1 + PIN)^3 / (1 - PIN)^2, 5 PIN_REL (measured 3.0 PIN_REL); the others within their own PIN_REL
        assert out.values[k] == pytest.approx(off[k], rel=(6 if k == "pacejka_B" else 2) * PIN_REL), k
    # the marker's place is still fitted: the data's -0.04 m within 1 mm although mu is off (measured 0.4 mm)
    assert out.values["point_x_m"] == pytest.approx(TRUE["point_x_m"], abs=1e-3)
