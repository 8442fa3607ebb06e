"""The named-checks API (pipeline.checks): construction, JSON round trip, ordering, explanations."""
from __future__ import annotations

import json
import re

import pytest

from pipeline.checks import (CATALOGUE, SEVERITIES, Check, checks_json, count_by_severity,
                             explain, read_checks, read_checks_file, sort_checks, worst)
from pipeline.errors import PipelineError
from conftest import REPO


def _lost(sev="warning"):
    return Check("marker_lost_run", sev, "marker lost for 0.97 s (29 frames) from 1.20 s",
                 "re-click marker.center_px on the marker", figures={"lost_run_s": 0.97})


def test_check_fills_stage_from_catalogue_and_round_trips():
    c = _lost()
    assert c.stage == "track"
    data = json.loads(json.dumps(checks_json([c])))
    assert data == [{"name": "marker_lost_run", "severity": "warning", "stage": "track",
                     "message": c.message, "hint": c.hint, "figures": {"lost_run_s": 0.97}}]
    back = read_checks({"checks": data})
    assert back == [c]


@pytest.mark.parametrize("kwargs, word", [
    (dict(name="no_such_check"), "unknown check name"),
    (dict(severity="fatal"), "severity"),
    (dict(hint=""), "hint"),
])
def test_bad_checks_are_refused(kwargs, word):
    base = dict(name="marker_lost_run", severity="warning", message="m", hint="h")
    with pytest.raises(ValueError, match=word):
        Check(**{**base, **kwargs})


def test_order_worst_first_then_stage():
    fit = Check("cruise_slip_constant", "error", "m", "h")
    sync = Check("sync_uncertain", "warning", "m", "h")
    track = _lost("warning")
    info = Check("marker_jump", "info", "m", "h")
    assert [c.name for c in sort_checks([info, sync, fit, track])] == [
        "cruise_slip_constant", "marker_lost_run", "sync_uncertain", "marker_jump"]
    assert worst([info, sync]) == "warning" and worst([]) is None
    assert count_by_severity([info, sync, fit, track]) == {"error": 1, "warning": 2, "info": 1}


def test_explain_names_upstream_warnings_only():
    info = Check("marker_jump", "info", "one small jump", "nothing to do")
    text = explain("the fit did not converge", [info, _lost()])
    assert text.startswith("the fit did not converge; upstream checks")
    assert "marker_lost_run (track)" in text and "re-click" in text
    assert "marker_jump" not in text
    assert explain("x", [info]) == "x"


def test_read_checks_refuses_malformed(tmp_path):
    path = tmp_path / "sync.json"
    path.write_text(json.dumps({"offset_s": 0.1, "checks": [{"severity": "warning"}]}))
    with pytest.raises(PipelineError, match="name, severity"):
        read_checks_file(path, drive="d")
    path.write_text(json.dumps({"checks": {"a": 1}}))
    with pytest.raises(PipelineError, match="a list"):
        read_checks_file(path, drive="d")
    path.write_text(json.dumps({"offset_s": 0.1}))
    assert read_checks_file(path, drive="d") == []


def test_unknown_names_from_newer_files_are_kept():
    c = read_checks({"checks": [{"name": "future_check", "severity": "info", "message": "m",
                                 "hint": "h", "stage": "x"}]})[0]
    assert c.name == "future_check" and c.stage == "x"


def test_every_catalogued_check_is_documented():
    text = (REPO / "docs" / "formats.md").read_text(encoding="utf-8")
    documented = set(re.findall(r"^\| `([a-z0-9_]+)` \| (?:info|warning|error)", text, re.M))
    assert set(CATALOGUE) <= documented, sorted(set(CATALOGUE) - documented)
    assert SEVERITIES == ("info", "warning", "error")


def test_explain_drives_names_each_drive(tmp_path):
    from pipeline.checks import checks_in_folder, explain_drives

    for d, check in (("a", _lost()), ("b", Check("marker_jump", "info", "small", "none"))):
        (tmp_path / d).mkdir()
        (tmp_path / d / "track.json").write_text(json.dumps({"checks": checks_json([check])}))
    assert [c.name for c in checks_in_folder(tmp_path / "a", drive="a")] == ["marker_lost_run"]
    text = explain_drives("the surface fit did not converge", {"a": tmp_path / "a", "b": tmp_path / "b"})
    assert "warning marker_lost_run (track): drive a: marker lost" in text
    assert "marker_jump" not in text
