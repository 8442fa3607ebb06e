"""Summarise every drive of the study (study/summary.csv, study/report.html).

``summary.csv`` has one row per drive: ``drive_id``, ``status``, the counts and names of the
drive's checks (every stage JSON's ``checks``) and the headline numbers of its ``slip.json``,
``fit.json`` and ``comparison.json`` (and, for drives with ground truth, ``validation.json`` with
its keys prefixed ``validation_``). With ``--partial`` (after a failed run) a drive whose stage
failed or whose results are missing is marked, not refused, and its page is not linked.

``report.html`` is self-contained like the drive reports: a table of the drives linking each one's
page (``../<drive_id>/report.html``) with their checks and headline numbers (rounded, grouped, each
column with its summary.csv name), one figure comparing the drives (a data URI), the odometry
calibration of each robot/surface and the prediction table: one row per drive, the models side by
side (path RMSE and final position error in % of the distance against the goals), what they were
fitted on and whether that is the drive itself (in sample).
"""
from __future__ import annotations

import html
import io
import re
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from pipeline.checks import DRIVE_CHECK_FILES, checks_in_folder, count_by_severity, sort_checks  # noqa: E402
from pipeline.cli import run_stage, stage_parser  # noqa: E402
from pipeline.errors import PipelineError  # noqa: E402
from pipeline.io import atomic_path, read_json_object, write_csv  # noqa: E402
from pipeline.report import CSS, format_value, png_data_uri  # noqa: E402

# summary column -> (source file, key)
HEADLINE_COLUMNS: dict[str, tuple[str, str]] = {
    "displacement_difference_pct": ("slip.json", "displacement_difference_pct"),
    "velocity_difference_pct": ("slip.json", "velocity_difference_pct"),
    "mean_torque_Nm": ("fit.json", "mean_torque_Nm"),
    "mean_torque_total_Nm": ("fit.json", "mean_torque_total_Nm"),
    "residual_rms_mps": ("fit.json", "residual_rms_mps"),
    "fit_converged": ("fit.json", "converged"),
    "velocity_rel_diff_pct": ("comparison.json", "velocity_rel_diff_pct"),
    "displacement_rel_diff_pct": ("comparison.json", "displacement_rel_diff_pct"),
    "velocity_rmse_mps": ("comparison.json", "velocity_rmse_mps"),
    "position_rmse_m": ("comparison.json", "position_rmse_m"),
    "max_position_error_m": ("comparison.json", "max_position_error_m"),
}
VALIDATION_KEYS = ("track_rmse_px", "position_rmse_m", "sync_error_s", "displacement_difference_error_pct")
# Table 1's effective torque is the robot's total over its four wheels.
PAPER = {"displacement_difference_pct": 6.58, "mean_torque_total_Nm": 0.133}


def _read(path: Path, *, drive: str, required: bool = True) -> dict | None:
    if not path.is_file():
        if required:
            raise PipelineError("result missing (expected the drive's stages to have run)",
                                drive=drive, file=path)
        return None
    return read_json_object(path, drive=drive)


CHECK_COLUMNS = ("checks_error", "checks_warning", "checks_info", "checks")


ERROR_LINE = re.compile(r"^slipstudy (\S+) error: (.*)$")


def drive_failure(folder: Path) -> tuple[str, str] | None:
    """``(stage, message)`` of the newest stage log of a drive that ends in an error, or None.

    Stage CLIs report a broken input as one line ``slipstudy <stage> error: ...`` on stderr,
    which the rule writes into ``logs/<rule>.log``; a rule that runs again overwrites its log.
    """
    found = []
    for log_path in sorted((folder / "logs").glob("*.log")):
        try:
            lines = log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            continue
        for line in lines:
            m = ERROR_LINE.match(line.strip())
            if m:
                found.append((log_path.stat().st_mtime, m.group(1), m.group(2)))
    if not found:
        return None
    _, stage, message = max(found)
    return stage, message


def failed_row(drive_id: str, status: str, stage: str | None, message: str) -> dict:
    """The summary row of a drive whose results are missing or whose upstream stage failed."""
    return {"drive_id": drive_id, "status": status, "failed_stage": stage, "error": message}


