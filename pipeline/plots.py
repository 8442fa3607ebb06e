"""Draw the paper's figures for one drive (plots/*.png).

One PNG per figure of :data:`FIGURES` (the keys are the file names the workflow expects, ``PLOTS``
in ``rules/common.smk``). Figures are drawn with matplotlib's object API on the Agg canvas (no pyplot
state, no display), all written into a temporary folder first and then moved into place, so a
failed run leaves no partial set behind.
"""
from __future__ import annotations

import os
import shutil
import textwrap
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from pipeline.cli import run_stage, stage_parser  # noqa: E402
from pipeline.errors import PipelineError  # noqa: E402
from pipeline.io import partial_prefix, read_csv_table, read_json_object  # noqa: E402
from pipeline.plots_prediction import MODEL_STYLE, fig_prediction, model_paths  # noqa: E402

WHEELS = ("FL", "FR", "RL", "RR")
PHASES = ("rest", "accelerate", "cruise", "brake")
PHASE_COLOURS = {"rest": "#d9d9d9", "accelerate": "#fdd49e", "cruise": "#c7e9c0", "brake": "#c6dbef"}
WHEEL_COLOURS = {"FL": "#1b9e77", "FR": "#d95f02", "RL": "#7570b3", "RR": "#e7298a"}
C_TRACK, C_CMD, C_SIM = "#222222", "#d62728", "#1f77b4"

# figure name (file stem) -> caption; the names are exactly PLOTS of rules/common.smk
FIGURES: dict[str, str] = {
    "fig05_distance": "Distance from the wheels vs the tracked point over time (paper Fig. 5)",
    "fig06_velocity": "Velocity from the wheels vs tracked, whole run (paper Fig. 6)",
    "fig07_velocity_first_phase": "Velocity of each wheel vs tracked, first (accelerate) phase (paper Fig. 7)",
    "fig08_velocity_last_phase": "Velocity of each wheel vs tracked, last (brake) phase (paper Fig. 8)",
    "fig09_trajectory": "Trajectory in the plane: tracked point, simulated point and wheel tracks (paper Fig. 9)",
    "fig10_torque": "Fitted effective drive torque course, left and right side, ±1 standard error (paper Fig. 10)",
    "fig11_velocity_sim": "Goodness of fit: velocity tracked vs simulated with the torque fitted to this drive (paper Fig. 11)",
    "fig12_distance_sim": "Goodness of fit: distance tracked vs simulated with the torque fitted to this drive (paper Fig. 12)",
    "slip_ratio": "Slip ratio over time, background shaded by phase",
    "wheel_forces": "Per-wheel longitudinal ground forces of the simulation, with the friction limit",
    "prediction": "The drive predicted from its wheel log and initial pose by each model (parameters fitted "
                  "on the other drives of its robot/surface) against the tracked point, and the distance "
                  "between them over time",
}


@dataclass(frozen=True)
class PlotStyle:
    """How the figures look (sizes in inches, font in points)."""

    width_in: float = 8.0
    height_in: float = 4.5
    dpi: int = 120
    font_pt: float = 11.0
    zoom_margin_s: float = 0.5        # time shown before/after the zoomed phase (Figs. 7, 8)
    wheel_speed_window_s: float = 0.1  # moving-average window of the per-wheel speeds (Figs. 7, 8)


@dataclass(frozen=True)
class DriveData:
    """Everything the figures of one drive are drawn from.

    Attributes
    ----------
    drive_id : str
    trajectory : DataFrame
        trajectory.csv: ``t_s, x_m, y_m, s_m, v_mps, a_mps2``.
    commanded : DataFrame
        commanded.csv: ``t_s, FL_m, FR_m, RL_m, RR_m, s_cmd_m, v_cmd_mps``.
    slip : DataFrame
        slip.csv: ``t_s, s_track_m, s_cmd_m, v_track_mps, v_cmd_mps, slip_ratio, phase``.
    slip_summary : dict
        slip.json.
    fit : dict
        fit.json (``knots_t_s``, ``torque_left_Nm``, ``torque_right_Nm``, their ``*_stderr_Nm``, ...).
    simulation : DataFrame
        simulation.csv: ``t_s, x_m, y_m, beta_rad, ..., s_m, v_mps, Fx_FL_N, ..., Fx_RR_N``.
    prediction : DataFrame, optional
        prediction.csv: ``t_s, model, x_m, y_m, v_mps, yaw_rad`` (Fig. 9's corrected odometry, the
        prediction figure).
    robot : dict
        The robot's config (``wheel_radius_m``, ``weight_N``, ``effective_torque_Nm``,
        ``mu_longitudinal``, ``wheelbase_m``, ``track_m``).
    """

    drive_id: str
    trajectory: pd.DataFrame
    commanded: pd.DataFrame
    slip: pd.DataFrame
    slip_summary: dict
    fit: dict
    simulation: pd.DataFrame | None   # None where the model does not apply (fit.json applies: false)
    robot: dict
    prediction: pd.DataFrame | None = None

    @property
    def model_applies(self) -> bool:
        return self.simulation is not None and self.fit.get("applies", True) is not False


