"""Body motion commanded by the four wheels: skid-steer and mecanum kinematics.

Body frame: x forward, y left, yaw counter-clockwise. Wheel displacements ``d_k = r_k * angle``
(forward positive, as in ``commanded.csv``). With ``L = (wheelbase + track) / 2`` (the
mecanum ``l + w``, half-distances from the centre along x and y):

* ``skid_steer``: ``vx = mean(d')``, ``vy = 0``, ``omega = (right - left) / track``;
* ``mecanum`` (rollers at 45 degrees in an X, seen from above): ``vx = (FL + FR + RL + RR) / 4``,
  ``vy = (-FL + FR + RL - RR) / 4``, ``omega = (-FL + FR - RL + RR) / (4 L)``
  (the inverse of ``FL = vx - vy - L omega``, ``FR = vx + vy + L omega``,
  ``RL = vx + vy - L omega``, ``RR = vx - vy + L omega``).

The same formulas turn displacement increments into body-frame displacement increments; a
kinematic calibration replaces ``r`` by an effective radius and ``L`` (or the track) by an
effective one.
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
from pipeline.stats import effective_sample_fraction

KINEMATICS = ("skid_steer", "mecanum")


def kinematics_of(robot: Mapping) -> str:
    """The robot's ``kinematics`` (default ``skid_steer``)."""
    return str(robot.get("kinematics", "skid_steer"))


def yaw_lever_m(robot: Mapping) -> float:
    """``L``: for mecanum ``l + w`` = (wheelbase + track) / 2; for skid-steer half the track."""
    if kinematics_of(robot) == "mecanum":
        return 0.5 * (float(robot["wheelbase_m"]) + float(robot["track_m"]))
    return 0.5 * float(robot["track_m"])


def body_from_wheels(fl, fr, rl, rr, *, kinematics: str, lever_m: float):
    """Body-frame ``(vx, vy, omega)`` (or displacement increments) from the four wheels'.

    Parameters
    ----------
    fl, fr, rl, rr : array_like
        Wheel surface speeds (m/s) or displacement increments (m), forward positive.
    kinematics : ``skid_steer`` or ``mecanum``
    lever_m : float
        ``L`` of the module docstring (m): mecanum ``l + w``, skid-steer ``track / 2``.

    Returns
    -------
    (vx, vy, omega) : ndarrays (m/s, m/s, rad/s — or m, m, rad for increments)
    """
    fl, fr, rl, rr = (np.asarray(a, dtype=float) for a in (fl, fr, rl, rr))
    vx = 0.25 * (fl + fr + rl + rr)
    if kinematics == "mecanum":
        vy = 0.25 * (-fl + fr + rl - rr)
        omega = (-fl + fr - rl + rr) / (4.0 * lever_m)
    elif kinematics == "skid_steer":
        vy = np.zeros_like(vx)
        omega = (0.5 * (fr + rr) - 0.5 * (fl + rl)) / (2.0 * lever_m)
    else:
        raise ValueError(f"unknown kinematics {kinematics!r} (expected one of {KINEMATICS})")
    return vx, vy, omega


def wheels_from_body(vx, vy, omega, *, kinematics: str, lever_m: float):
    """Wheel surface speeds ``(FL, FR, RL, RR)`` that command a body velocity (the inverse)."""
    vx, vy, omega = (np.asarray(a, dtype=float) for a in (vx, vy, omega))
    if kinematics == "mecanum":
        return (vx - vy - lever_m * omega, vx + vy + lever_m * omega,
                vx + vy - lever_m * omega, vx - vy + lever_m * omega)
    if kinematics == "skid_steer":
        left, right = vx - lever_m * omega, vx + lever_m * omega
        return left, right, left, right
    raise ValueError(f"unknown kinematics {kinematics!r} (expected one of {KINEMATICS})")


def integrate_body(t_s, dx_b, dy_b, dyaw, *, x0_m=0.0, y0_m=0.0, yaw0_rad=0.0):
    """Dead reckoning: world ``(x, y, yaw)`` from body-frame increments per step.

    Each increment is turned into the world frame at the mid-step heading. Arrays of shape
    (n,), the first increment belongs to the first sample (normally 0).
    """
    dyaw = np.asarray(dyaw, dtype=float)
    yaw = yaw0_rad + np.cumsum(dyaw)
    mid = yaw - 0.5 * dyaw
    c, s = np.cos(mid), np.sin(mid)
    dx_b, dy_b = np.asarray(dx_b, float), np.asarray(dy_b, float)
    x = x0_m + np.cumsum(c * dx_b - s * dy_b)
    y = y0_m + np.cumsum(s * dx_b + c * dy_b)
    return x, y, yaw