def summary_row(results_dir: str | Path, drive_id: str, *, partial: bool = False) -> dict:
    """The headline numbers of one drive (missing keys are empty cells, missing files an error).

    With ``partial`` (a run in which some job failed), a drive with a failed stage log or a
    missing result gets a row with ``status`` ``failed`` or ``incomplete`` and the error instead
    of numbers: its other files may be left from an earlier run and are not shown.
    """
    folder = Path(results_dir) / drive_id
    if partial:
        failure = drive_failure(folder)
        if failure is not None:
            return failed_row(drive_id, "failed", *failure)
        missing = [n for n in ("slip.json", "fit.json", "comparison.json", "report.html")
                   if not (folder / n).is_file()]
        if missing:
            return failed_row(drive_id, "incomplete", None, f"missing {', '.join(missing)}")
    files = {name: _read(folder / name, drive=drive_id)
             for name in ("slip.json", "fit.json")}
    # no comparison where the paper's model does not apply to the robot (fit.json applies: false)
    files["comparison.json"] = (_read(folder / "comparison.json", drive=drive_id)
                                if files["fit.json"].get("applies", True) is not False else {})
    row: dict = {"drive_id": drive_id, "status": "ok", "failed_stage": None, "error": None}
    for col, (fname, key) in HEADLINE_COLUMNS.items():
        value = files[fname].get(key)
        row[col] = value if isinstance(value, (int, float, bool)) else np.nan
    checks = checks_in_folder(folder, drive=drive_id, names=DRIVE_CHECK_FILES)
    counts = count_by_severity(checks)
    for sev in ("error", "warning", "info"):
        row[f"checks_{sev}"] = counts[sev]
    row["checks"] = " ".join(f"{c.name}({c.severity})" for c in sort_checks(checks))
    validation = _read(folder / "validation.json", drive=drive_id, required=False)
    for key in VALIDATION_KEYS:
        value = validation.get(key) if validation else None
        row[f"validation_{key}"] = value if isinstance(value, (int, float)) else np.nan
    return row


def build_summary(results_dir: str | Path, drives: Sequence[str], *, partial: bool = False) -> pd.DataFrame:
    """One row per drive (sorted by id); validation columns dropped when no drive has truth,
    ``failed_stage``/``error`` dropped when every drive is ``ok``."""
    frame = pd.DataFrame([summary_row(results_dir, d, partial=partial) for d in sorted(drives)],
                         columns=["drive_id", "status", "failed_stage", "error", *CHECK_COLUMNS,
                                  *HEADLINE_COLUMNS, *(f"validation_{k}" for k in VALIDATION_KEYS)])
    if (frame["status"] == "ok").all():
        frame = frame.drop(columns=["failed_stage", "error"])
    val_cols = [c for c in frame.columns if c.startswith("validation_")]
    if frame[val_cols].isna().all().all():
        frame = frame.drop(columns=val_cols)
    return frame


#: study/prediction.csv: one row per drive and model with the numbers of its prediction.json
PREDICTION_ROW_KEYS = ("ok", "path_rmse_m", "path_rmse_pct", "final_position_error_m", "final_position_error_pct",
                       "distance_error_pct", "speed_rmse_mps", "distance_m", "in_sample")


def build_prediction_table(results_dir: str | Path, drives: Sequence[str], *, partial: bool = False) -> pd.DataFrame:
    """``study/prediction.csv``: per drive and model the errors of its prediction, ``fitted_on``
    (drive ids joined by ``;``) and ``message``. A missing prediction.json is an error unless ``partial``
    (then the drive has no rows)."""
    rows = []
    for d in sorted(drives):
        pred = _read(Path(results_dir) / d / "prediction.json", drive=d, required=not partial)
        for model, e in (pred or {}).items():
            if not isinstance(e, dict):
                continue
            row = {"drive_id": d, "model": model}
            row.update({k: e.get(k) for k in PREDICTION_ROW_KEYS})
            row["fitted_on"] = ";".join(map(str, e.get("fitted_on") or []))
            row["message"] = e.get("message") or ""
            rows.append(row)
    return pd.DataFrame(rows, columns=["drive_id", "model", *PREDICTION_ROW_KEYS, "fitted_on", "message"])




def _clean(v):
    """A pandas cell as a plain Python value (NaN -> None)."""
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return None if np.isnan(v) else float(v)
    return v


