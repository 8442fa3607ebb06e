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
def test_the_turn_at_the_truth_is_within_the_goal_and_the_simplified_law_is_not(capsys):
    """The slip model's structure: at the lab floor's true parameters (no fit), on the truth's wheel
    speeds, it reproduces the tag turn; the former simplified law (E = 0) does not."""
    cfg = validate_config(read_yaml(REPO / "config" / "config.yaml"))
    robot = dict(cfg["robots"]["leo_rover"], name="leo_rover")
    settings = Settings.from_params(cfg["prediction"], cfg["model"])
    r = oracle("tags_turn", robot, settings)
    # measured 0.09 % path RMSE / 0.15 % final (Pacejka with E, speed floor 0.01 m/s): bounds 2x
    assert r["truth"][0] < 0.2 and r["truth"][1] < 0.3
    simplified = oracle("tags_turn", robot, settings, drop=("pacejka_E",))
    # E = 0 at the same true mu, B, C: far off (measured 21.6 % / 37.8 %), far beyond the goals
    assert simplified["truth"][0] > 1.0 and simplified["truth"][1] > 2.0
    assert main(["tags_turn"]) == 0 and "tags_turn" in capsys.readouterr().out


@pytest.mark.slow
def test_the_round_marks_place_costs_the_tag_turn_many_times_its_floor():
    """docs/model.md: one place for a tag and a round mark (1 cm apart) costs tags_turn a path error
    many times its floor at the truth (``oracle tags_turn --point -0.04 0``)."""
    from pipeline.synth.render import MarkerSpec

    assert MarkerSpec().body_xy_m == (-0.04, 0.0)                 # the round mark's place docs/model.md names
    assert scenario("tags_turn").marker.body_xy_m == (-0.03, 0.0)  # the tag's
    cfg = validate_config(read_yaml(REPO / "config" / "config.yaml"))
    robot = dict(cfg["robots"]["leo_rover"], name="leo_rover")
    settings = Settings.from_params(cfg["prediction"], cfg["model"])
    floor = oracle("tags_turn", robot, settings)["truth"]
    moved = oracle("tags_turn", robot, settings, point_xy_m=(-0.04, 0.0))["truth"]
    # measured 1.25 % / 2.03 % against the floor's 0.09 % / 0.15 % (14x): "many times" is > 5x
    assert moved[0] > 5 * floor[0] and moved[1] > 5 * floor[1]
