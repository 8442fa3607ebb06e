"""Write one drive's self-contained HTML report (report.html).

The page carries everything inline: CSS in a ``<style>`` element, every figure as a base64
``data:`` URI. It loads nothing (no scripts, no fonts, no external URLs), so it can be mailed,
archived or opened offline.
"""
from __future__ import annotations

import base64
import html
import json
import math
from pathlib import Path
from typing import Any, Iterable, Sequence


from pipeline.checks import Check, count_by_severity, read_checks, sort_checks
from pipeline.cli import run_stage, stage_parser
from pipeline.errors import PipelineError
from pipeline.io import atomic_path, read_json_object, read_yaml_object
from pipeline.plots import FIGURES

PHASES = ("rest", "accelerate", "cruise", "brake")
PHASE_METRICS = ("duration_s", "mean_slip_ratio", "displacement_difference_m")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# unit of a key, from the suffix of its name (SPEC: units in the names)
UNIT_SUFFIXES = (("_pct", "%"), ("_Nm", "N·m"), ("_mps2", "m/s²"), ("_mps", "m/s"), ("_rads", "rad/s"),
                 ("_rad", "rad"), ("_px", "px"), ("_m", "m"), ("_s", "s"), ("_N", "N"))

# headline numbers: (file key, key, label, paper value or None)
HEADLINES = (
    ("slip", "displacement_difference_pct", "wheel vs tracked distance at the end", "paper: 6.58 %"),
    ("slip", "velocity_difference_pct", "wheel vs tracked speed, cruise", "paper: < 1 %"),
    ("fit", "mean_torque_total_Nm", "mean fitted effective torque, all four wheels", "paper: 0.133 N·m"),
    # the paper's < 1 % is wheels vs tracked in cruise (the card above), not a model error
    ("comparison", "velocity_rel_diff_pct", "goodness of fit: simulated vs tracked speed (RMS / max)",
     "no paper value (its < 1 % is wheels vs tracked, above)"),
    ("comparison", "position_rmse_m", "goodness of fit: simulated vs tracked position RMSE", None),
)

# prediction.json columns shown per model: (key, header)
PREDICTION_COLUMNS = (("path_rmse_m", "path RMSE [m]"), ("path_rmse_pct", "path RMSE [% of distance]"),
                      ("final_position_error_m", "final position error [m]"),
                      ("final_position_error_pct", "final position error [% of distance]"),
                      ("distance_error_pct", "distance error [%]"), ("speed_rmse_mps", "speed RMSE [m/s]"))


def prediction_table(prediction: dict) -> str:
    """One row per model of ``prediction.json``: its errors, what it was fitted on, or why it has none."""
    rows = []
    for name, e in prediction.items():
        if not isinstance(e, dict):
            continue
        fitted = ", ".join(map(str, e.get("fitted_on") or [])) + (" (in sample)" if e.get("in_sample") else "")
        rows.append([name, *[e.get(k) for k, _ in PREDICTION_COLUMNS], fitted,
                     "" if e.get("ok") else e.get("message", "")])
    return html_table(["model", *[h for _, h in PREDICTION_COLUMNS], "fitted on", "not available because"], rows)

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 0; color: #1d1d1f;
       background: #f6f7f9; line-height: 1.45; }