def _goal_cell(value, goal: float, applies: bool = True) -> tuple[str, bool | None]:
    """A prediction cell: the value and met/missed (``<=`` goal); ``(html, met or None)``."""
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return "<td>—</td>", None
    text = html.escape(format_value(value))
    if not applies:
        return f'<td class="num">{text} <span class="note">straight</span></td>', None
    met = value <= goal
    return (f'<td class="num">{text} <span class="{"ok" if met else "bad"}">{"met" if met else "missed"}</span>'
            "</td>"), met


def prediction_section(table: pd.DataFrame, odometry: dict | None,
                       turning: dict[str, bool | None] | None = None) -> str:
    """The study page's section on prediction: the odometry calibration, then one row per drive with
    the models side by side (path RMSE and final position error in % of the distance against the
    goals), what they were fitted on and whether that includes the drive itself (in sample).

    ``turning``: ``{drive_id: whether it turns}`` (fit.json ``course_change_rad``); the final-error goal
    counts on turning drives only.
    """
    from pipeline.report import GOAL_FINAL_ERROR_PCT, GOAL_PATH_RMSE_PCT, MODEL_ORDER, fitted_on_html

    esc = html.escape
    turning = turning or {}
    parts = ['<section id="prediction"><h2>Prediction from the other drives of each surface</h2>'
             '<p>A validation on drives not fitted: every model is fitted on the <b>other</b> drives of the '
             "robot/surface and predicts the drive from its wheel log and initial pose alone "
             "(study/prediction.csv). The paper model's per-drive numbers in the drives table above are a "
             "goodness of fit.</p>"]
    if odometry:
        from pipeline.surfaces import firmware_lines

        parts.append("<h3>Odometry calibration (study/odometry.json)</h3><ul>"
                     + "".join(f"<li>{esc(line)}</li>" for line in firmware_lines(odometry)) + "</ul>")
    records = [{k: _clean(v) for k, v in r.items()} for r in table.to_dict(orient="records")]
    present = list(dict.fromkeys(r["model"] for r in records))
    models = [m for m in MODEL_ORDER if m in present] + [m for m in present if m not in MODEL_ORDER]
    by_drive: dict[str, dict[str, dict]] = {}
    for r in records:
        by_drive.setdefault(str(r["drive_id"]), {})[r["model"]] = r
    parts.append(f'<p>Goals: path RMSE ≤ {GOAL_PATH_RMSE_PCT:g} % of the distance on every drive, final '
                 f"position error ≤ {GOAL_FINAL_ERROR_PCT:g} % of the distance on turning drives "
                 '(<span class="ok">met</span> / <span class="bad">missed</span>). Rows marked '
                 '<span class="warn">in sample</span>: the surface has no other drive, so the model was fitted '
                 "on the drive itself (a goodness of fit, not counted below).</p>")
    head1 = ('<tr><th rowspan="2">drive</th><th rowspan="2">course</th><th rowspan="2">fitted on</th>'
             + "".join(f'<th colspan="2">{esc(m)}</th>' for m in models) + "</tr>")
    head2 = "<tr>" + "".join("<th>path RMSE [% of distance]</th><th>final error [% of distance]</th>"
                             for _ in models) + "</tr>"
    tally = {m: {"path": [0, 0], "final": [0, 0]} for m in models}
    rows = []
    for d, per_model in by_drive.items():
        turns = turning.get(d)
        in_sample = any(r.get("in_sample") for r in per_model.values())
        fitted = next((r["fitted_on"] for r in per_model.values() if r.get("fitted_on")), "")
        names = [n for n in str(fitted or "").split(";") if n]
        cells = [f"<td><b>{esc(d)}</b></td>",
                 f"<td>{'—' if turns is None else ('turning' if turns else 'straight')}</td>",
                 f"<td>{fitted_on_html(names, in_sample)}</td>"]
        for m in models:
            r = per_model.get(m)
            if r is None:
                cells.append('<td colspan="2">—</td>')
                continue
            if not r.get("ok"):
                cells.append(f'<td colspan="2" class="note" title="{esc(str(r.get("message") or ""), quote=True)}">'
                             f"{esc(str(r.get('message') or 'no prediction'))}</td>")
                continue
            path_html, path_met = _goal_cell(r.get("path_rmse_pct"), GOAL_PATH_RMSE_PCT)
            final_html, final_met = _goal_cell(r.get("final_position_error_pct"), GOAL_FINAL_ERROR_PCT,
                                               applies=turns is not False)
            cells += [path_html, final_html]
            if not r.get("in_sample"):
                for goal, met in (("path", path_met), ("final", final_met)):
                    if met is not None:
                        tally[m][goal][0] += int(met)
                        tally[m][goal][1] += 1
        rows.append(('<tr class="insample">' if in_sample else "<tr>") + "".join(cells) + "</tr>")
    parts.append('<table class="pred study-pred">\n' + head1 + "\n" + head2 + "\n" + "\n".join(rows)
                 + "\n</table>")
    lines = [f"<li><b>{esc(m)}</b>: path RMSE goal met on {t['path'][0]} of {t['path'][1]} drives predicted "
             f"from other drives; final-error goal met on {t['final'][0]} of {t['final'][1]} turning drives</li>"
             for m, t in tally.items() if t["path"][1]]
    if lines:
        parts.append("<ul>" + "".join(lines) + "</ul>")
    parts.append('<p class="note">The errors in metres, the distance and the speed RMSE of every drive and model '
                 "are in study/prediction.csv and on each drive's page.</p></section>\n")
    return "".join(parts)


