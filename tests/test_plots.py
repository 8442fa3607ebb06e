"""Figures of one drive: every PNG of PLOTS is written, is a real non-blank image, and the helpers
computing what the figures show (phases, zoom windows, wheel speeds, odometry, wheel tracks, torque
course) give the known answers."""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from pipeline import plots
from pipeline.errors import PipelineError
from test_report_inputs import HEADING_RAD, ROBOT, make_tables, write_drive_results

REPO = Path(__file__).resolve().parent.parent


def plots_of_workflow() -> list[str]:
    """The keys of PLOTS in rules/common.smk (the file names the workflow expects)."""
    text = (REPO / "rules" / "common.smk").read_text()
    block = text[text.index("PLOTS = {"):]
    block = block[:block.index("}")]
    return re.findall(r'^\s*"([a-z0-9_]+)":', block, flags=re.M)


def assert_real_png(path: Path, *, min_size=(400, 300)) -> None:
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    assert img is not None, f"{path} does not decode"
    h, w = img.shape[:2]
    assert w >= min_size[0] and h >= min_size[1], (path, w, h)
    gray = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    assert gray.std() > 5.0, f"{path} looks blank (pixel std {gray.std():.2f})"
    # something besides background and axes: at least a few percent of pixels not white
    assert (gray < 250).mean() > 0.02, path


def test_figure_names_match_the_workflow():
    assert list(plots.FIGURES) == plots_of_workflow()


@pytest.fixture(scope="module")
def drive_files(tmp_path_factory):
    return write_drive_results(tmp_path_factory.mktemp("plots") / "results", "synth_a")


def _cli(paths: dict, out_dir: Path, robot=ROBOT) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipeline.plots", "--drive", "synth_a", "--params",
         json.dumps({"robot": robot}), "--trajectory", str(paths["trajectory"]),
         "--commanded", str(paths["commanded"]), "--slip-csv", str(paths["slip"]),
         "--slip-json", str(paths["slip_json"]), "--fit", str(paths["fit"]),
         "--simulation", str(paths["simulation"]), "--out-dir", str(out_dir)],
        capture_output=True, text=True, cwd=REPO)


def test_cli_writes_every_figure_as_a_real_image(drive_files, tmp_path):
    out = tmp_path / "plots"
    run = _cli(drive_files, out)
    assert run.returncode == 0, run.stderr
    written = sorted(p.stem for p in out.glob("*.png"))
    assert written == sorted(plots_of_workflow())
    for p in out.glob("*.png"):
        assert_real_png(p)
        img = cv2.imread(str(p))
        # ~8 x 4.5 in at 120 dpi
        assert abs(img.shape[1] - 960) <= 20 and abs(img.shape[0] - 540) <= 20, (p.name, img.shape)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".plots.")], "temp folder left behind"


def test_figures_differ_from_each_other(drive_files, tmp_path):
    run = _cli(drive_files, tmp_path / "plots")
    assert run.returncode == 0, run.stderr
    digests = {p.read_bytes() for p in (tmp_path / "plots").glob("*.png")}
    assert len(digests) == len(plots.FIGURES)


def test_missing_column_is_named_and_nothing_is_written(drive_files, tmp_path):
    bad = tmp_path / "slip.csv"
    pd.read_csv(drive_files["slip"]).drop(columns=["slip_ratio"]).to_csv(bad, index=False)
    run = _cli(dict(drive_files, slip=bad), tmp_path / "plots")
    assert run.returncode == 1
    assert "slip_ratio" in run.stderr and "synth_a" in run.stderr and str(bad) in run.stderr
    assert not (tmp_path / "plots").exists()


def test_fit_with_uneven_lists_is_refused(drive_files, tmp_path):
    fit = json.loads(Path(drive_files["fit"]).read_text())
    fit["torque_right_Nm"] = fit["torque_right_Nm"][:-1]
    bad = tmp_path / "fit.json"
    bad.write_text(json.dumps(fit))
    with pytest.raises(PipelineError, match="torque_right_Nm"):
        plots.check_fit(fit, drive="synth_a", path=bad)


