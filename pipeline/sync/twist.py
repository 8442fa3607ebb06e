"""The velocity-vector (body twist) estimator of the clock offset, for motion sources with a
heading (motion capture)."""
from __future__ import annotations

import math

import numpy as np
from scipy.signal import savgol_filter

from pipeline.stats import effective_sample_fraction
from pipeline.sync.params import FINE_STEP_S

VECTOR_GRID_S = 0.01     # grid of the velocity-vector match (s)
COMPONENTS = ("vx", "vy", "omega")
#: a twist component is matched alone when its commanded RMS reaches this (m/s, m/s, rad/s)
COMPONENT_MIN_RMS = {"vx": 0.05, "vy": 0.05, "omega": 0.1}


def vector_offset(t_source_s, x_m, y_m, yaw_rad, t_log_s, vx_cmd, vy_cmd, omega_cmd, *,
                  around_s: float, half_range_s: float = 0.1, window_s: float = 0.25,
                  max_gap_s: float = 0.05, component: str | None = None
                  ) -> tuple[float, float] | None:
    """Offset matching the measured body velocity *vector* with the wheels' commanded one.

    For a motion source with a heading (motion capture): the measured world velocity turned
    into the body frame at the measured yaw, and the measured yaw rate, against the commanded
    ``vx, vy, omega`` of ``commanded.csv`` (one scale for the translation, one for the yaw rate,
    solved linearly at each shift: the match is free of the radius and lever errors). Every
    change of direction or of turning times it, not only the starts, and it needs no slip
    model. Both are smoothed by the same Savitzky-Golay window on a ``VECTOR_GRID_S`` grid;
    grid points within ``window_s`` of a measured gap longer than ``max_gap_s`` are left out.
    The offset is scanned in 1 ms steps over ``around_s +- half_range_s``; the uncertainty is
    the profile-likelihood error with the residuals' autocorrelation counted.

    ``component`` (``"vx"``, ``"vy"`` or ``"omega"``) matches that component of the twist
    alone, with its own scale (:func:`twist_component_offsets`).

    Returns
    -------
    (offset_s, uncertainty_s) or None when the data do not allow it (or the best offset is at
    the edge of the scan).
    """
    t = np.asarray(t_source_s, float)
    if t.size < 20:
        return None
    step = VECTOR_GRID_S
    grid = np.arange(t[0] + window_s, t[-1] - window_s, step)
    if grid.size < 50:
        return None
    ok = np.ones(grid.size, dtype=bool)
    for i in np.flatnonzero(np.diff(t) > max_gap_s):
        ok &= ~((grid > t[i] - window_s) & (grid < t[i + 1] + window_s))
    win = int(round(window_s / step)) | 1

    def smooth(v, deriv=0):
        return savgol_filter(np.interp(grid, t, v), win, 2, deriv=deriv, delta=step)

    yaw = np.unwrap(np.asarray(yaw_rad, float))
    vxw, vyw = smooth(np.asarray(x_m, float), 1), smooth(np.asarray(y_m, float), 1)
    heading = np.interp(grid, t, yaw)
    c, s_ = np.cos(heading), np.sin(heading)
    meas = (c * vxw + s_ * vyw, -s_ * vxw + c * vyw, smooth(yaw, 1))
    tl = np.asarray(t_log_s, float)
    cmd_cols = [np.asarray(a, float) for a in (vx_cmd, vy_cmd, omega_cmd)]

    def solve(o):
        tq = grid + o
        inside = ok & (tq >= tl[0]) & (tq <= tl[-1])
        cm = [savgol_filter(np.interp(tq, tl, a), win, 2) for a in cmd_cols]
        a_xy, m_xy = np.concatenate([cm[0], cm[1]]), np.concatenate([meas[0], meas[1]])
        sel = np.concatenate([inside, inside])
        res = []
        pairs = (((a_xy, m_xy, sel), (cm[2], meas[2], inside)) if component is None else
                 ((cm[COMPONENTS.index(component)], meas[COMPONENTS.index(component)], inside),))
        for a, m, w in pairs:
            den = float(np.dot(a[w], a[w]))
            if den <= 0:
                continue
            res.append(m[w] - (float(np.dot(a[w], m[w])) / den) * a[w])
        r = np.concatenate(res) if res else np.zeros(0)
        return float(np.dot(r, r)), r

    scan = around_s + np.arange(-half_range_s, half_range_s + 0.5 * FINE_STEP_S, FINE_STEP_S)
    cost = np.array([solve(o)[0] for o in scan])
    i = int(np.argmin(cost))
    if not 0 < i < scan.size - 1:
        return None
    c0, c1, c2 = cost[i - 1], cost[i], cost[i + 1]
    denom = c0 - 2 * c1 + c2
    if denom <= 0:
        return None
    o = float(scan[i] + 0.5 * FINE_STEP_S * (c0 - c2) / denom)
    ssr, r = solve(o)
    n_eff = max(4.0, r.size * effective_sample_fraction(r))
    sigma2 = ssr / max(n_eff - 2.0, 1.0)
    curvature = denom / FINE_STEP_S ** 2
    return o, math.sqrt(2.0 * sigma2 / curvature)




def twist_component_offsets(t_source_s, x_m, y_m, yaw_rad, t_log_s, vx_cmd, vy_cmd, omega_cmd, *,
                            around_s: float, half_range_s: float = 0.1) -> dict:
    """Each component of the twist (forward ``vx``, sideways ``vy``, yaw rate ``omega``, body
    frame) matched alone (:func:`vector_offset` with ``component``), for the components the
    drive commands (RMS at least ``COMPONENT_MIN_RMS``).

    The body follows each component of its wheels' motion with its own lag (a mecanum wheel
    rolls forward with its rollers at rest, but moves sideways and turns through its rollers,
    which slip), and every lag puts a curve match early; so the components can disagree by
    more than their errors, and only a component shared by two drives compares their clocks.

    Returns
    -------
    dict
        ``{component: (offset_s, uncertainty_s)}`` for the components matched.
    """
    cmd = {"vx": np.asarray(vx_cmd, float), "vy": np.asarray(vy_cmd, float),
           "omega": np.asarray(omega_cmd, float)}
    out = {}
    for name in COMPONENTS:
        a = cmd[name][np.isfinite(cmd[name])]
        if a.size == 0 or math.sqrt(float(np.mean(a ** 2))) < COMPONENT_MIN_RMS[name]:
            continue
        got = vector_offset(t_source_s, x_m, y_m, yaw_rad, t_log_s, vx_cmd, vy_cmd, omega_cmd,
                            around_s=around_s, half_range_s=half_range_s, component=name)
        if got is not None:
            out[name] = got
    return out
