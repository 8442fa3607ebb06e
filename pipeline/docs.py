"""Write the measured figures of README.md and docs/*.md from ``results/`` (``make docs``).

Numbers in the documentation are generated, not typed: each measured table or sentence sits
between two markers,

    <!-- generated: example_drives -->
    ...
    <!-- end generated -->

and this module rewrites what is between them from the study's results (and the drives'
``truth/`` folders and the config). ``--check`` writes nothing and exits 1 naming every block
whose committed text differs from what the results give (the CI test runs it on the example
drives). Every block names the settings its figures were made with.

The real blocks (:data:`REAL_GENERATORS`) hold figures of real data, which is not in the
repository: ``real_drives`` the results of a run on the polimi_omni ROS bags, ``real_footage`` the
tracker on the real footage (:mod:`pipeline.real_footage`'s ``footage.json``). They are rendered
only with ``--real-results-dir`` (the results of a run on those drives, ``--real-raw-dir`` their
drive folders; or the folder holding ``footage.json``), each only where that folder holds its
input, and left as committed otherwise, so the example check needs no real data
(tests/test_real_bags.py and tests/test_track_real.py check them where the data is).

``python -m pipeline.docs --results-dir results [--raw-dir raw] [--real-results-dir R
--real-raw-dir D] [--check] [FILE ...]``
"""
from __future__ import annotations

import argparse
import difflib
import json
import re
import sys
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

from pipeline.docs_fits import clock_shifts
from pipeline.docs_real import real_drives, real_footage

REPO = Path(__file__).resolve().parent.parent
BLOCK = re.compile(r"(<!-- generated: (?P<name>[a-z0-9_]+) -->\n)(?P<body>.*?)(<!-- end generated -->)",
                   re.S)
DEFAULT_FILES = ("README.md", "docs/*.md")


class Sources:
    """What the generators read: per-drive result JSONs, truth.json, the validated config."""

    def __init__(self, results_dir: Path, raw_dir: Path, config: Mapping):
        self.results_dir, self.raw_dir, self.config = Path(results_dir), Path(raw_dir), config

    def drives(self) -> list[str]:
        """Drive ids with a result folder holding comparison.json (finished drives), sorted."""
        return sorted(p.parent.name for p in self.results_dir.glob("*/comparison.json"))

    def json(self, drive: str, name: str) -> dict | None:
        path = self.results_dir / drive / name
        return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None

    def truth(self, drive: str) -> dict | None:
        path = self.raw_dir / drive / "truth" / "truth.json"
        return json.loads(path.read_text(encoding="utf-8")) if path.is_file() else None


def _num(value, digits: int = 2, unit: str = "", signed: bool = False) -> str:
    if value is None:
        return "—"
    text = f"{value:+.{digits}f}" if signed else f"{value:.{digits}f}"
    text = text.replace("-", "−")
    return f"{text} {unit}".rstrip() if unit else text


def _table(header: Sequence[str], rows: Iterable[Sequence[str]]) -> str:
    """A Markdown table: the header cells, the rule, one line per row of cells."""
    return "\n".join(["| " + " | ".join(header) + " |", "|" + " --- |" * len(header),
                      *("| " + " | ".join(row) + " |" for row in rows)])


def _settings_default(name: str):
    """The default of a field of the models' settings (:class:`pipeline.models.Settings`)."""
    from pipeline.models.base import Settings

    return getattr(Settings, name)


def settings_line(cfg: Mapping) -> str:
    """The settings the study's figures depend on most, as one sentence."""
    t, f, m, tr = cfg["tracking"], cfg["fit"], cfg["model"], cfg["trajectory"]
    return (f"Settings: `config/config.yaml` as committed — `tracking.centre: {t.get('centre', 'click')}`, "
            f"`tracking.lk_model: {t['lk_model']}`, `trajectory.savgol_window_s: {tr['savgol_window_s']}`, "
            f"`fit.knots_per_phase: {f['knots_per_phase']}`, `fit.sides: {f['sides']}`, "
            f"`model.rk4_step_s: {m['rk4_step_s']}`.")


