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
from pipeline.figures import FIGURES, MODEL_FIGURES
from pipeline.report_tables import (PHASE_METRICS, PHASES, cell_html, clock_shift_table, envelope_table,  # noqa: F401
                                    esc as _esc, flatten, folded, format_pm, format_shift_ms, format_sigmas,
                                    format_value, html_table, is_num as _is_num, is_records as _is_records,
                                    key_html, key_value_table, knot_table, label_of, phase_rows, phase_table,
                                    records_table, unit_of)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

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

#: the issue's goals for a prediction (% of the drive's distance); the final error counts on turning drives
GOAL_PATH_RMSE_PCT = 1.0
GOAL_FINAL_ERROR_PCT = 2.0
#: the order of the models on the pages (others follow)
MODEL_ORDER = ("slip", "kinematic", "odometry")
#: a drive turns when fit.json's course change exceeds this (the fit's default ``turn_min_rad``)
TURN_MIN_RAD = 0.1

# prediction.json columns shown per model: (key, header)
PREDICTION_COLUMNS = (("path_rmse_pct", "path RMSE [% of distance]"), ("path_rmse_m", "path RMSE [m]"),
                      ("final_position_error_pct", "final position error [% of distance]"),
                      ("final_position_error_m", "final position error [m]"),
                      ("distance_error_pct", "distance error [%]"), ("speed_rmse_mps", "speed RMSE [m/s]"))

# the figures of the page in groups: (anchor, title, note, figure names); others follow in "More figures"
FIGURE_GROUPS = (
    ("fig-slip", "Wheels against the tracked point (paper Figs. 5–9)",
     "What the wheels report against what the camera or motion capture saw: the slip.",
     ("fig05_distance", "fig06_velocity", "fig07_velocity_first_phase", "fig08_velocity_last_phase",
      "fig09_trajectory", "slip_ratio")),
    ("fig-model", "The paper's model fitted to this drive (paper Figs. 10–12): goodness of fit",
     "The torque course is fitted to this very drive, so Figs. 11 and 12 show how well the model can "
     "follow it (a goodness of fit), not how well it predicts; the prediction below does that.",
     ("fig10_torque", "fig11_velocity_sim", "fig12_distance_sim", "wheel_forces")),
)


def turns(fit: dict) -> bool | None:
    """Whether the drive turns (fit.json ``course_change_rad`` > :data:`TURN_MIN_RAD`), None if unknown."""
    cc = fit.get("course_change_rad")
    return None if not _is_num(cc) else bool(cc > TURN_MIN_RAD)


def goal_html(value: Any, goal: float, applies: bool = True) -> str:
    """A cell: the rounded value and whether it meets the goal (``<=``)."""
    if not _is_num(value):
        return _esc(format_value(value))
    if not applies:
        return f'{_esc(format_value(value))} <span class="note">(straight: no goal)</span>'
    met = value <= goal
    return (f'{_esc(format_value(value))} <span class="{"ok" if met else "bad"}">'
            f'{"met" if met else "missed"}</span>')


def fitted_on_html(names: Sequence[str], in_sample: bool) -> str:
    """``fitted_on`` shortened: the count, the drive ids folded (complete) and on hover."""
    names = [str(n) for n in names or []]
    if not names:
        return "—"
    tag = ' <span class="warn">in sample</span>' if in_sample else ""
    if len(names) == 1:
        return f"{_esc(names[0])}{tag}"
    return (f'<details><summary title="{_esc(", ".join(names))}">{len(names)} drives</summary>'
            f'{_esc(", ".join(names))}</details>{tag}')


