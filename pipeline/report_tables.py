"""Numbers and tables of the HTML reports (drive pages and the study page).

Every number is rounded for reading (:func:`format_value`: 4 significant digits, up to 6 for log-clock
times), every key of a JSON file is shown as it is spelled in the file (users grep for it) beside a
human label (:data:`LABELS`), and lists too long for a cell are folded into a ``<details>`` element
that still holds every value.
"""
from __future__ import annotations

import html
import math
from typing import Any, Iterable, Sequence

# unit of a key, from the suffix of its name (units are in the names)
UNIT_SUFFIXES = (("_pct", "%"), ("_Nm", "N·m"), ("_mps2", "m/s²"), ("_mps", "m/s"), ("_rads", "rad/s"),
                 ("_rad", "rad"), ("_deg", "°"), ("_px", "px"), ("_m", "m"), ("_s", "s"), ("_N", "N"))
#: significant digits of a number in a cell (log-clock times keep two decimals, at most MAX_DIGITS)
SIG_DIGITS = 4
MAX_DIGITS = 6
#: a list longer than this (items) or whose text is longer than LIST_CHARS is folded into <details>
LIST_ITEMS = 8
LIST_CHARS = 90
#: a table of records (phase intervals, sync candidates) with more rows is folded into <details>
RECORD_ROWS = 6
#: the phases of slip.json in time order, and the per-phase figures shown first
PHASES = ("rest", "accelerate", "cruise", "brake")
PHASE_METRICS = ("duration_s", "mean_slip_ratio", "displacement_difference_m")

