"""Calibrated, smoothed marker trajectory on the log clock (trajectory.csv).

``track_to_world`` maps the visible frames of ``track.csv`` to metres (``pipeline.calibration``);
``smooth_trajectory`` smooths them with a Savitzky–Golay filter and differentiates:

* the window is ``savgol_window_s`` seconds (an odd number of samples, at least
  ``polyorder + 2``), the polynomial order ``savgol_polyorder``; position, velocity and
  acceleration come from the same local polynomial fits (``scipy.signal.savgol_filter`` with
  ``deriv=0, 1, 2``), which at the ends of a segment are fitted to the segment's first/last
  window (``mode="interp"``), not padded;
* lost frames are gaps. The visible frames are split into *segments* at gaps longer than
  ``max_gap_s``; each segment is smoothed on its own. Inside a segment, short gaps are bridged
  by linear interpolation **for the filter only**: the output has rows at visible frames only,
  never at invented ones;
* ``v_mps`` is the speed ``|(vx, vy)|``; ``a_mps2`` the tangential acceleration
  ``(v . a) / |v|`` (0 where the speed is below 1 mm/s, where the direction is undefined);
* stamps in bursts (a motion-capture bridge delivering a stall's poses within microseconds)
  are left out of the fits but the last of each burst, and in a segment with bursts, samples
  far off the smoothed path (the catch-up) are dropped and the fit repeated
  (:func:`burst_members`, :func:`_smooth_channels`); a segment shorter than the window gets
  the speed of a straight line through it and no acceleration (``a_mps2`` empty: not
  measurable);
* ``s_m`` is the path length on the *smoothed* positions (so tracking jitter, above all at
  rest, adds next to no length); across a gap between segments the straight chord between
  the segment ends is added (the least distance the marker travelled).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pandas as pd

from pipeline.cli import run_stage, stage_parser
from pipeline.config import params_from_section
from pipeline.errors import PipelineError

log = logging.getLogger("slipstudy.trajectory")

TRAJECTORY_COLUMNS = ["t_s", "x_m", "y_m", "s_m", "v_mps", "a_mps2"]
# where the motion source measures the heading (a fiducial tag, motion capture)
YAW_COLUMNS = ["yaw_rad", "omega_rads"]
_REST_SPEED_MPS = 1e-3


@dataclass(frozen=True)
class TrajectoryParams:
    """Tunables of the smoother (config section ``trajectory:``)."""

    savgol_window_s: float = 0.25
    savgol_polyorder: int = 3
    max_gap_s: float = 0.2

    @classmethod
    def from_config(cls, section: dict | None) -> "TrajectoryParams":
        return params_from_section(cls, section)


def track_to_world(track: pd.DataFrame, calibration) -> pd.DataFrame:
    """Visible frames of a track in world metres.

    Parameters
    ----------
    track : DataFrame
        ``track.csv``: ``frame, t_video_s, u_px, v_px, score, lost``.
    calibration : pipeline.calibration.Calibration

    Returns
    -------
    DataFrame
        ``t_video_s, x_m, y_m`` (plus ``frame``), one row per visible frame, time-ordered.
    """
    for col in ("t_video_s", "u_px", "v_px", "lost"):
        if col not in track.columns:
            raise PipelineError(f"missing column (expected frame, t_video_s, u_px, v_px, "
                                f"score, lost)", key=col)
    lost = track["lost"].astype(str).str.lower().isin(["true", "1"])
    ok = ~lost & track["u_px"].notna() & track["v_px"].notna()
    vis = track.loc[ok].sort_values("t_video_s")
    x, y = calibration.image_to_world(vis["u_px"].to_numpy(float), vis["v_px"].to_numpy(float))
    out = pd.DataFrame({"t_video_s": vis["t_video_s"].to_numpy(float), "x_m": x, "y_m": y})
    if "frame" in vis.columns:
        out.insert(0, "frame", vis["frame"].to_numpy(int))
    return out.reset_index(drop=True)


def _odd_window(n: int, polyorder: int, n_avail: int) -> int:
    n = max(n, polyorder + 2)
    n = min(n, n_avail)
    if n % 2 == 0:
        n -= 1
    return n


def _interp_linear_ends(t_new: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Linear interpolation that continues the end slopes (a grid point just past the last
    sample must not flatten the path there)."""
    out = np.interp(t_new, t, x)
    if len(t) >= 2:
        after = t_new > t[-1]
        out[after] = x[-1] + (t_new[after] - t[-1]) * (x[-1] - x[-2]) / (t[-1] - t[-2])
    return out