def study_figure(summary: pd.DataFrame) -> bytes:
    """PNG: per drive, the wheel-vs-tracked distance difference and the model's speed error, and the
    fitted mean torque, with the paper's values dashed."""
    n = max(len(summary), 1)
    fig = Figure(figsize=(max(8.0, 0.7 * n + 4), 4.5), dpi=120, layout="constrained")
    ax1, ax2 = fig.subplots(1, 2, width_ratios=[2, 1])
    x = np.arange(len(summary))
    ids = summary["drive_id"].tolist()
    w = 0.38
    ax1.bar(x - w / 2, summary["displacement_difference_pct"], w, color="#d62728",
            label="wheels vs tracked distance at the end [%]")
    ax1.bar(x + w / 2, summary["velocity_rel_diff_pct"], w, color="#1f77b4",
            label="goodness of fit: simulated vs tracked speed, RMS/max [%]")
    ax1.axhline(PAPER["displacement_difference_pct"], color="#d62728", ls="--", lw=1,
                label="paper: 6.58 % distance difference")
    ax1.axhline(0, color="k", lw=0.6)
    ax1.set_xticks(x, ids, rotation=30 if n > 2 else 0, ha="right" if n > 2 else "center")
    ax1.set_ylabel("difference [%]")
    ax1.set_title("Slip and model error per drive")
    vals = np.r_[summary["displacement_difference_pct"].to_numpy(float),
                 summary["velocity_rel_diff_pct"].to_numpy(float), PAPER["displacement_difference_pct"], 0.0]
    vals = vals[np.isfinite(vals)]  # the paper's values are always there
    span = vals.max() - vals.min()
    ax1.set_ylim(vals.min() - 0.05 * span, vals.max() + 0.45 * span)  # room for the legend on top
    ax1.legend(fontsize=9, loc="upper left")
    ax1.grid(True, axis="y", alpha=0.3)
    ax2.bar(x, summary["mean_torque_total_Nm"], 0.6, color="#2ca02c",
            label="fitted mean torque, four wheels")
    ax2.axhline(PAPER["mean_torque_total_Nm"], color="k", ls="--", lw=1, label="paper: 0.133 N·m")
    ax2.set_xticks(x, ids, rotation=30 if n > 2 else 0, ha="right" if n > 2 else "center")
    ax2.set_ylabel("effective torque [N·m]")
    ax2.set_title("Fitted effective torque")
    top = np.nanmax(np.r_[summary["mean_torque_total_Nm"].to_numpy(float), PAPER["mean_torque_total_Nm"]])
    bottom = min(0.0, np.nanmin(np.r_[summary["mean_torque_total_Nm"].to_numpy(float), 0.0]))
    ax2.set_ylim(bottom, top * 1.4)
    ax2.legend(fontsize=9, loc="upper left")
    ax2.grid(True, axis="y", alpha=0.3)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def failed_note(summary: pd.DataFrame) -> str:
    """A warning paragraph naming the drives that failed (their pages may be stale: not linked)."""
    bad = summary[summary["status"] != "ok"] if "status" in summary else summary.iloc[:0]
    if bad.empty:
        return ""
    items = "".join(f"<li><b>{html.escape(str(r.drive_id))}</b>: {html.escape(str(r.status))}"
                    + (f" in stage <code>{html.escape(str(r.failed_stage))}</code>"
                       if isinstance(r.failed_stage, str) else "")
                    + f" — {html.escape(str(r.error))}</li>" for r in bad.itertuples())
    return (f'<p class="bad">{len(bad)} of {len(summary)} drives have no current results: their '
            f"pages are not linked (any left from an earlier run would be stale).</p><ul>{items}</ul>\n")