#: human labels of JSON keys: the full dotted key first, else its last part
LABELS: dict[str, str] = {
    # drive.yaml
    "robot": "robot (config robots:)", "description": "description", "surface": "surface",
    "calibration.image_points": "calibration points in the image", "calibration.world_points":
    "calibration points on the floor", "marker.frame": "frame the marker is clicked in",
    "marker.center_px": "marker centre in that frame", "marker.radius_px": "marker radius in that frame",
    "sync.offset_s": "clock offset given by hand", "camera_matrix": "camera matrix",
    "dist_coeffs": "lens distortion coefficients", "ticks_per_rev": "encoder ticks per revolution",
    "counter_bits": "encoder counter width",
    # track.json
    "frames": "video frames", "visible_frames": "frames with the marker found", "lost_frames":
    "frames with the marker lost", "lost_fraction": "fraction of frames lost", "longest_lost_run_frames":
    "longest run of lost frames", "longest_lost_run_s": "longest run of lost frames (time)",
    "max_step_px": "largest step of the marker between frames", "jumps": "jumps of the marker",
    "lost_reasons": "why frames were lost (frames per reason)", "calibration.kind": "calibration kind",
    "calibration.n_points": "calibration points used", "calibration.residual_px":
    "calibration residual in the image", "calibration.residual_m": "calibration residual on the floor",
    "calibration.scale_rel_uncertainty": "calibration scale, relative uncertainty",
    "point_order_conflicts": "point-order conflicts", "m_per_px_at_marker":
    "floor scale at the marker (m per px)", "marker_diameter_m": "marker diameter on the floor",
    "robot_length_px": "robot length in the image", "focal_px": "focal length", "focal_estimated":
    "focal length estimated", "position_m": "camera position", "reprojection_px": "tag reprojection error",
    "tags": "tags seen", "tags_missing": "tags not seen",
    # sync.json
    "offset_s": "clock offset t_log − t_video", "method": "method", "uncertainty_s": "uncertainty",
    "coarse_offset_s": "coarse offset (cross-correlation)", "correlation": "speed correlation, wheels vs tracked",
    "speed_gain": "speed gain, wheels vs tracked", "slip_accel_coef_s": "slip-on-acceleration coefficient",
    "slip_fit_offset_s": "offset of the slip fit", "slip_fit_uncertainty_s": "uncertainty of the slip fit",
    "onset_offset_s": "offset from the start of motion", "onset_uncertainty_s":
    "uncertainty of the start-of-motion offset", "edge_spread_s": "spread of the start-of-motion edges",
    "catch_up_s": "catch-up time after the wheels start", "warning": "warning", "candidates":
    "offset candidates", "decision": "decision",
    # trajectory.json
    "samples": "samples", "path_length_m": "tracked path length", "duration_s": "duration",
    "max_speed_mps": "top speed", "max_accel_mps2": "largest acceleration", "speed_limit_mps":
    "plausible speed limit", "accel_limit_mps2": "plausible acceleration limit",
    # slip.json
    "displacement_difference_pct": "wheel vs tracked distance at the end",
    "velocity_difference_pct": "wheel vs tracked speed, cruise", "t_start_s": "start (log clock)",
    "t_end_s": "end (log clock)", "span_s": "time span video and log share", "s_track_m":
    "tracked distance", "s_cmd_m": "distance from the wheels", "cruise_speed_gain":
    "speed gain in cruise, wheels vs tracked", "cruise_slip_mean": "mean slip ratio in cruise",
    "cruise_slip_std": "std. of the slip ratio in cruise", "uncertainty": "uncertainty",
    "uncertainty_sources": "uncertainty sources", "sync_uncertainty_s": "clock offset uncertainty",
    "calibration_scale_rel_uncertainty": "calibration scale, relative uncertainty",
    "calibration_scale": "from the calibration scale", "sync": "from the clock offset", "total": "total",
    "phase_intervals": "phases in time order",
    # fit.json
    "knots_t_s": "knot times (log clock)", "torque_left_Nm": "torque at the knots, left",
    "torque_right_Nm": "torque at the knots, right", "torque_left_stderr_Nm": "its standard error, left",
    "torque_right_stderr_Nm": "its standard error, right", "knot_fitted": "knot fitted (not fixed at 0)",
    "sides": "torque sides", "course_change_rad": "course change (5–95 % range)",
    "side_difference_knots_t_s": "knots with a left/right difference", "rolling_resistance":
    "rolling resistance coefficient", "rolling_resistance_fitted": "rolling resistance fitted",
    "rolling_resistance_stderr": "its standard error", "residual_rms_mps": "speed residual (RMS)",
    "yaw_rate_residual_rms_rads": "yaw-rate residual (RMS)", "n_samples": "samples",
    "n_parameters": "parameters", "converged": "fit converged", "mean_torque_Nm":
    "mean effective torque per wheel", "mean_torque_stderr_Nm": "its standard error",
    "mean_torque_total_Nm": "mean effective torque, all four wheels",
    "mean_torque_total_stderr_Nm": "its standard error", "mean_torque_drive_Nm":
    "mean torque over the whole drive", "peak_torque_Nm": "peak torque", "x0_m": "start x", "y0_m":
    "start y", "beta0_rad": "start heading", "vx0_mps": "start speed x", "vy0_mps": "start speed y",
    "omega0_rads": "start yaw rate", "phases": "phases", "optimizer_status": "optimizer status",
    "optimizer_message": "optimizer message", "nfev": "model evaluations", "njev": "Jacobian evaluations",
    "sign_smoothing_effective_mps": "sign smoothing speed", "rk4_step_s": "RK4 step",
    "torque_definition": "torque definition", "mean_torque_definition": "mean torque definition",
    "inputs": "inputs", "commanded_used": "commanded speeds used", "applies": "model applies",
    "reason": "why not",
    # comparison.json
    "velocity_rel_diff_pct": "simulated vs tracked speed (RMS / max)", "displacement_rel_diff_pct":
    "simulated vs tracked distance at the end", "velocity_rmse_mps": "speed RMSE", "position_rmse_m":
    "position RMSE", "max_position_error_m": "largest position error", "displacement_signed_diff_pct":
    "simulated − tracked distance at the end", "s_sim_m": "simulated distance", "v_track_max_mps":
    "tracked top speed",
    # validation.json
    "track_rmse_px": "track vs true marker (RMS)", "sync_error_s": "clock offset − true offset",
    "displacement_difference_error_pct": "distance difference − true (percentage points)",
    "track_max_error_px": "track vs true marker (max)", "track_frames_compared": "frames compared",
    "track_frames_visible": "frames the marker is visible", "track_lost_fraction_visible":
    "visible frames lost", "track_reported_while_hidden": "frames reported while hidden",
    "position_max_error_m": "position vs truth (max)", "position_samples": "samples compared",
    "position_rmse_frame_matched_m": "position vs truth, frame-matched (RMS)",
    "velocity_difference_error_pct": "speed difference − true (percentage points)",
    "track_heading_rmse_deg": "heading vs truth (RMS)", "track_heading_max_error_deg": "heading vs truth (max)",
    "truth": "truth", "estimated": "estimated", "rolling_radius_m": "rolling radius",
    # tracker_comparison.json
    "rmse_px": "pipeline vs Tracker (RMS)", "max_error_px": "pipeline vs Tracker (max)",
    "mean_offset_px": "mean offset", "n_frames": "frames compared", "n_tracker_frames": "Tracker frames",
    "n_lost_on_tracker_frames": "frames lost where Tracker has a point", "n_common_frames": "common frames",
    # prediction.json
    "path_rmse_m": "path RMSE", "path_rmse_pct": "path RMSE, % of distance", "final_position_error_m":
    "final position error", "final_position_error_pct": "final position error, % of distance",
    "distance_error_pct": "distance error", "speed_rmse_mps": "speed RMSE", "distance_m": "distance",
    "fitted_on": "fitted on", "in_sample": "in sample", "initial_yaw_rad": "initial heading",
    "effective_radius_m": "effective wheel radius", "icr_expansion": "ICR expansion (yaw factor)",
    "point_x_m": "marked point x (body)", "point_y_m": "marked point y (body)", "mu": "friction coefficient",
}


