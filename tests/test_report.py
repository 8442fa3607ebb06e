"""The drive report: one self-contained page that loads nothing, embeds every figure (the very
bytes of the PNGs) and shows the numbers of every JSON table, with optional sections when given."""
from __future__ import annotations

import base64
import json
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

from pipeline import report, report_tables
from pipeline.plots import FIGURES
from test_report_inputs import ROBOT, write_drive_results

REPO = Path(__file__).resolve().parent.parent


class _Loads(HTMLParser):
    """Every attribute that would make a browser load something, and every embedded image."""

    def __init__(self):
        super().__init__()
        self.loads: list[tuple[str, str, str]] = []
        self.images: list[str] = []
        self.tags: set[str] = set()

    def handle_starttag(self, tag, attrs):
        self.tags.add(tag)
        for name, value in attrs:
            if name in ("src", "href", "srcset", "poster", "data", "action", "background") and value:
                self.loads.append((tag, name, value))
        if tag == "img":
            self.images.append(dict(attrs).get("src", ""))


def parse(page: str) -> _Loads:
    p = _Loads()
    p.feed(page)
    return p


def assert_self_contained(page: str) -> _Loads:
    p = parse(page)
    for tag, attr, value in p.loads:
        ok = value.startswith("#") or value.startswith("data:") or (
            attr == "href" and not re.match(r"^[a-z][a-z0-9+.-]*:", value, re.I))
        assert ok, f"<{tag} {attr}={value[:80]!r}> would load something"
        assert not re.match(r"^(https?:)?//", value), value[:80]
    assert "script" not in p.tags and "link" not in p.tags and "iframe" not in p.tags
    assert not re.search(r"url\(\s*['\"]?(https?:)?//", page), "CSS loads a remote resource"
    assert "@import" not in page
    return p


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    results = tmp_path_factory.mktemp("report") / "results"
    paths = write_drive_results(results, "synth_a", with_validation=True)
    plots_dir = results / "synth_a" / "plots"
    run = subprocess.run(
        [sys.executable, "-m", "pipeline.plots", "--drive", "synth_a", "--params",
         json.dumps({"robot": ROBOT}), "--trajectory", str(paths["trajectory"]),
         "--commanded", str(paths["commanded"]), "--slip-csv", str(paths["slip"]),
         "--slip-json", str(paths["slip_json"]), "--fit", str(paths["fit"]),
         "--simulation", str(paths["simulation"]), "--out-dir", str(plots_dir)],
        capture_output=True, text=True, cwd=REPO)
    assert run.returncode == 0, run.stderr
    tracker = results / "synth_a" / "tracker_comparison.json"
    tracker.write_text(json.dumps({"rmse_px": 0.77, "n_common_frames": 123}))
    return dict(paths, plots_dir=plots_dir, tracker_comparison=tracker)


def _run(drive, out: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipeline.report", "--drive", "synth_a", "--params", "{}",
         "--meta", str(drive["meta"]), "--plots-dir", str(drive["plots_dir"]), "--sync", str(drive["sync"]),
         "--slip-json", str(drive["slip_json"]), "--fit", str(drive["fit"]),
         "--comparison", str(drive["comparison"]), *extra, "--out-report", str(out)],
        capture_output=True, text=True, cwd=REPO)


def test_report_is_self_contained_and_embeds_every_plot(drive, tmp_path):
    out = tmp_path / "report.html"
    run = _run(drive, out, "--validation", str(drive["validation"]),
               "--tracker-comparison", str(drive["tracker_comparison"]))
    assert run.returncode == 0, run.stderr
    page = out.read_text(encoding="utf-8")
    p = assert_self_contained(page)
    embedded = {base64.b64decode(src.split(",", 1)[1]) for src in p.images}
    assert all(src.startswith("data:image/png;base64,") for src in p.images)
    for name in FIGURES:
        assert (drive["plots_dir"] / f"{name}.png").read_bytes() in embedded, name
        assert f'id="{name}"' in page
    assert len(p.images) == len(FIGURES)


