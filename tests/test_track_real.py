"""The tracker on real footage in ../shared/real (skipped when absent), measured by
:mod:`pipeline.real_footage` (the clips, the clicks and the settings are described there).

* BallToss.trz: Tracker's example project, a ball hand-marked in frames 2-12, tracked from the
  mark at frame 2 (as a user's click) and compared with the marks of frames 3-12.
* pendulum_film1_vga.mp4: a swinging globe-patterned bob, 1535 frames at 59.9 fps. Goals: no
  lost frame; the swing period constant over the film.

The figures README.md and docs/tracking.md give (their ``real_footage`` block) are this run's:
the block test fails when the committed block differs.
"""
import json

import pytest

from conftest import SHARED_REAL
from pipeline import real_footage

BALLTOSS = SHARED_REAL / real_footage.BALLTOSS
PENDULUM = SHARED_REAL / real_footage.PENDULUM


@pytest.fixture(scope="module")
def balltoss(tmp_path_factory):
    if not BALLTOSS.is_file():
        pytest.skip(f"../shared/real/{real_footage.BALLTOSS} not present")
    res = real_footage.measure_balltoss(BALLTOSS, tmp_path_factory.mktemp("balltoss"))
    print(f"BallToss: RMSE {res['rmse_px']:.3f} px, max {res['max_error_px']:.3f} px over "
          f"{res['n_frames']} frames")
    return res


@pytest.fixture(scope="module")
def pendulum():
    if not PENDULUM.is_file():
        pytest.skip(f"../shared/real/{real_footage.PENDULUM} not present")
    res = real_footage.measure_pendulum(PENDULUM)
    print(f"pendulum: {res['n_periods']} periods, mean {res['period_mean_s']:.4f} s, std "
          f"{1000 * res['period_std_s']:.1f} ms, range {1000 * res['period_range_s']:.1f} ms")
    return res


def test_balltoss_against_tracker_hand_marks(balltoss):
    assert balltoss["n_frames"] == 10 and balltoss["settings"] == {}    # the defaults
    # measured 0.66 px RMS (tracking.centre: mark, the default); the bound is twice that
    assert balltoss["rmse_px"] <= 1.3


def test_pendulum_no_lost_frames_and_steady_period(pendulum):
    # The bob is a ball whose printed globe turns in the image as it swings: an affine
    # alignment (the default, for flat markers seen in changing perspective) absorbs part of
    # that turn into a shift (measured: period std 18 ms); translation only: 6 ms.
    assert pendulum["settings"] == {"lk_model": "translation"}
    assert pendulum["n_frames"] == 1535
    assert pendulum["n_lost"] == 0
    assert pendulum["n_periods"] >= 20
    # measured 6.3 ms (24 periods of 1.025 s); 1 % of the period (10.2 ms) is 1.6 times that
    assert pendulum["period_std_s"] < 0.01 * pendulum["period_mean_s"]


def test_swing_periods_of_a_known_sine():
    """The period counter on a sampled sine of 1.25 s (known answer, no footage needed)."""
    import numpy as np

    t = np.arange(0.0, 10.0, 1 / 60)
    p = real_footage.swing_periods(t, 100 + 30 * np.sin(2 * np.pi * t / 1.25 + 0.3))
    assert len(p) == 7
    assert np.allclose(p, 1.25, atol=1e-3)     # linear interpolation of a crossing at 60 Hz


def test_docs_real_footage_block_is_generated_from_this_run(balltoss, pendulum, tmp_path):
    """README.md's and docs/tracking.md's ``real_footage`` block is what pipeline.docs renders from
    this run's figures (regenerate: ``python -m pipeline.real_footage --out DIR/footage.json``, then
    ``python -m pipeline.docs --real-results-dir DIR README.md docs/tracking.md``)."""
    from pipeline import docs
    from pipeline.config import read_yaml, validate_config
    from tests.conftest import REPO

    (tmp_path / real_footage.FOOTAGE_JSON).write_text(json.dumps({"balltoss": balltoss, "pendulum": pendulum}))
    src = docs.Sources(tmp_path, tmp_path, validate_config(read_yaml(REPO / "config" / "config.yaml")))
    for name in ("README.md", "docs/tracking.md"):
        text = (REPO / name).read_text(encoding="utf-8")
        assert "<!-- generated: real_footage -->" in text, name
        rendered = docs.render(text, None, file=name, real=src, only=())
        assert rendered == text, f"{name}'s real_footage block differs from this run: regenerate it (see this test)"