header { background: #24313f; color: #fff; padding: 18px 32px; }
header h1 { margin: 0 0 4px 0; font-size: 1.6em; }
header p { margin: 0; opacity: 0.85; }
main { max-width: 1100px; margin: 0 auto; padding: 16px 32px 48px 32px; }
nav { margin: 12px 0 8px 0; font-size: 0.95em; }
nav a { margin-right: 14px; color: #24518f; }
section { background: #fff; border: 1px solid #dde1e6; border-radius: 6px; padding: 8px 20px 16px 20px;
          margin: 16px 0; }
h2 { font-size: 1.25em; border-bottom: 1px solid #e4e7eb; padding-bottom: 4px; }
h3 { font-size: 1.05em; margin-bottom: 6px; }
table { border-collapse: collapse; margin: 6px 0 10px 0; font-size: 0.93em; }
th, td { border: 1px solid #dde1e6; padding: 4px 10px; text-align: left; vertical-align: top; }
th { background: #eef1f4; }
td.num { text-align: right; font-variant-numeric: tabular-nums; font-family: ui-monospace, monospace; }
.cards { display: flex; flex-wrap: wrap; gap: 12px; margin: 8px 0; }
.card { flex: 1 1 180px; border: 1px solid #dde1e6; border-radius: 6px; padding: 10px 14px; background: #fafbfc; }
.card .value { font-size: 1.5em; font-weight: 600; font-variant-numeric: tabular-nums; }
.card .label { font-size: 0.88em; color: #555; }
.card .ref { font-size: 0.8em; color: #888; }
figure { margin: 14px 0 22px 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #e4e7eb; }
figcaption { font-size: 0.9em; color: #444; margin-top: 4px; }
.note { color: #666; font-size: 0.9em; }
.bad { color: #b00020; font-weight: 600; }
.warn { color: #9a5b00; font-weight: 600; }
"""


# ----------------------------------------------------------------------------- formatting

def unit_of(key: str) -> str:
    """The unit of a key from its suffix (``velocity_rmse_mps`` -> ``m/s``), or ``''``."""
    for suffix, unit in UNIT_SUFFIXES:
        if key.endswith(suffix):
            return unit
    return ""


def format_value(value: Any) -> str:
    """A cell's text: floats to 4 significant digits (thousands kept), lists compactly, None as —."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        if value == 0 or abs(value) < 1.0:
            return f"{value:.4g}"
        digits = max(4, int(math.log10(abs(value))) + 3)  # keep two decimals of large numbers (times)
        return f"{value:.{digits}g}"
    if isinstance(value, (list, tuple, dict)):
        text = json.dumps(value, separators=(", ", ": "), default=str)
        return text if len(text) <= 160 else text[:157] + "…"
    return str(value)


def flatten(data: Any, prefix: str = "") -> list[tuple[str, Any]]:
    """Nested dicts as ``(dotted.key, value)`` rows; lists stay values."""
    rows: list[tuple[str, Any]] = []
    if isinstance(data, dict):
        for k, v in data.items():
            key = f"{prefix}.{k}" if prefix else str(k)
            if isinstance(v, dict) and v:
                rows += flatten(v, key)
            else:
                rows.append((key, v))
    else:
        rows.append((prefix, data))
    return rows


def _esc(text: Any) -> str:
    return html.escape(str(text), quote=True)


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def html_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """An HTML table; numeric cells right-aligned."""
    out = ["<table>", "<tr>" + "".join(f"<th>{_esc(h)}</th>" for h in header) + "</tr>"]
    for row in rows:
        cells = []
        for v in row:
            cls = ' class="num"' if _is_num(v) else ""
            cells.append(f"<td{cls}>{_esc(format_value(v))}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def _is_records(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def records_table(records: list[dict]) -> str:
    """A list of JSON objects (``phase_intervals``) as a table, one column per key."""
    cols: list[str] = []
    for r in records:
        cols += [k for k in r if k not in cols]
    header = [f"{c} [{unit_of(c)}]" if unit_of(c) else c for c in cols]
    return html_table(header, [[r.get(c) for c in cols] for r in records])


def key_value_table(data: dict, *, skip: Iterable[str] = ()) -> str:
    """A ``key | value | unit`` table of a (flattened) JSON object.

    Values that are lists of objects (e.g. ``phase_intervals``) follow as tables of their own.
    """
    skip = set(skip)
    rows, extra = [], []
    for k, v in flatten(data):
        if k.split(".")[0] in skip:
            continue
        if _is_records(v):
            extra.append(f"<h3>{_esc(k)}</h3>\n" + records_table(v))
        else:
            rows.append((k, v, unit_of(k)))
    return html_table(("key", "value", "unit"), rows) + "\n".join(extra)


# ----------------------------------------------------------------------------- content

def phase_rows(slip: dict) -> list[dict]:
    """Per-phase rows of slip.json, whatever its layout.

    Accepts ``{"phases": {phase: {...}}}``, ``{"phases": [{"phase": ..., ...}]}`` (also under
    ``per_phase``), top-level ``{phase: {...}}`` and flat ``<phase>_<metric>`` keys. Returns
    ``[{"phase": name, metric: value, ...}]`` in the order rest, accelerate, cruise, brake.
    """
    found: dict[str, dict] = {}
    for container in ("phases", "per_phase"):
        block = slip.get(container)
        if isinstance(block, dict):
            for name, vals in block.items():
                if isinstance(vals, dict):
                    found[str(name)] = dict(vals)
        elif isinstance(block, list):
            for item in block:
                if isinstance(item, dict) and "phase" in item:
                    found[str(item["phase"])] = {k: v for k, v in item.items() if k != "phase"}
    for name in PHASES:
        if isinstance(slip.get(name), dict):
            found.setdefault(name, dict(slip[name]))
        flat = {m: slip[f"{name}_{m}"] for m in PHASE_METRICS if f"{name}_{m}" in slip}
        if flat:
            found.setdefault(name, {}).update(flat)
    order = [p for p in PHASES if p in found] + [p for p in found if p not in PHASES]
    return [{"phase": p, **found[p]} for p in order]


def phase_table(slip: dict) -> str:
    rows = phase_rows(slip)
    if not rows:
        return '<p class="note">slip.json has no per-phase figures.</p>'
    metrics = list(PHASE_METRICS) + sorted({k for r in rows for k in r if k != "phase"} - set(PHASE_METRICS))
    header = ["phase"] + [f"{m} [{unit_of(m)}]" if unit_of(m) else m for m in metrics]
    return html_table(header, [[r["phase"]] + [r.get(m) for m in metrics] for r in rows])


def knot_table(fit: dict) -> str:
    """The fitted torque at its knots: time, left and right torque with standard errors."""
    knots = fit.get("knots_t_s") or []
    cols = [("torque_left_Nm", "left [N·m]"), ("torque_left_stderr_Nm", "left std. error [N·m]"),
            ("torque_right_Nm", "right [N·m]"), ("torque_right_stderr_Nm", "right std. error [N·m]")]
    rows = []
    for i, t in enumerate(knots):
        row = [t]
        for key, _ in cols:
            vals = fit.get(key) or []
            row.append(vals[i] if i < len(vals) else None)
        rows.append(row)
    return html_table(["knot t [s]"] + [c[1] for c in cols], rows)


def headline_cards(files: dict[str, dict]) -> str:
    out = ['<div class="cards">']
    for source, key, label, ref in HEADLINES:
        value = files.get(source, {}).get(key)
        if value is None:
            continue
        unit = unit_of(key)
        unc = ((files.get(source, {}).get("uncertainty") or {}).get(key) or {}).get("total")
        text = format_value(value) + (f" ± {format_value(unc)}" if unc is not None else "") \
            + (f" {unit}" if unit else "")
        out.append(f'<div class="card"><div class="value">{_esc(text)}</div>'
                   f'<div class="label">{_esc(label)} <code>{_esc(key)}</code></div>'
                   + (f'<div class="ref">{_esc(ref)}</div>' if ref else "") + "</div>")
    out.append("</div>")
    return "\n".join(out)


SEVERITY_STYLE = {"error": "bad", "warning": "warn", "info": "note"}


def motion_start(slip: dict) -> float | None:
    """Log time of the start of motion: the start of slip.json's first phase interval that is not rest."""
    for iv in slip.get("phase_intervals") or []:
        if isinstance(iv, dict) and iv.get("phase") != "rest" and _is_num(iv.get("t_start_s")):
            return float(iv["t_start_s"])
    return None


def checks_section(checks: Sequence[Check]) -> str:
    """The drive's checks, worst first: severity, name, stage, what was seen, the fix."""
    if not checks:
        return ('<p class="note">No check found anything doubtful in this drive\'s set-up or '
                'results (docs/formats.md lists the checks).</p>')
    counts = count_by_severity(checks)
    lead = ", ".join(f"{n} {s}{'s' if n != 1 else ''}" for s, n in counts.items() if n)
    rows = ["<table>", "<tr><th>severity</th><th>check</th><th>stage</th><th>what was seen</th>"
            "<th>fix</th></tr>"]
    for c in sort_checks(checks):
        rows.append(f'<tr><td class="{SEVERITY_STYLE.get(c.severity, "")}">{_esc(c.severity)}</td>'
                    f"<td><code>{_esc(c.name)}</code></td><td>{_esc(c.stage)}</td>"
                    f"<td>{_esc(c.message)}</td><td>{_esc(c.hint)}</td></tr>")
    rows.append("</table>")
    worst_text = ("Fix the set-up before reading the numbers below." if counts["error"]
                  else "The numbers below are doubtful where these checks say so.")
    return f'<p><b>{_esc(lead)}.</b> {_esc(worst_text)}</p>\n' + "\n".join(rows)


def png_data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def build_report_html(*, drive_id: str, meta: dict, sync: dict, slip: dict, fit: dict,
                      comparison: dict | None,
                      figures: dict[str, bytes], captions: dict[str, str] | None = None,
                      validation: dict | None = None, tracker_comparison: dict | None = None,
                      track: dict | None = None, trajectory: dict | None = None,
                      prediction: dict | None = None, kinematic: dict | None = None) -> str:
    """The report page of one drive as one HTML string.

    Parameters
    ----------
    drive_id : str
    meta : dict
        drive.yaml.
    sync, slip, fit, comparison : dict
        sync.json, slip.json, fit.json, comparison.json (None where the model does not apply:
        fit.json ``applies: false`` and its reason are shown instead).
    figures : dict
        ``{figure name: PNG bytes}``, shown in this order.
    captions : dict, optional
        ``{figure name: caption}`` (default: :data:`pipeline.plots.FIGURES`).
    validation, tracker_comparison, kinematic : dict, optional
        validation.json, tracker_comparison.json and kinematic.json, when the drive has them.
    track, trajectory : dict, optional
        track.json and trajectory.json.
    prediction : dict, optional
        prediction.json.

    The page starts with every stage's ``checks`` (worst first).
    """
    captions = FIGURES if captions is None else captions
    sections: list[tuple[str, str, str]] = []  # (anchor, title, body)
    stage_files = {"track": track, "sync": sync, "trajectory": trajectory, "slip": slip,
                   "fit": fit, "comparison": comparison}
    checks = [c for data in stage_files.values() if data for c in read_checks(data)]
    sections.append(("checks", "Checks", checks_section(checks)))

    sections.append(("summary", "Headline numbers",
                     headline_cards({"slip": slip, "fit": fit, "comparison": comparison or {}})
                     + ('<p class="note">The fit did <span class="bad">not converge</span>.</p>'
                        if fit.get("converged") is False else "")))
    sections.append(("metadata", "Drive metadata (drive.yaml)", key_value_table(meta)))
    if track is not None:
        sections.append(("track", "Marker track and calibration (track.json)",
                         key_value_table(track, skip={"checks"})))
    sections.append(("sync", "Clock synchronisation (sync.json)",
                     '<p class="note">t_log = t_video + offset_s (t_video: the video\'s or the '
                     'motion capture\'s clock)</p>'
                     + key_value_table(sync, skip={"checks"})))
    if trajectory is not None:
        sections.append(("trajectory", "Tracked motion (trajectory.json)",
                         key_value_table(trajectory, skip={"checks"})))
    phase_keys = {"phases", "per_phase", "checks", "phase_intervals", *PHASES}
    t0 = motion_start(slip)
    intervals = [dict(iv, **{"t_start_from_motion_s": iv["t_start_s"] - t0,
                             "t_end_from_motion_s": iv["t_end_s"] - t0})
                 for iv in slip.get("phase_intervals") or [] if t0 is not None]
    sections.append(("slip", "Slip (slip.json)",
                     key_value_table(slip, skip=phase_keys) + "<h3>Per phase</h3>" + phase_table(slip)
                     + (f"<h3>phase_intervals</h3><p class=\"note\">Start of motion (the first phase "
                        f"that is not rest) at t_s = {_esc(format_value(t0))} s on the log clock; the "
                        f"*_from_motion_s columns count from there.</p>" + records_table(intervals)
                        if intervals else "")))
    list_keys = {"checks", "knots_t_s", "torque_left_Nm", "torque_right_Nm", "torque_left_stderr_Nm",
                 "torque_right_stderr_Nm"}
    if fit.get("applies", True) is False:
        sections.append(("fit", "The paper's model does not apply (fit.json)",
                         f'<p class="note">{_esc(fit.get("reason", ""))}</p>'
                         + key_value_table(fit, skip=["reason"])))
    else:
        sections.append(("fit", "Fitted effective drive torque (fit.json)",
                         key_value_table(fit, skip=list_keys) + "<h3>Torque at the knots</h3>"
                         + knot_table(fit)))
    if comparison is not None:
        sections.append(("comparison", "Goodness of fit: the paper's model fitted to this drive, simulated "
                         "against its own tracked motion (comparison.json)",
                         '<p class="note">A goodness of fit, not a validation: the torque course was fitted to '
                         "this drive. The prediction below is made without it.</p>"
                         + key_value_table(comparison, skip={"checks"})))
    if prediction is not None:
        sections.append(("prediction", "Prediction from the other drives of the surface (prediction.json)",
                         '<p class="note">Each model fitted on the other drives of this robot/surface, then '
                         "run from this drive's wheel log and initial pose alone.</p>"
                         + prediction_table(prediction)))
    if validation is not None:
        sections.append(("validation", "Accuracy against the synthetic truth (validation.json)",
                         key_value_table(validation)))
    if kinematic is not None:
        sections.append(("kinematic", "Kinematic calibration and wheel odometry (kinematic.json)",
                         '<p class="note">Effective wheel radius and yaw lever (mecanum: l + w) '
                         'fitted against the measured motion; odometry over the whole drive from '
                         'the measured start pose, with the nominal and the fitted values.</p>'
                         + key_value_table(kinematic)))
    if tracker_comparison is not None:
        sections.append(("tracker", "Pipeline track vs the Tracker export (tracker_comparison.json)",
                         key_value_table(tracker_comparison)))
    figs = []
    for name, png in figures.items():
        cap = captions.get(name, name)
        figs.append(f'<figure id="{_esc(name)}"><img src="{png_data_uri(png)}" alt="{_esc(cap)}">'
                    f"<figcaption><b>{_esc(name)}</b>: {_esc(cap)}</figcaption></figure>")
    sections.append(("figures", "Figures", "\n".join(figs)))

    nav = " ".join(f'<a href="#{a}">{_esc(t.split(" (")[0])}</a>' for a, t, _ in sections)
    body = "\n".join(f'<section id="{a}"><h2>{_esc(t)}</h2>\n{b}\n</section>' for a, t, b in sections)
    desc = meta.get("description", "")
    robot = meta.get("robot", "")
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>slipstudy — {_esc(drive_id)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
            f"<header><h1>Drive {_esc(drive_id)}</h1><p>{_esc(desc)} · robot {_esc(robot)}</p></header>\n"
            f"<main>\n<nav>{nav}</nav>\n{body}\n</main>\n</body>\n</html>\n")


# ----------------------------------------------------------------------------- I/O

def read_figures(plots_dir: str | Path, *, drive: str) -> dict[str, bytes]:
    """PNG bytes of every figure of :data:`FIGURES` (in that order), then any other PNG in the folder."""
    plots_dir = Path(plots_dir)
    names = list(FIGURES) + sorted(p.stem for p in plots_dir.glob("*.png") if p.stem not in FIGURES)
    out = {}
    for name in names:
        path = plots_dir / f"{name}.png"
        try:
            data = path.read_bytes()
        except OSError:
            raise PipelineError("figure missing (expected one PNG per figure of the plots stage)",
                                drive=drive, file=path) from None
        if not data.startswith(PNG_MAGIC):
            raise PipelineError("not a PNG image", drive=drive, file=path)
        out[name] = data
    return out


def _read_json(path: str | Path, *, drive: str) -> dict:
    return read_json_object(path, drive=drive)


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--plots-dir", required=True)
    parser.add_argument("--sync", required=True)
    parser.add_argument("--slip-json", required=True)
    parser.add_argument("--fit", required=True)
    parser.add_argument("--comparison", help="absent where the model does not apply")
    parser.add_argument("--out-report", required=True)
    parser.add_argument("--validation")
    parser.add_argument("--tracker-comparison")
    parser.add_argument("--track-json")
    parser.add_argument("--trajectory-json")
    parser.add_argument("--prediction-json")
    parser.add_argument("--kinematic")
    args = parser.parse_args(argv)
    d = args.drive
    meta = read_yaml_object(args.meta, drive=d)
    page = build_report_html(
        drive_id=d, meta=meta, sync=_read_json(args.sync, drive=d),
        slip=_read_json(args.slip_json, drive=d), fit=_read_json(args.fit, drive=d),
        comparison=_read_json(args.comparison, drive=d) if args.comparison else None,
        figures=read_figures(args.plots_dir, drive=d),
        validation=_read_json(args.validation, drive=d) if args.validation else None,
        tracker_comparison=(_read_json(args.tracker_comparison, drive=d)
                            if args.tracker_comparison else None),
        track=_read_json(args.track_json, drive=d) if args.track_json else None,
        trajectory=_read_json(args.trajectory_json, drive=d) if args.trajectory_json else None,
        prediction=_read_json(args.prediction_json, drive=d) if args.prediction_json else None,
        kinematic=_read_json(args.kinematic, drive=d) if args.kinematic else None)
    with atomic_path(args.out_report) as tmp:
        tmp.write_text(page, encoding="utf-8")


if __name__ == "__main__":
    run_stage(main, stage="report")