def example_drives(src: Sources) -> str:
    """README: per example drive, the pipeline's figures against the drive's truth."""
    rows = ["| drive | track RMSE | lost frames | sync error | displacement diff. (truth) | "
            "velocity diff. cruise (truth) | model speed error / distance error | model position RMSE "
            "| fitted torque, 4 wheels | checks |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for d in src.drives():
        val = src.json(d, "validation.json") or {}
        slip, cmp_, fit = (src.json(d, n) or {} for n in ("slip.json", "comparison.json", "fit.json"))
        track = src.json(d, "track.json") or {}
        truth = val.get("truth") or src.truth(d) or {}
        checks = [c for n in ("track.json", "sync.json", "trajectory.json", "slip.json", "fit.json",
                              "comparison.json") for c in (src.json(d, n) or {}).get("checks", [])]
        names = ", ".join(f"`{c['name']}` ({c['severity']})" for c in checks) or "none"
        sync_ms = val.get("sync_error_s")
        unc = {k: (v or {}).get("total") for k, v in (slip.get("uncertainty") or {}).items()}

        def pm(key):
            return f" ± {_num(unc[key], 2)}" if unc.get(key) is not None else ""

        rows.append(
            f"| `{d}` | {_num(val.get('track_rmse_px'), 3, 'px')} | {track.get('lost_frames', '—')} "
            f"| {_num(None if sync_ms is None else 1000 * sync_ms, 1, 'ms', signed=True)} "
            f"| {_num(slip.get('displacement_difference_pct'), 2)}{pm('displacement_difference_pct')} % "
            f"({_num(truth.get('displacement_difference_pct'), 2, '%')}) "
            f"| {_num(slip.get('velocity_difference_pct'), 2)}{pm('velocity_difference_pct')} % "
            f"({_num(truth.get('velocity_difference_pct'), 2, '%')}) "
            f"| {_num(cmp_.get('velocity_rel_diff_pct'), 2, '%')} / "
            f"{_num(cmp_.get('displacement_rel_diff_pct'), 2, '%')} "
            f"| {_num(None if cmp_.get('position_rmse_m') is None else 1000 * cmp_['position_rmse_m'], 1, 'mm')} "
            f"| {_num(fit.get('mean_torque_total_Nm'), 3)} ± {_num(fit.get('mean_torque_total_stderr_Nm'), 3, 'N·m')} "
            f"| {names} |")
    notes = ["",
             "Slip figures ± their standard uncertainty from the sync and the calibration scale "
             "(`slip.json` `uncertainty`). Sync error: estimated minus true clock offset. Model speed error: RMS(v_sim − v_track) / "
             "max v_track (`velocity_rel_diff_pct`), a fit residual with no counterpart in the paper; "
             "the paper's \"< 1 % in velocity\" is the wheels-vs-tracked column before it. Fitted torque: "
             "`mean_torque_total_Nm`, the time average over the accelerate phases summed over the four "
             "wheels, ± its standard error; the paper's Table 1 gives 0.133 N·m for the robot's total.",
             "", settings_line(src.config)]
    return "\n".join(rows + notes) + "\n"


def tracker_marks(src: Sources) -> str:
    """README: our track against the simulated Tracker hand marks."""
    out = []
    for d in src.drives():
        tc = src.json(d, "tracker_comparison.json")
        if tc:
            out.append(f"`{d}`: `tracker_comparison.json` puts our track {_num(tc.get('rmse_px'), 2, 'px')} "
                       f"RMS from Tracker's marks over {tc.get('n_frames')} marks "
                       f"(max {_num(tc.get('max_error_px'), 2, 'px')}).")
    return ("\n".join(out) or "No example drive has a Tracker file.") + "\n"


def truth_vs_measured(src: Sources) -> str:
    """docs/synth.md: the pipeline's figures against each drive's truth."""
    drives = [d for d in src.drives() if src.json(d, "validation.json")]
    head = "| figure | " + " | ".join(f"`{d}` truth | measured" for d in drives) + " |"
    rule = "| --- |" + " --- | --- |" * len(drives)
    rows = [head, rule]

    def row(label, truth_of, measured_of):
        cells = []
        for d in drives:
            val = src.json(d, "validation.json") or {}
            cells += [truth_of(d, val), measured_of(d, val)]
        rows.append(f"| {label} | " + " | ".join(cells) + " |")

    t = lambda key: (lambda d, v: _num((v.get("truth") or {}).get(key), 2, "%"))  # noqa: E731
    e = lambda key: (lambda d, v: _num((v.get("estimated") or {}).get(key), 2, "%"))  # noqa: E731
    blank = lambda d, v: ""  # noqa: E731
    row("displacement difference", t("displacement_difference_pct"), e("displacement_difference_pct"))
    row("velocity difference (cruise)", t("velocity_difference_pct"), e("velocity_difference_pct"))
    row("clock offset error (`sync_error_s`)", blank,
        lambda d, v: _num(None if v.get("sync_error_s") is None else 1000 * v["sync_error_s"], 1, "ms",
                          signed=True))
    row("track RMSE", blank, lambda d, v: _num(v.get("track_rmse_px"), 3, "px"))
    row("position RMSE (frame-matched)", blank,
        lambda d, v: _num(None if v.get("position_rmse_frame_matched_m") is None
                          else 1000 * v["position_rmse_frame_matched_m"], 1, "mm"))
    return "\n".join(rows) + "\n\n" + settings_line(src.config) + "\n"


def floors(src: Sources) -> str:
    """docs/synth.md: each synthetic floor's truth parameters (``truth.json`` ``scenario.vehicle``)
    and the drives on it; a floor whose drives disagree is an error of the generator."""
    keys = ("mu", "pacejka_B", "pacejka_C", "pacejka_E", "rolling_radius_m", "rolling_resistance")
    by_floor: dict[str, tuple[tuple, list[str]]] = {}
    for drive in sorted(p.name for p in src.raw_dir.iterdir() if p.is_dir()):
        truth = src.truth(drive)
        if truth is None:
            continue
        vehicle = truth["scenario"]["vehicle"]
        params = tuple(vehicle[k] for k in keys)
        floor = truth["surface"]
        known, drives = by_floor.setdefault(floor, (params, []))
        if known != params:
            raise SystemExit(f"{src.raw_dir / drive / 'truth' / 'truth.json'}: floor {floor!r} has "
                             f"other truth parameters than {drives[0]}'s ({params} vs {known})")
        drives.append(drive)
    rows = [[f"`{floor}`", ", ".join(f"`{d}`" for d in drives), f"{mu:g}", f"{b:g}, {c:g}, {e:g}", f"{r_e:g} m",
             f"{f:g}"] for floor, ((mu, b, c, e, r_e, f), drives) in sorted(by_floor.items())]
    return _table(["surface", "drives", "peak μ", "Pacejka B, C, E", "rolling radius `r_e`",
                   "rolling resistance `f`"], rows) + "\n"


def slip_truth(src: Sources) -> str:
    """docs/synth.md: where each example drive's displacement difference comes from, split on
    its truth (:mod:`pipeline.synth.decomposition`), with its video's size."""
    import inspect

    from pipeline.synth.decomposition import read_decomposition, slip_decomposition

    fraction = inspect.signature(slip_decomposition).parameters["speed_fraction"].default
    rows = []
    for drive in src.drives():
        truth, body = src.truth(drive), src.raw_dir / drive / "truth"
        if truth is None or not (body / "body.csv").is_file():
            continue
        d = read_decomposition(body)
        video = next((p for p in sorted((src.raw_dir / drive).glob("video*")) if p.is_file()), None)
        size = "—" if video is None else (f"{video.stat().st_size / 1000:.0f} kB, {truth['frames']} "
                                          f"frames, {truth['width']}x{truth['height']}")
        rows.append([f"`{drive}`", f"{_num(d['difference_pct'], 2, '%')} of {d['s_track_m']:.3f} m",
                     *(_num(d[k], 3, "m", signed=True) for k in ("start_m", "cruise_m", "brake_m")),
                     f"{d['wheels_at_speed_s']:.2f} / {d['body_at_speed_s']:.2f} s", f"{d['max_abs_kappa']:.2f}",
                     size])
    return _table(["drive", "truth difference", "start-up", "cruise", "braking",
                   f"wheels / body at {100 * fraction:g} % of cruise speed",
                   "max \\|κ\\|", "video"], rows) + "\n"


#: the drive docs/reports.md sizes the recording of
RECORDING_SIZE_DRIVE = "paper_straight"


def recording_size(src: Sources) -> str:
    """docs/reports.md: the size of one example drive's Rerun recording, per frame."""
    from pipeline.recording import RecordingParams

    drive = RECORDING_SIZE_DRIVE
    rrd, truth = src.results_dir / drive / "recording.rrd", src.truth(drive)
    if not rrd.is_file() or truth is None:
        return f"No recording of `{drive}` in the results.\n"
    p = RecordingParams()
    frames = truth["frames"]
    if truth["fps"] > p.max_fps:
        frames = int(frames * p.max_fps / truth["fps"])
    return (f"`{drive}` ({truth['frames']} frames, {truth['width']}×{truth['height']}, "
            f"{truth['fps']:g} fps): `recording.rrd` {rrd.stat().st_size / 1e6:.1f} MB, "
            f"{rrd.stat().st_size / 1e3 / frames:.0f} kB per frame (JPEG frames at most "
            f"{p.max_width_px} px wide, quality {p.jpeg_quality}, at most {p.max_fps:g} fps; the "
            f"tables and paths included).\n")


def model_fits(src: Sources) -> str:
    """docs/model.md: the fitted model of every drive, from its pipeline track."""
    rows = ["| drive | velocity_rel_diff_pct | displacement_rel_diff_pct | position_rmse_m | "
            "mean torque per wheel (accelerate) | ×4 wheels | knots | converged |",
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for d in src.drives():
        cmp_, fit = src.json(d, "comparison.json") or {}, src.json(d, "fit.json") or {}
        rows.append(f"| {d} | {_num(cmp_.get('velocity_rel_diff_pct'), 2)} "
                    f"| {_num(cmp_.get('displacement_rel_diff_pct'), 3)} "
                    f"| {_num(cmp_.get('position_rmse_m'), 4)} "
                    f"| {_num(fit.get('mean_torque_Nm'), 4)} ± {_num(fit.get('mean_torque_stderr_Nm'), 4, 'N·m')} "
                    f"| {_num(fit.get('mean_torque_total_Nm'), 3)} ± "
                    f"{_num(fit.get('mean_torque_total_stderr_Nm'), 3, 'N·m')} "
                    f"| {len(fit.get('knots_t_s') or [])} | {'yes' if fit.get('converged') else 'no'} |")
    return "\n".join(rows) + "\n\n" + settings_line(src.config) + "\n"


def calibration_scale(src: Sources) -> str:
    """docs/model.md: each example drive's calibration scale uncertainty (``track.json``
    ``calibration.scale_rel_uncertainty``, the width of the fit's prior on its scale error), by
    where the calibration comes from (clicked points, floor tags)."""
    clicked, tags = [], []
    for d in src.drives():
        cal = (src.json(d, "track.json") or {}).get("calibration") or {}
        rel = cal.get("scale_rel_uncertainty")
        if rel is None:
            continue
        if (cal.get("camera") or {}).get("tags"):
            tags.append(f"`{d}` {_num(100 * rel, 3, '%')}")
        else:
            clicked.append(f"`{d}` {_num(100 * rel, 2, '%')} ({cal.get('n_points')} points)")
    parts = [f"{what}: {', '.join(items)}" for what, items in (("clicked points", clicked), ("floor tags", tags))
             if items]
    return ("The example drives' calibration scale uncertainty (`track.json` `calibration.scale_rel_uncertainty`, "
            "the width of the prior on `σ_d`) — " + ("; ".join(parts) or "none in the results") + ".\n")


#: models of prediction.json in the order of the table
PREDICTION_MODELS = ("odometry", "kinematic", "slip")
#: truth keys (truth.json ``scenario.vehicle``) of the fitted surface parameters
SURFACE_TRUTH = {"effective_radius_m": "rolling_radius_m", "mu": "mu", "pacejka_B": "pacejka_B",
                 "pacejka_C": "pacejka_C", "pacejka_E": "pacejka_E", "rolling_resistance": "rolling_resistance"}
#: the issue's goal for the fitted effective radius, % of the truth
RADIUS_GOAL_PCT = 0.5


def predictions(src: Sources) -> str:
    """README: every example drive predicted by every model from the other drives of its surface,
    and the surfaces' fitted parameters against the truth."""
    rows = ["| drive | surface | fitted on | in sample | " + " | ".join(f"{m}: path RMSE / final" for m in PREDICTION_MODELS)
            + " |", "| --- | --- | --- | --- |" + " --- |" * len(PREDICTION_MODELS)]
    for d in src.drives():
        pred = src.json(d, "prediction.json")
        if not pred:
            continue
        truth = src.truth(d) or {}
        first = next((pred[m] for m in PREDICTION_MODELS if m in pred), {})
        cells = []
        for m in PREDICTION_MODELS:
            e = pred.get(m) or {}
            cells.append(f"{_num(e.get('path_rmse_pct'), 2)} % / {_num(e.get('final_position_error_pct'), 2)} %"
                         if e.get("ok") else "not run" if not e else f"failed ({e.get('message', '')[:40]})")
        rows.append(f"| `{d}` | {truth.get('surface', '—')} | {len(first.get('fitted_on') or [])} "
                    f"| {'yes' if first.get('in_sample') else 'no'} | " + " | ".join(cells) + " |")
    surf_path = src.results_dir / "study" / "surfaces.json"
    surfaces = json.loads(surf_path.read_text(encoding="utf-8")) if surf_path.is_file() else {}
    srows = ["| robot/surface | model | drives | fitted (truth) | effective radius off truth |",
             "| --- | --- | --- | --- | --- |"]
    for key, entry in sorted(surfaces.items()):
        vehicle = {}
        for d in entry.get("drives", []):
            vehicle = ((src.truth(d) or {}).get("scenario") or {}).get("vehicle") or {}
            if vehicle:
                break
        for name, fit in sorted((entry.get("models") or {}).items()):
            if not fit.get("ok"):
                srows.append(f"| `{key}` | {name} | {len(fit.get('drives') or [])} | failed: {fit.get('message', '')} | — |")
                continue
            params = {p["name"]: p["value"] for p in fit.get("parameters", [])}
            shown = []
            for k, v in params.items():
                if k.startswith("point_"):
                    continue
                t = vehicle.get(SURFACE_TRUTH.get(k, ""))
                shown.append(f"{k} {v:.4g}" + (f" ({t:.4g})" if t is not None else ""))
            if "mu" in params and "pacejka_E" not in params and vehicle.get("pacejka_E") is not None:
                shown.append(f"no pacejka_E ({vehicle['pacejka_E']:.4g})")
            r, rt = params.get("effective_radius_m"), vehicle.get("rolling_radius_m")
            off = (f"{_num(100 * (r - rt) / rt, 2, '%', signed=True)} "
                   f"({'within' if abs(100 * (r - rt) / rt) <= RADIUS_GOAL_PCT else 'beyond'} {RADIUS_GOAL_PCT} %)"
                   if r is not None and rt else "—")
            srows.append(f"| `{key}` | {name} | {len(fit.get('drives') or [])} | {', '.join(shown)} | {off} |")
    notes = ["", "Path RMSE and final position error in % of the tracked distance (`prediction.json`), each "
             "drive predicted from its own wheel log and initial pose with parameters fitted on the other "
             "drives of its robot/surface (`fitted on`: how many; `in sample`: no other drive shares the "
             "surface, so the drive is fitted on itself and the figure is no prediction). The issue's goals "
             "on drives not fitted: path RMSE <= 1 %, final error <= 2 % on turning drives.", "",
             "Fitted on all the drives of each surface (`study/surfaces.json`), against the truth of the "
             "synthetic floor (`truth/truth.json`), the truth in brackets; the point on the body is left out "
             "(it differs between the drives' markers).", "",
             settings_line(src.config) + " Prediction: `prediction.max_nfev: "
             f"{src.config['prediction']['max_nfev']}`, `prediction.slip_speed_floor_mps: "
             f"{src.config['prediction']['slip_speed_floor_mps']}`, `prediction.slip_max_step_s: "
             f"{src.config['prediction'].get('slip_max_step_s', _settings_default('slip_max_step_s'))}`."]
    return "\n".join(rows + [""] + srows + notes) + "\n"


def _sig(value, digits: int = 4) -> str:
    """A number to ``digits`` significant digits (no exponent between 1e-3 and 1e6)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    v = float(value)
    if v != 0 and not 1e-3 <= abs(v) < 1e6:
        return f"{v:.{digits - 1}e}".replace("-", "−")
    text = f"{v:.{digits}g}"
    if "e" in text:
        text = f"{v:.0f}"
    return text.replace("-", "−")


def sync_accuracy(src: Sources) -> str:
    """docs/slip.md: per example drive with a truth, the clock offset and slip figures' errors."""
    rows = ["| drive | method | sync error | `uncertainty_s` | `edge_spread_s` | `catch_up_s` | "
            "`onset_window_spread_s` | slip fit − onset | displacement diff. error | velocity diff. error |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for d in src.drives():
        val, sync = src.json(d, "validation.json"), src.json(d, "sync.json") or {}
        if not val:
            continue

        def ms(x):
            return _num(None if x is None else 1000 * x, 1, "ms", signed=True)

        def s_(key):
            return _num(sync.get(key), 3, "s")

        slip_fit, onset = sync.get("slip_fit_offset_s"), sync.get("onset_offset_s")
        diff = None if slip_fit is None or onset is None else slip_fit - onset
        rows.append(f"| `{d}` | {sync.get('method', '—')} | {ms(val.get('sync_error_s'))} "
                    f"| {s_('uncertainty_s')} | {s_('edge_spread_s')} | {s_('catch_up_s')} "
                    f"| {_num(None if sync.get('onset_window_spread_s') is None else 1000 * sync['onset_window_spread_s'], 1, 'ms')} "
                    f"| {ms(diff)} "
                    f"| {_num(val.get('displacement_difference_error_pct'), 3, 'pp', signed=True)} "
                    f"| {_num(val.get('velocity_difference_error_pct'), 3, 'pp', signed=True)} |")
    return "\n".join(rows + ["", settings_line(src.config)]) + "\n"


#: the figures of each bench block, in order (names as ``make bench`` prints them)
BENCH_BLOCKS = {
    "bench_tracking": ("decode_fps", "track_fps", "track_fps_over_decode_fps", "tag_decode_fps",
                       "tag_track_fps", "tag_track_fps_over_decode_fps"),
    "bench_model": ("rk4_realtime_factor", "scipy_rk45_realtime_factor", "rk4_vs_scipy_rk45_speedup",
                    "scipy_rk45_compiled_rhs_realtime_factor", "rk4_vs_scipy_rk45_same_rhs_speedup",
                    "rk4_batch_realtime_factor", "rk4_compile_s", "rk4_vs_rk45_max_speed_diff_mps",
                    "slip_rk4_realtime_factor", "slip_scipy_rk45_realtime_factor",
                    "slip_rk4_vs_rk45_max_position_diff_m", "slip_compile_s", "joint_fit_s",
                    "kinematic_joint_fit_s"),
}


def bench_block(name: str, record_dir: Path | None = None) -> str:
    """A docs table of one ``make bench`` family from the newest committed record
    (``docs/bench/*.jsonl``, see :mod:`pipeline.bench_record`): machine-dependent figures that CI
    cannot re-measure equal, so they are rendered from the record, not from results."""
    from pipeline.bench_record import RECORD_DIR, latest_record

    head, figures = latest_record(record_dir or RECORD_DIR)
    rows = ["| figure | value | unit | note |", "| --- | --- | --- | --- |"]
    for key in BENCH_BLOCKS[name]:
        r = figures.get(key)
        if r is None:
            rows.append(f"| `{key}` | — | | not in this record |")
        else:
            rows.append(f"| `{key}` | {_sig(r['value'])} | {r.get('unit', '')} | {r.get('note', '')} |")
    failed = [n for n, r in figures.items() if "error" in r]
    notes = ["", f"One `make bench` run, recorded in `{head['file']}`: {head['date']}, commit "
                 f"`{head['commit']}`, {head['machine']}, 1-minute load {_sig(head['load_1min'], 2)}."
                 + (f" {head['note']}." if head.get("note") else "")
                 + (f" Failed families: {', '.join(f'`{n}`' for n in failed)}." if failed else ""),
             "", "Timings depend on the machine and its load: `make bench` prints today's. To record "
                 "a run: `python -m pipeline.bench_record OUTPUT.jsonl --commit REV --machine TEXT "
                 "--load LOAD`, then `python -m pipeline.docs --only " + " ".join(BENCH_BLOCKS) + "`."]
    return "\n".join(rows + notes) + "\n"


#: blocks rendered only from real data's results (--real-results-dir); a generator returns None
#: (the block left as committed) where that folder lacks its input
REAL_GENERATORS: dict[str, Callable[[Sources], str | None]] = {"real_drives": real_drives,
                                                              "real_footage": real_footage}

#: the scale tables' columns
_SCALE_HEADER = ["run", "commit", "drives", "wall s", "wall s per drive", "CPU s (all our processes)",
                 "CPU s per drive", "others' CPU s meanwhile", "load (1 min)"]


def _scale_label(r: dict) -> str:
    """A scale row's label, naming the fork server where the run used it."""
    return r["label"] + (", fork server" if r.get("fork_server") and "fork server" not in r["label"] else "")


def _scale_row(head: dict, r: dict) -> list:
    others = r.get("others_cpu_s")
    return [_scale_label(r), f"`{head['commit']}`", str(r["n_drives"]), f"{r['wall_s']:.0f}",
            f"{r['wall_s'] / r['n_drives']:.0f}", f"{r['cpu_s']:.0f}", f"{r['cpu_s'] / r['n_drives']:.0f}",
            "—" if others is None else format(others, ".0f"), f"{r['load_1min']:.1f}"]


def _scale_note(head: dict) -> str:
    return (f"`{head['file']}`: {head['date']}, {head['machine']}."
            + (f" {head['note'].rstrip('.')}." if head.get("note") else ""))


def scale_runs(record_dir: Path | None = None) -> str:
    """The study's cost as measured, from the committed run records (``docs/scale/*.jsonl``, see
    :mod:`pipeline.bench_scale`): one row per run, oldest record first, each record's note."""
    from pipeline.bench_scale import RECORD_DIR, read_records

    records = read_records(record_dir or RECORD_DIR)
    rows = [_scale_row(head, r) for head, runs in records for r in runs]
    return "\n\n".join([_table(_SCALE_HEADER, rows).rstrip("\n"),
                         *(_scale_note(head) for head, _ in records)]) + "\n"


def _scale_kind(r: dict) -> tuple:
    """What a scale row measures: its ``kind`` (the example drives, or N scaled drives), N, and with
    or without the fork server."""
    return (r["kind"], r["n_drives"], bool(r.get("fork_server")))


def scale_latest(record_dir: Path | None = None) -> str:
    """The newest committed measurement of each kind of run (the four example drives; N scaled
    drives for each N measured), oldest kind first, with the notes of the records they come from."""
    from pipeline.bench_scale import RECORD_DIR, read_records

    latest: dict[tuple, tuple[dict, dict]] = {}
    for head, runs in read_records(record_dir or RECORD_DIR):
        for r in runs:
            latest[_scale_kind(r)] = (head, r)
    picked = sorted(latest.values(), key=lambda hr: (_scale_kind(hr[1])[0] != "examples", *_scale_kind(hr[1])[1:]))
    heads = list({h["file"]: h for h, _ in picked}.values())
    return "\n\n".join([_table(_SCALE_HEADER, [_scale_row(h, r) for h, r in picked]).rstrip("\n"),
                         *(_scale_note(h) for h in heads)]) + "\n"


def tracking_accuracy() -> str:
    """The tracker against the exact truth of the small synthetic videos, measured now
    (:mod:`pipeline.tracking_accuracy`: rendered and tracked in a temporary folder, ~15 s)."""
    import tempfile

    from pipeline.tracking_accuracy import measure

    with tempfile.TemporaryDirectory(prefix="slipstudy-docs-") as tmp:
        rows = measure(Path(tmp))
    return _table(["video", "settings", "frames lost / with < 20 % visible", "RMSE px", "max px"],
                  ([f"`{r['video']}`", r["label"], f"{r['n_lost']} / {r['n_hidden']}", f"{r['rmse_px']:.3f}",
                    f"{r['max_px']:.3f}"] for r in rows)) + "\n"


#: blocks rendered from committed run records, needing no study results
RECORD_BLOCKS = (*BENCH_BLOCKS, "scale_runs", "scale_latest")
#: blocks that need no study results at all: the records' and those measured on the spot
NO_RESULTS_BLOCKS = (*RECORD_BLOCKS, "tracking_accuracy")

GENERATORS: dict[str, Callable[[Sources], str]] = {
    **{name: (lambda src, name=name: bench_block(name)) for name in BENCH_BLOCKS},
    "scale_runs": lambda src: scale_runs(),
    "scale_latest": lambda src: scale_latest(),
    "tracking_accuracy": lambda src: tracking_accuracy(),
    "example_drives": example_drives,
    "tracker_marks": tracker_marks,
    "truth_vs_measured": truth_vs_measured,
    "slip_truth": slip_truth,
    "floors": floors,
    "recording_size": recording_size,
    "model_fits": model_fits,
    "calibration_scale": calibration_scale,
    "predictions": predictions,
    "sync_accuracy": sync_accuracy,
    "clock_shifts": lambda src: clock_shifts(src),
}


def render(text: str, src: Sources | None, *, file: str = "", only: Sequence[str] | None = None,
           real: Sources | None = None) -> str:
    """``text`` with every generated block rewritten (with ``only``: those blocks only): the
    example blocks from ``src``, the real data's from ``real`` (each left as it is when ``real`` is
    None or lacks its input)."""
    def repl(m: re.Match) -> str:
        name = m.group("name")
        if name in REAL_GENERATORS:
            body = None if real is None else REAL_GENERATORS[name](real)
            return m.group(0) if body is None else m.group(1) + body + m.group(4)
        if name not in GENERATORS:
            raise SystemExit(f"{file}: unknown generated block '{name}' (known: "
                             f"{', '.join([*GENERATORS, *REAL_GENERATORS])})")
        if only is not None and name not in only:
            return m.group(0)
        return m.group(1) + GENERATORS[name](src) + m.group(4)

    return BLOCK.sub(repl, text)


def doc_files(patterns: Sequence[str], root: Path = REPO) -> list[Path]:
    files = []
    for pat in patterns:
        files += sorted(root.glob(pat)) if any(ch in pat for ch in "*?[") else [root / pat]
    return files


def main(argv: Sequence[str] | None = None) -> int:
    from pipeline.config import read_yaml, validate_config

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("files", nargs="*", default=list(DEFAULT_FILES))
    parser.add_argument("--results-dir", default="results",
                        help="the example study's results (without finished drives there and with "
                        "--real-results-dir, only the real_drives block is rendered)")
    parser.add_argument("--raw-dir", default="raw")
    parser.add_argument("--real-results-dir", help="results of a run on the real drives (the "
                        "real_drives block) or a folder holding footage.json (the real_footage "
                        "block, see pipeline.real_footage); left as committed without them")
    parser.add_argument("--real-raw-dir", help="the real drives' folders (with --real-results-dir)")
    parser.add_argument("--config", default=str(REPO / "config" / "config.yaml"))
    parser.add_argument("--check", action="store_true",
                        help="write nothing; exit 1 if any generated block differs from the results")
    parser.add_argument("--only", nargs="+", metavar="BLOCK", choices=sorted(GENERATORS),
                        help="these blocks only (these need no results: --only "
                             + " ".join(NO_RESULTS_BLOCKS) + ")")
    args = parser.parse_args(argv)
    results = Path(args.results_dir)
    examples = any(results.glob("*/comparison.json"))
    bench_only = bool(args.only) and set(args.only) <= set(NO_RESULTS_BLOCKS)
    if not examples and not args.real_results_dir and not bench_only:
        print(f"slipstudy docs error: no finished drive in {results} (run `make study` first)",
              file=sys.stderr)
        return 1
    config = validate_config(read_yaml(Path(args.config)))
    # without example results: the real drives' block and the bench blocks asked for (the
    # others are left)
    src = Sources(results, Path(args.raw_dir), config) if examples else None
    real = (Sources(Path(args.real_results_dir), Path(args.real_raw_dir or args.raw_dir), config)
            if args.real_results_dir else None)
    only = args.only if src is not None else [n for n in (args.only or ()) if n in NO_RESULTS_BLOCKS]
    stale = []
    for path in doc_files(args.files):
        old = path.read_text(encoding="utf-8")
        new = render(old, src, file=str(path), real=real, only=only)
        if new == old:
            continue
        if args.check:
            stale.append(path)
            sys.stdout.writelines(difflib.unified_diff(old.splitlines(True), new.splitlines(True),
                                                       f"{path} (committed)", f"{path} (from results)", n=0))
        else:
            path.write_text(new, encoding="utf-8")
            print(f"docs: rewrote {path}")
    if stale:
        print(f"slipstudy docs error: {len(stale)} file(s) differ from what {results} gives: "
              f"{', '.join(map(str, stale))}; run `make docs`", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