def test_phase_segments_and_zoom_windows():
    t = np.arange(10.0)
    phase = np.array(["rest"] * 2 + ["accelerate"] * 3 + ["cruise"] * 2 + ["brake"] * 2 + ["rest"])
    seg = plots.phase_segments(t, phase)
    assert [s[0] for s in seg] == ["rest", "accelerate", "cruise", "brake", "rest"]
    assert seg[1][1:] == (1.5, 4.5) and seg[0][1] == 0.0 and seg[-1][2] == 9.0
    # tiles without gaps
    assert all(a[2] == b[1] for a, b in zip(seg, seg[1:]))
    t0, t1, note = plots.zoom_window(seg, "first", margin_s=0.5, t_span=(0, 9))
    assert (t0, t1, note) == (1.0, 5.0, "accelerate")
    t0, t1, note = plots.zoom_window(seg, "last", margin_s=0.5, t_span=(0, 9))
    assert (t0, t1, note) == (6.0, 9.0, "brake")
    only_cruise = plots.phase_segments(t, np.array(["rest"] + ["cruise"] * 8 + ["rest"]))
    t0, t1, note = plots.zoom_window(only_cruise, "last", margin_s=0.5, t_span=(0, 9))
    assert "no brake phase" in note and t1 > t0


def test_wheel_speeds_recover_a_known_rate():
    t = np.linspace(0, 2, 201)
    cmd = pd.DataFrame({"t_s": t, "FL_m": 0.3 * t, "FR_m": 0.5 * t, "RL_m": 0.3 * t + 0.01,
                        "RR_m": 0.1 * t ** 2})
    v = plots.wheel_speeds_mps(cmd, window_s=0.1)
    assert np.allclose(v["FL_mps"], 0.3, atol=1e-9)
    assert np.allclose(v["FR_mps"], 0.5, atol=1e-9)
    inner = slice(10, -10)
    assert np.allclose(v["RR_mps"].to_numpy()[inner], 0.2 * t[inner], atol=1e-3)


def test_dead_reckoning_straight_and_turning():
    t = np.linspace(0, 1, 101)
    straight = pd.DataFrame({"t_s": t, **{f"{w}_m": 2.0 * t for w in plots.WHEELS}})
    dr = plots.dead_reckoning(straight, track_m=0.4, x0_m=1.0, y0_m=2.0, heading0_rad=np.pi / 2,
                              t_ref_s=0.0)
    assert np.allclose(dr["x_m"], 1.0, atol=1e-12) and np.isclose(dr["y_m"].iloc[-1], 4.0)
    # right wheels travel further: a left turn of (dr - dl) / track rad, on a circle
    track, radius = 0.4, 1.0
    phi = np.linspace(0, np.pi / 2, 2001)
    left, right = (radius - track / 2) * phi, (radius + track / 2) * phi
    turn = pd.DataFrame({"t_s": phi, "FL_m": left, "RL_m": left, "FR_m": right, "RR_m": right})
    dr = plots.dead_reckoning(turn, track_m=track, x0_m=0.0, y0_m=0.0, heading0_rad=0.0, t_ref_s=0.0)
    assert np.isclose(dr["heading_rad"].iloc[-1], np.pi / 2)
    assert np.isclose(dr["x_m"].iloc[-1], radius, atol=1e-3)
    assert np.isclose(dr["y_m"].iloc[-1], radius, atol=1e-3)


def test_wheel_tracks_are_offset_by_the_geometry():
    sim = pd.DataFrame({"x_m": [0.0, 1.0], "y_m": [0.0, 0.0], "beta_rad": [0.0, 0.0]})
    tracks = plots.wheel_tracks(sim, wheelbase_m=0.3, track_m=0.4)
    assert np.allclose(tracks["FL"][["x_m", "y_m"]].iloc[0], [0.15, 0.2])
    assert np.allclose(tracks["RR"][["x_m", "y_m"]].iloc[1], [0.85, -0.2])
    sim["beta_rad"] = np.pi / 2   # facing +y: the left wheels are at -x
    tracks = plots.wheel_tracks(sim, wheelbase_m=0.3, track_m=0.4)
    assert np.allclose(tracks["FL"][["x_m", "y_m"]].iloc[0], [-0.2, 0.15])


