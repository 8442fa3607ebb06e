"""The slip model's structural floor at the synthetic floor's true parameters (pipeline.synth.oracle)."""
from __future__ import annotations

import pytest

from pipeline.config import read_yaml, validate_config
from pipeline.models import Settings
from pipeline.synth.oracle import main, oracle, truth_values
from pipeline.synth.scenarios import scenario
from tests.conftest import REPO


def test_truth_values_are_the_floor_and_the_marker():
    sc = scenario("tags_turn")
    v = truth_values(sc.vehicle, sc.marker.body_xy_m)
    assert v["effective_radius_m"] == 0.0615 and v["mu"] == 0.7 and v["point_x_m"] == -0.03


@pytest.mark.slow
def test_pivot_at_the_truth_is_within_the_goal(capsys):
    cfg = validate_config(read_yaml(REPO / "config" / "config.yaml"))
    robot = dict(cfg["robots"]["leo_rover"], name="leo_rover")
    r = oracle("lab_pivot", robot, Settings.from_params(cfg["prediction"], cfg["model"]))
    # measured 0.41 % / 0.57 % with the simplified law (E = 0) at the lab floor's truth: bounds 2x
    assert r["truth"][0] < 0.8 and r["truth"][1] < 1.2
    assert main(["lab_pivot"]) == 0 and "lab_pivot" in capsys.readouterr().out