def prediction_table(prediction: dict, *, drive_turns: bool | None = None) -> str:
    """One row per model of ``prediction.json``: its errors against the goals, what it was fitted on,
    or why it has none; the fitted parameters folded."""
    head = ["model", *[h for _, h in PREDICTION_COLUMNS], "fitted on", "parameters"]
    out = ['<table class="pred">', "<tr>" + "".join(f"<th>{_esc(h)}</th>" for h in head) + "</tr>"]
    names = [m for m in MODEL_ORDER if m in prediction] + [m for m in prediction if m not in MODEL_ORDER]
    for name in names:
        e = prediction[name]
        if not isinstance(e, dict):
            continue
        if not e.get("ok", True):
            out.append(f"<tr><td><b>{_esc(name)}</b></td><td colspan=\"{len(head) - 1}\" class=\"note\">"
                       f"not available: {_esc(e.get('message', ''))}</td></tr>")
            continue
        cells = []
        for key, _ in PREDICTION_COLUMNS:
            v = e.get(key)
            if key == "path_rmse_pct":
                text = goal_html(v, GOAL_PATH_RMSE_PCT)
            elif key == "final_position_error_pct":
                text = goal_html(v, GOAL_FINAL_ERROR_PCT, applies=drive_turns is not False)
            else:
                text = _esc(format_value(v))
            cells.append(f'<td class="num">{text}</td>' if _is_num(v) else f"<td>{text}</td>")
        params = e.get("parameters") or {}
        ptab = ("<details><summary>" + f"{len(params)} values</summary>"
                + "<br>".join(f"{key_html(k)} = {_esc(format_value(v))}"
                              + (f" {_esc(unit_of(k))}" if unit_of(k) else "") for k, v in params.items())
                + "</details>") if params else "—"
        out.append(f"<tr><td><b>{_esc(name)}</b></td>{''.join(cells)}"
                   f"<td>{fitted_on_html(e.get('fitted_on') or [], bool(e.get('in_sample')))}</td>"
                   f"<td>{ptab}</td></tr>")
    out.append("</table>")
    return "\n".join(out)

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, sans-serif; margin: 0; color: #1d1d1f;
       background: #f6f7f9; line-height: 1.45; font-size: 15px; }
