"""Start-of-motion estimators of the clock offset (see :mod:`pipeline.sync`, step 3)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter
from scipy.optimize import minimize

from pipeline.sync.params import FINE_STEP_S

ONSET_PRE_S = 1.5   # rest before the start of motion that enters the onset fit (s)
RISE_STEP_S = 0.002  # grid step of the acceleration rise time scan (s)


@dataclass(frozen=True)
class Onset:
    """A start of motion found by :func:`motion_onset`.

    ``t_s`` the onset (s, the signal's clock), ``stderr_s`` its standard error, ``rise_s`` the
    time over which the acceleration builds up (0: abrupt), ``accel_mps2`` the acceleration
    reached (m/s^2, along the direction of motion).
    """

    t_s: float
    stderr_s: float
    rise_s: float
    accel_mps2: float


def onset_shape(u_s: np.ndarray, rise_s: float) -> np.ndarray:
    """Displacement per unit acceleration of a start whose acceleration rises linearly from 0
    to its final value over ``rise_s`` (then stays), ``u_s = t - t0`` (0 before the onset).

    ``u^3 / (6 rise)`` while the acceleration builds, then ``(u - rise/2)^2 / 2 + rise^2 / 24``
    (continuous up to the second derivative); ``rise_s = 0`` is the abrupt start ``u^2 / 2``.
    A speed-controlled motor starts so: its torque grows with the speed error until it
    saturates (or the error stops growing), so its acceleration ramps up over a few tens of ms.

    Parameters
    ----------
    u_s : ndarray
        Time since the onset (s); negative values count as 0.
    rise_s : float
        Rise time of the acceleration (s, >= 0).

    Returns
    -------
    ndarray, same shape as ``u_s`` (s^2: multiply by the acceleration to get metres)
    """
    u = np.clip(np.asarray(u_s, dtype=float), 0.0, None)
    if rise_s <= 1e-9:
        return 0.5 * u ** 2
    return np.where(u < rise_s, u ** 3 / (6.0 * rise_s),
                    0.5 * (u - 0.5 * rise_s) ** 2 + rise_s ** 2 / 24.0)


def _onset_costs(ts: np.ndarray, ss: np.ndarray, grid: np.ndarray, rise_s: float):
    """Least-squares cost (and acceleration) of ``c + a * onset_shape(t - t0, rise)`` for
    every ``t0`` of ``grid``; ``c``, ``a`` solved in closed form."""
    B = onset_shape(ts[None, :] - grid[:, None], rise_s)
    Bm = B - B.mean(axis=1, keepdims=True)
    sm = ss - ss.mean()
    sbb = np.einsum("ij,ij->i", Bm, Bm)
    sbs = Bm @ sm
    ok = sbb > 0
    safe = np.where(ok, sbb, 1.0)
    cost = np.where(ok, float(sm @ sm) - sbs ** 2 / safe, float(sm @ sm))
    return cost, np.where(ok, sbs / safe, 0.0)


def motion_onset(t_s: np.ndarray, s_m: np.ndarray, *, reach_m: float, rise_s: float | None = 0.0,
                 max_rise_s: float = 0.08, pre_s: float = ONSET_PRE_S,
                 step_s: float = FINE_STEP_S, detect_s: float = 0.0) -> Onset | None:
    """Time at which a displacement signal at rest starts to move, by a fit of the start.

    The samples from ``pre_s`` before until the first sample ``reach_m`` away from the rest
    level are fitted by ``c + a * onset_shape(t - t0, rise)``: at rest before ``t0``, then an
    acceleration ramping up over ``rise`` to ``a`` (:func:`onset_shape`). ``rise_s = 0`` is the
    abrupt start (``c + a (t - t0)_+^2 / 2``); ``rise_s = None`` fits it too, within
    ``[0, max_rise_s]``. ``t0`` (and the rise) are scanned in ``step_s`` (``RISE_STEP_S``)
    steps with ``c``, ``a`` solved linearly, the best point refined (parabola in ``t0`` for a
    fixed rise; a Nelder-Mead polish of both when the rise is fitted).

    Parameters
    ----------
    t_s : ndarray, shape (n,)
        Increasing times (s).
    s_m : ndarray, shape (n,)
        Displacement along the direction of motion (m), at rest at the start.
    reach_m : float
        Distance from rest that ends the fitted window.
    rise_s, max_rise_s : float
        Fixed rise time of the acceleration (s), or None to fit it up to ``max_rise_s``.
    detect_s : float
        With a noisy signal (a motion-capture yaw), the rest check and the end of the window
        use the running median over this long (s); the fit itself uses the samples as they are.

    Returns
    -------
    Onset or None
        The onset, its standard error from the curvature of the (profiled) cost in ``t0``, the
        rise and the acceleration; None when the signal never moves ``reach_m`` or does not
        rest before the motion.
    """
    t = np.asarray(t_s, dtype=float)
    s = np.asarray(s_m, dtype=float)
    rest = t < t[0] + 0.3
    s_det = running_median(t, s, detect_s)
    s_rest = float(np.median(s[rest])) if rest.sum() >= 3 else float(s[0])
    far = np.nonzero(np.abs(s_det - s_rest) >= reach_m)[0]
    if far.size == 0 or far[0] < 3 or t[far[0]] - t[0] < 0.3:
        return None
    if np.ptp(s_det[rest]) > 0.25 * reach_m:      # not at rest at the start
        return None
    i_end = int(far[0])
    sel = (t >= t[i_end] - pre_s) & (t <= t[i_end])
    ts, ss = t[sel], (s[sel] - s_rest) * np.sign(s[i_end] - s_rest)
    grid = np.arange(ts[0], ts[-1], step_s)
    if grid.size < 3:
        return None
    rises = ([float(rise_s)] if rise_s is not None else
             list(np.arange(0.0, max_rise_s + 0.5 * RISE_STEP_S, RISE_STEP_S)))
    best = None
    for rise in rises:
        costs, _ = _onset_costs(ts, ss, grid, rise)
        j = int(np.argmin(costs))
        if best is None or costs[j] < best[0]:
            best = (float(costs[j]), j, rise, costs)
    c1, i, rise, costs = best
    t0 = float(grid[i])
    if rise_s is None:      # polish (t0, rise) jointly
        def cost_at(q):
            r = min(max(float(q[1]), 0.0), max_rise_s)
            return float(_onset_costs(ts, ss, np.array([q[0]]), r)[0][0])
        res = minimize(cost_at, [t0, rise], method="Nelder-Mead",
                       options=dict(xatol=1e-6, fatol=1e-16,
                                    initial_simplex=[[t0, rise], [t0 + step_s, rise],
                                                     [t0, rise + RISE_STEP_S]]))
        if res.fun <= c1:
            t0, rise, c1 = float(res.x[0]), min(max(float(res.x[1]), 0.0), max_rise_s), res.fun
    else:
        if 0 < i < grid.size - 1:
            c0, c2 = costs[i - 1], costs[i + 1]
            denom = c0 - 2 * costs[i] + c2
            if denom > 0:
                t0 = float(grid[i] + 0.5 * step_s * (c0 - c2) / denom)
    # standard error from the curvature in t0 of the cost profiled over c, a (and the rise)
    def profile(tq: float) -> float:
        if rise_s is not None:
            return float(_onset_costs(ts, ss, np.array([tq]), rise)[0][0])
        return min(float(_onset_costs(ts, ss, np.array([tq]), r)[0][0])
                   for r in np.linspace(max(rise - 4 * RISE_STEP_S, 0.0),
                                        min(rise + 4 * RISE_STEP_S, max_rise_s), 33))
    cm, cc, cp = profile(t0 - step_s), profile(t0), profile(t0 + step_s)
    curv = (cm - 2 * cc + cp) / step_s ** 2
    n_par = 3 if rise_s is not None else 4
    sigma2 = max(cc, 0.0) / max(ts.size - n_par, 1)
    stderr = math.sqrt(2.0 * sigma2 / curv) if curv > 0 else float(pre_s)
    accel = float(_onset_costs(ts, ss, np.array([t0]), rise)[1][0])
    return Onset(t_s=t0, stderr_s=stderr, rise_s=float(rise), accel_mps2=accel)


def along_track(x_m: np.ndarray, y_m: np.ndarray, reach_m: float) -> np.ndarray:
    """Displacement of positions along the direction from the first position to the first one
    ``reach_m`` away (linear in the positions, so noise keeps zero mean; m)."""
    x = np.asarray(x_m, dtype=float)
    y = np.asarray(y_m, dtype=float)
    d = np.hypot(x - x[0], y - y[0])
    far = np.nonzero(d >= reach_m)[0]
    if far.size == 0:
        return d
    j = int(far[0])
    ux, uy = (x[j] - x[0]) / d[j], (y[j] - y[0]) / d[j]
    return (x - x[0]) * ux + (y - y[0]) * uy


def running_median(t_s: np.ndarray, v: np.ndarray, window_s: float) -> np.ndarray:
    """Centred running median of ``v`` (axis 0) over about ``window_s`` (s) of samples (the
    median sample interval sets the count); ``window_s <= 0`` returns ``v``."""
    v = np.asarray(v, dtype=float)
    if window_s <= 0 or v.shape[0] < 3:
        return v
    k = int(round(window_s / float(np.median(np.diff(t_s))))) | 1
    if k < 3:
        return v
    return median_filter(v, size=(k,) + (1,) * (v.ndim - 1), mode="nearest")


def along_path(t_s: np.ndarray, p: np.ndarray, reach_m: float, *, detect_s: float = 0.0
               ) -> np.ndarray:
    """Displacement of the rows of ``p`` (n, k) from their rest (the median of the first
    0.3 s) along the direction to the first row ``reach_m`` away (m; linear in ``p``, so noise
    keeps zero mean). The direction and that first row are taken from the running median over
    ``detect_s`` (:func:`running_median`), so one noisy sample does not set them.

    The rows are any positions in metres: the body's ``(x, y, lever * yaw)``, the four wheels'
    travel divided by 2 (so that a translation or a turn on the spot moves the wheels' and the
    body's signals by the same distance, whichever wheels turn which way).
    """
    p = np.asarray(p, dtype=float)
    t = np.asarray(t_s, dtype=float)
    rest = t < t[0] + 0.3
    p = p - (np.median(p[rest], axis=0) if rest.sum() >= 3 else p[0])
    q = running_median(t, p, detect_s)
    d = np.linalg.norm(q, axis=1)
    far = np.nonzero(d >= DIRECTION_REACH * reach_m)[0]
    if far.size == 0:
        far = np.nonzero(d >= reach_m)[0]
    if far.size == 0:
        return np.linalg.norm(p, axis=1)
    return p @ (q[far[0]] / d[far[0]])


DIRECTION_REACH = 1.0
ONSET_DETECT_S = 0.1   # running median of the body's signal that finds its rest and reach (s)


def onset_offset(t_video_s, x_m, y_m, t_log_s, s_cmd_m, *, reach_body_m: float = 0.04,
                 reach_wheels_m: float = 0.01, max_rise_s: float = 0.08, wheels_m=None,
                 yaw_rad=None, lever_m: float | None = None
                 ) -> tuple[float, float, float] | None:
    """Offset matching the start of motion of the marker (video) with that of the wheels (log).

    The body cannot move before the wheels turn, and once they drive it, it moves: the traction
    force appears with the first wheel slip, whatever the size of the later spin-up. So the two
    onsets (:func:`motion_onset`) are the same instant, ``offset = t0_log - t0_video``.

    The wheels' acceleration builds up over a few tens of ms (the motor's speed controller
    raises its torque with the growing speed error until the limit): their onset is fitted
    with that rise time free (an abrupt-start fit lands about half of it late). The body's
    acceleration follows the wheels' until it reaches what the grip allows: it rises at the
    wheels' rate to its own level ``a_body``, i.e. over ``rise_wheels * min(1, a_body /
    a_wheels)``: a friction-limited body (spin-up) starts almost abruptly, a body that grips
    starts with the wheels' rise. That rise is fixed from the wheels' fit (the noisy positions
    could not resolve it), ``a_body`` from an abrupt fit, updated once.

    A start that turns the robot on the spot leaves the wheels' mean travel (``s_cmd_m``) and
    a marker at the centre at rest. With the body's heading ``yaw_rad``, the wheels' travel
    ``wheels_m`` (n, 4) and ``lever_m`` (the lever of a turn: wheel travel per radian of yaw,
    ``l + w`` of a mecanum robot, half the track of a skid-steer one) the start is that of any
    motion: the wheels' displacement in the four-wheel space (:func:`along_path`) against the
    body's in ``(x, y, lever * yaw)``, found through the running median (the yaw of motion
    capture is noisy). Without all three, the marker's translation against the mean travel.

    Returns
    -------
    (offset_s, stderr_s, t_wheels_s) or None
        The offset, its standard error and the wheels' onset (s, log clock); None when either
        recording does not start at rest or never moves far enough.
    """
    tv = np.asarray(t_video_s, dtype=float)
    tl = np.asarray(t_log_s, dtype=float)
    # the body's heading and the four wheels go together: a marker's translation is matched
    # with the wheels' mean travel, the full motion (turns too) with all four wheels
    turns = (yaw_rad is not None and wheels_m is not None and lever_m is not None
             and np.isfinite(lever_m) and lever_m > 0)
    detect = 0.0
    if turns:
        s_wheels = along_path(tl, 0.5 * dequantise_travel(wheels_m), reach_wheels_m)
        p = np.column_stack([x_m, y_m, lever_m * np.unwrap(np.asarray(yaw_rad, dtype=float))])
        detect = ONSET_DETECT_S
        s_body = along_path(tv, p, reach_body_m, detect_s=detect)
    else:
        s_wheels = np.abs(np.asarray(s_cmd_m, float))
        s_body = along_track(x_m, y_m, reach_body_m)
    wheels = motion_onset(tl, s_wheels, reach_m=reach_wheels_m, rise_s=None,
                          max_rise_s=max_rise_s)
    if wheels is None:
        return None
    body = motion_onset(tv, s_body, reach_m=reach_body_m, rise_s=0.0, detect_s=detect)
    for _ in range(2):
        if body is None:
            return None
        ratio = body.accel_mps2 / wheels.accel_mps2 if wheels.accel_mps2 > 0 else 1.0
        body = motion_onset(tv, s_body, reach_m=reach_body_m, detect_s=detect,
                            rise_s=wheels.rise_s * float(np.clip(ratio, 0.0, 1.0)))
    if body is None:
        return None
    return wheels.t_s - body.t_s, math.hypot(wheels.stderr_s, body.stderr_s), wheels.t_s


def dequantise_travel(w_m: np.ndarray) -> np.ndarray:
    """Wheel travel read from an encoder's integer counts, moved to the middle of its count.

    A count ``k`` means a travel in ``[k q, (k + 1) q)`` (``q`` one count; ``k < 0``
    mirrored), so the counts trail the travel by half a count on average, and a start by the
    time the wheel takes to turn that far: 2.2 mm at 1.5 m/s^2 is 55 ms, the first count, and
    that delays a fitted start by ~10 ms. ``q`` is the smallest step of the series (each
    column); series whose values are not whole multiples of it (not counts) come back as they
    are, and so does a zero count (a wheel at rest has not moved).
    """
    w = np.array(w_m, dtype=float, copy=True)
    cols = w.reshape(w.shape[0], -1)
    for j in range(cols.shape[1]):
        v = cols[:, j] - cols[0, j]
        steps = np.abs(np.diff(v))
        steps = steps[steps > 1e-12]
        if steps.size < 3:
            continue
        q = float(np.min(steps))
        k = v / q
        if np.max(np.abs(k - np.round(k))) > 1e-6:
            continue
        cols[:, j] = cols[0, j] + v + 0.5 * q * np.sign(np.round(k))
    return cols.reshape(w.shape)


ONSET_WINDOW_SCALES = (0.75, 1.5)   # fit windows (reach factors) of the sensitivity check


def onset_window_spread(t_video_s, x_m, y_m, t_log_s, s_cmd_m, *, offset_s: float,
                        reach_body_m: float = 0.04, reach_wheels_m: float = 0.01,
                        **kw) -> float | None:
    """How much the start-of-motion offset depends on its fit windows (s): half the range of
    ``offset_s`` and :func:`onset_offset` with both reaches scaled by ``ONSET_WINDOW_SCALES``.

    The onset model (rest, then an acceleration ramp) is exact only for a start that follows
    it; where the start is of another shape (a speed jump of a fast controller sampled at
    50 Hz, a body that creeps), a longer window moves the fitted onset. The fit's own
    standard error does not see that; this does (None when no scaled window gives an onset).
    """
    found = [offset_s]
    for k in ONSET_WINDOW_SCALES:
        got = onset_offset(t_video_s, x_m, y_m, t_log_s, s_cmd_m, reach_body_m=k * reach_body_m,
                           reach_wheels_m=k * reach_wheels_m, **kw)
        if got is not None:
            found.append(got[0])
    return 0.5 * float(np.ptp(found)) if len(found) > 1 else None


CATCH_UP_FRACTION = 0.9   # the body is "at the wheels' speed" at this share of g |v_cmd|


def catch_up_time(t_video_s: np.ndarray, v_track_mps: np.ndarray, t_log_s: np.ndarray,
                  v_cmd_mps: np.ndarray, *, offset_s: float, t_wheels_onset_s: float,
                  speed_gain: float = 1.0, fraction: float = CATCH_UP_FRACTION) -> float | None:
    """Time from the wheels' start until the body runs at the wheels' speed (s).

    On the clock of ``offset_s`` (``t_log = t_video + offset_s``), the first tracked sample at
    or after ``t_wheels_onset_s`` (log clock) whose speed reaches ``fraction * g * |v_cmd|``
    while ``|v_cmd|`` is at least half its peak (``g = speed_gain``, the constant speed ratio
    of the slip fit, clipped to [0.5, 1.5]). A start-up spin can delay the body's speed curve
    behind the wheels' by at most this long, so it bounds how far the start of motion may lie
    from the slip fit. Measured on the slip fit's clock, which a spin-up puts early by the
    very delay in question, it comes out that much short (a conservative bound).

    Returns
    -------
    float or None
        The time (s, >= 0), or None when the body never catches up inside the overlap.
    """
    tv = np.asarray(t_video_s, dtype=float)
    vt = np.asarray(v_track_mps, dtype=float)
    tl = np.asarray(t_log_s, dtype=float)
    vc = np.abs(np.asarray(v_cmd_mps, dtype=float))
    t_log = tv + offset_s
    v_at = np.interp(t_log, tl, vc, left=np.nan, right=np.nan)
    g = float(np.clip(speed_gain, 0.5, 1.5)) if np.isfinite(speed_gain) else 1.0
    with np.errstate(invalid="ignore"):
        hit = ((t_log >= t_wheels_onset_s) & (v_at >= 0.5 * float(np.nanmax(vc)))
               & (vt >= fraction * g * v_at))
    if not hit.any():
        return None
    return float(t_log[np.argmax(hit)] - t_wheels_onset_s)