def test_report_shows_the_numbers_of_every_table(drive, tmp_path):
    out = tmp_path / "report.html"
    assert _run(drive, out, "--validation", str(drive["validation"]),
                "--tracker-comparison", str(drive["tracker_comparison"])).returncode == 0
    page = out.read_text(encoding="utf-8")
    slip = json.loads(Path(drive["slip_json"]).read_text())
    fit = json.loads(Path(drive["fit"]).read_text())
    comparison = json.loads(Path(drive["comparison"]).read_text())
    sync = json.loads(Path(drive["sync"]).read_text())
    for value in (slip["displacement_difference_pct"], slip["velocity_difference_pct"],
                  fit["mean_torque_Nm"], fit["residual_rms_mps"], comparison["position_rmse_m"],
                  comparison["velocity_rel_diff_pct"]):
        assert report.format_value(value) in page, value
    assert report.format_value(sync["offset_s"], "s") in page        # seconds to the millisecond
    for phase, vals in slip["phases"].items():
        assert f"<td>{phase}</td>" in page
        assert report.format_value(vals["mean_slip_ratio"]) in page
    for t, torque in zip(fit["knots_t_s"], fit["torque_left_Nm"]):
        assert report.format_value(t, "s") in page and report.format_value(torque) in page
    assert "track_rmse_px" in page and report.format_value(0.31) in page          # validation
    assert "n_common_frames" in page and "123" in page                             # tracker comparison
    assert "synthetic straight run synth_a" in page                                # drive.yaml


def test_optional_sections_absent_without_their_files(drive, tmp_path):
    out = tmp_path / "report.html"
    assert _run(drive, out).returncode == 0
    page = out.read_text(encoding="utf-8")
    assert 'id="validation"' not in page and 'id="tracker"' not in page


def test_missing_figure_is_named(drive, tmp_path):
    plots_dir = tmp_path / "plots"
    plots_dir.mkdir()
    for p in drive["plots_dir"].glob("*.png"):
        if p.stem != "fig10_torque":
            (plots_dir / p.name).write_bytes(p.read_bytes())
    out = tmp_path / "report.html"
    run = _run(dict(drive, plots_dir=plots_dir), out)
    assert run.returncode == 1
    assert "fig10_torque.png" in run.stderr and "synth_a" in run.stderr
    assert not out.exists()


def test_text_from_the_metadata_is_escaped():
    page = report.build_report_html(
        drive_id="d1", meta={"description": '<script src="http://evil/x.js"></script>', "robot": "r"},
        sync={}, slip={}, fit={}, comparison={}, figures={})
    assert "<script" not in page
    assert_self_contained(page)


@pytest.mark.parametrize("slip", [
    {"phases": {"cruise": {"duration_s": 2.0, "mean_slip_ratio": 0.01}}},
    {"phases": [{"phase": "cruise", "duration_s": 2.0, "mean_slip_ratio": 0.01}]},
    {"per_phase": {"cruise": {"duration_s": 2.0, "mean_slip_ratio": 0.01}}},
    {"cruise": {"duration_s": 2.0, "mean_slip_ratio": 0.01}},
    {"cruise_duration_s": 2.0, "cruise_mean_slip_ratio": 0.01},
])
def test_phase_rows_read_every_layout(slip):
    rows = report.phase_rows(slip)
    assert rows == [{"phase": "cruise", "duration_s": 2.0, "mean_slip_ratio": 0.01}]


def test_units_and_number_format():
    assert report.unit_of("velocity_rmse_mps") == "m/s"
    assert report.unit_of("mean_torque_Nm") == "N·m"
    assert report.unit_of("displacement_difference_pct") == "%"
    assert report.unit_of("offset_s") == "s" and report.unit_of("method") == ""
    assert report.format_value(6.5812) == "6.581"
    assert report.format_value(101.25) == "101.25"
    assert report.format_value(3305.5778624150444) == "3305.58"     # two decimals from 100 up
    assert report.format_value(3305.5778624150444, "s") == "3305.578"   # times in s: to the ms
    assert report.format_value(1.7e9 + 0.1234, "s") == "1700000000.123"  # a ROS bag's clock
    assert report.format_value(1234567.891) == "1.23457e+06"        # never more than 6 digits
    assert report.format_value([0.123456789, True]) == "[0.1235, yes]"
    assert report_tables.format_pm(-15.958265, 2.402486) == "-16.0 ± 2.4"
    assert report.format_value(None) == "—" and report.format_value(True) == "yes"