def test_torque_course_is_piecewise_linear_and_held_at_the_ends():
    fit = {"knots_t_s": [1.0, 2.0, 4.0], "torque_left_Nm": [0.1, 0.3, -0.1],
           "torque_right_Nm": [0.0, 0.0, 0.0], "torque_left_stderr_Nm": [0.01, 0.02, 0.03],
           "torque_right_stderr_Nm": [0.0, 0.0, 0.0]}
    c = plots.torque_course(fit, np.array([0.0, 1.5, 3.0, 5.0]))
    assert np.allclose(c["torque_left_Nm"], [0.1, 0.2, 0.1, -0.1])
    assert np.allclose(c["torque_left_stderr_Nm"], [0.01, 0.015, 0.025, 0.03])


def test_synthetic_odometry_follows_the_tracked_heading():
    tables = make_tables()
    assert np.isclose(plots.initial_heading_rad(tables["trajectory"]), HEADING_RAD, atol=1e-9)
    traj = tables["trajectory"]
    dr = plots.dead_reckoning(tables["commanded"], track_m=ROBOT["track_m"], x0_m=traj["x_m"].iloc[0],
                              y0_m=traj["y_m"].iloc[0], heading0_rad=HEADING_RAD,
                              t_ref_s=traj["t_s"].iloc[0])
    # starts where the tracked path starts, heading along it
    assert np.isclose(dr["x_m"].iloc[0], traj["x_m"].iloc[0])
    step = dr[["x_m", "y_m"]].diff().dropna()
    moving = step[np.hypot(step["x_m"], step["y_m"]) > 1e-6]
    assert np.isclose(np.arctan2(moving["y_m"].iloc[0], moving["x_m"].iloc[0]), HEADING_RAD, atol=1e-3)


def test_epoch_log_clock_is_shown_from_a_round_origin():
    """A ROS clock (1.6e9 s) is not printed as small ticks plus an unreadable '+1.649e9' offset:
    the ticks count from a round origin named in the label; a small clock stays as it is."""
    from matplotlib.figure import Figure

    from pipeline.plot_time import log_time_axis

    fig = Figure()
    ax = fig.subplots()
    ax.plot([1649348648.76, 1649348752.1], [0, 1])
    log_time_axis(ax)
    assert ax.get_xlabel() == "log time t − 1649348000 s [s]"
    labels = [ax.xaxis.get_major_formatter()(v, 0) for v in ax.get_xticks()]
    assert all(abs(float(x)) < 1000 for x in labels), labels
    assert ax.xaxis.get_offset_text().get_text() == ""
    ax2 = Figure().subplots()
    ax2.plot([0.0, 9.1], [0, 1])
    log_time_axis(ax2)
    assert ax2.get_xlabel() == "log time t [s]"


def test_one_draw_png_has_the_pixels_of_savefig(drive_files, tmp_path):
    # save_png skips savefig's second (layout-only) draw; the constrained layout must still run:
    # without it the axes keep their default position and every figure below differs
    data = plots.load_drive_data(drive="synth_a", trajectory=drive_files["trajectory"],
                                 commanded=drive_files["commanded"], slip_csv=drive_files["slip"],
                                 slip_json=drive_files["slip_json"], fit=drive_files["fit"],
                                 simulation=drive_files["simulation"], robot=ROBOT)
    style = plots.PlotStyle()
    names = ("fig06_velocity", "fig09_trajectory", "prediction")  # legend, equal aspect, two axes
    renderers = {}      # shared as save_figures shares it: a renderer drawn on before must not leak
    with plots.matplotlib.rc_context(plots._rc(style)):
        for name in names:
            plots.save_png(plots.DRAW[name](data, style), tmp_path / f"{name}.one.png", dpi=style.dpi,
                           renderers=renderers)
            plots.DRAW[name](data, style).savefig(tmp_path / f"{name}.two.png", dpi=style.dpi)
    for name in names:
        one = cv2.imread(str(tmp_path / f"{name}.one.png"), cv2.IMREAD_UNCHANGED)
        two = cv2.imread(str(tmp_path / f"{name}.two.png"), cv2.IMREAD_UNCHANGED)
        assert one.shape == two.shape and np.array_equal(one, two), name
    assert len(renderers) == 1     # one size: one renderer for all three