REQUIRED_COLUMNS = {
    "trajectory": ("t_s", "x_m", "y_m", "s_m", "v_mps"),
    "commanded": ("t_s", "FL_m", "FR_m", "RL_m", "RR_m", "s_cmd_m", "v_cmd_mps"),
    "slip": ("t_s", "s_track_m", "s_cmd_m", "v_track_mps", "v_cmd_mps", "slip_ratio", "phase"),
    "simulation": ("t_s", "x_m", "y_m", "beta_rad", "s_m", "v_mps", "Fx_FL_N", "Fx_FR_N", "Fx_RL_N",
                   "Fx_RR_N"),
}
REQUIRED_FIT_KEYS = ("knots_t_s", "torque_left_Nm", "torque_right_Nm", "torque_left_stderr_Nm",
                     "torque_right_stderr_Nm")


# ----------------------------------------------------------------------------- helpers

def phase_segments(t_s: np.ndarray, phase: np.ndarray) -> list[tuple[str, float, float]]:
    """Contiguous runs of one phase as ``(phase, t_start_s, t_end_s)``.

    A segment ends where the next one begins (half-way between the samples), so shaded spans tile
    the time axis without gaps.
    """
    t_s = np.asarray(t_s, float)
    phase = np.asarray(phase).astype(str)
    if len(t_s) == 0:
        return []
    change = np.flatnonzero(phase[1:] != phase[:-1]) + 1
    starts = np.r_[0, change]
    ends = np.r_[change, len(t_s)]
    mids = np.r_[t_s[0], 0.5 * (t_s[1:] + t_s[:-1]), t_s[-1]]
    return [(phase[a], float(mids[a]), float(mids[b])) for a, b in zip(starts, ends)]


def zoom_window(segments: list[tuple[str, float, float]], which: str, *, margin_s: float,
                t_span: tuple[float, float]) -> tuple[float, float, str]:
    """Time window around the first ``accelerate`` (``which='first'``) or last ``brake`` segment.

    Returns ``(t0_s, t1_s, note)``; when the drive has no such phase the first or last quarter of
    the moving time is shown and ``note`` says so.
    """
    wanted = "accelerate" if which == "first" else "brake"
    hits = [s for s in segments if s[0] == wanted]
    if hits:
        _, a, b = hits[0] if which == "first" else hits[-1]
        return max(t_span[0], a - margin_s), min(t_span[1], b + margin_s), wanted
    moving = [s for s in segments if s[0] != "rest"] or segments
    a, b = moving[0][1], moving[-1][2]
    quarter = 0.25 * (b - a)
    if which == "first":
        return a - margin_s, a + quarter, f"no {wanted} phase found: first quarter of the motion"
    return b - quarter, b + margin_s, f"no {wanted} phase found: last quarter of the motion"


def wheel_speeds_mps(commanded: pd.DataFrame, *, window_s: float) -> pd.DataFrame:
    """Per-wheel speed (m/s) as the time derivative of ``FL_m .. RR_m``, lightly smoothed.

    Returns a DataFrame ``t_s, FL_mps, FR_mps, RL_mps, RR_mps``. The moving average spans
    ``window_s`` (at least one sample), which removes the encoder quantisation steps only.
    """
    t = commanded["t_s"].to_numpy(float)
    out = pd.DataFrame({"t_s": t})
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1.0
    n = max(1, int(round(window_s / dt)) | 1)
    for w in WHEELS:
        v = np.gradient(commanded[f"{w}_m"].to_numpy(float), t) if len(t) > 1 else np.zeros_like(t)
        if n > 1:
            v = pd.Series(v).rolling(n, center=True, min_periods=1).mean().to_numpy()
        out[f"{w}_mps"] = v
    return out