def unit_of(key: str) -> str:
    """The unit of a key from its suffix (``velocity_rmse_mps`` -> ``m/s``), or ``''``."""
    for suffix, unit in UNIT_SUFFIXES:
        if key.endswith(suffix):
            return unit
    return ""


def label_of(key: str) -> str:
    """A human label for a (dotted) JSON key: :data:`LABELS`, else the key's words."""
    if key in LABELS:
        return LABELS[key]
    parts = key.split(".")
    if len(parts) > 1:
        return " › ".join(label_of(p) for p in parts)
    words = key
    for suffix, _ in UNIT_SUFFIXES:
        if words.endswith(suffix):
            words = words[: -len(suffix)]
            break
    return words.replace("_", " ")


def format_number(value: float, unit: str = "") -> str:
    """A float rounded for reading: 4 significant digits, two decimals of numbers >= 100, never more
    than :data:`MAX_DIGITS` significant digits; times in seconds from 10 s up (log-clock times, also a
    ROS bag's 1.7e9 s) to the millisecond."""
    if not math.isfinite(value):
        return str(value)
    if unit == "s" and abs(value) >= 10:
        return f"{value:.3f}"
    if value == 0 or abs(value) < 1.0:
        return f"{value:.{SIG_DIGITS}g}"
    digits = min(MAX_DIGITS, max(SIG_DIGITS, int(math.log10(abs(value))) + 3))
    return f"{value:.{digits}g}"


def format_value(value: Any, unit: str = "") -> str:
    """A cell's text: floats rounded (:func:`format_number`, ``unit`` the value's), lists element-wise
    (complete), None as —, booleans as yes/no."""
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return format_number(value, unit)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(format_value(v, unit) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {format_value(v, unit_of(str(k)))}" for k, v in value.items()) + "}"
    return str(value)


def format_pm(value: float, uncertainty: float | None) -> str:
    """``value ± uncertainty``: the uncertainty to 2 significant digits, the value to its decimals."""
    if uncertainty is None or not math.isfinite(uncertainty) or uncertainty <= 0 or not math.isfinite(value):
        return format_value(value)
    decimals = max(0, 1 - int(math.floor(math.log10(uncertainty))))
    return f"{value:.{decimals}f} ± {uncertainty:.{decimals}f}"


def esc(text: Any) -> str:
    return html.escape(str(text), quote=True)


def key_html(key: str) -> str:
    """A JSON key as ``<code class="key">``, spelled exactly as in the file (the page's CSS lets it
    break anywhere, so a long dotted key wraps instead of widening its table)."""
    return f'<code class="key">{esc(key)}</code>'


