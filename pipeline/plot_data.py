"""The data behind one drive's figures, without matplotlib: reading and checking the inputs
(:func:`load_drive_data`) and the series the figures (``pipeline.plots``) and the recording
(``pipeline.recording``) share: phase segments, per-wheel speeds, the wheels' dead reckoning,
wheel tracks, the torque course.

Kept apart from the drawing so that the recording, which draws nothing, starts without importing
matplotlib (0.5-1 s a process).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from pipeline.errors import PipelineError
from pipeline.figures import FIGURES  # noqa: F401  (re-exported)
from pipeline.io import read_csv_table, read_json_object

WHEELS = ("FL", "FR", "RL", "RR")
PHASES = ("rest", "accelerate", "cruise", "brake")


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


# ----------------------------------------------------------------------------- inputs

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