def initial_heading_rad(trajectory: pd.DataFrame, fit: dict | None = None,
                        robot: dict | None = None) -> float:
    """Direction of travel at the start of the tracked path (rad, from +x towards +y).

    A mecanum robot need not drive where it faces: its measured yaw (``yaw_rad``) at the start
    when the trajectory has one.

    The fit's initial heading (``fit.json`` ``beta0_rad``) when given, so that the wheels'
    dead reckoning starts where the simulation starts; otherwise from the start to the first point
    at least 10 % of the largest distance from the start away (jitter at rest does not decide it).
    """
    if robot is not None and robot.get("kinematics") == "mecanum" and "yaw_rad" in trajectory:
        return float(trajectory["yaw_rad"].iloc[0])
    if fit is not None and isinstance(fit.get("beta0_rad"), (int, float)):
        return float(fit["beta0_rad"])
    x = trajectory["x_m"].to_numpy(float)
    y = trajectory["y_m"].to_numpy(float)
    d = np.hypot(x - x[0], y - y[0])
    if len(d) < 2 or d.max() <= 0:
        return 0.0
    i = int(np.argmax(d >= 0.1 * d.max()))
    return float(np.arctan2(y[i] - y[0], x[i] - x[0]))


def dead_reckoning(commanded: pd.DataFrame, *, track_m: float, x0_m: float, y0_m: float,
                   heading0_rad: float, t_ref_s: float, robot: dict | None = None) -> pd.DataFrame:
    """Planar path of the robot's centre from the wheel displacements alone (skid-steer odometry).

    Each step advances by the mean of the four wheel increments and turns by
    ``(right - left) / track_m``. The path is placed so that at ``t_ref_s`` (the first tracked
    sample) it sits at ``(x0_m, y0_m)`` heading ``heading0_rad``.

    Returns
    -------
    DataFrame ``t_s, x_m, y_m, heading_rad``, one row per commanded sample. With a mecanum
    ``robot``, the wheels' increments are its body-frame increments
    (:func:`pipeline.kinematics.body_from_wheels`) and ``heading0_rad`` the body's yaw.
    """
    t = commanded["t_s"].to_numpy(float)
    if robot is not None and robot.get("kinematics") == "mecanum":
        from pipeline.kinematics import body_from_wheels, integrate_body, yaw_lever_m

        inc = [np.diff(commanded[f"{w}_m"].to_numpy(float), prepend=commanded[f"{w}_m"].iloc[0])
               for w in WHEELS]
        dx, dy, dyaw = body_from_wheels(*inc, kinematics="mecanum", lever_m=yaw_lever_m(robot))
        x, y, yaw = integrate_body(t, dx, dy, dyaw)
        i = min(int(np.searchsorted(t, t_ref_s)), len(t) - 1)
        rot = heading0_rad - yaw[i]
        c, s_ = np.cos(rot), np.sin(rot)
        xr, yr = c * (x - x[i]) - s_ * (y - y[i]), s_ * (x - x[i]) + c * (y - y[i])
        return pd.DataFrame({"t_s": t, "x_m": xr + x0_m, "y_m": yr + y0_m, "heading_rad": yaw + rot})
    left = 0.5 * (commanded["FL_m"].to_numpy(float) + commanded["RL_m"].to_numpy(float))
    right = 0.5 * (commanded["FR_m"].to_numpy(float) + commanded["RR_m"].to_numpy(float))
    ds = np.diff(0.5 * (left + right), prepend=0.5 * (left[0] + right[0]))
    heading = (right - left) / track_m
    heading = heading - np.interp(t_ref_s, t, heading) + heading0_rad
    mid_heading = np.r_[heading[0], 0.5 * (heading[1:] + heading[:-1])]
    x = np.cumsum(ds * np.cos(mid_heading))
    y = np.cumsum(ds * np.sin(mid_heading))
    x += x0_m - np.interp(t_ref_s, t, x)
    y += y0_m - np.interp(t_ref_s, t, y)
    return pd.DataFrame({"t_s": t, "x_m": x, "y_m": y, "heading_rad": heading})