# --------------------------------------------------------------------------------------------
# Kinematic calibration against a measured motion with heading (motion capture)




def _ratio_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float, int]:
    """``y = c x`` by least squares; ``c``, its standard error (residuals' autocorrelation
    counted: N_eff independent samples) and N."""
    sxx = float(np.dot(x, x))
    if x.size < 3 or sxx <= 0:
        return float("nan"), float("nan"), int(x.size)
    c = float(np.dot(x, y)) / sxx
    resid = y - c * x
    n_eff = max(2.0, x.size * effective_sample_fraction(resid))
    sigma2 = float(np.dot(resid, resid)) / max(x.size - 1, 1)
    # var(c) = sigma^2 / sxx for independent residuals; N / N_eff times that for correlated
    return c, float(np.sqrt(sigma2 / sxx * x.size / n_eff)), int(x.size)


def calibration_increments(commanded, trajectory, robot: Mapping, *, window_s: float = 0.5,
                           max_gap_s: float = 0.1):
    """Measured and commanded motion over consecutive windows of ``window_s``.

    The commanded body-frame increments of every wheel-log step (nominal radius and ``L``) are
    turned into the world frame at the *measured* heading, so that a window's commanded world
    displacement depends on the radius only; the heading change is compared with the wheels'
    commanded turn. Windows across a gap of the measured motion longer than ``max_gap_s`` are
    left out.

    Returns
    -------
    dict of ndarrays
        ``cmd_xy`` (n, 2) and ``meas_xy`` (n, 2) world displacements (m), ``cmd_yaw`` and
        ``meas_yaw`` (n,) heading changes (rad), ``t_s`` (n,) window starts.
    """
    kind = kinematics_of(robot)
    lever = yaw_lever_m(robot)
    t = commanded["t_s"].to_numpy(float)
    tt = trajectory["t_s"].to_numpy(float)
    yaw_t = trajectory["yaw_rad"].to_numpy(float)
    inc = [np.diff(commanded[f"{w}_m"].to_numpy(float), prepend=commanded[f"{w}_m"].iloc[0])
           for w in ("FL", "FR", "RL", "RR")]
    dx, dy, dyaw = body_from_wheels(*inc, kinematics=kind, lever_m=lever)
    inside = (t >= tt[0]) & (t <= tt[-1])
    yaw_at = np.interp(t, tt, yaw_t)
    c, s = np.cos(yaw_at), np.sin(yaw_at)
    wx, wy = c * dx - s * dy, s * dx + c * dy
    cum = [np.cumsum(np.where(inside, a, 0.0)) for a in (wx, wy, dyaw)]
    edges = np.arange(max(t[0], tt[0]), min(t[-1], tt[-1]), window_s)
    gaps = np.diff(tt)
    big = np.flatnonzero(gaps > max_gap_s)
    rows = []
    for a, b in zip(edges[:-1], edges[1:]):
        if any((tt[i] < b) and (tt[i + 1] > a) for i in big):
            continue
        ia, ib = np.searchsorted(t, [a, b])
        if ib <= ia + 1:
            continue
        cmd = [q[ib - 1] - q[ia - 1 if ia > 0 else 0] for q in cum]
        ma = np.interp([a, b], tt, trajectory["x_m"].to_numpy(float))
        mb = np.interp([a, b], tt, trajectory["y_m"].to_numpy(float))
        my = np.interp([a, b], tt, yaw_t)
        rows.append((a, cmd[0], cmd[1], cmd[2], ma[1] - ma[0], mb[1] - mb[0], my[1] - my[0]))
    arr = np.asarray(rows, dtype=float).reshape(-1, 7)
    return {"t_s": arr[:, 0], "cmd_xy": arr[:, 1:3], "cmd_yaw": arr[:, 3],
            "meas_xy": arr[:, 4:6], "meas_yaw": arr[:, 6]}