def test_lists_of_objects_become_tables():
    html = report.key_value_table({"a_m": 1.5, "phase_intervals": [
        {"phase": "rest", "t_start_s": 0.0, "t_end_s": 1.25}, {"phase": "cruise", "t_start_s": 1.25,
                                                              "t_end_s": 3.0}]})
    assert "<th>t_start_s [s]</th>" in html and "<td>cruise</td>" in html
    assert "1.25" in html and "[{" not in html


def test_checks_come_first_worst_first_and_slip_figures_carry_their_uncertainty():
    from pipeline.checks import Check, checks_json

    slip = {"displacement_difference_pct": 6.45,
            "uncertainty": {"displacement_difference_pct": {"sync": 0.0, "calibration_scale": 0.087,
                                                            "total": 0.087}},
            "phase_intervals": [{"phase": "rest", "t_start_s": 1000.0, "t_end_s": 1000.8},
                                {"phase": "accelerate", "t_start_s": 1000.8, "t_end_s": 1002.0}],
            "checks": checks_json([Check("cruise_slip_constant", "warning", "cruise slip −17 %",
                                         "check the calibration scale or the wheel radius")])}
    track = {"frames": 10, "checks": checks_json([Check("calibration_point_order", "error",
                                                        "8 of 146 triples", "swap points 1 and 2")])}
    page = report.build_report_html(drive_id="d1", meta={"robot": "r"}, sync={}, slip=slip, fit={},
                                    comparison={}, figures={}, track=track)
    sections = re.findall(r'<section id="([a-z-]+)"', page)
    assert sections[:2] == ["summary", "checks"]
    start = page.index('<section id="checks"')
    checks = page[start:page.index("</section>", start)]
    assert "1 error, 1 warning" in checks and "Fix the set-up" in checks
    assert checks.index("calibration_point_order") < checks.index("cruise_slip_constant")
    assert "6.450 ± 0.087 %" in page      # the uncertainty to 2 significant digits, the value to its decimals
    assert "t_start_from_motion_s" in page and "1000.8" in page
    empty = report.build_report_html(drive_id="d1", meta={}, sync={}, slip={}, fit={}, comparison={},
                                     figures={})
    assert "No check found anything doubtful" in empty


class _Cells(HTMLParser):
    """The text of every table cell (nested elements included)."""

    def __init__(self):
        super().__init__()
        self.cells: list[str] = []
        self._depth = 0

    def handle_starttag(self, tag, attrs):
        if tag in ("td", "th"):
            self._depth += 1
            self.cells.append("")

    def handle_endtag(self, tag):
        if tag in ("td", "th"):
            self._depth -= 1

    def handle_data(self, data):
        if self._depth > 0:
            self.cells[-1] += data


NUMBER = re.compile(r"(?<![\w.])-?(\d+\.\d+|\d+)(?:e[+-]?\d+)?")


def significant_digits(number: str) -> int:
    mantissa = re.split("e", number.lstrip("-"), flags=re.I)[0]
    digits = mantissa.replace(".", "").lstrip("0")
    return len(digits) if "." in mantissa else len(digits.rstrip("0"))


def assert_rounded(page: str, max_digits: int = 6) -> list[str]:
    """Every number in a table cell has at most ``max_digits`` significant digits (a float
    written out unrounded, 3305.5778624150444, has 17), but for times to the millisecond (at most
    3 decimals: a ROS bag's log clock 1700000000.123 s)."""
    p = _Cells()
    p.feed(page)
    assert p.cells, "no table cells"
    for cell in p.cells:
        for m in NUMBER.finditer(cell):
            decimals = len(m.group(1).split(".")[1]) if "." in m.group(1) else 0
            assert significant_digits(m.group(0)) <= max_digits or decimals <= 3, \
                f"unrounded number {m.group(0)!r} in {cell[:120]!r}"
    return p.cells