BURST_FRACTION = 0.25    # an interval below this share of the median one is a stamp burst


def burst_members(t: np.ndarray) -> np.ndarray:
    """Samples stamped in a burst, all but the last of it (bool mask).

    A motion-capture bridge may deliver several poses within microseconds (bag2 of polimi_omni:
    13 poses spanning 20 mm of travel stamped within 2 ms): their positions are right, but
    their stamps are not their times. A sample whose next one follows within
    ``BURST_FRACTION`` of the median interval is such a member; the last of a burst keeps its
    stamp (the newest pose at delivery). Regular recordings (video frames) have none.
    """
    t = np.asarray(t, dtype=float)
    if t.size < 3:
        return np.zeros(t.size, dtype=bool)
    dts = np.diff(t)
    return np.concatenate([dts < BURST_FRACTION * float(np.median(dts)), [False]])


def _smooth_channels(t: np.ndarray, channels: Sequence[np.ndarray], window_s: float,
                     polyorder: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Smooth each channel of one segment; returns (value, rate, second rate) per channel at
    the segment's samples.

    The samples of a stamp burst but its last (:func:`burst_members`) are left out of the fits
    (differentiated, their bunched stamps would turn their spread of positions into speed and
    acceleration spikes); every sample still gets the fitted values at its stamp. A segment
    shorter than the window cannot give an acceleration (NaN there): its speed is that of a
    straight-line fit through its samples, its position the fitted line.
    """
    n = len(t)
    if n == 1:
        z = np.zeros(1)
        return [(c.copy(), z, np.full(1, np.nan)) for c in channels]
    use = ~burst_members(t)
    if use.sum() < 2:
        use[:] = True
    tu = t[use]
    if tu[-1] - tu[0] < window_s:
        # too short for the window: a straight line is all the samples can tell
        out = []
        for c in channels:
            slope, icpt = np.polyfit(tu - tu[0], c[use], 1)
            out.append((icpt + slope * (t - tu[0]), np.full(n, slope), np.full(n, np.nan)))
        return out
    fitted = _savgol_at(t, tu, [c[use] for c in channels], window_s, polyorder)
    # in a segment with bursts, a pose whose stamp is off (the catch-up after a burst) lies off
    # the smooth path: drop those beyond OUTLIER_MADS robust deviations from the fits (the 2-D
    # distance, at most a fifth of the samples), refit once
    dev = np.sqrt(sum((c[use] - f[0][use]) ** 2 for c, f in zip(channels, fitted)))
    scale = 1.4826 * float(np.median(np.abs(dev - np.median(dev))))
    off = dev > max(OUTLIER_MADS * scale, OUTLIER_FLOOR)
    if (use.sum() < n and off.any()
            and (~off).sum() >= max(polyorder + 2, 0.8 * off.size)):
        keep = np.flatnonzero(use)[~off]
        fitted = _savgol_at(t, t[keep], [c[keep] for c in channels], window_s, polyorder)
    return fitted


OUTLIER_MADS = 5.0        # a sample this many robust deviations off the smooth path is dropped
#: (m) ... and never for less than this: a body at rest whose track repeats one position exactly has a
#: robust deviation of 0, and every sample off its fit by float rounding (~1e-14 m) would be an
#: outlier; with most samples so flagged the refit is refused and a real catch-up pose stays (at rest
#: with one pose 5 mm off, 6.4 mm/s of speed where 1e-14 is left with the floor). 1e-9 m is far above
#: rounding and far below any tracking noise (>= 0.1 mm), so it never decides anything else.
OUTLIER_FLOOR = 1e-9


def _savgol_at(t: np.ndarray, tu: np.ndarray, channels: Sequence[np.ndarray], window_s: float,
               polyorder: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Savitzky-Golay fits of the samples ``(tu, channels)`` on a uniform grid, read at ``t``."""
    from scipy.signal import savgol_filter

    dts = np.diff(tu)
    dt = float(np.median(dts))
    # Uniform grid through the segment (bridges short gaps for the filter only).
    n_grid = int(np.ceil((tu[-1] - tu[0]) / dt - 1e-9)) + 1    # the grid covers every sample
    grid_t = tu[0] + np.arange(n_grid) * dt
    m = len(grid_t)
    win = _odd_window(int(round(window_s / dt)) | 1, polyorder, m)
    order = min(polyorder, win - 1)
    out = []
    for c in channels:
        g = _interp_linear_ends(grid_t, tu, c)
        if win < 3:  # two or three samples: finite differences
            res = g, np.gradient(g, dt), np.zeros(m)
        else:
            kw = dict(window_length=win, polyorder=order, delta=dt, mode="interp")
            res = (savgol_filter(g, deriv=0, **kw), savgol_filter(g, deriv=1, **kw),
                   savgol_filter(g, deriv=2, **kw) if order >= 2 else np.zeros(m))
        # back to the samples' own times (jittered or variable-rate timestamps fall between
        # grid points; a burst's members get the values at their stamp)
        out.append(tuple(_interp_linear_ends(t, grid_t, r) if k == 0 else np.interp(t, grid_t, r)
                         for k, r in enumerate(res)))
    return out


def _smooth_segment(t: np.ndarray, x: np.ndarray, y: np.ndarray, window_s: float,
                    polyorder: int) -> tuple[np.ndarray, ...]:
    """Smooth one segment; returns x, y, vx, vy, ax, ay at the segment's samples."""
    (sx, vx, ax), (sy, vy, ay) = _smooth_channels(t, [x, y], window_s, polyorder)
    return sx, sy, vx, vy, ax, ay


def smooth_trajectory(t_s, x_m, y_m, *, window_s: float, polyorder: int,
                      max_gap_s: float | None = None, yaw_rad=None) -> pd.DataFrame:
    """Savitzky–Golay smoothed positions, path length, speed and tangential acceleration.

    Parameters
    ----------
    t_s, x_m, y_m : array_like, shape (n,)
        Visible samples, time-ordered (s, m).
    window_s : float
        Filter window, seconds.
    polyorder : int
        Local polynomial order.
    max_gap_s : float, optional
        Gaps longer than this split the samples into separately smoothed segments; default
        ``window_s``.
    yaw_rad : array_like, shape (n,), optional
        The body's heading (rad) where the motion source measures it; unwrapped and smoothed
        by the same filter (``yaw_rad``, and its rate ``omega_rads``).

    Returns
    -------
    DataFrame
        ``t_s, x_m, y_m, s_m, v_mps, a_mps2`` (+ ``yaw_rad, omega_rads`` with a heading), one
        row per input sample.
    """
    t = np.asarray(t_s, float)
    x = np.asarray(x_m, float)
    y = np.asarray(y_m, float)
    if not (len(t) == len(x) == len(y)):
        raise ValueError("t_s, x_m and y_m must have the same length")
    yaw = None if yaw_rad is None else np.unwrap(np.asarray(yaw_rad, float))
    if yaw is not None and len(yaw) != len(t):
        raise ValueError("yaw_rad must have the length of t_s")
    if len(t) == 0:
        return pd.DataFrame({c: np.zeros(0) for c in
                             TRAJECTORY_COLUMNS + (YAW_COLUMNS if yaw is not None else [])})
    if np.any(np.diff(t) <= 0):
        raise PipelineError("time is not strictly increasing", key="t_video_s")
    max_gap = window_s if max_gap_s is None else max_gap_s
    dts = np.diff(t)
    dt_med = float(np.median(dts)) if len(dts) else 1.0
    cuts = np.flatnonzero(dts > max(max_gap, 1.5 * dt_med)) + 1
    bounds = np.concatenate([[0], cuts, [len(t)]])
    parts = []
    s_prev_end = 0.0
    last_xy = None
    for a, b in zip(bounds[:-1], bounds[1:]):
        sx, sy, vx, vy, ax, ay = _smooth_segment(t[a:b], x[a:b], y[a:b], window_s, polyorder)
        steps = np.hypot(np.diff(sx), np.diff(sy))
        start = s_prev_end + (0.0 if last_xy is None else
                              float(np.hypot(sx[0] - last_xy[0], sy[0] - last_xy[1])))
        s = start + np.concatenate([[0.0], np.cumsum(steps)])
        speed = np.hypot(vx, vy)
        with np.errstate(invalid="ignore", divide="ignore"):
            a_t = np.where(speed > _REST_SPEED_MPS, (vx * ax + vy * ay) / speed, 0.0)
        a_t = np.where(np.isnan(ax) | np.isnan(ay), np.nan, a_t)   # not measurable there
        part = pd.DataFrame({"t_s": t[a:b], "x_m": sx, "y_m": sy, "s_m": s,
                             "v_mps": speed, "a_mps2": a_t})
        if yaw is not None:
            ((syaw, omega, _),) = _smooth_channels(t[a:b], [yaw[a:b]], window_s, polyorder)
            part["yaw_rad"], part["omega_rads"] = syaw, omega
        parts.append(part)
        s_prev_end, last_xy = float(s[-1]), (sx[-1], sy[-1])
    if len(parts) > 1:
        log.info("trajectory: %d segments (gaps longer than %.3f s are not bridged)",
                 len(parts), max_gap)
    return pd.concat(parts, ignore_index=True)


def main(argv: Sequence[str] | None = None) -> None:
    from pipeline.io import read_csv_table, read_json_object, write_csv

    parser = stage_parser(__doc__)
    parser.add_argument("--measured", required=True)
    parser.add_argument("--sync", required=True)
    parser.add_argument("--out-trajectory", required=True)
    parser.add_argument("--out-trajectory-json", help="trajectory.json: path length, peak speed "
                        "and acceleration, and their checks against the robot's limits")
    args = parser.parse_args(argv)
    params = TrajectoryParams.from_config(args.params.get("trajectory"))
    measured = read_csv_table(args.measured, columns=("t_source_s", "x_m", "y_m"),
                              drive=args.drive)
    # offset_s = t_log - t_source (the video's or the motion capture's clock)
    offset = read_json_object(args.sync, drive=args.drive, numbers=("offset_s",))["offset_s"]
    if len(measured) < 2:
        raise PipelineError(f"only {len(measured)} measured samples: the marker was lost in "
                            f"(nearly) all of the drive", drive=args.drive, file=args.measured,
                            key="t_source_s")
    yaw = measured["yaw_rad"].to_numpy(float) if "yaw_rad" in measured.columns else None
    traj = smooth_trajectory(measured["t_source_s"].to_numpy(float) + float(offset),
                             measured["x_m"].to_numpy(float), measured["y_m"].to_numpy(float),
                             window_s=params.savgol_window_s, polyorder=params.savgol_polyorder,
                             max_gap_s=params.max_gap_s, yaw_rad=yaw)
    log.info("trajectory: %d samples, path %.3f m, max speed %.3f m/s", len(traj),
             float(traj["s_m"].iloc[-1]), float(traj["v_mps"].max()))
    columns = TRAJECTORY_COLUMNS + (YAW_COLUMNS if yaw is not None else [])
    write_csv(args.out_trajectory, traj[columns], float_format=None)  # shortest exact repr
    if args.out_trajectory_json:
        from pipeline.checks import CheckParams, checks_json, log_checks
        from pipeline.io import write_json
        from pipeline.motion_checks import trajectory_checks

        summary, found = trajectory_checks(traj["v_mps"], traj["a_mps2"], traj["t_s"],
                                           args.params.get("robot"),
                                           CheckParams.from_config(args.params.get("checks")))
        log_checks(log, found)
        write_json(args.out_trajectory_json,
                   {"samples": len(traj), "path_length_m": float(traj["s_m"].iloc[-1]),
                    "duration_s": float(traj["t_s"].iloc[-1] - traj["t_s"].iloc[0]),
                    **summary, "checks": checks_json(found)})


if __name__ == "__main__":
    run_stage(main, stage="trajectory")
