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
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from pipeline.cli import run_stage, stage_parser  # noqa: E402
from pipeline.io import partial_prefix  # noqa: E402
# the figures' data (no matplotlib there; the recording and the report import it from there)
from pipeline.figures import MODEL_FIGURES  # noqa: E402
from pipeline.plot_data import (FIGURES, PHASES, REQUIRED_COLUMNS, REQUIRED_FIT_KEYS,  # noqa: E402,F401
                                WHEELS, DriveData, check_fit, dead_reckoning, initial_heading_rad,
                                load_drive_data, phase_segments, read_table, torque_course,
                                wheel_speeds_mps, wheel_tracks, zoom_window)
from pipeline.plot_time import log_time_axis  # noqa: E402
from pipeline.plots_prediction import MODEL_STYLE, fig_prediction, model_paths  # noqa: E402

PHASE_COLOURS = {"rest": "#d9d9d9", "accelerate": "#fdd49e", "cruise": "#c7e9c0", "brake": "#c6dbef"}
WHEEL_COLOURS = {"FL": "#1b9e77", "FR": "#d95f02", "RL": "#7570b3", "RR": "#e7298a"}
C_TRACK, C_CMD, C_SIM = "#222222", "#d62728", "#1f77b4"


@dataclass(frozen=True)
class PlotStyle:
    """How the figures look (sizes in inches, font in points)."""

    width_in: float = 8.0
    height_in: float = 4.5
    dpi: int = 120
    font_pt: float = 11.0
    zoom_margin_s: float = 0.5        # time shown before/after the zoomed phase (Figs. 7, 8)
    wheel_speed_window_s: float = 0.1  # moving-average window of the per-wheel speeds (Figs. 7, 8)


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
    log_time_axis(ax)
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
    log_time_axis(ax)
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
    log_time_axis(ax)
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
        drawer.model_figure = True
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
    log_time_axis(ax)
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
    log_time_axis(ax)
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
    log_time_axis(ax)
    ax.set_ylabel("distance s [m]")
    ax.legend(loc="upper left")
    return fig


def fig_slip_ratio(d: DriveData, style: PlotStyle) -> Figure:
    """Slip ratio over time with the phases shaded behind it."""
    fig, ax = _new_figure(style, f"{d.drive_id}: slip ratio (+ wheels ahead, − body ahead)")
    _shade_phases(ax, phase_segments(d.slip["t_s"], d.slip["phase"]), alpha=0.6, legend=True)
    ax.plot(d.slip["t_s"], d.slip["slip_ratio"], color="k", lw=1.6, label="slip ratio")
    ax.axhline(0.0, color="k", lw=0.6)
    log_time_axis(ax)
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
    log_time_axis(ax)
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
assert {n for n, f in DRAW.items() if getattr(f, "model_figure", False)} == set(MODEL_FIGURES)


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


#: zlib level of the PNGs: Pillow's default 6 takes 44 ms a figure for files 8 % smaller than 3's 27 ms
PNG_COMPRESS_LEVEL = 3


def save_png(fig: Figure, path: str | Path, *, dpi: int, renderers: dict | None = None) -> None:
    """Write ``fig`` as a PNG of ``dpi`` with one draw of the Agg canvas.

    ``Figure.savefig`` draws a figure with a layout engine twice: once without rendering to run the
    constrained layout, then again to render. :meth:`FigureCanvasAgg.print_png` runs the layout at
    the start of its one draw: the same pixels (``tests/test_plots.py``) for about half the CPU.

    ``renderers`` (a dict kept by the caller across figures) shares one Agg renderer between the
    figures of a size: each draw clears it, and the text extents matplotlib caches per renderer
    (tick labels, legend entries) are measured once for all of them. Where matplotlib's canvas no
    longer takes the renderer (its ``_lastKey``), each figure simply gets its own.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig.set_dpi(dpi)
    canvas = FigureCanvasAgg(fig)
    if renderers is not None:
        key = (*fig.bbox.size, fig.dpi)
        if key in renderers:
            canvas.renderer, canvas._lastKey = renderers[key], key
        else:
            renderers[key] = canvas.get_renderer()
    canvas.print_png(path, pil_kwargs={"compress_level": PNG_COMPRESS_LEVEL})


def save_figures(figures: dict[str, Figure], out_dir: str | Path, *, dpi: int) -> list[Path]:
    """Save the figures as ``<name>.png`` in ``out_dir``, all or nothing.

    All PNGs are written into a temporary folder beside ``out_dir`` and only then moved into place
    (each move is an atomic rename on the same file system).
    """
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=partial_prefix(out_dir.name), dir=out_dir.parent))
    try:
        renderers: dict = {}
        for name, fig in figures.items():
            save_png(fig, tmp / f"{name}.png", dpi=dpi, renderers=renderers)
        out_dir.mkdir(exist_ok=True)
        written = []
        for name in figures:
            os.replace(tmp / f"{name}.png", out_dir / f"{name}.png")
            written.append(out_dir / f"{name}.png")
        return written
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


# ----------------------------------------------------------------------------- input checks / CLI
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