def is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def list_summary(values: Sequence, unit: str = "") -> str:
    """A one-line summary of a long list: its length and range, or its counts."""
    n = len(values)
    if all(isinstance(v, bool) for v in values):
        yes = sum(values)
        return f"{n} values: {yes} yes, {n - yes} no"
    if all(is_num(v) for v in values):
        lo, hi = min(values), max(values)
        return f"{n} values, {format_value(lo, unit)} … {format_value(hi, unit)}"
    if all(isinstance(v, str) for v in values):
        head = ", ".join(values[:3])
        return f"{n}: {head}{', …' if n > 3 else ''}"
    if all(isinstance(v, (list, tuple)) and v and all(is_num(x) for x in v) for v in values):
        return f"{n} points"
    return f"{n} items"


def cell_html(value: Any, unit: str = "") -> str:
    """The inside of a table cell: the rounded value, a long list folded into ``<details>``."""
    text = format_value(value, unit)
    if isinstance(value, (list, tuple)) and (len(value) > LIST_ITEMS or len(text) > LIST_CHARS):
        return (f'<details><summary>{esc(list_summary(value, unit))}</summary>'
                f'<div class="list">{esc(text)}</div></details>')
    return esc(text)


def html_table(header: Sequence[str], rows: Iterable[Sequence[Any]], *, units: Sequence[str] = (),
               cls: str = "") -> str:
    """An HTML table of values (escaped, rounded with the column's unit of ``units``); numeric cells
    right-aligned."""
    out = [f'<table class="{cls}">' if cls else "<table>",
           "<tr>" + "".join(f"<th>{esc(h)}</th>" for h in header) + "</tr>"]
    for row in rows:
        cells = [f'<td class="num">{cell_html(v, u)}</td>' if is_num(v) else f"<td>{cell_html(v, u)}</td>"
                 for v, u in zip(row, list(units) + [""] * (len(row) - len(units)))]
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def folded(summary: str, body: str, *, open_: bool = False) -> str:
    """``<details>`` around ``body`` (a long table), closed unless ``open_``."""
    return f"<details{' open' if open_ else ''}><summary>{esc(summary)}</summary>\n{body}\n</details>"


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


def is_records(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)


def column_header(key: str) -> str:
    unit = unit_of(key)
    return f"{key} [{unit}]" if unit else key


def records_table(records: list[dict]) -> str:
    """A list of JSON objects (``phase_intervals``) as a table, one column per key."""
    cols: list[str] = []
    for r in records:
        cols += [k for k in r if k not in cols]
    return html_table([column_header(c) for c in cols], [[r.get(c) for c in cols] for r in records],
                      units=[unit_of(c) for c in cols])


def key_value_table(data: dict, *, skip: Iterable[str] = ()) -> str:
    """A ``quantity | key | value | unit`` table of a (flattened) JSON object.

    Values that are lists of objects (e.g. ``phase_intervals``) follow as tables of their own,
    folded when longer than :data:`RECORD_ROWS` rows.
    """
    skip = set(skip)
    rows, extra = [], []
    for k, v in flatten(data):
        if k.split(".")[0] in skip:
            continue
        if is_records(v):
            table = records_table(v)
            title = f"{label_of(k)} ({len(v)} rows)"
            extra.append(f"<h3>{key_html(k)}: {esc(label_of(k))}</h3>\n"
                         + (folded(title, table) if len(v) > RECORD_ROWS else table))
        else:
            u = unit_of(k)
            value = f'<td class="num">{cell_html(v, u)}</td>' if is_num(v) else f"<td>{cell_html(v, u)}</td>"
            rows.append(f"<tr><td>{esc(label_of(k))}</td><td>{key_html(k)}</td>{value}"
                        f"<td>{esc(unit_of(k))}</td></tr>")
    table = ('<table class="kv"><tr><th>quantity</th><th>key</th><th>value</th><th>unit</th></tr>\n'
             + "\n".join(rows) + "\n</table>") if rows else ""
    return table + "\n".join(extra)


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
    return html_table(header, [[r["phase"]] + [r.get(m) for m in metrics] for r in rows],
                      units=[""] + [unit_of(m) for m in metrics])