def test_significant_digits_counts_the_digits_that_carry():
    assert significant_digits("3305.5778624150444") == 17
    assert significant_digits("0.0007183") == 4 and significant_digits("-1.23457e+06") == 6
    assert significant_digits("42") == 2 and significant_digits("12000") == 2


def test_page_order_rounding_and_folded_lists(drive, tmp_path):
    """Headline numbers, checks, the paper's figures, the prediction, then the tables; every number
    rounded; long lists and the per-knot table folded but complete."""
    out = tmp_path / "report.html"
    assert _run(drive, out).returncode == 0
    page = out.read_text(encoding="utf-8")
    order = re.findall(r'<section id="([a-z-]+)"', page)
    assert order[:2] == ["summary", "checks"]
    assert order.index("fig-slip") < order.index("fig-model") < order.index("slip") < order.index("fit")
    assert order.index("fig-model") < order.index("comparison")
    for name in FIGURES:                    # every figure before the first table of a file
        assert page.index(f'<figure id="{name}"') < page.index('<section id="slip"'), name
    assert "goodness of fit" in page.lower()
    fit = json.loads(Path(drive["fit"]).read_text())
    assert_rounded(page)
    # the knot table is folded and holds every knot
    knots = page[page.index("Torque at the knots"):]
    knots = knots[:knots.index("</details>")]
    assert "<details>" in knots and knots.count("<tr>") == len(fit["knots_t_s"]) + 1


def test_real_fit_lists_are_folded_complete_and_rounded():
    """fit.json's long lists (knot times of a 5 s drive on a log clock at 3305 s) in a <details>, every
    value there, rounded; dotted keys keep their exact spelling beside a human label."""
    knots = [3305.5778624150444 + 0.1133333 * i for i in range(20)]
    fit = {"knots_t_s": knots, "torque_left_Nm": [0.80939401362975] * 20, "knot_fitted": [False, True] * 10,
           "side_difference_knots_t_s": knots[:15], "mean_torque_Nm": 0.04146598040493033}
    slip = {"displacement_difference_pct": -5.710222292476511,
            "uncertainty_sources": {"calibration_scale_rel_uncertainty": 0.0032272126128965713}}
    page = report.build_report_html(drive_id="d1", meta={"robot": "r"}, sync={"offset_s": 3305.1978624150456},
                                    slip=slip, fit=fit, comparison={}, figures={})
    assert_rounded(page)
    assert "3305.5778624150444" not in page and "[false" not in page
    assert "15 values, 3305.578 … 3307.165" in page               # the list's summary, to the ms
    side = page[page.index("side_difference_knots_t_s"):]
    side = side[side.index('<div class="list">'):side.index("</details>")]
    assert side.count(", ") == 14                                 # all 15 values, folded
    assert "<code class=\"key\">uncertainty_sources.calibration_scale_rel_uncertainty</code>" in page
    assert "calibration scale, relative uncertainty" in page


def test_prediction_section_is_a_validation_with_the_goals():
    pred = {"slip": {"ok": True, "in_sample": False, "fitted_on": ["a", "b", "c"], "path_rmse_pct": 0.6576,
                     "final_position_error_pct": 1.2288, "path_rmse_m": 0.00346, "parameters": {"mu": 2.0}},
            "odometry": {"ok": True, "in_sample": False, "fitted_on": ["a", "b", "c"], "path_rmse_pct": 18.19,
                         "final_position_error_pct": 42.28},
            "paper": {"ok": False, "message": "does not apply: mecanum"}}
    page = report.build_report_html(drive_id="d1", meta={}, sync={}, slip={}, fit={"course_change_rad": 1.05},
                                    comparison=None, figures={}, prediction=pred)
    sec = page[page.index('<section id="prediction"'):]
    sec = sec[:sec.index("</section>")]
    assert "validation on a drive not fitted" in sec.lower() and "other" in sec
    assert "0.6576 <span class=\"ok\">met</span>" in sec and "18.19 <span class=\"bad\">missed</span>" in sec
    assert "1.229 <span class=\"ok\">met</span>" in sec and "does not apply: mecanum" in sec
    assert "3 drives" in sec and "a, b, c" in sec
    straight = report.build_report_html(drive_id="d1", meta={}, sync={}, slip={}, fit={"course_change_rad": 0.02},
                                        comparison=None, figures={},
                                        prediction={"slip": dict(pred["slip"], in_sample=True, fitted_on=["d1"])})
    assert "straight: no goal" in straight and "in sample" in straight.lower()
    assert "not a validation" in straight


