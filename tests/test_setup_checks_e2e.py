"""The bad set-ups a new user makes, each named by a check in the first stage that can see it.

One snakemake run on four copies of the tiny synthetic drive, each with one user error in its
drive.yaml (never the truth: the errors a user really makes):

- ``click_below``: ``marker.center_px`` 30 px below the marker (the click lands on the robot's
  edge and the floor): named in track.json (lost) or sync.json (``marker_static``), see the test;
- ``click_floor``: 30 px above (on the floor): the tracked point stays put while the wheels turn
  (``marker_static`` in sync.json), and the fit fails naming that check;
- ``bowtie``: two world points swapped (``calibration_point_order`` in track.json);
- ``scale20``: world points 20 % too large (``cruise_slip_constant`` in slip.json).

The run also shows that a drive whose stage failed is marked in the study page (the onerror
handler) and that its stale pages are not linked.
"""
from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import pandas as pd
import pytest
import yaml

from tests.conftest import REPO, SNAKEMAKE, snakemake_env

pytestmark = pytest.mark.slow


def _edit(folder: Path, change) -> None:
    path = folder / "drive.yaml"
    meta = yaml.safe_load(path.read_text())
    change(meta)
    path.chmod(0o644)
    path.write_text(yaml.safe_dump(meta, sort_keys=False))


def _shift_click(dv_px):
    def change(meta):
        u, v = meta["marker"]["center_px"]
        meta["marker"]["center_px"] = [u, v + dv_px]
    return change


def _swap_world(meta):
    w = meta["calibration"]["world_points"]
    w[0], w[1] = w[1], w[0]


def _scale_world(meta):
    meta["calibration"]["world_points"] = [[round(1.2 * x, 4), round(1.2 * y, 4)]
                                           for x, y in meta["calibration"]["world_points"]]


SETUPS = {"click_below": _shift_click(30), "click_floor": _shift_click(-30),
          "bowtie": _swap_world, "scale20": _scale_world}


@pytest.fixture(scope="module")
def bad_run(tmp_path_factory, tiny_drive_source):
    root = tmp_path_factory.mktemp("setups")
    raw, results = root / "raw", root / "results"
    for name, change in SETUPS.items():
        shutil.copytree(tiny_drive_source, raw / name)
        for p in (raw / name).rglob("*"):
            p.chmod(0o644 if p.is_file() else 0o755)
        _edit(raw / name, change)
    targets = [str(results / d / "slip.json") for d in SETUPS] + [str(results / "click_floor" / "fit.json")]
    proc = subprocess.run([SNAKEMAKE, *targets, "--cores", "2", "--keep-going", "--config",
                           f"raw_dir={raw}", f"results_dir={results}"], cwd=REPO,
                          capture_output=True, text=True, env=snakemake_env(), timeout=900)
    return results, proc


def _checks(results: Path, drive: str, stage: str) -> dict:
    data = json.loads((results / drive / f"{stage}.json").read_text())
    return {c["name"]: c for c in data["checks"]}


def test_click_30px_below_the_marker_is_named_by_the_track_or_sync_stage(bad_run):
    """Where a click 30 px off lands decides which stage sees it first: a track that loses the
    marker (track.json: lost runs, lost fraction, jumps) or a track that holds on to a floor or edge
    feature, barely moving while the wheels turn (sync.json: marker_static). With the tracker of
    issue 17 (lost-target tests) this click is held on a feature that moves 0.10 m of the wheels'
    0.88 m: marker_static; before it, the track lost the marker in a third of the frames."""
    results, _ = bad_run
    named = {**_checks(results, "click_below", "track"), **_checks(results, "click_below", "sync")}
    click = {"marker_lost_fraction", "marker_lost_run", "marker_jump", "marker_static"} & set(named)
    assert click, named
    assert all("re-click marker.center_px" in named[n]["hint"] for n in click)


def test_click_30px_on_the_floor_is_static_in_the_sync_stage_and_named_by_the_fit(bad_run):
    results, proc = bad_run
    assert proc.returncode != 0
    checks = _checks(results, "click_floor", "sync")
    assert "marker_static" in checks, checks
    # the floor point stays within ~0.07 m of its start while the wheels turn 0.88 m; the check's
    # limit is 20 % of the wheels' distance (0.18 m)
    assert checks["marker_static"]["figures"]["tracked_extent_m"] < 0.18, checks
    assert not (results / "click_floor" / "fit.json").exists()
    log = (results / "click_floor" / "logs" / "fit.log").read_text()
    assert "upstream checks that may explain it:" in log and "warning marker_static (sync)" in log


def test_bowtie_point_order_in_the_track_stage(bad_run):
    results, _ = bad_run
    checks = _checks(results, "bowtie", "track")
    c = checks["calibration_point_order"]
    assert c["severity"] == "error" and c["figures"]["suspect_points"] == [1, 2]
    assert "calibration_residual" in checks


def test_20pct_scale_error_is_constant_cruise_slip_in_the_slip_stage(bad_run):
    results, _ = bad_run
    assert _checks(results, "scale20", "track") == {}     # nothing upstream can see a scale error
    c = _checks(results, "scale20", "slip")["cruise_slip_constant"]
    assert "check the calibration scale or the wheel radius" in c["hint"]
    # the tracked speed is 1.2x the true one (true cruise gain ~0.95, a few % of real slip)
    assert 1.1 < c["figures"]["cruise_speed_gain"] < 1.3


def test_failed_drive_is_marked_in_the_study_page_without_a_link(bad_run):
    results, _ = bad_run
    summary = pd.read_csv(results / "study" / "summary.csv").set_index("drive_id")
    assert summary.loc["click_floor", "status"] == "failed"
    assert summary.loc["click_floor", "failed_stage"] == "fit"
    assert "marker_static" in summary.loc["click_floor", "error"]
    page = (results / "study" / "report.html").read_text()
    assert 'href="../click_floor/report.html"' not in page
    assert "click_floor" in page and "no current results" in page