def knot_table(fit: dict, t0: float | None = None) -> str:
    """The fitted torque at its knots: time (log clock and from the start of motion), whether the
    knot is fitted, left and right torque with standard errors."""
    knots = fit.get("knots_t_s") or []
    cols = [("knot_fitted", "fitted"), ("torque_left_Nm", "left [N·m]"),
            ("torque_left_stderr_Nm", "left std. error [N·m]"), ("torque_right_Nm", "right [N·m]"),
            ("torque_right_stderr_Nm", "right std. error [N·m]")]
    cols = [c for c in cols if c[0] != "knot_fitted" or fit.get("knot_fitted")]
    rows = []
    for i, t in enumerate(knots):
        row = [t] + ([t - t0] if t0 is not None and is_num(t) else [])
        for key, _ in cols:
            vals = fit.get(key) or []
            row.append(vals[i] if i < len(vals) else None)
        rows.append(row)
    head = ["knot t [s]"] + (["from start of motion [s]"] if t0 is not None else []) + [c[1] for c in cols]
    units = ["s"] + (["s"] if t0 is not None else []) + [unit_of(c[0]) for c in cols]
    return html_table(head, rows, units=units)


#: a verdict of :func:`pipeline.models.slip_checks.clock_shift_rows` -> (CSS class, text)
CLOCK_VERDICTS = {"agrees": ("ok", "agrees"), "clock_shift_disagrees": ("warn", "clock_shift_disagrees (warning)"),
                  "none": ("note", "—")}


def format_shift_ms(shift_s: float | None) -> str:
    """A clock shift (s) in ms to a tenth, signed (``-10.1``); — for None."""
    return "—" if shift_s is None else f"{1000.0 * shift_s:+.1f}".replace("-", "−")


def format_sigmas(sigmas: float | None) -> str:
    """A distance in uncertainties to 2 significant digits (``2.6``, ``0.045``); — for None."""
    return "—" if sigmas is None else f"{sigmas:.2g}"


def clock_shift_table(rows: Sequence[dict]) -> str:
    """The sync against the slip fits' clock shifts (rows of
    :func:`pipeline.models.slip_checks.clock_shift_rows`): one line per fit, the shift in ms; with a
    ``drive_id`` in the rows (the study page), a drive column first."""
    by_drive = any("drive_id" in r for r in rows)
    head = (("<tr><th>drive</th>" if by_drive else "<tr>") + "<th>fit (file)</th><th>sync offset ± uncertainty [s]<br>" + key_html("offset_s") + " "
            + key_html("uncertainty_s") + "</th><th>clock shift [ms]<br>" + key_html("clock_shift_s")
            + "</th><th>offset + shift [s]</th><th>shift in sync uncertainties [σ]</th><th>verdict</th></tr>")
    out = ['<table class="clock">', head]
    for r in rows:
        off, sd = r.get("offset_s"), r.get("uncertainty_s")
        sync = (format_pm(off, sd) if is_num(off) and is_num(sd) and sd > 0 else format_value(off)
                + (" (exact)" if is_num(off) and not sd else ""))
        shift, shifted = r.get("clock_shift_s"), r.get("offset_shifted_s")
        # the shifted offset to the sync's decimals (its uncertainty's)
        shifted = (format_pm(shifted, sd).split(" ± ")[0] if is_num(shifted) and is_num(sd) and sd > 0
                   else format_value(shifted, "s"))
        cls, verdict = CLOCK_VERDICTS.get(r.get("verdict"), ("", str(r.get("verdict"))))
        cells = ([f"<td><b>{esc(r.get('drive_id'))}</b></td>"] if by_drive else []) + [
                 f"<td>{esc(r.get('fit'))}<br><code>{esc(r.get('file'))}</code></td>",
                 f'<td class="num">{esc(sync)}</td>',
                 f'<td class="num">{esc(format_shift_ms(shift))}</td>',
                 f'<td class="num">{esc(shifted)}</td>',
                 f'<td class="num">{esc(format_sigmas(r.get("sigmas")))}</td>',
                 f'<td><span class="{cls}">{esc(verdict)}</span>'
                 + (f'<br><span class="note">{esc(r["note"])}</span>' if r.get("note") else "") + "</td>"]
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def envelope_table(rows: Sequence[dict]) -> str:
    """``prediction.json`` ``envelope``: per excitation measure from the wheels the drive's value, the
    maximum of the drives its models were fitted on and the drive reaching it
    (:mod:`pipeline.prediction_envelope`; beyond it, the check prediction_outside_training)."""
    return html_table(["measure", "this drive", "training drives' maximum", "reached by", "unit"],
                      [[r.get("measure"), r.get("drive_value"), r.get("training_max"), r.get("training_drive"),
                        r.get("unit") or "—"] for r in rows])
