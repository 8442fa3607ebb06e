"""The log-clock time axis of the figures, readable whatever the clock's origin.

A ROS bag's clock counts seconds since 1970 (1.6e9 s): matplotlib would print the ticks as small
numbers plus an offset "+1.649348e9" in the corner, which no one can read back to a time. Such an
axis keeps its data (absolute log times, so every curve stays aligned) and shows the ticks from a
round origin instead, named in the axis label.
"""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:       # matplotlib only where a figure is drawn (the recording reads the constant)
    from matplotlib.axes import Axes

EPOCH_LIKE_S = 1e5     # log clocks beyond this are shown from a round origin
ORIGIN_STEP_S = 1000.0  # the origin is a multiple of this (round ticks, one origin for a drive)


def log_time_axis(ax: Axes, label: str = "log time t") -> None:
    """Label the x axis (log clock, s); a large clock is shown from a round origin."""
    from matplotlib.ticker import FuncFormatter

    lo = float(ax.get_xlim()[0])
    if abs(lo) < EPOCH_LIKE_S:
        ax.set_xlabel(f"{label} [s]")
        return
    origin = math.floor(lo / ORIGIN_STEP_S) * ORIGIN_STEP_S
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v - origin:g}"))
    ax.set_xlabel(f"{label} − {origin:.0f} s [s]")
