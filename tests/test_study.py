"""The study summary: one row per drive with the numbers of its JSON files, validation columns only
when a drive has truth, and a self-contained page linking every drive's report."""
from __future__ import annotations

import base64
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from pipeline import study
from pipeline.errors import PipelineError
from test_report import assert_rounded, assert_self_contained, parse
from test_report_inputs import write_drive_results

REPO = Path(__file__).resolve().parent.parent


def _run(results: Path, drives: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipeline.study", "--drive", "study", "--results-dir", str(results),
         "--drives", *drives, "--out-summary", str(results / "study" / "summary.csv"),
         "--out-report", str(results / "study" / "report.html")],
        capture_output=True, text=True, cwd=REPO)


@pytest.fixture
def results(tmp_path):
    results = tmp_path / "results"
    write_drive_results(results, "b_truth", with_validation=True, slip_scale=2.0)
    write_drive_results(results, "a-plain")
    return results


def test_summary_rows_hold_each_drives_numbers(results):
    run = _run(results, ["b_truth", "a-plain"])
    assert run.returncode == 0, run.stderr
    summary = pd.read_csv(results / "study" / "summary.csv")
    assert summary["drive_id"].tolist() == ["a-plain", "b_truth"]
    for _, row in summary.iterrows():
        folder = results / row["drive_id"]
        slip = json.loads((folder / "slip.json").read_text())
        fit = json.loads((folder / "fit.json").read_text())
        comparison = json.loads((folder / "comparison.json").read_text())
        assert np.isclose(row["displacement_difference_pct"], slip["displacement_difference_pct"])
        assert np.isclose(row["velocity_difference_pct"], slip["velocity_difference_pct"])
        assert np.isclose(row["mean_torque_Nm"], fit["mean_torque_Nm"])
        assert np.isclose(row["residual_rms_mps"], fit["residual_rms_mps"])
        assert np.isclose(row["velocity_rel_diff_pct"], comparison["velocity_rel_diff_pct"])
        assert np.isclose(row["displacement_rel_diff_pct"], comparison["displacement_rel_diff_pct"])
        assert np.isclose(row["position_rmse_m"], comparison["position_rmse_m"])
    truth = summary.set_index("drive_id")
    assert np.isclose(truth.loc["b_truth", "validation_track_rmse_px"], 0.31)
    assert np.isnan(truth.loc["a-plain", "validation_track_rmse_px"])
    # slip_scale=2 doubles the displacement difference
    assert np.isclose(truth.loc["b_truth", "displacement_difference_pct"],
                      2 * truth.loc["a-plain", "displacement_difference_pct"])


def test_no_validation_columns_without_truth(tmp_path):
    results = tmp_path / "results"
    write_drive_results(results, "only")
    assert _run(results, ["only"]).returncode == 0
    summary = pd.read_csv(results / "study" / "summary.csv")
    assert not [c for c in summary.columns if c.startswith("validation_")]
    assert len(summary) == 1


def test_study_page_links_every_drive_and_embeds_a_figure(results):
    assert _run(results, ["b_truth", "a-plain"]).returncode == 0
    page = (results / "study" / "report.html").read_text(encoding="utf-8")
    p = assert_self_contained(page)
    links = [v for tag, attr, v in p.loads if tag == "a" and attr == "href" and not v.startswith("#")]
    assert links == ["../a-plain/report.html", "../b_truth/report.html"]
    # the links resolve from study/ to each drive's folder
    for link in links:
        assert (results / "study" / link).resolve().parent.is_dir()
    assert len(p.images) == 1
    assert_rounded(page)            # no cell number with more than 6 significant digits
    assert "displacement_difference_pct" in page and "mean_torque_total_Nm" in page   # summary.csv names
    png = base64.b64decode(p.images[0].split(",", 1)[1])
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[1] >= 900 and cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).std() > 5


def test_missing_result_names_drive_and_file(results):
    (results / "a-plain" / "fit.json").unlink()
    run = _run(results, ["b_truth", "a-plain"])
    assert run.returncode == 1
    assert "a-plain" in run.stderr and "fit.json" in run.stderr
    assert not (results / "study" / "summary.csv").exists()


def test_build_summary_sorts_and_keeps_missing_keys_empty(results):
    fit = json.loads((results / "a-plain" / "fit.json").read_text())
    del fit["residual_rms_mps"]
    (results / "a-plain" / "fit.json").write_text(json.dumps(fit))
    summary = study.build_summary(results, ["b_truth", "a-plain"])
    assert summary["drive_id"].tolist() == ["a-plain", "b_truth"]
    assert np.isnan(summary.loc[0, "residual_rms_mps"]) and summary.loc[1, "residual_rms_mps"] > 0
    links = [load for load in parse(study.build_study_html(summary, b"")).loads if not load[2].startswith("#")]
    assert links[0] == ("a", "href", "../a-plain/report.html")