def wheel_tracks(simulation: pd.DataFrame, *, wheelbase_m: float, track_m: float) -> dict[str, pd.DataFrame]:
    """Ground tracks of the four wheels from the simulated pose (``x_m, y_m, beta_rad``).

    Wheel ``FL`` sits at ``(+wheelbase/2, +track/2)`` in the body frame (x forward, y left).
    Returns ``{wheel: DataFrame[x_m, y_m]}``.
    """
    x = simulation["x_m"].to_numpy(float)
    y = simulation["y_m"].to_numpy(float)
    b = simulation["beta_rad"].to_numpy(float)
    c, s = np.cos(b), np.sin(b)
    offsets = {"FL": (+0.5, +0.5), "FR": (+0.5, -0.5), "RL": (-0.5, +0.5), "RR": (-0.5, -0.5)}
    out = {}
    for w, (fx, fy) in offsets.items():
        dx, dy = fx * wheelbase_m, fy * track_m
        out[w] = pd.DataFrame({"x_m": x + c * dx - s * dy, "y_m": y + s * dx + c * dy})
    return out


def torque_course(fit: dict, t_s: np.ndarray) -> dict[str, np.ndarray]:
    """Fitted torques (N·m) and standard errors at ``t_s``, piecewise linear between the knots."""
    knots = np.asarray(fit["knots_t_s"], float)
    out = {}
    for key in REQUIRED_FIT_KEYS[1:]:
        vals = np.asarray(fit[key], float)
        out[key] = np.interp(t_s, knots, vals)
    return out


# ----------------------------------------------------------------------------- figures

def _new_figure(style: PlotStyle, title: str) -> tuple[Figure, Axes]:
    fig = Figure(figsize=(style.width_in, style.height_in), dpi=style.dpi, layout="constrained")
    ax = fig.add_subplot()
    ax.set_title(title, fontsize=style.font_pt + 1)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _shade_phases(ax: Axes, segments, *, alpha: float = 0.5, legend: bool = False) -> None:
    seen = set()
    for name, a, b in segments:
        label = name if (legend and name not in seen) else None
        seen.add(name)
        ax.axvspan(a, b, color=PHASE_COLOURS.get(name, "#eeeeee"), alpha=alpha, lw=0, label=label,
                   zorder=0)


def fig_distance(d: DriveData, style: PlotStyle) -> Figure:
    """Paper Fig. 5: path from the wheels and of the tracked point against time."""
    pct = d.slip_summary.get("displacement_difference_pct")
    note = f" — wheels {pct:+.2f} % at the end" if isinstance(pct, (int, float)) else ""
    fig, ax = _new_figure(style, f"{d.drive_id}: distance, wheels vs tracked{note}")
    ax.plot(d.slip["t_s"], d.slip["s_cmd_m"], color=C_CMD, lw=2, label="from wheels $s_{cmd}$")
    ax.plot(d.slip["t_s"], d.slip["s_track_m"], color=C_TRACK, lw=2, ls="--",
            label="tracked point $s_{track}$")
    ax.set_xlabel("log time t [s]")
    ax.set_ylabel("distance s [m]")
    ax.legend(loc="upper left")
    return fig


def fig_velocity(d: DriveData, style: PlotStyle) -> Figure:
    """Paper Fig. 6: speed from the wheels and of the tracked point, whole run."""
    pct = d.slip_summary.get("velocity_difference_pct")
    note = f" — cruise {pct:+.2f} %" if isinstance(pct, (int, float)) else ""
    fig, ax = _new_figure(style, f"{d.drive_id}: velocity, wheels vs tracked{note}")
    _shade_phases(ax, phase_segments(d.slip["t_s"], d.slip["phase"]), alpha=0.35, legend=True)
    ax.plot(d.slip["t_s"], d.slip["v_cmd_mps"], color=C_CMD, lw=2, label="from wheels $v_{cmd}$")
    ax.plot(d.slip["t_s"], d.slip["v_track_mps"], color=C_TRACK, lw=2, ls="--",
            label="tracked point $v_{track}$")
    ax.set_xlabel("log time t [s]")
    ax.set_ylabel("velocity v [m/s]")
    ax.legend(loc="lower center", ncols=3, fontsize=style.font_pt - 1)
    return fig