#: the drives table's column groups: (title, [(summary column, label)])
SUMMARY_GROUPS = (
    ("Slip: wheels vs tracked", (("displacement_difference_pct", "distance at the end [%] (paper 6.58)"),
                                 ("velocity_difference_pct", "speed in cruise [%] (paper < 1)"))),
    ("The paper's model fitted to the drive: goodness of fit",
     (("mean_torque_total_Nm", "mean torque, 4 wheels [N·m] (paper 0.133)"),
      ("fit_converged", "converged"), ("residual_rms_mps", "speed residual [m/s]"),
      ("velocity_rel_diff_pct", "speed RMS / max [%]"), ("displacement_rel_diff_pct", "distance at the end [%]"),
      ("position_rmse_m", "position RMSE [m]"), ("max_position_error_m", "largest position error [m]"))),
)
VALIDATION_LABELS = {"track_rmse_px": "track vs true marker (RMS) [px]",
                     "position_rmse_m": "position vs truth (RMS) [m]",
                     "sync_error_s": "clock offset − true offset [s]",
                     "displacement_difference_error_pct": "distance difference − true [percentage points]"}
STUDY_CSS = """
main { max-width: 1200px; }
table.drives, table.study-pred { width: 100%; font-size: 0.84em; }
table.drives td:first-child { white-space: nowrap; }
table.drives td.checks { min-width: 13em; font-size: 0.95em; }
table.drives th, table.study-pred th { vertical-align: bottom; }
th code.key { display: block; font-weight: normal; color: #666; font-size: 0.82em; }
tr.insample td { background: #fffaf0; }
"""


def _header_cell(col: str, label: str) -> str:
    col = html.escape(col, quote=True)
    return f'<th title="{col}">{html.escape(label)}<code class="key">{col}</code></th>'


def _num_cell(v) -> str:
    v = _clean(v)
    cls = ' class="num"' if isinstance(v, (int, float)) and not isinstance(v, bool) else ""
    return f"<td{cls}>{html.escape(format_value(v))}</td>"


def _checks_cell(rec: dict) -> str:
    counts = [(rec.get(f"checks_{s}"), s) for s in ("error", "warning", "info")]
    counts = [(int(n), s) for n, s in counts if _clean(n)]
    if not counts:
        return '<td class="checks note">none</td>'
    cls = {"error": "bad", "warning": "warn", "info": "note"}
    text = " · ".join(f'<span class="{cls[s]}">{n} {s}{"s" if n != 1 else ""}</span>' for n, s in counts)
    names = []           # summary.csv's "name(severity) ...": each name coloured by its severity
    for item in str(rec.get("checks") or "").split():
        name, _, sev = item.rstrip(")").partition("(")
        names.append(f'<br><code class="key {cls.get(sev, "")}" title="{html.escape(sev)}">{html.escape(name)}</code>')
    return f'<td class="checks">{text}{"".join(names)}</td>'