def test_checks_are_counted_per_drive(tmp_path):
    from pipeline.checks import Check, checks_json

    folder = tmp_path / "d1"
    folder.mkdir()
    for name in ("slip.json", "fit.json", "comparison.json"):
        (folder / name).write_text("{}")
    (folder / "track.json").write_text(json.dumps({"checks": checks_json([
        Check("marker_lost_run", "warning", "lost 0.6 s", "re-click"),
        Check("calibration_point_order", "error", "bowtie", "swap")])}))
    (folder / "sync.json").write_text(json.dumps({"checks": checks_json([
        Check("sync_candidates_disagree", "info", "spin-up", "nothing")])}))
    row = study.build_summary(tmp_path, ["d1"]).iloc[0]
    assert (row["status"], row["checks_error"], row["checks_warning"], row["checks_info"]) == ("ok", 1, 1, 1)
    assert row["checks"] == ("calibration_point_order(error) marker_lost_run(warning) "
                             "sync_candidates_disagree(info)")


def test_prediction_table_and_section(tmp_path):
    import json as _json

    from pipeline.study import build_prediction_table, prediction_section

    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        (tmp_path / d / "prediction.json").write_text(_json.dumps({
            "odometry": {"ok": True, "path_rmse_m": 0.05, "path_rmse_pct": 5.0, "final_position_error_m": 0.1,
                         "final_position_error_pct": 10.0, "distance_error_pct": 3.0, "speed_rmse_mps": 0.01,
                         "distance_m": 1.0, "in_sample": False, "fitted_on": ["b" if d == "a" else "a"]},
            "slip": {"ok": False, "message": "does not apply: mecanum", "fitted_on": [], "in_sample": False}}))
    table = build_prediction_table(tmp_path, ["b", "a"])
    assert list(table["drive_id"]) == ["a", "a", "b", "b"] and list(table["model"][:2]) == ["odometry", "slip"]
    assert table.loc[0, "fitted_on"] == "b" and table.loc[1, "message"] == "does not apply: mecanum"
    html = prediction_section(table, {"leo_rover/lab": {"ok": True, "effective_radius_m": 0.0613,
                                                         "firmware": {"angular_velocity_multiplier": 1.84,
                                                                      "angular_velocity_multiplier_stderr": 0.01,
                                                                      "firmware_default": 1.76,
                                                                      "with_wheel_radius_m": 0.064}}})
    assert "angular_velocity_multiplier to 1.840" in html and "does not apply: mecanum" in html
    # a surface whose drives do not turn: no multiplier to set (the kinematic fit writes null)
    for fw in ({"angular_velocity_multiplier": None, "angular_velocity_multiplier_stderr": None},
               {"angular_velocity_multiplier": 1.455, "angular_velocity_multiplier_stderr": None}):
        html = prediction_section(table, {"leo_rover/wet_ice": {
            "ok": True, "effective_radius_m": 0.0524,
            "firmware": dict(fw, firmware_default=1.76, with_wheel_radius_m=0.064)}})
        assert "not identifiable from these drives (no turns" in html and "set angular" not in html
    # a multiplier the drives hardly determine (the example slippery floor: 1.873 +- 1.502) is shown, not advised
    html = prediction_section(table, {"leo_rover/slippery": {
        "ok": True, "effective_radius_m": 0.0584,
        "firmware": {"angular_velocity_multiplier": 1.873, "angular_velocity_multiplier_stderr": 1.502,
                     "firmware_default": 1.76, "with_wheel_radius_m": 0.064}}})
    assert "poorly determined by these drives (1.873 +- 1.502, 80 %)" in html and "set angular" not in html
    with pytest.raises(PipelineError, match="prediction.json"):
        build_prediction_table(tmp_path, ["a", "missing"])


def test_prediction_table_has_one_row_per_drive_with_the_models_side_by_side(tmp_path):
    from pipeline.study import build_prediction_table, prediction_section

    def entry(path_pct, final_pct, fitted_on, in_sample=False):
        return {"ok": True, "path_rmse_pct": path_pct, "final_position_error_pct": final_pct, "path_rmse_m": 0.01,
                "in_sample": in_sample, "fitted_on": fitted_on}

    preds = {"turn": {"slip": entry(0.66, 1.23, ["b", "c", "d"]), "odometry": entry(18.19, 42.28, ["b", "c", "d"])},
             "straight": {"slip": entry(1.5, 3.0, ["straight"], in_sample=True),
                          "odometry": entry(15.0, 16.0, ["straight"], in_sample=True)}}
    for d, p in preds.items():
        (tmp_path / d).mkdir()
        (tmp_path / d / "prediction.json").write_text(json.dumps(p))
    table = build_prediction_table(tmp_path, list(preds))
    html = prediction_section(table, None, {"turn": True, "straight": False})
    body = html[html.index("<table"):html.index("</table>")]
    assert body.count("<tr") == 2 + 2                       # two header rows, one row per drive
    assert body.index(">slip<") < body.index(">odometry<")  # the models side by side, slip first
    turn = body[body.index("<b>turn</b>"):]                 # drives sorted: straight, turn
    assert '0.66 <span class="ok">met</span>' in turn and '1.23 <span class="ok">met</span>' in turn
    assert '18.19 <span class="bad">missed</span>' in turn and "3 drives" in turn and "b, c, d" in turn
    straight = body[body.index("<b>straight</b>"):body.index("<b>turn</b>")]
    assert "in sample" in straight and "straight</span>" in straight      # no final-error goal
    assert '<tr class="insample">' in body
    # the tally counts only drives predicted from other drives
    assert "path RMSE goal met on 1 of 1 drives" in html and "final-error goal met on 1 of 1 turning" in html