def _fig_velocity_zoom(d: DriveData, style: PlotStyle, which: str) -> Figure:
    segments = phase_segments(d.slip["t_s"], d.slip["phase"])
    t_span = (float(d.slip["t_s"].min()), float(d.slip["t_s"].max()))
    t0, t1, note = zoom_window(segments, which, margin_s=style.zoom_margin_s, t_span=t_span)
    label = "first" if which == "first" else "last"
    fig, ax = _new_figure(style, f"{d.drive_id}: velocity of each wheel, {label} phase: {note}")
    _shade_phases(ax, segments, alpha=0.35)
    speeds = wheel_speeds_mps(d.commanded, window_s=style.wheel_speed_window_s)
    sel = (speeds["t_s"] >= t0) & (speeds["t_s"] <= t1)
    for w, lw in zip(WHEELS, (3.2, 2.4, 1.7, 1.0)):   # decreasing widths: equal wheels stay visible
        ax.plot(speeds["t_s"][sel], speeds[f"{w}_mps"][sel], color=WHEEL_COLOURS[w], lw=lw,
                label=f"wheel {w}")
    sel = (d.slip["t_s"] >= t0) & (d.slip["t_s"] <= t1)
    ax.plot(d.slip["t_s"][sel], d.slip["v_track_mps"][sel], color=C_TRACK, lw=2.2, ls="--",
            label="tracked point")
    ax.set_xlim(t0, t1)
    ax.set_xlabel("log time t [s]")
    ax.set_ylabel("velocity v [m/s]")
    ax.legend(loc="best", ncols=2, fontsize=style.font_pt - 1)
    return fig


def fig_velocity_first(d: DriveData, style: PlotStyle) -> Figure:
    """Paper Fig. 7: per-wheel velocities while accelerating."""
    return _fig_velocity_zoom(d, style, "first")


def fig_velocity_last(d: DriveData, style: PlotStyle) -> Figure:
    """Paper Fig. 8: per-wheel velocities while braking."""
    return _fig_velocity_zoom(d, style, "last")


def fig_trajectory(d: DriveData, style: PlotStyle) -> Figure:
    """Paper Fig. 9: the plane, with the tracked point, the simulated point and the wheel tracks."""
    fig, ax = _new_figure(style, f"{d.drive_id}: trajectory in the plane")
    tracks = wheel_tracks(d.simulation, wheelbase_m=float(d.robot.get("wheelbase_m", 0.305)),
                          track_m=float(d.robot.get("track_m", 0.358))) if d.model_applies else {}
    for w, tr in tracks.items():
        ax.plot(tr["x_m"], tr["y_m"], color=WHEEL_COLOURS[w], lw=1.2, alpha=0.9,
                ls="-" if w.startswith("F") else "--", label=f"wheel {w} (simulated)")
    dr = dead_reckoning(d.commanded, track_m=float(d.robot.get("track_m", 0.358)),
                        x0_m=float(d.trajectory["x_m"].iloc[0]), y0_m=float(d.trajectory["y_m"].iloc[0]),
                        heading0_rad=initial_heading_rad(d.trajectory, d.fit, d.robot),
                        t_ref_s=float(d.trajectory["t_s"].iloc[0]), robot=d.robot)
    t_lo, t_hi = d.trajectory["t_s"].iloc[0], d.trajectory["t_s"].iloc[-1]
    dr = dr[(dr["t_s"] >= t_lo) & (dr["t_s"] <= t_hi)]
    ax.plot(dr["x_m"], dr["y_m"], color=C_CMD, lw=1.5, ls=":", label="from wheels (plain odometry)")
    ax.plot(d.trajectory["x_m"], d.trajectory["y_m"], color=C_TRACK, lw=2.8, label="tracked point")
    corrected = model_paths(d.prediction).get("kinematic")
    if corrected is not None:   # drawn over the tracked point, which it follows closely
        ax.plot(corrected["x_m"], corrected["y_m"], color=MODEL_STYLE["kinematic"]["color"], lw=1.6, ls="-.",
                label="corrected odometry (fitted on the other drives)")
    if d.model_applies:
        ax.plot(d.simulation["x_m"], d.simulation["y_m"], color=C_SIM, lw=1.6, ls="--",
                label="simulated point")
    ax.plot(d.trajectory["x_m"].iloc[:1], d.trajectory["y_m"].iloc[:1], "o", color=C_TRACK, ms=6)
    ax.plot(d.trajectory["x_m"].iloc[-1:], d.trajectory["y_m"].iloc[-1:], "s", color=C_TRACK, ms=6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="best", fontsize=style.font_pt - 2, ncols=2)
    return fig