def drives_table(summary: pd.DataFrame) -> str:
    """The drives table: a link to each drive's page, its checks, then its numbers by group, every
    column with its summary.csv name."""
    esc = html.escape
    groups = [(title, [(c, lab) for c, lab in cols if c in summary.columns]) for title, cols in SUMMARY_GROUPS]
    groups = [(t, cols) for t, cols in groups if cols]
    show_status = "status" in summary.columns and (summary["status"] != "ok").any()
    head1 = ('<tr><th rowspan="2">drive</th>' + ('<th rowspan="2">status</th>' if show_status else "")
             + '<th rowspan="2">checks<code class="key">checks</code></th>'
             + "".join(f'<th colspan="{len(cols)}">{esc(t)}</th>' for t, cols in groups) + "</tr>")
    head2 = "<tr>" + "".join(_header_cell(c, lab) for _, cols in groups for c, lab in cols) + "</tr>"
    rows = []
    for rec in summary.to_dict(orient="records"):
        d = str(rec["drive_id"])
        ok = rec.get("status", "ok") == "ok"
        link = (f'<a href="../{esc(d, quote=True)}/report.html">{esc(d)}</a>' if ok
                else f'<span class="bad">{esc(d)}</span>')
        cells = [f"<td>{link}</td>"]
        if show_status:
            cells.append(f'<td class="{"" if ok else "bad"}">{esc(str(rec.get("status")))}</td>')
        cells.append(_checks_cell(rec) if ok else "<td>—</td>")
        cells += [_num_cell(rec.get(c)) for _, cols in groups for c, _ in cols]
        rows.append("<tr>" + "".join(cells) + "</tr>")
    table = '<table class="drives">\n' + head1 + "\n" + head2 + "\n" + "\n".join(rows) + "\n</table>"
    val_cols = [c for c in summary.columns if c.startswith("validation_")]
    if val_cols:
        vhead = "<tr><th>drive</th>" + "".join(
            _header_cell(c, VALIDATION_LABELS.get(c[len("validation_"):], c)) for c in val_cols) + "</tr>"
        vrows = [f"<tr><td>{esc(str(rec['drive_id']))}</td>" + "".join(_num_cell(rec.get(c)) for c in val_cols)
                 + "</tr>" for rec in summary.to_dict(orient="records")
                 if any(_clean(rec.get(c)) is not None for c in val_cols)]
        table += ("<h3>Against the synthetic truth (validation.json)</h3>"
                  '<table class="drives">\n' + vhead + "\n" + "\n".join(vrows) + "\n</table>")
    return table


def clock_rows(results_dir: str | Path, drives: Sequence[str], surfaces: dict) -> list[dict]:
    """Per drive (sorted), its sync against the clock shift of each slip fit it is in: its robot/surface's
    (``surfaces.json``) and its prediction fold's where the fold fits on it (in sample)
    (:func:`pipeline.models.slip_checks.clock_shift_rows`, each row with its ``drive_id``)."""
    from pipeline.models.slip_checks import clock_shift_rows

    results_dir = Path(results_dir)
    folds = [(p, _read(p, drive="study")) for p in sorted((results_dir / "study" / "folds").glob("*/*/fold*.json"))]
    rows = []
    for d in sorted(drives):
        sync = _read(results_dir / d / "sync.json", drive=d, required=False)
        if sync is None:
            continue
        fits = [(f"surface fit {key}", "study/surfaces.json", entry) for key, entry in surfaces.items()]
        fits += [(f"prediction fold {f.get('fold')}" + (" (in sample)" if f.get("in_sample") else ""),
                  p.relative_to(results_dir).as_posix(), f) for p, f in folds if d in (f.get("fitted_on") or [])
                 and d in (f.get("held_out") or [])]
        rows += [dict(r, drive_id=d) for r in clock_shift_rows(d, sync, fits)]
    return rows


def clock_section(rows: Sequence[dict]) -> str:
    """The study page's section on the drives' clocks (:func:`clock_rows`)."""
    from pipeline.report_tables import clock_shift_table

    if not rows:
        return ""
    n_warn = sum(r["verdict"] == "clock_shift_disagrees" for r in rows)
    return ('<section id="clocks"><h2>Clocks: each drive\'s sync and the slip fit\'s clock shift</h2>'
            '<p>The slip model fitted across the drives of a surface compares its path with the track at '
            "t + clock_shift_s, a Gaussian prior of the sync's uncertainty (sync.json uncertainty_s) keeping the "
            "shift near 0; beyond 3 uncertainties (or at the fit's bound) the fit warns "
            "<code>clock_shift_disagrees</code>: the sync and the wheels disagree. Rows: the fit of the drive's "
            "robot/surface (study/surfaces.json) and, where the drive's prediction fold fits on the drive "
            "itself (in sample), that fold.</p>"
            + (f'<p class="warn">{n_warn} fit(s) warn clock_shift_disagrees.</p>' if n_warn else "")
            + clock_shift_table(rows) + "</section>\n")


