"""Where a synthetic drive's displacement difference comes from, read off its truth.

``truth/body.csv`` holds the true body motion over the span video and log share: the tracked
marker's path length ``s_track_m``, the commanded one ``s_cmd_m`` (the wheels' travel at the
nominal radius), both speeds and the ``cruise`` flag of the slip stage's definitions. The difference
``s_cmd - s_track`` at the end of the span splits exactly into what it gained before the first
cruise sample (the start-up: wheels spinning up ahead of the body), during cruise, and after the
last cruise sample (braking: negative when the body slides on after the wheels stop).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

WHEELS = ("FL", "FR", "RL", "RR")


def _first_reaching(t_s: np.ndarray, v: np.ndarray, level: float, after_s: float) -> float:
    """First time at or after ``after_s`` at which ``v`` reaches ``level``."""
    i = np.flatnonzero((t_s >= after_s) & (v >= level))
    return float(t_s[i[0]]) if i.size else float("nan")


def slip_decomposition(body: pd.DataFrame, rest_speed_mps: float = 0.02,
                       speed_fraction: float = 0.97) -> dict:
    """Split ``s_cmd - s_track`` of a truth body table into start-up, cruise and braking.

    Parameters
    ----------
    body : DataFrame
        ``truth/body.csv``: ``t_s``, ``s_track_m``, ``s_cmd_m``, ``v_track_mps``, ``v_cmd_mps``,
        ``cruise`` and the per-wheel ``<W>_kappa`` columns.
    rest_speed_mps : float
        Below this commanded speed the robot is at rest (the slip stage's default).
    speed_fraction : float
        The wheels are "at speed" once they reach this fraction of the median commanded cruise
        speed, the body once it reaches this fraction of its own median cruise speed (below the
        commanded one when the wheels slip while cruising).

    Returns
    -------
    dict
        ``start_m``, ``cruise_m``, ``brake_m`` (they sum to ``difference_m``), ``s_track_m``,
        ``difference_pct`` (of ``s_track_m``), ``wheels_at_speed_s`` and ``body_at_speed_s``
        (from the first commanded motion), ``body_stops_s`` (the last time the body moves faster
        than ``rest_speed_mps``, from the first commanded motion) and ``max_abs_kappa``.
    """
    t = body["t_s"].to_numpy(float)
    gap = body["s_cmd_m"].to_numpy(float) - body["s_track_m"].to_numpy(float)
    cruise = body["cruise"].astype(str).str.lower().eq("true").to_numpy() \
        if body["cruise"].dtype == object else body["cruise"].to_numpy(bool)
    if not cruise.any():
        raise ValueError("truth body table has no cruise sample: nothing to split at")
    i0, i1 = np.flatnonzero(cruise)[[0, -1]]
    v_cmd = body["v_cmd_mps"].to_numpy(float)
    v_track = body["v_track_mps"].to_numpy(float)
    moving = np.flatnonzero(v_cmd > rest_speed_mps)
    t_go = float(t[moving[0]])
    kappa = np.abs(body[[f"{w}_kappa" for w in WHEELS]].to_numpy(float))
    s_track = float(body["s_track_m"].iloc[-1])
    return dict(
        start_m=float(gap[i0] - gap[0]), cruise_m=float(gap[i1] - gap[i0]),
        brake_m=float(gap[-1] - gap[i1]), difference_m=float(gap[-1] - gap[0]),
        s_track_m=s_track, difference_pct=float(100.0 * (gap[-1] - gap[0]) / s_track),
        wheels_at_speed_s=_first_reaching(t, v_cmd, speed_fraction * float(np.median(v_cmd[cruise])),
                                          t_go) - t_go,
        body_at_speed_s=_first_reaching(t, v_track, speed_fraction * float(np.median(v_track[cruise])),
                                        t_go) - t_go,
        body_stops_s=float(t[np.flatnonzero(v_track > rest_speed_mps)[-1]]) - t_go,
        max_abs_kappa=float(np.nanmax(kappa)),
    )


def read_decomposition(truth_dir: Path) -> dict:
    """:func:`slip_decomposition` of ``<truth_dir>/body.csv``."""
    return slip_decomposition(pd.read_csv(Path(truth_dir) / "body.csv"))