def fig_not_applicable(d: DriveData, style: PlotStyle, what: str) -> Figure:
    """A figure of the paper's model for a drive it does not apply to: says so, draws nothing."""
    fig, ax = _new_figure(style, f"{d.drive_id}: {what}")
    reason = d.fit.get("reason") or "the paper's model was not fitted to this drive"
    ax.text(0.5, 0.5, "\n".join(textwrap.wrap(f"Not drawn: {reason}", 70)), ha="center",
            va="center", transform=ax.transAxes, fontsize=style.font_pt + 1)
    ax.set_axis_off()
    return fig


def not_applicable(what: str):
    """Decorator: draw :func:`fig_not_applicable` instead where the model does not apply."""
    def wrap(draw):
        def drawer(d: DriveData, style: PlotStyle) -> Figure:
            if not d.model_applies:
                return fig_not_applicable(d, style, what)
            return draw(d, style)
        drawer.__doc__ = draw.__doc__
        return drawer
    return wrap


@not_applicable("fitted effective drive torque")
def fig_torque(d: DriveData, style: PlotStyle) -> Figure:
    """Paper Fig. 10: the fitted effective drive torque per side with a ±1 standard-error band."""
    fit = d.fit
    knots = np.asarray(fit["knots_t_s"], float)
    t0 = float(fit.get("t_start_s", knots.min()))
    t1 = float(fit.get("t_end_s", knots.max()))
    t = np.union1d(np.linspace(min(t0, knots.min()), max(t1, knots.max()), 400), knots)
    course = torque_course(fit, t)
    mean = fit.get("mean_torque_Nm")
    note = f" — mean {mean:.3f} N·m" if isinstance(mean, (int, float)) else ""
    fig, ax = _new_figure(style, f"{d.drive_id}: fitted effective drive torque per wheel{note}")
    same = np.allclose(course["torque_left_Nm"], course["torque_right_Nm"])
    sides = (("left", "#9467bd", "both sides"),) if same else (
        ("left", "#2ca02c", "left side"), ("right", "#9467bd", "right side"))
    for side, colour, label in sides:
        val = course[f"torque_{side}_Nm"]
        err = course[f"torque_{side}_stderr_Nm"]
        ax.fill_between(t, val - err, val + err, color=colour, alpha=0.25, lw=0,
                        label=f"{label} ±1 std. error")
        ax.plot(t, val, color=colour, lw=2, label=label)
        ax.plot(knots, np.asarray(fit[f"torque_{side}_Nm"], float), "o", color=colour, ms=4)
    paper = d.robot.get("effective_torque_Nm")
    if paper is not None:
        # Table 1's effective torque is the robot's total: a quarter of it acts at each wheel.
        ax.axhline(float(paper) / 4, color="k", ls="--", lw=1.2,
                   label=f"paper {float(paper):.3f} N·m / 4 wheels")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("log time t [s]")
    ax.set_ylabel("effective torque per wheel M [N·m]")
    ax.legend(loc="best", ncols=2, fontsize=style.font_pt - 1)
    return fig


@not_applicable("velocity, tracked vs simulated")
def fig_velocity_sim(d: DriveData, style: PlotStyle) -> Figure:
    """Paper Fig. 11: tracked against simulated speed."""
    rms = d.fit.get("residual_rms_mps")
    note = f" — fit residual RMS {rms:.4f} m/s" if isinstance(rms, (int, float)) else ""
    fig, ax = _new_figure(style, f"{d.drive_id}: goodness of fit, velocity tracked vs simulated{note}")
    ax.plot(d.trajectory["t_s"], d.trajectory["v_mps"], color=C_TRACK, lw=2, label="tracked (experiment)")
    ax.plot(d.simulation["t_s"], d.simulation["v_mps"], color=C_SIM, lw=2, ls="--",
            label="simulated (RK4 model)")
    ax.set_xlabel("log time t [s]")
    ax.set_ylabel("velocity v [m/s]")
    ax.legend(loc="lower center")
    return fig


@not_applicable("distance, tracked vs simulated")
def fig_distance_sim(d: DriveData, style: PlotStyle) -> Figure:
    """Paper Fig. 12: tracked against simulated distance."""
    fig, ax = _new_figure(style, f"{d.drive_id}: goodness of fit, distance tracked vs simulated")
    ax.plot(d.trajectory["t_s"], d.trajectory["s_m"], color=C_TRACK, lw=2, label="tracked (experiment)")
    ax.plot(d.simulation["t_s"], d.simulation["s_m"], color=C_SIM, lw=2, ls="--",
            label="simulated (RK4 model)")
    ax.set_xlabel("log time t [s]")
    ax.set_ylabel("distance s [m]")
    ax.legend(loc="upper left")
    return fig


