"""The prediction figure of one drive (plots/prediction.png) and the corrected odometry of Fig. 9.

Drawn from ``prediction.csv`` (the drive predicted by each model from its wheel log and initial pose,
parameters fitted on the other drives of its robot/surface) and ``trajectory.csv``; the errors come
from :func:`pipeline.predict.prediction_errors`.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import pandas as pd

if TYPE_CHECKING:
    from matplotlib.figure import Figure

from pipeline.plot_time import log_time_axis

MODEL_STYLE = {"odometry": dict(color="#d62728", ls=":", label="plain odometry"),
               "kinematic": dict(color="#9467bd", ls="-.", label="corrected odometry (kinematic model)"),
               "slip": dict(color="#1f77b4", ls="--", label="slip model")}
C_TRACK = "#222222"


def model_paths(prediction: pd.DataFrame | None) -> dict[str, pd.DataFrame]:
    """``model -> its rows of prediction.csv`` (empty when there is no prediction)."""
    if prediction is None or prediction.empty:
        return {}
    return {str(m): g for m, g in prediction.groupby("model", sort=False)}


def fig_prediction(drive_id: str, trajectory: pd.DataFrame, prediction: pd.DataFrame | None, style) -> Figure:
    """Left: the tracked path and each model's predicted path; right: the distance between them."""
    from matplotlib.figure import Figure

    from pipeline.predict import prediction_errors

    fig = Figure(figsize=(style.width_in, style.height_in), dpi=style.dpi, layout="constrained")
    ax, ax_e = fig.subplots(1, 2, width_ratios=[1.2, 1])
    fig.suptitle(f"{drive_id}: predicted from its wheel log and initial pose\n"
                 "(each model fitted on the other drives of the surface)", fontsize=style.font_pt)
    ax.plot(trajectory["x_m"], trajectory["y_m"], color=C_TRACK, lw=2.8, label="tracked point")
    ax.plot(trajectory["x_m"].iloc[:1], trajectory["y_m"].iloc[:1], "o", color=C_TRACK, ms=6)
    paths = model_paths(prediction)
    errors = prediction_errors(prediction, trajectory) if paths else {}
    for name, path in paths.items():
        st = MODEL_STYLE.get(name, dict(color="#7f7f7f", ls="--", label=name))
        ax.plot(path["x_m"], path["y_m"], color=st["color"], ls=st["ls"], lw=1.8, label=st["label"])
        e = errors[name]
        ax_e.plot(e["t_s"], 1000 * e["error_m"], color=st["color"], ls=st["ls"], lw=1.8, label=st["label"])
    if not paths:
        ax.text(0.5, 0.5, "no model could predict this drive (see prediction.json)", transform=ax.transAxes,
                ha="center")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=style.font_pt - 3)
    log_time_axis(ax_e)
    ax_e.set_ylabel("distance predicted - tracked [mm]")
    ax_e.set_yscale("symlog", linthresh=1.0)
    ax_e.set_ylim(bottom=0.0)          # a distance: no negative decades
    ax_e.grid(True, alpha=0.3)
    ax_e.set_title("prediction error", fontsize=style.font_pt)
    return fig