def fit_kinematic(commanded, trajectory, robot: Mapping, *, window_s: float = 0.5,
                  min_turn_rad: float = 0.02, min_move_m: float = 0.01) -> dict:
    """Effective wheel radius and yaw lever (mecanum: effective ``l + w``) from a drive with a
    measured heading.

    ``radius_scale`` = measured / commanded world displacement (least squares through 0 over
    the windows that move at least ``min_move_m``), ``yaw_ratio`` = measured / commanded heading
    change (windows turning at least ``min_turn_rad``); then ``r_eff = r * radius_scale`` and
    ``L_eff = L * radius_scale / yaw_ratio`` (the wheels' turn is ``r (...) / (4 L)``).
    Standard errors from the residuals with their autocorrelation; ``L_eff``'s by propagation.
    A drive that does not turn (or does not translate) leaves the quantity it cannot
    identify ``null``.
    """
    inc = calibration_increments(commanded, trajectory, robot, window_s=window_s)
    r_nom = float(robot["wheel_radius_m"])
    lever = yaw_lever_m(robot)
    cmd, meas = inc["cmd_xy"], inc["meas_xy"]
    moving = np.hypot(cmd[:, 0], cmd[:, 1]) >= min_move_m
    k, k_se, n_xy = _ratio_fit(cmd[moving].ravel(), meas[moving].ravel())
    turning = np.abs(inc["cmd_yaw"]) >= min_turn_rad
    q, q_se, n_yaw = _ratio_fit(inc["cmd_yaw"][turning], inc["meas_yaw"][turning])
    out = {"kinematics": kinematics_of(robot), "window_s": window_s,
           "nominal_radius_m": r_nom, "nominal_lever_m": lever,
           "n_windows_translation": int(moving.sum()), "n_windows_rotation": int(turning.sum())}
    ok_k = n_xy >= 10 and np.isfinite(k)
    ok_q = n_yaw >= 10 and np.isfinite(q) and q > 0
    out["effective_radius_m"] = r_nom * k if ok_k else None
    out["effective_radius_m_stderr"] = r_nom * k_se if ok_k else None
    out["yaw_ratio"] = q if ok_q else None
    out["yaw_ratio_stderr"] = q_se if ok_q else None
    if ok_k and ok_q:
        lev = lever * k / q
        out["effective_lever_m"] = lev
        out["effective_lever_m_stderr"] = lev * float(np.hypot(k_se / k, q_se / q))
        out["icr_expansion"] = lev / lever      # yaw factor: effective / nominal lever
        out["icr_expansion_stderr"] = out["effective_lever_m_stderr"] / lever
    else:
        out.update(effective_lever_m=None, effective_lever_m_stderr=None, icr_expansion=None,
                   icr_expansion_stderr=None)
    return out


def odometry_error(commanded, trajectory, robot: Mapping, *, radius_m: float | None = None,
                   lever_m: float | None = None) -> dict:
    """Wheel odometry over the whole drive against the measured motion.

    Dead reckoning from the measured start pose with the wheels alone (radius ``radius_m`` and
    lever ``lever_m``, default nominal): final position error in metres and in % of the
    measured path length (a closed course hides a radius error in it: see ``path_rmse_m``, the
    RMS distance over the whole drive), and the final heading error.
    """
    kind = kinematics_of(robot)
    r_nom = float(robot["wheel_radius_m"])
    scale = (radius_m / r_nom) if radius_m else 1.0
    lever = lever_m or yaw_lever_m(robot)
    t = commanded["t_s"].to_numpy(float)
    tt = trajectory["t_s"].to_numpy(float)
    sel = (t >= tt[0]) & (t <= tt[-1])
    t = t[sel]
    inc = [scale * np.diff(commanded[f"{w}_m"].to_numpy(float)[sel], prepend=np.nan)
           for w in ("FL", "FR", "RL", "RR")]
    inc = [np.nan_to_num(a) for a in inc]
    dx, dy, dyaw = body_from_wheels(*inc, kinematics=kind, lever_m=lever)
    x0 = float(np.interp(t[0], tt, trajectory["x_m"]))
    y0 = float(np.interp(t[0], tt, trajectory["y_m"]))
    yaw0 = float(np.interp(t[0], tt, trajectory["yaw_rad"]))
    x, y, yaw = integrate_body(t, dx, dy, dyaw, x0_m=x0, y0_m=y0, yaw0_rad=yaw0)
    xe = float(np.interp(t[-1], tt, trajectory["x_m"]))
    ye = float(np.interp(t[-1], tt, trajectory["y_m"]))
    yawe = float(np.interp(t[-1], tt, trajectory["yaw_rad"]))
    s_path = float(np.interp(t[-1], tt, trajectory["s_m"]) - np.interp(t[0], tt, trajectory["s_m"]))
    err = float(np.hypot(x[-1] - xe, y[-1] - ye))
    xm = np.interp(tt, t, x)
    ym = np.interp(tt, t, y)
    inside = (tt >= t[0]) & (tt <= t[-1])
    rmse = float(np.sqrt(np.mean((xm - trajectory["x_m"].to_numpy(float))[inside] ** 2
                                 + (ym - trajectory["y_m"].to_numpy(float))[inside] ** 2)))
    return {"radius_m": r_nom * scale, "lever_m": lever, "final_position_error_m": err,
            "path_rmse_m": rmse,
            "path_length_m": s_path, "final_position_error_pct": 100.0 * err / s_path,
            "final_heading_error_rad": float(yaw[-1] - yawe)}
