"""``make docs`` (pipeline.docs): generated blocks in README.md and docs/*.md.

The unit tests rewrite blocks from made-up results; the CI check that the committed documentation
is what the example drives give runs in tests/test_example_study.py (on the study it shares).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from pipeline.docs import GENERATORS, REAL_GENERATORS, main, render, Sources
from tests.conftest import REPO

CONFIG = {"tracking": {"centre": "mark", "lk_model": "affine"}, "trajectory": {"savgol_window_s": 0.25},
          "fit": {"knots_per_phase": 2, "sides": "auto"}, "model": {"rk4_step_s": 0.001}}


def _results(tmp: Path, torque: float) -> Path:
    d = tmp / "results" / "d1"
    d.mkdir(parents=True)
    (d / "comparison.json").write_text(json.dumps({"velocity_rel_diff_pct": 0.5,
                                                   "displacement_rel_diff_pct": 0.01,
                                                   "position_rmse_m": 0.004, "checks": []}))
    (d / "fit.json").write_text(json.dumps({"mean_torque_Nm": torque / 4, "mean_torque_stderr_Nm": 0.0005,
                                            "mean_torque_total_Nm": torque,
                                            "mean_torque_total_stderr_Nm": 0.002, "knots_t_s": [1, 2],
                                            "converged": True, "checks": []}))
    (d / "slip.json").write_text(json.dumps({"displacement_difference_pct": 6.47, "checks": [
        {"name": "cruise_slip_constant", "severity": "warning", "stage": "slip", "message": "m", "hint": "h"}]}))
    return tmp / "results"


def test_blocks_are_rewritten_from_results(tmp_path):
    src = Sources(_results(tmp_path, 0.117), tmp_path / "raw", CONFIG)
    text = ("intro\n<!-- generated: model_fits -->\nstale 0.132\n<!-- end generated -->\nafter\n"
            "<!-- generated: example_drives -->\n<!-- end generated -->\n")
    out = render(text, src)
    assert out.startswith("intro\n<!-- generated: model_fits -->\n| drive |")
    assert "0.132" not in out and "| d1 |" in out and "0.117 ± 0.002 N·m" in out
    assert "`cruise_slip_constant` (warning)" in out            # the checks column
    assert "`tracking.lk_model: affine`" in out                 # every block names its settings
    assert render(out, src) == out                               # idempotent
    with pytest.raises(SystemExit, match="unknown generated block 'nope'"):
        render("<!-- generated: nope -->\n<!-- end generated -->", src, file="x.md")


def test_predictions_block_from_prediction_and_surfaces(tmp_path):
    results = _results(tmp_path, 0.117)
    pred = {m: {"ok": True, "path_rmse_pct": r, "final_position_error_pct": f, "fitted_on": ["d2", "d3"],
                "in_sample": False}
            for m, r, f in (("odometry", 14.2, 25.9), ("kinematic", 1.15, 1.32), ("slip", 0.67, 0.62))}
    pred["slip"] = {"ok": False, "message": "the slip fit failed: x", "fitted_on": ["d2", "d3"], "in_sample": False}
    (results / "d1" / "prediction.json").write_text(json.dumps(pred))
    (results / "study").mkdir()
    fit = {"ok": True, "drives": ["d1", "d2", "d3"],
           "parameters": [{"name": "effective_radius_m", "value": 0.0612}, {"name": "mu", "value": 0.43},
                          {"name": "point_x_m", "value": -0.04}]}
    (results / "study" / "surfaces.json").write_text(json.dumps(
        {"leo_rover/lab_floor": {"drives": ["d1", "d2", "d3"], "models": {"slip": fit}}}))
    truth = tmp_path / "raw" / "d1" / "truth"
    truth.mkdir(parents=True)
    (truth / "truth.json").write_text(json.dumps({"surface": "lab_floor", "scenario": {"vehicle": {
        "rolling_radius_m": 0.0615, "mu": 0.7, "pacejka_E": 0.97}}}))
    cfg = {**CONFIG, "prediction": {"max_nfev": 200, "slip_speed_floor_mps": 0.05}}
    out = GENERATORS["predictions"](Sources(results, tmp_path / "raw", cfg))
    assert "| `d1` | lab_floor | 2 | no | 14.20 % / 25.90 % | 1.15 % / 1.32 % | failed (the slip fit" in out
    # 0.0612 against 0.0615: -0.49 %, inside the 0.5 %; the truth in brackets; no point
    assert "mu 0.43 (0.7)" in out and "−0.49 % (within 0.5 %)" in out and "point_x_m" not in out
    assert "no pacejka_E (0.97)" in out and "`prediction.max_nfev: 200`" in out


def test_clock_shifts_block_from_surfaces_sync_and_validation(tmp_path):
    """Each drive's sync against its surface fit's clock shift, with the sync's truth error: the shift
    should be about -1 x that error (lab_arc's figures at 32991c7: -10.1 ms of 3.8 ms)."""
    results = _results(tmp_path, 0.117)
    (results / "d1" / "sync.json").write_text(json.dumps({"offset_s": 1.5, "uncertainty_s": 0.0038}))
    (results / "d1" / "validation.json").write_text(json.dumps({"sync_error_s": 0.0093}))
    (results / "study").mkdir()
    slip = {"ok": True, "clock_shift_s": {"d1": {"value": -0.0101, "prior_sd": 0.0038}}, "checks": []}
    (results / "study" / "surfaces.json").write_text(json.dumps(
        {"leo_rover/lab_floor": {"drives": ["d1", "d2"], "models": {"slip": slip}}}))
    out = GENERATORS["clock_shifts"](Sources(results, tmp_path / "raw", CONFIG))
    assert "| d1 | leo_rover/lab_floor | 3.8 | +9.3 | −10.1 | −0.8 | 2.7 | agrees |" in out
    assert "The largest shift is 2.7 of its sync's uncertainties (d1;" in out
    assert "the clock errors left after the shift (shift + error) 0.8 ms" in out
    assert "`tracking.lk_model: affine`" in out


def test_check_fails_on_stale_text_and_passes_after_writing(tmp_path, capsys):
    results = _results(tmp_path, 0.117)
    doc = tmp_path / "doc.md"
    doc.write_text("<!-- generated: model_fits -->\n| old | table |\n<!-- end generated -->\n")
    args = [str(doc), "--results-dir", str(results), "--raw-dir", str(tmp_path / "raw")]
    assert main(args + ["--check"]) == 1
    assert "| old | table |" in doc.read_text()                   # --check writes nothing
    assert "differ from what" in capsys.readouterr().err
    assert main(args) == 0
    assert main(args + ["--check"]) == 0


def test_every_block_in_the_docs_is_known():
    import re

    for path in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        for name in re.findall(r"<!-- generated: ([a-z0-9_]+) -->", path.read_text(encoding="utf-8")):
            assert name in GENERATORS or name in REAL_GENERATORS, (path, name)


def test_real_block_is_left_alone_without_the_real_results(tmp_path):
    """The real drives' block needs the real bags' results: rendered from the example results
    alone it stays exactly as committed (tests/test_real_bags.py checks its content)."""
    text = "<!-- generated: real_drives -->\n| kept |\n<!-- end generated -->\n"
    src = Sources(tmp_path, tmp_path, {})
    assert render(text, src) == text


def test_real_footage_block_from_footage_json_and_left_without_it(tmp_path):
    """The real_footage block is rendered from footage.json in the real results folder (with the
    settings each clip was tracked with) and left as committed where the folder lacks it, as the
    real_drives block is where it lacks the drives (so each real test renders its own block)."""
    import json

    text = ("<!-- generated: real_footage -->\n| kept |\n<!-- end generated -->\n"
            "<!-- generated: real_drives -->\n| kept too |\n<!-- end generated -->\n")
    real = Sources(tmp_path, tmp_path, {})
    assert render(text, None, real=real, only=()) == text
    pend = {"file": "p.mp4", "n_frames": 100, "fps": 59.9, "n_lost": 2, "marker": [0, 10.5, 20.0, 9.0],
            "n_periods": 5, "period_mean_s": 1.0247, "period_std_s": 0.00631, "period_range_s": 0.0242,
            "settings": {"lk_model": "translation"}}
    (tmp_path / "footage.json").write_text(json.dumps({"balltoss": None, "pendulum": pend}))
    out = render(text, None, real=real, only=())
    assert "| kept too |" in out and "| kept |" not in out
    assert "2 of 100 frames lost; 5 swing periods" in out and "of 1.025 s with 6.3 ms" in out
    assert "tracked with `lk_model: translation` (the rest the defaults)" in out


def test_bench_blocks_equal_the_committed_bench_record():
    """Timings cannot be re-measured equal in CI: the docs' bench blocks must be the rendering of
    the newest committed `make bench` record (docs/bench/*.jsonl), README's scale table that of
    the committed scale-run records (docs/scale/*.jsonl)."""
    from pipeline.docs import BENCH_BLOCKS, RECORD_BLOCKS

    seen = set()
    for path in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        text = path.read_text(encoding="utf-8")
        assert render(text, None, only=RECORD_BLOCKS) == text, (
            f"{path}: a bench block differs from docs/bench's newest record; run `make docs`")
        seen |= {n for n in RECORD_BLOCKS if f"<!-- generated: {n} -->" in text}
    assert seen == set(RECORD_BLOCKS)
    assert main(["--only", *RECORD_BLOCKS, "--check", "--results-dir", "/nonexistent"]) == 0


def test_bench_record_round_trip_and_block(tmp_path):
    from pipeline.bench_record import latest_record, write_record
    from pipeline.docs import bench_block

    lines = ['{"name": "decode_fps", "value": 689.64, "unit": "frames/s"}',
             '{"name": "pipeline.bench_scale", "error": "x"}']
    write_record(lines, tmp_path, commit="abc1234", machine="2 cores", load_1min=1.2, day="2026-01-02")
    write_record(lines[:1], tmp_path, commit="old", machine="m", load_1min=3.0, day="2025-12-31")
    head, figures = latest_record(tmp_path)
    assert head["commit"] == "abc1234" and figures["decode_fps"]["value"] == 689.64
    out = bench_block("bench_tracking", tmp_path)
    assert "| `decode_fps` | 689.6 | frames/s |" in out and "| `track_fps` | — |" in out
    assert "commit `abc1234`" in out and "load 1.2" in out and "`pipeline.bench_scale`" in out
    (tmp_path / "2026-02-01.jsonl").write_text('{"name": "decode_fps", "value": 1}\n')
    with pytest.raises(Exception, match="header"):
        latest_record(tmp_path)


def test_sync_accuracy_block_from_validation_and_sync(tmp_path):
    results = _results(tmp_path, 0.117)
    (results / "d1" / "validation.json").write_text(json.dumps(
        {"sync_error_s": 0.0031, "displacement_difference_error_pct": -0.0506,
         "velocity_difference_error_pct": 0.052}))
    (results / "d1" / "sync.json").write_text(json.dumps(
        {"method": "xcorr+onset", "uncertainty_s": 0.208, "edge_spread_s": 0.208, "catch_up_s": 0.893,
         "slip_fit_offset_s": 1000.595, "onset_offset_s": 1000.803, "onset_window_spread_s": 0.0043}))
    out = GENERATORS["sync_accuracy"](Sources(results, tmp_path / "raw", CONFIG))
    assert ("| `d1` | xcorr+onset | +3.1 ms | 0.208 s | 0.208 s | 0.893 s | 4.3 ms | −208.0 ms | −0.051 pp "
            "| +0.052 pp |") in out
    assert "`tracking.lk_model: affine`" in out


def test_scale_latest_keeps_the_newest_row_of_each_kind(tmp_path):
    """README's scale table: per kind of run (the example drives; N scaled drives) the newest
    record's row only, the full history staying in docs/scale.md's block."""
    import json

    from pipeline.docs import scale_latest, scale_runs

    def record(name, commit, rows):
        head = {"record": "study scale", "date": "2026-12-2x", "commit": commit, "machine": "2 cores",
                "note": f"run {commit}"}
        (tmp_path / name).write_text("\n".join(json.dumps(x) for x in [head, *rows]) + "\n")

    row = {"wall_s": 10.0, "cpu_s": 20.0, "load_1min": 1.0}
    # the row's kind says what it measures, whatever its label reads
    record("a.jsonl", "old1", [dict(row, kind="examples", label="four drives", n_drives=4),
                               dict(row, kind="scaled", label="8 short drives", n_drives=8)])
    record("b.jsonl", "new1", [dict(row, kind="scaled", label="1 scaled drive(s)", n_drives=1),
                               dict(row, kind="scaled", label="8 scaled drive(s)", n_drives=8, wall_s=99.0)])
    out = scale_latest(tmp_path)
    lines = [x for x in out.splitlines() if x.startswith("| ") and "---" not in x][1:]
    assert [x.split(" | ")[0:3] for x in lines] == [["| four drives", "`old1`", "4"],
                                                     ["| 1 scaled drive(s)", "`new1`", "1"],
                                                     ["| 8 scaled drive(s)", "`new1`", "8"]]
    assert "| 99 |" in lines[2] and "run old1" in out and "run new1" in out
    assert out.count("scaled drive(s)") == 2 and "8 short drives" not in out
    assert "8 short drives" in scale_runs(tmp_path)


def test_config_values_quoted_in_the_docs_are_the_configs():
    """A config value the prose quotes next to its key (`` `sync.onset_max_rise_s` = 0.08 s``,
    `` `prediction.slip_max_step_s`, 5 ms``, ``10 ms grid (`sync.coarse_step_s`)``) is an input,
    not a measurement: it must be config/config.yaml's (outside the generated blocks)."""
    import math
    import re

    from pipeline.config import read_yaml, validate_config

    cfg = validate_config(read_yaml(REPO / "config" / "config.yaml"))
    key = r"`(?P<key>[a-z_]+\.[a-z_0-9]+)`"
    num = r"(?P<num>\d+(?:\.\d+)?)\s?(?P<unit>ms|µm|mm|m/s|s|m|%)?(?![\w.])"
    patterns = [re.compile(key + r"(?: = |, |: | \()" + num), re.compile(num + r"(?: [a-z-]+){0,3} \(" + key + r"\)")]
    scale = {"ms": 1e-3, "mm": 1e-3, "µm": 1e-6}
    quoted = []
    for path in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        text = " ".join(re.sub(r"<!-- generated: [a-z0-9_]+ -->\n.*?<!-- end generated -->", " ",
                               path.read_text(encoding="utf-8"), flags=re.S).split())
        for pat in patterns:
            for m in pat.finditer(text):
                section, name = m.group("key").split(".", 1)
                if not isinstance(cfg.get(section), dict) or name not in cfg[section]:
                    continue        # a file name (`tracker.txt`), not a config key
                value = float(m.group("num")) * scale.get(m.group("unit"), 1.0)
                quoted.append(m.group("key"))
                assert math.isclose(value, float(cfg[section][name]), rel_tol=1e-9), (
                    f"{path.name}: '{m.group(0)}' but config/config.yaml has {m.group('key')}: {cfg[section][name]}")
    # the quotes this test was written against (a test that finds none checks nothing)
    assert {"prediction.slip_speed_floor_mps", "prediction.slip_max_step_s", "model.rk4_step_s",
            "sync.onset_max_rise_s", "slip.track_accel_window_s", "sync.coarse_step_s"} <= set(quoted)


def test_model_constants_quoted_in_docs_model_are_the_codes():
    """docs/model.md quotes the slip model's priors and bounds (inputs, not measurements): they
    must be pipeline/models/slip.py's."""
    from pipeline.models.slip import MARKER_PRIOR_M, MAX_CLOCK_SHIFT_S, PRIORS

    text = " ".join((REPO / "docs" / "model.md").read_text(encoding="utf-8").split())
    c, e = PRIORS["pacejka_C"], PRIORS["pacejka_E"]
    for quote in (f"`C`: {c[0]:g} ± {c[1]:g}, and `E`: {e[0]:g} ± {e[1]:g}",
                  f"centre {PRIORS['point_x_m'][0]:g}, width {PRIORS['point_x_m'][1]:g} m",
                  f"with a {MARKER_PRIOR_M:g} m prior (`MARKER_PRIOR_M`)",
                  f"±{1000 * MAX_CLOCK_SHIFT_S:g} ms (`MAX_CLOCK_SHIFT_S`"):
        assert quote in text, f"docs/model.md does not quote pipeline/models/slip.py's {quote!r}"


def test_synth_md_quotes_the_scenarios_inputs():
    """docs/synth.md's tables of paper_straight's and low_friction's parameters are inputs (the
    scenarios of pipeline/synth/scenarios.py), not measurements: they must be the scenarios'."""
    from pipeline.synth.scenarios import PAPER_RUN_S, SCENARIOS, scenario

    text = " ".join((REPO / "docs" / "synth.md").read_text(encoding="utf-8").split())
    sc = scenario("paper_straight")
    v, (t, speed) = sc.vehicle, (sc.profile.t_s, sc.profile.left_mps)
    below_pct = 100 * (1 - v.rolling_radius_m / v.nominal_wheel_radius_m)
    quotes = [f"| loaded rolling radius `r_e` | {v.rolling_radius_m:g} m ({below_pct:.1f} % below nominal) |",
              f"| command | 0 → {speed[2]:g} m/s in {t[2] - t[1]:.1f} s at t = {t[1]:.1f} s, cruise, "
              f"{t[4] - t[3]:.2f} s ramp to 0; {PAPER_RUN_S:g} s in all |",
              f"| motor | PI (kp {v.kp_Nms:g} N m s/rad, ki {v.ki_Nm:g} N m/rad), torque limit "
              f"{v.torque_limit_Nm:g} N m (Table 1) |",
              f"Pacejka B {v.pacejka_B:g}, C {v.pacejka_C:g}, E {v.pacejka_E:g}, peak μ {v.mu:g}",
              f"rolling resistance {v.rolling_resistance:g} |",
              f"B·C·μ = {v.pacejka_B * v.pacejka_C * v.mu:.1f} per unit slip",
              f"| mass, geometry | {v.weight_N:g} N, wheelbase {v.wheelbase_m:g} m, track {v.track_m:g} m, "
              f"`J` {v.wheel_inertia_kgm2 * 1000:g}e-3 kg m² |"]
    sc = scenario("low_friction")
    v, (t, speed) = sc.vehicle, (sc.profile.t_s, sc.profile.left_mps)
    quotes.append(f"with a {v.torque_limit_Nm:g} N m motor (kp {v.kp_Nms:g}, ki {v.ki_Nm:.1f}), command 0 → "
                  f"{speed[2]:g} m/s in {t[2] - t[1]:.1f} s at {t[1]:g} s and a {t[4] - t[3]:.1f} s ramp-down "
                  f"ending at {t[4]:g} s")
    lo, hi = sc.click_error_px
    assert all(scenario(name).click_error_px == (lo, hi) for name in SCENARIOS)
    quotes.append(f'"clicked" {lo:g}–{hi:g} px off in a random direction, `Scenario.click_error_px`')
    for quote in quotes:
        assert quote in text, f"docs/synth.md does not quote pipeline/synth/scenarios.py's {quote!r}"


def test_calibration_scale_block_by_the_calibrations_source(tmp_path):
    results = _results(tmp_path, 0.117)
    (results / "d1" / "track.json").write_text(json.dumps(
        {"calibration": {"kind": "homography", "n_points": 12, "scale_rel_uncertainty": 0.003226}}))
    (results / "d2").mkdir()
    (results / "d2" / "comparison.json").write_text("{}")
    (results / "d2" / "track.json").write_text(json.dumps(
        {"calibration": {"kind": "homography", "n_points": 0, "camera": {"tags": [3, 4]},
                         "scale_rel_uncertainty": 0.000809}}))
    out = GENERATORS["calibration_scale"](Sources(results, tmp_path / "raw", CONFIG))
    assert "clicked points: `d1` 0.32 % (12 points); floor tags: `d2` 0.081 %." in out