def fig_slip_ratio(d: DriveData, style: PlotStyle) -> Figure:
    """Slip ratio over time with the phases shaded behind it."""
    fig, ax = _new_figure(style, f"{d.drive_id}: slip ratio (+ wheels ahead, − body ahead)")
    _shade_phases(ax, phase_segments(d.slip["t_s"], d.slip["phase"]), alpha=0.6, legend=True)
    ax.plot(d.slip["t_s"], d.slip["slip_ratio"], color="k", lw=1.6, label="slip ratio")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("log time t [s]")
    ax.set_ylabel("slip ratio [–]")
    ax.legend(loc="best", ncols=5, fontsize=style.font_pt - 1)
    return fig


@not_applicable("simulated wheel forces")
def fig_wheel_forces(d: DriveData, style: PlotStyle) -> Figure:
    """Per-wheel longitudinal ground forces of the simulation, with the friction limit μ·G/4."""
    fig, ax = _new_figure(style, f"{d.drive_id}: simulated longitudinal wheel forces")
    for w in WHEELS:
        ax.plot(d.simulation["t_s"], d.simulation[f"Fx_{w}_N"], color=WHEEL_COLOURS[w], lw=1.5,
                label=f"$F_x$ {w}")
    mu, weight = d.robot.get("mu_longitudinal"), d.robot.get("weight_N")
    if mu is not None and weight is not None:
        limit = float(mu) * float(weight) / 4.0
        fmax = float(np.nanmax(np.abs(d.simulation[[f"Fx_{w}_N" for w in WHEELS]].to_numpy())))
        if fmax > 0.3 * limit:  # only when it is in range; else it would flatten the curves
            for sign in (1, -1):
                ax.axhline(sign * limit, color="k", ls="--", lw=1,
                           label=f"friction limit ±μG/4 = {limit:.1f} N" if sign > 0 else None)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("log time t [s]")
    ax.set_ylabel("longitudinal force $F_x$ [N]")
    ax.legend(loc="best", ncols=3, fontsize=style.font_pt - 1)
    return fig


DRAW: dict[str, Callable[[DriveData, PlotStyle], Figure]] = {
    "fig05_distance": fig_distance,
    "fig06_velocity": fig_velocity,
    "fig07_velocity_first_phase": fig_velocity_first,
    "fig08_velocity_last_phase": fig_velocity_last,
    "fig09_trajectory": fig_trajectory,
    "fig10_torque": fig_torque,
    "fig11_velocity_sim": fig_velocity_sim,
    "fig12_distance_sim": fig_distance_sim,
    "slip_ratio": fig_slip_ratio,
    "wheel_forces": fig_wheel_forces,
    "prediction": lambda d, style: fig_prediction(d.drive_id, d.trajectory, d.prediction, style),
}
assert DRAW.keys() == FIGURES.keys()


def _rc(style: PlotStyle) -> dict:
    return {"font.size": style.font_pt, "axes.titlesize": style.font_pt + 1,
            "axes.labelsize": style.font_pt, "xtick.labelsize": style.font_pt,
            "ytick.labelsize": style.font_pt, "legend.fontsize": style.font_pt - 1}


def draw_all(data: DriveData, style: PlotStyle = PlotStyle()) -> dict[str, Figure]:
    """Every figure of :data:`FIGURES`, drawn (not saved)."""
    with matplotlib.rc_context(_rc(style)):
        return {name: DRAW[name](data, style) for name in FIGURES}


def write_plots(data: DriveData, out_dir: str | Path, style: PlotStyle = PlotStyle()) -> list[Path]:
    """Draw every figure and save it as ``out_dir/<name>.png`` (all or nothing)."""
    with matplotlib.rc_context(_rc(style)):
        return save_figures(draw_all(data, style), out_dir, dpi=style.dpi)