def test_a_prediction_outside_its_training_drives_shows_in_the_checks_and_its_envelope():
    """prediction.json's checks (prediction_outside_training) are among the page's Checks, and its
    envelope is a table in the prediction section (the drive, the training maximum, who reaches it)."""
    from pipeline.checks import checks_json
    from pipeline.prediction_envelope import envelope_rows, outside_training

    turn = {"speed_mps": 0.2, "accel_mps2": 0.46, "yaw_rate_rads": 0.82, "turn_tightness": 1.12, "lateral_accel_mps2": 0.097}
    arc = {"speed_mps": 0.23, "accel_mps2": 0.51, "yaw_rate_rads": 0.44, "turn_tightness": 0.508, "lateral_accel_mps2": 0.101}
    pivot = {"speed_mps": 0.27, "accel_mps2": 0.97, "yaw_rate_rads": 1.19, "turn_tightness": 0.072, "lateral_accel_mps2": 0.009}
    training = {"lab_arc": arc, "lab_pivot": pivot}
    pred = {"slip": {"ok": True, "in_sample": False, "fitted_on": ["lab_arc", "lab_pivot"], "path_rmse_pct": 1.08},
            "checks": checks_json(outside_training(turn, training)), "envelope": envelope_rows(turn, training)}
    page = report.build_report_html(drive_id="tags_turn", meta={}, sync={}, slip={}, fit={}, comparison=None,
                                    figures={}, prediction=pred)
    checks = page[page.index('<section id="checks"'):]
    checks = checks[:checks.index("</section>")]
    assert "prediction_outside_training" in checks and "1.12 is beyond the training drives" in checks
    assert "(lab_arc, +120 %)" in checks and "add a training drive" in checks
    sec = page[page.index('<section id="prediction"'):]
    sec = sec[:sec.index("</section>")]
    assert "training drives&#x27; maximum" in sec and sec.count("lab_pivot") >= 1
    assert "<td>turn_tightness</td>" in sec and "<td>m/s</td>" in sec
    assert "<b>checks</b>" not in sec and "<b>envelope</b>" not in sec       # no model rows of them


def _surface_fit(drives, shifts, checks=(), ok=True):
    """A robot/surface's fit file (study/surfaces/<robot>/<surface>.json) with its slip outcome."""
    return {"robot": "leo_rover", "surface": "lab_floor", "drives": list(drives),
            "models": {"slip": {"model": "slip", "ok": ok, "message": "" if ok else "diverged",
                                "clock_shift_s": shifts, "checks": list(checks)}}}