def test_partial_page_shows_no_prediction_of_a_failed_drive(results):
    """After a failed run, a failed drive's prediction.json may be left from an earlier run: the page
    marks the drive and shows no prediction row of it."""
    for d in ("a-plain", "b_truth"):
        (results / d / "prediction.json").write_text(json.dumps({"slip": {
            "ok": True, "path_rmse_pct": 0.5, "final_position_error_pct": 1.0, "in_sample": False,
            "fitted_on": ["a-plain" if d == "b_truth" else "b_truth"]}}))
    (results / "a-plain" / "report.html").write_text("<html></html>")   # a drive that finished
    (results / "b_truth" / "logs").mkdir(exist_ok=True)
    (results / "b_truth" / "logs" / "track.log").write_text("slipstudy track error: marker lost\n")
    run = subprocess.run(
        [sys.executable, "-m", "pipeline.study", "--drive", "study", "--partial", "--results-dir", str(results),
         "--drives", "b_truth", "a-plain", "--out-summary", str(results / "study" / "summary.csv"),
         "--out-report", str(results / "study" / "report.html")], capture_output=True, text=True, cwd=REPO)
    assert run.returncode == 0, run.stderr
    page = (results / "study" / "report.html").read_text(encoding="utf-8")
    pred = page[page.index('<section id="prediction"'):]
    assert "<b>a-plain</b>" in pred and "<b>b_truth</b>" not in pred
    assert "marker lost" in page and 'href="../b_truth/report.html"' not in page


def test_study_page_lists_each_drives_clock_shift(results):
    """The study page's clocks section: per drive its sync and the clock shift of its surface's slip fit
    (study/surfaces.json) in sync uncertainties with the fit's verdict; an in-sample fold (the fold fits
    on the drive it predicts) adds a row, a fold holding the drive out none."""
    slip = {"model": "slip", "ok": True, "checks": [
        {"name": "clock_shift_disagrees", "severity": "warning", "message": "drive b_truth: far off",
         "figures": {"drive_id": "b_truth"}}],
        "clock_shift_s": {"a-plain": {"value": -0.004, "prior_sd": 0.01}, "b_truth": {"value": 0.045, "prior_sd": 0.01}}}
    surfaces = results / "study" / "surfaces.json"
    surfaces.parent.mkdir(parents=True, exist_ok=True)
    surfaces.write_text(json.dumps({"r/s": {"robot": "r", "surface": "s", "drives": ["a-plain", "b_truth"],
                                            "models": {"slip": slip}}}))
    folds = results / "study" / "folds" / "r" / "s"
    folds.mkdir(parents=True)
    for k, (held, train) in enumerate(((["a-plain"], ["b_truth"]), (["b_truth"], ["a-plain"]))):
        (folds / f"fold{k}.json").write_text(json.dumps({"fold": k, "held_out": held, "fitted_on": train,
                                                         "in_sample": False, "models": {"slip": slip}}))
    run = subprocess.run(
        [sys.executable, "-m", "pipeline.study", "--drive", "study", "--results-dir", str(results),
         "--drives", "a-plain", "b_truth", "--out-summary", str(results / "study" / "summary.csv"),
         "--out-report", str(results / "study" / "report.html"), "--surfaces", str(surfaces)],
        capture_output=True, text=True, cwd=REPO)
    assert run.returncode == 0, run.stderr
    page = (results / "study" / "report.html").read_text(encoding="utf-8")
    section = page[page.index('<section id="clocks">'):]
    section = section[:section.index("</section>")]
    rows = study.clock_rows(results, ["b_truth", "a-plain"], json.loads(surfaces.read_text()))
    assert [(r["drive_id"], r["verdict"]) for r in rows] == [("a-plain", "agrees"),
                                                             ("b_truth", "clock_shift_disagrees")]
    assert rows[1]["sigmas"] == pytest.approx(4.5) and "<td>prediction fold" not in section
    assert ">−4.0<" in section and ">+45.0<" in section and ">4.5<" in section and "1 fit(s) warn clock_shift_disagrees" in section
    assert 'href="#clocks"' in page
    # an in-sample fold (a lone drive: fitted on the drive it predicts) adds its row
    (folds / "fold0.json").write_text(json.dumps({"fold": 0, "held_out": ["a-plain"], "fitted_on": ["a-plain"],
                                                  "in_sample": True, "models": {"slip": slip}}))
    rows = study.clock_rows(results, ["a-plain"], json.loads(surfaces.read_text()))
    assert [r["fit"] for r in rows] == ["surface fit r/s", "prediction fold 0 (in sample)"]
    assert rows[1]["file"] == "study/folds/r/s/fold0.json"