def build_study_html(summary: pd.DataFrame, figure_png: bytes, prediction_html: str = "",
                     clock_html: str = "") -> str:
    """The study page: the drives table with a link per drive, the figure, the prediction section and
    the drives' clocks (:func:`clock_section`)."""
    return ('<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
            '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
            f"<title>slipstudy — study of {len(summary)} drives</title>\n<style>{CSS}{STUDY_CSS}</style>\n"
            "</head>\n<body>\n"
            f"<header><h1>slipstudy: {len(summary)} drives</h1>"
            "<p>Slip between wheels and tracked body, fitted effective torque, RK4 model vs measurement, "
            "prediction of each drive from the others</p>"
            "</header>\n<main>\n"
            '<nav><a href="#drives">Drives</a> <a href="#across">Across drives</a> '
            '<a href="#prediction">Prediction</a>' + (' <a href="#clocks">Clocks</a>' if clock_html else "")
            + "</nav>\n"
            '<section id="drives"><h2>Drives</h2><p class="note">Each drive id links to its report; the numbers '
            "are those of study/summary.csv (column names in grey); it also holds the per-wheel mean torque "
            "(mean_torque_Nm) and the model's speed RMSE (velocity_rmse_mps).</p>\n"
            f"{failed_note(summary)}"
            f"{drives_table(summary)}\n</section>\n"
            f'<section id="across"><h2>Across drives</h2><figure><img src="{png_data_uri(figure_png)}" '
            'alt="per-drive slip, model error and fitted torque"><figcaption>Left: distance difference '
            "wheels vs tracked at the end of each drive (red) and the model's speed error (blue); right: "
            "the fitted mean effective torque. Dashed: the paper's values.</figcaption></figure></section>\n"
            f"{prediction_html}{clock_html}"
            "</main>\n</body>\n</html>\n")


def turning_drives(results_dir: str | Path, drives: Sequence[str]) -> dict[str, bool | None]:
    """``{drive_id: whether it turns}`` from each drive's fit.json (None where unknown)."""
    from pipeline.report import turns

    out = {}
    for d in drives:
        fit = _read(Path(results_dir) / d / "fit.json", drive=d, required=False)
        out[d] = turns(fit) if fit else None
    return out


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--results-dir", required=True)
    parser.add_argument("--out-summary", required=True)
    parser.add_argument("--out-report", required=True)
    parser.add_argument("--drives", nargs="*", default=[])
    parser.add_argument("--out-prediction", help="study/prediction.csv")
    parser.add_argument("--odometry", help="study/odometry.json (firmware settings on the page)")
    parser.add_argument("--surfaces", help="study/surfaces.json (the slip fits' clock shifts on the page)")
    parser.add_argument("--partial", action="store_true",
                        help="after a failed run: mark drives with a failed stage or missing "
                             "results instead of refusing (the workflow's onerror handler)")
    args = parser.parse_args(argv)
    if not args.drives:
        raise PipelineError("no drives given (expected --drives <id> ...)", drive=args.drive)
    summary = build_summary(args.results_dir, args.drives, partial=args.partial)
    # the prediction table is required when it is asked for (the workflow's study rule)
    # after a failed run, a failed drive's prediction.json may be left from an earlier run: not shown
    ok_drives = [d for d in args.drives if d in set(summary.loc[summary["status"] == "ok", "drive_id"])]
    predictions = build_prediction_table(args.results_dir, ok_drives if args.partial else args.drives,
                                         partial=args.partial or not args.out_prediction)
    odometry = _read(Path(args.odometry), drive="study", required=not args.partial) if args.odometry else None
    surfaces = _read(Path(args.surfaces), drive="study", required=not args.partial) if args.surfaces else None
    page = build_study_html(summary, study_figure(summary),
                            prediction_section(predictions, odometry, turning_drives(args.results_dir, args.drives)),
                            clock_section(clock_rows(args.results_dir, ok_drives, surfaces)) if surfaces else "")
    write_csv(args.out_summary, summary)
    if args.out_prediction:
        write_csv(args.out_prediction, predictions)
    with atomic_path(args.out_report) as tmp:
        tmp.write_text(page, encoding="utf-8")


if __name__ == "__main__":
    run_stage(main, stage="study")