header { background: #24313f; color: #fff; padding: 18px 32px; }
header h1 { margin: 0 0 4px 0; font-size: 1.6em; }
header p { margin: 0; opacity: 0.85; }
main { max-width: 1100px; margin: 0 auto; padding: 16px 32px 48px 32px; }
nav { margin: 12px 0 8px 0; font-size: 0.95em; }
nav a { margin-right: 14px; color: #24518f; white-space: nowrap; }
nav .group { color: #666; margin-right: 6px; }
section { background: #fff; border: 1px solid #dde1e6; border-radius: 6px; padding: 8px 20px 16px 20px;
          margin: 16px 0; }
h2 { font-size: 1.25em; border-bottom: 1px solid #e4e7eb; padding-bottom: 4px; }
h3 { font-size: 1.05em; margin-bottom: 6px; }
table { border-collapse: collapse; margin: 6px 0 10px 0; font-size: 0.92em; max-width: 100%; }
th, td { border: 1px solid #dde1e6; padding: 4px 8px; text-align: left; vertical-align: top;
         overflow-wrap: break-word; }
th { background: #eef1f4; font-weight: 600; }
td.num { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
table.kv { width: 100%; }
table.kv td:nth-child(1) { width: 30%; }
table.kv td:nth-child(2) { width: 26%; color: #555; font-size: 0.92em; }
table.kv td:nth-child(4), table.kv th:nth-child(4) { width: 3.5em; white-space: nowrap; }
table.pred { width: 100%; }
table.checks { width: 100%; }
table.checks td:nth-child(-n+3) { white-space: nowrap; }
table.pred td:first-child { white-space: nowrap; }
code { font-family: ui-monospace, "SFMono-Regular", Menlo, monospace; font-size: 0.92em; }
code.key { overflow-wrap: anywhere; }
details > summary { cursor: pointer; color: #24518f; }
details .list { font-family: ui-monospace, monospace; font-size: 0.88em; max-width: 60em; white-space: normal; }
section > details { margin: 8px 0; }
.cards { display: flex; flex-wrap: wrap; gap: 12px; margin: 8px 0; }
.card { flex: 1 1 180px; border: 1px solid #dde1e6; border-radius: 6px; padding: 10px 14px; background: #fafbfc; }
.card .value { font-size: 1.45em; font-weight: 600; font-variant-numeric: tabular-nums; }
.card .label { font-size: 0.88em; color: #555; }
.card .ref { font-size: 0.8em; color: #888; }
.facts { font-size: 0.95em; color: #333; }
figure { margin: 14px 0 26px 0; }
figure img { display: block; width: 960px; max-width: 100%; height: auto; border: 1px solid #e4e7eb; }
figcaption { font-size: 0.92em; color: #333; margin-top: 4px; max-width: 960px; }
.note { color: #666; font-size: 0.92em; }
.ok { color: #1b7f3b; font-weight: 600; }
.bad { color: #b00020; font-weight: 600; }
.warn { color: #9a5b00; font-weight: 600; }
"""


# ----------------------------------------------------------------------------- content

def validation_section(validation: dict) -> tuple[str, str, str]:
    """The validation.json section: against the synthetic truth, or the video track against
    the motion source (the reference), or both."""
    if validation.get("reference") != "motion":
        return ("validation", "Accuracy against the synthetic truth (validation.json)",
                key_value_table(validation))
    head = [("video track vs motion capture, RMS", validation.get("track_rmse_m"), "m"),
            ("video track vs motion capture, max", validation.get("track_max_error_m"), "m"),
            ("video frames compared", validation.get("track_samples_compared"), ""),
            ("video clock -> motion clock", validation.get("video_motion_offset_s"), "s"),
            ("  its uncertainty", validation.get("video_motion_offset_uncertainty_s"), "s"),
            ("video's own sync with the wheels - reference (sync_error_s)",
             validation.get("sync_error_s"), "s"),
            ("calibration frame -> capture frame, rotation",
             validation.get("video_frame_rotation_deg"), "deg")]
    note = ('<p class="note">The motion capture is the reference: sync, trajectory, slip and '
            "models use it; the video track is measured against it (its clock mapped onto the "
            "capture's from the positions, its frame by the best rigid motion).</p>")
    return ("validation", "The video track against the motion capture (validation.json)",
            note + html_table(("figure", "value", "unit"), head)
            + "<h3>all figures</h3>" + key_value_table(validation))


def card_number(value: Any) -> str:
    """A headline number: 3 significant digits (the tables below hold 4)."""
    return f"{value:.3g}" if isinstance(value, float) and math.isfinite(value) else format_value(value)


def _card(value_text: str, label: str, key: str | None = None, ref: str | None = None) -> str:
    return (f'<div class="card"><div class="value">{_esc(value_text)}</div>'
            f'<div class="label">{_esc(label)}' + (f" {key_html(key)}" if key else "") + "</div>"
            + (f'<div class="ref">{_esc(ref)}</div>' if ref else "") + "</div>")


def headline_cards(files: dict[str, dict], prediction: dict | None = None) -> str:
    """The headline numbers as cards, each with its key; values with their uncertainty (2 significant
    digits) where the file has one; the prediction's path RMSE of every model that has one."""
    out = ['<div class="cards">']
    for source, key, label, ref in HEADLINES:
        value = files.get(source, {}).get(key)
        if value is None:
            continue
        unit = unit_of(key)
        unc = ((files.get(source, {}).get("uncertainty") or {}).get(key) or {}).get("total")
        text = (format_pm(value, unc) if _is_num(value) and _is_num(unc) else card_number(value)) \
            + (f" {unit}" if unit else "")
        out.append(_card(text, label, key, ref))
    models = {m: e for m, e in (prediction or {}).items()
              if isinstance(e, dict) and e.get("ok") and _is_num(e.get("path_rmse_pct"))}
    if models:
        order = [m for m in MODEL_ORDER if m in models] + [m for m in models if m not in MODEL_ORDER]
        text = " · ".join(f"{m} {card_number(models[m]['path_rmse_pct'])} %" for m in order)
        in_sample = any(e.get("in_sample") for e in models.values())
        out.append(_card(text, "prediction from the wheel log alone: path RMSE, % of distance",
                         "path_rmse_pct", ("in sample: fitted on this drive too (no other drive of its "
                                           "surface), not a validation" if in_sample else
                                           f"validation on a drive not fitted; goal ≤ {GOAL_PATH_RMSE_PCT:g} %")))
    out.append("</div>")
    return "\n".join(out)


def facts_line(meta: dict, slip: dict, sync: dict, trajectory: dict | None, fit: dict,
               clock_shift: Sequence[dict] = ()) -> str:
    """One line of what the drive is: robot, surface, duration, distance, turn, clock offset and the
    first of ``clock_shift`` (the surface fit's shift of it, linked to the sync section)."""
    parts = []
    for key in ("robot", "surface"):
        if meta.get(key):
            parts.append(f"{key} <b>{_esc(meta[key])}</b>")
    traj = trajectory or {}
    if _is_num(traj.get("duration_s")):
        parts.append(f"{_esc(format_value(traj['duration_s']))} s tracked")
    dist = traj.get("path_length_m", slip.get("s_track_m"))
    if _is_num(dist):
        parts.append(f"{_esc(format_value(dist))} m driven")
    if _is_num(fit.get("course_change_rad")):
        cc = float(fit["course_change_rad"])
        parts.append(f"course change {math.degrees(cc):.0f}° ({'turning' if turns(fit) else 'straight'})")
    if _is_num(sync.get("offset_s")):
        unc = sync.get("uncertainty_s")
        offset = format_pm(sync["offset_s"], unc) if _is_num(unc) else format_value(sync["offset_s"])
        parts.append(f"clock offset {_esc(offset)} s" + (f" ({_esc(sync['method'])})" if sync.get("method") else ""))
    for r in [r for r in clock_shift if r.get("clock_shift_s") is not None][:1]:
        parts.append(f'<a href="#sync">the slip fit shifts it {format_shift_ms(r["clock_shift_s"])} ms, '
                     f'{format_sigmas(r["sigmas"])} σ</a>' + (' <span class="warn">clock_shift_disagrees</span>'
                                                            if r["verdict"] == "clock_shift_disagrees" else ""))
    return f'<p class="facts">{" · ".join(parts)}</p>' if parts else ""


def figure_html(name: str, png: bytes, caption: str) -> str:
    return (f'<figure id="{_esc(name)}"><img src="{png_data_uri(png)}" alt="{_esc(caption)}">'
            f"<figcaption><b>{_esc(name)}</b>: {_esc(caption)}</figcaption></figure>")


def not_drawn_html(names: Sequence[str], captions: dict[str, str], reason: str) -> str:
    """In place of figures of the paper's model where the model does not apply: one sentence
    naming them (each name an anchor) and why not."""
    listed = "; ".join(f'<span id="{_esc(n)}">{_esc(captions.get(n, n))}</span>' for n in names)
    return (f'<p class="note not-drawn">Not drawn: {listed}. The paper\'s model does not apply to '
            f"this drive: {_esc(reason)}.</p>")


def figure_sections(figures: dict[str, bytes], captions: dict[str, str], *,
                    not_applicable: str | None = None) -> list[tuple[str, str, str]]:
    """The figure sections of :data:`FIGURE_GROUPS` (figures the drive has), then the rest but the
    prediction figure (it goes with the prediction table) under "More figures".

    ``not_applicable``: why the paper's model does not apply (fit.json ``reason``); its figures
    (:data:`pipeline.figures.MODEL_FIGURES`) are then not shown: one sentence per section names
    them and says why."""
    def show(names: Sequence[str]) -> str:
        drawn = [n for n in names if not_applicable is None or n not in MODEL_FIGURES]
        skipped = [n for n in names if n not in drawn]
        return ("\n".join(figure_html(n, figures[n], captions.get(n, n)) for n in drawn)
                + (not_drawn_html(skipped, captions, not_applicable) if skipped else ""))

    out, used = [], {"prediction"}
    for anchor, title, note, names in FIGURE_GROUPS:
        have = [n for n in names if n in figures]
        used |= set(names)
        if have:
            drawn = not_applicable is None or any(n not in MODEL_FIGURES for n in have)
            out.append((anchor, title, (f'<p class="note">{_esc(note)}</p>' if drawn else "")
                        + show(have)))
    rest = [n for n in figures if n not in used]
    if rest:
        out.append(("fig-more", "More figures", show(rest)))
    return out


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
    rows = ['<table class="checks">', "<tr><th>severity</th><th>check</th><th>stage</th><th>what was seen</th>"
            "<th>fix</th></tr>"]
    for c in sort_checks(checks):
        rows.append(f'<tr><td class="{SEVERITY_STYLE.get(c.severity, "")}">{_esc(c.severity)}</td>'
                    f"<td>{key_html(c.name)}</td><td>{_esc(c.stage)}</td>"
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
                      prediction: dict | None = None, kinematic: dict | None = None,
                      clock_shift: Sequence[dict] | None = None) -> str:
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
        ``{figure name: caption}`` (default: :data:`pipeline.figures.FIGURES`).
    validation, tracker_comparison, kinematic : dict, optional
        validation.json, tracker_comparison.json and kinematic.json, when the drive has them.
    track, trajectory : dict, optional
        track.json and trajectory.json.
    prediction : dict, optional
        prediction.json.
    clock_shift : list of dict, optional
        The slip fits' clock shifts of this drive (:func:`pipeline.models.slip_checks.clock_shift_rows`),
        shown with the sync.

    The page shows the headline numbers, every stage's ``checks`` (worst first), the figures with
    the prediction, then the tables of every file (long lists and tables folded, complete).
    """
    captions = FIGURES if captions is None else captions
    stage_files = {"track": track, "sync": sync, "trajectory": trajectory, "slip": slip,
                   "fit": fit, "comparison": comparison, "prediction": prediction}
    checks = [c for data in stage_files.values() if data for c in read_checks(data)]
    t0 = motion_start(slip)
    model_applies = fit.get("applies", True) is not False

    # 1. what a reader wants first: the headline numbers, the checks, the figures, the prediction
    summary: list[tuple[str, str, str]] = [
        ("summary", "Headline numbers",
         facts_line(meta, slip, sync, trajectory, fit, clock_shift or ())
         + headline_cards({"slip": slip, "fit": fit, "comparison": comparison or {}}, prediction)
         + ('<p class="note">The fit did <span class="bad">not converge</span>.</p>'
            if fit.get("converged") is False else "")
         + (f'<p class="note">The paper\'s model does not apply to this robot: {_esc(fit.get("reason", ""))}</p>'
            if not model_applies else "")),
        ("checks", "Checks", checks_section(checks))]
    figure_secs = figure_sections(
        figures, captions,
        not_applicable=None if model_applies else (fit.get("reason") or "not fitted"))
    if prediction is not None:
        in_sample = any(isinstance(e, dict) and e.get("in_sample") for e in prediction.values())
        note = ("A validation on a drive not fitted: every model is fitted on the <b>other</b> drives of this "
                "robot/surface, then run from this drive's wheel log and initial pose alone and compared "
                "with its tracked motion. Goals: path RMSE ≤ "
                f"{GOAL_PATH_RMSE_PCT:g} % of the distance, final position error ≤ {GOAL_FINAL_ERROR_PCT:g} % "
                "on turning drives.")
        if in_sample:
            note += (' <span class="warn">In sample:</span> this surface has no other drive, so the models '
                     "marked <i>in sample</i> were fitted on this drive itself: for them this is a goodness of "
                     "fit, not a validation.")
        body = f"<p>{note}</p>" + (figure_html("prediction", figures["prediction"],
                                                captions.get("prediction", "prediction"))
                                    if "prediction" in figures else "")
        body += "<h3>Errors per model (prediction.json)</h3>" + prediction_table(prediction, drive_turns=turns(fit))
        if prediction.get("envelope"):
            body += ("<h3>This drive against its training drives (prediction.json <code>envelope</code>)</h3>"
                     + envelope_table(prediction["envelope"]))
        title = ("Prediction of this drive from the other drives: a validation" if not in_sample else
                 "Prediction of this drive from its wheel log (in sample: no other drive of its surface)")
        figure_secs.append(("prediction", title, body))
    elif "prediction" in figures:
        figure_secs.append(("prediction", "Prediction", figure_html("prediction", figures["prediction"],
                                                                     captions.get("prediction", "prediction"))))

    # 2. the tables of every file, folded where long
    tables: list[tuple[str, str, str]] = []
    phase_keys = {"phases", "per_phase", "checks", "phase_intervals", *PHASES}
    intervals = [dict(iv, **{"t_start_from_motion_s": iv["t_start_s"] - t0,
                             "t_end_from_motion_s": iv["t_end_s"] - t0})
                 for iv in slip.get("phase_intervals") or [] if t0 is not None]
    tables.append(("slip", "Slip (slip.json)",
                   key_value_table(slip, skip=phase_keys) + "<h3>Per phase</h3>" + phase_table(slip)
                   + (f"<h3>{key_html('phase_intervals')}: phases in time order</h3><p class=\"note\">Start of "
                      f"motion (the first phase that is not rest) at t_s = {_esc(format_value(t0, 's'))} s on the log "
                      f"clock; the *_from_motion_s columns count from there.</p>"
                      + folded(f"{len(intervals)} phase intervals", records_table(intervals),
                               open_=len(intervals) <= 6) if intervals else "")))
    list_keys = {"checks", "knots_t_s", "torque_left_Nm", "torque_right_Nm", "torque_left_stderr_Nm",
                 "torque_right_stderr_Nm", "knot_fitted"}
    if not model_applies:
        tables.append(("fit", "The paper's model does not apply (fit.json)",
                       f'<p class="note">{_esc(fit.get("reason", ""))}</p>'
                       + key_value_table(fit, skip=["reason"])))
    else:
        n_knots = len(fit.get("knots_t_s") or [])
        tables.append(("fit", "Fitted effective drive torque (fit.json)",
                       key_value_table(fit, skip=list_keys)
                       + (f"<h3>Torque at the knots ({key_html('knots_t_s')}, {key_html('torque_left_Nm')}, "
                          f"…)</h3>" + folded(f"{n_knots} knots: time, fitted, left and right torque with "
                                              "standard errors", knot_table(fit, t0)) if n_knots else "")))
    if comparison is not None:
        tables.append(("comparison", "Goodness of fit: the paper's model fitted to this drive, simulated "
                       "against its own tracked motion (comparison.json)",
                       '<p class="note">A goodness of fit, not a validation: the torque course was fitted to '
                       "this drive. The prediction above is made without it.</p>"
                       + key_value_table(comparison, skip={"checks"})))
    tables.append(("sync", "Clock synchronisation (sync.json)",
                   '<p class="note">t_log = t_video + offset_s (t_video: the video\'s or the '
                   'motion capture\'s clock)</p>' + key_value_table(sync, skip={"checks"})
                   + ("<h3>The slip fit's clock shift (study/surfaces, study/folds)</h3><p class=\"note\">The slip "
                      "model fitted across the drives of this surface compares its path with the track at "
                      "t + clock_shift_s, a prior of the sync's uncertainty keeping the shift near 0. Beyond 3 "
                      "uncertainties (or at the fit's ±50 ms bound) the fit warns clock_shift_disagrees: the sync "
                      "and the wheels disagree.</p>"
                      + clock_shift_table(clock_shift) if clock_shift else "")))
    if trajectory is not None:
        tables.append(("trajectory", "Tracked motion (trajectory.json)",
                       key_value_table(trajectory, skip={"checks"})))
    if track is not None:
        tables.append(("track", "Marker track and calibration (track.json)",
                       key_value_table(track, skip={"checks"})))
    if validation is not None:
        tables.append(validation_section(validation))
    if kinematic is not None:
        tables.append(("kinematic", "Kinematic calibration and wheel odometry (kinematic.json)",
                       '<p class="note">Effective wheel radius and yaw lever (mecanum: l + w) '
                       'fitted against the measured motion; odometry over the whole drive from '
                       'the measured start pose, with the nominal and the fitted values.</p>'
                       + key_value_table(kinematic)))
    if tracker_comparison is not None:
        tables.append(("tracker", "Pipeline track vs the Tracker export (tracker_comparison.json)",
                       key_value_table(tracker_comparison)))
    tables.append(("metadata", "Drive metadata (drive.yaml)", key_value_table(meta)))

    def short(title: str) -> str:
        return title.split(" (")[0].split(":")[0]

    nav = ('<span class="group">Results:</span>'
           + " ".join(f'<a href="#{a}">{_esc(short(t))}</a>' for a, t, _ in summary + figure_secs)
           + '<br><span class="group">Tables:</span>'
           + " ".join(f'<a href="#{a}">{_esc(t.split("(")[-1].rstrip(")") if "(" in t else short(t))}</a>'
                      for a, t, _ in tables))
    body = "\n".join(f'<section id="{a}"><h2>{_esc(t)}</h2>\n{b}\n</section>'
                     for a, t, b in summary + figure_secs)
    body += ('\n<h2 id="tables">Tables: every number of the drive\'s files</h2>'
             '<p class="note">Each quantity with its key as spelled in the file. Long lists and tables are '
             "folded: click to open them.</p>\n"
             + "\n".join(f'<section id="{a}"><h2>{_esc(t)}</h2>\n{b}\n</section>' for a, t, b in tables))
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


def study_path(path: str | Path) -> str:
    """A study file's path from its ``study/`` folder on (``study/surfaces/leo_rover/lab_floor.json``)."""
    parts = Path(path).parts
    return "/".join(parts[len(parts) - 1 - parts[::-1].index("study"):]) if "study" in parts else str(path)


def clock_shift_of(drive: str, sync: dict, surface_fit: str | None, fold_fit: str | None) -> list[dict]:
    """The rows of :func:`pipeline.models.slip_checks.clock_shift_rows` from the surface fit's and the
    prediction fold's files (either may be None)."""
    from pipeline.models.slip_checks import clock_shift_rows

    fits = []
    if surface_fit:
        fits.append(("surface fit", study_path(surface_fit), _read_json(surface_fit, drive=drive)))
    if fold_fit:
        fold = _read_json(fold_fit, drive=drive)
        fits.append((f"prediction fold {fold.get('fold')}" + (" (in sample)" if fold.get("in_sample") else ""),
                     study_path(fold_fit), fold))
    return clock_shift_rows(drive, sync, fits)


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
    parser.add_argument("--surface-fit", help="study/surfaces/<robot>/<surface>.json (the clock shift)")
    parser.add_argument("--fold-fit", help="study/folds/<robot>/<surface>/fold<k>.json (the clock shift)")
    args = parser.parse_args(argv)
    d = args.drive
    meta = read_yaml_object(args.meta, drive=d)
    sync = _read_json(args.sync, drive=d)
    page = build_report_html(
        drive_id=d, meta=meta, sync=sync, clock_shift=clock_shift_of(d, sync, args.surface_fit, args.fold_fit),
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