def save_figures(figures: dict[str, Figure], out_dir: str | Path, *, dpi: int) -> list[Path]:
    """Save the figures as ``<name>.png`` in ``out_dir``, all or nothing.

    All PNGs are written into a temporary folder beside ``out_dir`` and only then moved into place
    (each move is an atomic rename on the same file system).
    """
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=partial_prefix(out_dir.name), dir=out_dir.parent))
    try:
        for name, fig in figures.items():
            fig.savefig(tmp / f"{name}.png", dpi=dpi, format="png")
        out_dir.mkdir(exist_ok=True)
        written = []
        for name in figures:
            os.replace(tmp / f"{name}.png", out_dir / f"{name}.png")
            written.append(out_dir / f"{name}.png")
        return written
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# ----------------------------------------------------------------------------- input checks / CLI

def read_table(path: str | Path, kind: str, *, drive: str) -> pd.DataFrame:
    """Read a CSV and check the columns the figures need (PipelineError naming the missing one)."""
    frame = read_csv_table(path, columns=REQUIRED_COLUMNS.get(kind, ()), drive=drive)
    if len(frame) < 2:
        raise PipelineError(f"the {kind} table has {len(frame)} rows; at least 2 are needed to draw it",
                            drive=drive, file=path)
    return frame


def check_fit(fit: dict, *, drive: str, path: str | Path) -> None:
    """The torque keys of fit.json, equally long lists of numbers (``null`` = unknown), and the
    optional ``t_start_s`` / ``t_end_s`` numbers (PipelineError naming the key). A fit.json with
    ``applies: false`` (the model does not apply to the robot) needs its ``reason`` only."""
    def number(v) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if fit.get("applies", True) is False:
        if not isinstance(fit.get("reason"), str):
            raise PipelineError("expected a reason why the model does not apply", drive=drive,
                                file=path, key="reason")
        return

    for key in REQUIRED_FIT_KEYS:
        if not isinstance(fit.get(key), list) or not fit[key]:
            raise PipelineError("expected a non-empty list", drive=drive, file=path, key=key)
        if not all(v is None or number(v) for v in fit[key]):
            raise PipelineError("expected a list of numbers", drive=drive, file=path, key=key)
    for key in ("t_start_s", "t_end_s"):
        if key in fit and not number(fit[key]):
            raise PipelineError(f"expected a number, got {fit[key]!r}", drive=drive, file=path, key=key)
    n = len(fit["knots_t_s"])
    for key in REQUIRED_FIT_KEYS[1:]:
        if len(fit[key]) != n:
            raise PipelineError(f"expected {n} values (one per knot of knots_t_s), got {len(fit[key])}",
                                drive=drive, file=path, key=key)


def load_drive_data(*, drive: str, trajectory: str | Path, commanded: str | Path, slip_csv: str | Path,
                    slip_json: str | Path, fit: str | Path, simulation: str | Path | None,
                    robot: dict, prediction: str | Path | None = None) -> DriveData:
    """Read and check the inputs of the figures of one drive."""
    fit_data = read_json_object(fit, drive=drive)
    check_fit(fit_data, drive=drive, path=fit)
    return DriveData(drive_id=drive,
                     trajectory=read_table(trajectory, "trajectory", drive=drive),
                     commanded=read_table(commanded, "commanded", drive=drive),
                     slip=read_table(slip_csv, "slip", drive=drive),
                     slip_summary=read_json_object(slip_json, drive=drive), fit=fit_data,
                     simulation=(read_table(simulation, "simulation", drive=drive)
                                 if simulation is not None else None),
                     robot=dict(robot),
                     prediction=(read_csv_table(prediction, columns=("t_s", "model", "x_m", "y_m"), drive=drive,
                                                text_columns=("model",))
                                 if prediction is not None else None))


def main(argv: Sequence[str] | None = None) -> None:
    parser = stage_parser(__doc__)
    parser.add_argument("--trajectory", required=True)
    parser.add_argument("--commanded", required=True)
    parser.add_argument("--slip-csv", required=True)
    parser.add_argument("--slip-json", required=True)
    parser.add_argument("--fit", required=True)
    parser.add_argument("--simulation", help="absent where the model does not apply")
    parser.add_argument("--prediction", help="prediction.csv (corrected odometry, prediction figure)")
    parser.add_argument("--out-dir", required=True)
    args = parser.parse_args(argv)
    data = load_drive_data(drive=args.drive, trajectory=args.trajectory, commanded=args.commanded,
                           slip_csv=args.slip_csv, slip_json=args.slip_json, fit=args.fit,
                           simulation=args.simulation, robot=args.params.get("robot", {}),
                           prediction=args.prediction)
    write_plots(data, args.out_dir)


if __name__ == "__main__":
    run_stage(main, stage="plots")