def test_clock_shift_rows_put_the_fits_shift_in_the_syncs_uncertainties():
    """Per fit the drive is in: the sync's offset, the fitted clock shift and the offset it implies, the
    shift in sync uncertainties, and the fit's verdict (clock_shift_disagrees only where the fit named
    this drive). Figures of lab_arc in the example study: -8.7 ms of 3.8 ms."""
    from pipeline.models.slip_checks import clock_shift_rows

    sync = {"offset_s": 1.2346, "uncertainty_s": 0.0038, "method": "cross-correlation of speeds"}
    shifts = {"lab_arc": {"value": -0.0087, "prior_sd": 0.0038}, "other": {"value": 0.02, "prior_sd": 0.004}}
    warn_other = {"name": "clock_shift_disagrees", "severity": "warning", "message": "drive other: ...",
                  "figures": {"drive_id": "other"}}
    surface = _surface_fit(["lab_arc", "other"], shifts, [warn_other])
    held_out = dict(_surface_fit(["other"], shifts), fold=0, held_out=["lab_arc"], fitted_on=["other"])
    row, held = clock_shift_rows("lab_arc", sync, [("surface fit", "s.json", surface), ("fold 0", "f.json", held_out)])
    assert held["fit"] == "fold 0" and held["clock_shift_s"] is None and held["note"].startswith("held out")
    assert clock_shift_rows("third", sync, [("fold 0", "f.json", held_out)]) == []       # not in the fold at all
    assert row["fit"] == "surface fit" and row["verdict"] == "agrees"
    assert row["clock_shift_s"] == -0.0087 and row["sigmas"] == pytest.approx(0.0087 / 0.0038)
    assert row["offset_shifted_s"] == pytest.approx(1.2346 - 0.0087)
    assert (row["offset_s"], row["uncertainty_s"]) == (1.2346, 0.0038)
    (other,) = clock_shift_rows("other", {"offset_s": 0.5, "uncertainty_s": 0.004}, [("surface fit", "s", surface)])
    assert other["verdict"] == "clock_shift_disagrees" and other["note"] == "drive other: ..."
    assert other["sigmas"] == pytest.approx(5.0)
    # an exact offset (sync.offset_s given: no shift fitted) and a failed fit say why there is no shift
    (exact,) = clock_shift_rows("lab_arc", {"offset_s": 2.0, "uncertainty_s": 0.0},
                                [("surface fit", "s", _surface_fit(["lab_arc"], {}))])
    assert exact["clock_shift_s"] is None and exact["verdict"] == "none" and "drive.yaml" in exact["note"]
    (failed,) = clock_shift_rows("lab_arc", sync, [("surface fit", "s", _surface_fit(["lab_arc"], shifts, ok=False))])
    assert failed["clock_shift_s"] is None and failed["note"] == "diverged"
    mecanum = dict(_surface_fit(["lab_arc"], {}, ok=False))
    mecanum["models"]["slip"]["message"] = "does not apply: kinematics: mecanum"
    (row,) = clock_shift_rows("lab_arc", sync, [("surface fit", "s", mecanum)])
    assert row["note"] == "the slip model does not apply: kinematics: mecanum" and row["verdict"] == "none"


def test_report_shows_the_clock_shift_with_the_sync(drive, tmp_path):
    """The sync section shows each fit's clock shift (ms) and verdict: the surface fit and the drive's
    in-sample fold (a lone drive, the fold fits on it)."""
    sync = json.loads(Path(drive["sync"]).read_text())
    shifts = {"synth_a": {"value": 0.0123, "prior_sd": sync["uncertainty_s"]}}
    study = tmp_path / "study"
    (study / "folds").mkdir(parents=True)
    surface = study / "lab_floor.json"
    surface.write_text(json.dumps(_surface_fit(["synth_a"], shifts)))
    fold = study / "folds" / "fold0.json"
    fold.write_text(json.dumps(dict(_surface_fit(["synth_a"], shifts), fold=0, in_sample=True,
                                    held_out=["synth_a"], fitted_on=["synth_a"])))
    out = tmp_path / "report.html"
    run = _run(drive, out, "--surface-fit", str(surface), "--fold-fit", str(fold))
    assert run.returncode == 0, run.stderr
    page = out.read_text(encoding="utf-8")
    section = page[page.index('<section id="sync">'):]
    section = section[:section.index("</section>")]
    assert "clock_shift_s" in section and section.count("<td>surface fit") == 1
    assert "prediction fold 0 (in sample)" in section and "study/folds/fold0.json" in section
    assert section.count(">+12.3<") == 2 and section.count(">agrees<") == 2           # ms, both fits
    assert section.count(">1.2<") == 2                                                   # 1.23 sigmas
    assert report.format_value(sync["offset_s"] + 0.0123, "s") in section
    # without the study's files the section has no clock shift
    assert _run(drive, out).returncode == 0
    assert "clock_shift_s" not in out.read_text(encoding="utf-8")
