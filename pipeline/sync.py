"""Synchronise the video and log clocks (sync.json).

``offset_s`` is defined by ``t_log = t_video + offset_s`` (SPEC section 3). When ``drive.yaml``
gives ``sync.offset_s`` it is used as is (method ``given``, uncertainty 0). Otherwise it is
estimated from the data by aligning the commanded speed (log clock) with the tracked speed
(video clock), in two steps (:func:`estimate_offset`):

1. **Coarse**: both speeds (``|v_cmd|`` and the tracked ``v``) are resampled on a common uniform
   grid (``coarse_step_s``), zero where a recording has no sample, and their globally normalised
   cross-correlation is computed over every lag within ``+-max_offset_s`` of the offset that
   aligns the two recordings' starts. The best lag is the coarse offset.
2. **Fine**: least squares on the speed curves with slip modelled. Slip makes the body slower
   than the wheels while they accelerate and faster while they brake; a slip ratio proportional
   to the traction force (the linear part of any tyre curve) gives
   ``v_track(t) = g * V(t + o) - k * V(t + o) * A(t + o)``, ``V``/``A`` the commanded speed and
   acceleration, ``g`` a constant ratio (the rolling-radius error, cruise slip) and ``k`` the
   acceleration slip. A plain delay would be ``-delta * A``; the factor ``V`` makes the slip term
   vanish at the start of motion, which is what pins the offset. The commanded speed is smoothed
   with the same Savitzky-Golay window as the tracked one, so both curves have the same shape
   at the kinks. For each offset on a 1 ms scan of ``+-refine_range_s`` around the coarse value,
   ``g`` and ``k`` are solved linearly (variable projection); a parabola through the three best
   points of the cost gives the sub-millisecond minimum.

3. **Start of motion** (with the tracked positions): a strong spin-up (wheels at speed long
   before the body) is beyond the slip model, whose cost is then smallest a fifth of a second
   off. The start is pure timing whatever the slip: the body starts when the wheels start
   turning. :func:`onset_offset` matches the two starts (fits of the displacements' start with
   the acceleration rising linearly over a rise time: fitted for the wheels, whose motor
   controller builds its torque over tens of ms; the wheels' scaled by the grip for the body);
   when it and the slip fit disagree (by more than three standard errors of the start of
   motion, and at least 5 ms) the physics of a spin-up decides, not which fit is tighter: a
   spin-up puts the slip fit early and the start of motion later, by at most the body's
   catch-up time (:func:`catch_up_time`) plus ``edge_tolerance_s``. A start of motion later
   than the slip fit within that reach is used (method ``xcorr+onset``, the spread in
   ``uncertainty_s`` unless its own error is larger); one earlier than the slip fit (the body cannot start
   before the wheels) or beyond the reach is a spurious start (a nudge in one recording) and
   the slip fit stays, with a ``warning``. Every estimate goes into ``sync.json``
   (``candidates``: coarse cross-correlation, slip fit, start of motion, each with its
   uncertainty), with the ``decision`` and why, the spread and the catch-up time.

The uncertainty of the slip fit is the profile-likelihood standard error from the cost's curvature,
``sqrt(2 sigma^2 / SSR'')``, with ``sigma^2`` the residual variance and the sample count
reduced to the effective number of independent residuals (their autocorrelation; smoothing
correlates neighbouring samples).
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize
from scipy.signal import correlate, correlation_lags, savgol_filter

from pipeline.cli import run_stage, stage_parser
from pipeline.config import params_from_section
from pipeline.errors import PipelineError
from pipeline.stats import effective_sample_fraction

log = logging.getLogger("slipstudy")

FINE_STEP_S = 0.001          # step of the fine offset scan (s)


@dataclass(frozen=True)
class SyncParams:
    """Tunables of the offset estimate (config ``sync:`` and ``trajectory:`` sections)."""

    max_offset_s: float = 10.0          # search half-width around the start-aligned offset
    motion_threshold_mps: float = 0.03  # below this the robot is at rest
    min_correlation: float = 0.5        # weakest acceptable coarse correlation peak
    coarse_step_s: float = 0.01         # grid of the coarse cross-correlation
    refine_range_s: float = 0.1         # half-width of the fine scan around the coarse offset
    onset_reach_wheels_m: float = 0.01  # start-of-motion fit window of the wheels (distance)
    onset_max_rise_s: float = 0.08      # longest acceleration rise of the wheels' start
    onset_reach_body_m: float = 0.04    # start-of-motion fit window of the marker (distance)
    edge_tolerance_s: float = 0.04      # slip fit vs start-of-motion match: beyond, slip failed
    smooth_window_s: float | None = 0.25  # Savitzky-Golay window of the tracked speed
    smooth_polyorder: int = 3
    smooth_max_gap_s: float | None = 0.2  # lost-frame gaps longer than this split the smoothing

    @staticmethod
    def from_config(params: Mapping) -> "SyncParams":
        # the tracked speed is smoothed as the trajectory stage smooths it
        traj = dict(params.get("trajectory") or {})
        renamed = {ours: traj[theirs] for ours, theirs in (("smooth_window_s", "savgol_window_s"),
                                                           ("smooth_polyorder", "savgol_polyorder"),
                                                           ("smooth_max_gap_s", "max_gap_s"))
                   if theirs in traj}
        return params_from_section(SyncParams, params.get("sync"), **renamed)


@dataclass(frozen=True)
class SyncResult:
    """The clock offset ``t_log = t_video + offset_s`` and how it was found."""

    offset_s: float
    method: str
    uncertainty_s: float
    coarse_offset_s: float | None = None
    correlation: float | None = None
    speed_gain: float | None = None        # g of the fine model
    slip_accel_coef_s: float | None = None  # k of the fine model (s)
    n_samples: int | None = None
    slip_fit_offset_s: float | None = None   # the slip-model least squares alone
    slip_fit_uncertainty_s: float | None = None
    onset_offset_s: float | None = None      # the start-of-motion match alone
    onset_uncertainty_s: float | None = None
    edge_spread_s: float | None = None       # |slip fit - start-of-motion match|
    catch_up_s: float | None = None          # wheels' start until the body is at their speed
    warning: str | None = None               # why an estimate was not used, if one was not
    candidates: list | None = None           # every estimate: method, offset_s, uncertainty_s
    decision: str | None = None              # which candidate was chosen and why

    def to_json(self) -> dict:
        return asdict(self)


def _resample(t: np.ndarray, v: np.ndarray, t0: float, step: float, n: int) -> np.ndarray:
    """``v`` on the grid ``t0 + step * arange(n)``, zero outside ``[t[0], t[-1]]``."""
    grid = t0 + step * np.arange(n)
    out = np.interp(grid, t, v, left=0.0, right=0.0)
    return out


def coarse_offset(t_video_s: np.ndarray, v_track_mps: np.ndarray, t_log_s: np.ndarray,
                  v_cmd_mps: np.ndarray, *, max_offset_s: float, step_s: float = 0.01,
                  min_coverage: float = 0.5) -> tuple[float, float]:
    """Offset maximising the normalised cross-correlation of the two speed curves.

    The correlation at each lag is taken over the overlap of the two recordings only (a
    masked normalised cross-correlation, ``sum a b / sqrt(sum a^2 sum b^2)`` over the samples
    both recordings have), so a video that starts mid-drive is not matched against invented
    zeros. Lags at which the overlap holds less than ``min_coverage`` of the motion energy
    (``sum v^2``) of both signals are not considered.

    Parameters
    ----------
    t_video_s, v_track_mps : ndarray, shape (n,)
        Tracked speed (m/s, >= 0) on the video clock.
    t_log_s, v_cmd_mps : ndarray, shape (m,)
        Commanded speed (m/s; its magnitude is used) on the log clock.
    max_offset_s : float
        Half-width of the searched range around ``t_log_s[0] - t_video_s[0]``.
    step_s : float
        Grid step (s); the result is a multiple of it away from the start-aligned offset.
    min_coverage : float
        Smallest share of either signal's energy inside the overlap.

    Returns
    -------
    (offset_s, correlation)
        Best offset and its correlation coefficient in [0, 1] (0 when no lag qualifies).
    """
    tv0, tl0 = float(t_video_s[0]), float(t_log_s[0])
    nv = int(math.floor((t_video_s[-1] - tv0) / step_s)) + 1
    nl = int(math.floor((t_log_s[-1] - tl0) / step_s)) + 1
    b = _resample(t_video_s, v_track_mps, tv0, step_s, nv)
    a = _resample(t_log_s, np.abs(v_cmd_mps), tl0, step_s, nl)
    ea, eb = float(np.dot(a, a)), float(np.dot(b, b))
    if ea == 0.0 or eb == 0.0:
        return tl0 - tv0, 0.0
    ones_a, ones_b = np.ones_like(a), np.ones_like(b)
    # c[m] = sum_j a[j + m] b[j]: video sample j at log sample j + m, offset (tl0 - tv0) + m step
    num = correlate(a, b, mode="full")
    a2 = correlate(a * a, ones_b, mode="full")     # log energy inside the overlap
    b2 = correlate(ones_a, b * b, mode="full")     # video energy inside the overlap
    lags = correlation_lags(a.size, b.size, mode="full")
    offsets = (tl0 - tv0) + lags * step_s
    cover = np.minimum(a2 / ea, b2 / eb)
    keep = (np.abs(offsets - (tl0 - tv0)) <= max_offset_s + 1e-12) & (cover >= min_coverage)
    if not keep.any():
        return tl0 - tv0, 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        c = num / np.sqrt(np.maximum(a2, 1e-300) * np.maximum(b2, 1e-300))
    c = np.where(keep, c, -np.inf)
    i = int(np.argmax(c))
    return float(offsets[i]), float(c[i])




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
                 step_s: float = FINE_STEP_S) -> Onset | None:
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
    s_rest = float(np.median(s[rest])) if rest.sum() >= 3 else float(s[0])
    far = np.nonzero(np.abs(s - s_rest) >= reach_m)[0]
    if far.size == 0 or far[0] < 3 or t[far[0]] - t[0] < 0.3:
        return None
    if np.ptp(s[rest]) > 0.25 * reach_m:      # not at rest at the start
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


def onset_offset(t_video_s, x_m, y_m, t_log_s, s_cmd_m, *, reach_body_m: float = 0.04,
                 reach_wheels_m: float = 0.01, max_rise_s: float = 0.08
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

    Returns
    -------
    (offset_s, stderr_s, t_wheels_s) or None
        The offset, its standard error and the wheels' onset (s, log clock); None when either
        recording does not start at rest or never moves far enough.
    """
    tv = np.asarray(t_video_s, dtype=float)
    wheels = motion_onset(np.asarray(t_log_s, dtype=float), np.abs(np.asarray(s_cmd_m, float)),
                          reach_m=reach_wheels_m, rise_s=None, max_rise_s=max_rise_s)
    if wheels is None:
        return None
    s_body = along_track(x_m, y_m, reach_body_m)
    body = motion_onset(tv, s_body, reach_m=reach_body_m, rise_s=0.0)
    for _ in range(2):
        if body is None:
            return None
        ratio = body.accel_mps2 / wheels.accel_mps2 if wheels.accel_mps2 > 0 else 1.0
        body = motion_onset(tv, s_body, reach_m=reach_body_m,
                            rise_s=wheels.rise_s * float(np.clip(ratio, 0.0, 1.0)))
    if body is None:
        return None
    return wheels.t_s - body.t_s, math.hypot(wheels.stderr_s, body.stderr_s), wheels.t_s


AGREE_FLOOR_S = 0.005    # slip fit and start of motion closer than this always agree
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


def estimate_offset(t_video_s, v_track_mps, t_log_s, v_cmd_mps, *, s_cmd_m=None,
                    max_offset_s: float = 10.0, motion_threshold_mps: float = 0.03,
                    min_correlation: float = 0.5, coarse_step_s: float = 0.01,
                    refine_range_s: float = 0.1, smooth_window_s: float | None = 0.25,
                    smooth_polyorder: int = 3, x_m=None, y_m=None,
                    onset_reach_wheels_m: float = 0.01, onset_max_rise_s: float = 0.08,
                    onset_reach_body_m: float = 0.04,
                    edge_tolerance_s: float = 0.04, drive: str | None = None) -> SyncResult:
    """Estimate ``offset_s = t_log - t_video`` from the tracked and the commanded speed.

    Parameters
    ----------
    t_video_s, v_track_mps : array_like, shape (n,)
        Tracked (smoothed) speed of the marker, m/s, on the video clock; visible frames only,
        strictly increasing times. NaN samples are ignored.
    t_log_s, v_cmd_mps : array_like, shape (m,)
        Commanded speed from the wheels (``commanded.csv``), m/s, on the log clock.
    s_cmd_m : array_like, shape (m,), optional
        Commanded displacement (m) at ``t_log_s``; the fine step interpolates it with a cubic
        spline. Without it, the integral of ``v_cmd_mps`` is used.
    max_offset_s : float
        The offset is searched within ``+-max_offset_s`` of ``t_log_s[0] - t_video_s[0]``
        (the recordings are assumed to start within that time of each other).
    motion_threshold_mps : float
        Speeds below this count as rest; each signal must exceed it somewhere.
    min_correlation : float
        Smallest coarse correlation accepted as a match.
    coarse_step_s, refine_range_s : float
        Coarse grid step; half-width of the fine scan around the coarse offset.
    smooth_window_s, smooth_polyorder :
        Savitzky-Golay smoothing the tracked speed went through; applied to the commanded speed
        so that both have the same shape (``None``: no smoothing).
    x_m, y_m : array_like, shape (n,), optional
        Tracked positions (m) at ``t_video_s``; with them the start of motion is matched too
        (:func:`onset_offset`), and it replaces the slip fit when the two differ by more than
        ``edge_tolerance_s`` (a spin-up the slip model cannot explain) and by no more than a
        spin-up can: ``-edge_tolerance_s <= onset - slip fit <= catch_up_s +
        edge_tolerance_s``; outside that the slip fit stays and ``warning`` says why.
    onset_reach_wheels_m, onset_max_rise_s, onset_reach_body_m, edge_tolerance_s : float
        See :func:`onset_offset` and above.

    Returns
    -------
    SyncResult
        ``offset_s``, ``method`` (``xcorr+slip-lsq``, or ``xcorr+onset`` when the start of
        motion decided), ``uncertainty_s`` and diagnostics (both edge estimates, their spread).

    Raises
    ------
    PipelineError
        When the data cannot decide the offset (no motion in one of the signals, no overlap, a
        weak correlation); the message asks for ``sync.offset_s`` in ``drive.yaml``.
    """
    tv = np.asarray(t_video_s, dtype=float)
    vt = np.asarray(v_track_mps, dtype=float)
    ok = np.isfinite(tv) & np.isfinite(vt)
    tv, vt = tv[ok], vt[ok]
    have_xy = x_m is not None and y_m is not None
    if have_xy:
        xs = np.asarray(x_m, dtype=float)[ok]
        ys = np.asarray(y_m, dtype=float)[ok]
    tl = np.asarray(t_log_s, dtype=float)
    vc = np.abs(np.asarray(v_cmd_mps, dtype=float))
    okl = np.isfinite(tl) & np.isfinite(vc)
    tl, vc = tl[okl], vc[okl]
    ask = "set sync.offset_s (t_log - t_video, seconds) in drive.yaml"

    def fail(why: str):
        raise PipelineError(f"cannot estimate the clock offset: {why}; {ask}", drive=drive,
                            key="sync.offset_s")

    if tv.size < 5 or tl.size < 5:
        fail("too few samples (tracked %d, log %d)" % (tv.size, tl.size))
    if np.any(np.diff(tv) <= 0) or np.any(np.diff(tl) <= 0):
        fail("times are not strictly increasing")
    if not np.nanmax(vc) > motion_threshold_mps:
        if np.nanmax(vt) > motion_threshold_mps:   # the body moves: the log, not the clock, is wrong
            raise PipelineError(
                f"the wheels never turn faster than {motion_threshold_mps} m/s (at most "
                f"{float(np.nanmax(vc)):.3g} m/s) while the tracked marker moves at up to "
                f"{float(np.nanmax(vt)):.3g} m/s: the wheel log shows no motion; check that it is "
                f"this drive's log, its columns and units (rad, or ticks with "
                f"encoder.ticks_per_rev) and wheels.joints for a bag", drive=drive, key="FL_rad")
        fail(f"the wheels never move faster than {motion_threshold_mps} m/s")
    if not np.nanmax(vt) > motion_threshold_mps:
        fail(f"the tracked marker never moves faster than {motion_threshold_mps} m/s")

    # 1. coarse: normalised cross-correlation on a common grid
    o_coarse, corr = coarse_offset(tv, vt, tl, vc, max_offset_s=max_offset_s,
                                   step_s=coarse_step_s)
    if corr < min_correlation:
        fail(f"the wheel and tracked speeds do not match at any offset within "
             f"+-{max_offset_s} s (best correlation {corr:.2f} < {min_correlation})")

    # 2. fine: the commanded displacement, sampled at the (shifted) frame times of a uniform
    # frame grid and differentiated by the same Savitzky-Golay filter as the tracked positions
    if s_cmd_m is None:
        s_log = np.concatenate([[0.0], np.cumsum(0.5 * (vc[1:] + vc[:-1]) * np.diff(tl))])
    else:
        s_log = np.abs(np.asarray(s_cmd_m, dtype=float)[okl])
    spline = CubicSpline(tl, s_log)
    dt = float(np.median(np.diff(tv)))
    frame_index = np.rint((tv - tv[0]) / dt).astype(int)
    half_w = (smooth_window_s or 0) / 2
    margin = refine_range_s + 2 * coarse_step_s
    lo, hi = tl[0] + half_w + margin, tl[-1] - half_w - margin
    sel = (tv + o_coarse >= lo) & (tv + o_coarse <= hi)
    if sel.sum() < 10:
        fail("video and log barely overlap")
    tvs, vts, idx = tv[sel], vt[sel], frame_index[sel]
    if (vts > motion_threshold_mps).sum() < 3:
        fail("the robot does not move while both recordings run")
    # the uniform frame grid covering the selected samples plus the filter's half window
    n_half = int(round(half_w / dt)) + 1
    g0, g1 = idx[0] - n_half, idx[-1] + n_half
    grid = tv[0] + dt * np.arange(g0, g1 + 1)
    pick = idx - g0
    window = (int(round(smooth_window_s / dt)) | 1) if smooth_window_s else 0
    use_savgol = window > smooth_polyorder + 1 and window <= grid.size

    def commanded_at(o: float):
        t = np.clip(grid + o, tl[0], tl[-1])
        if use_savgol:
            S = spline(t)
            V = savgol_filter(S, window, smooth_polyorder, deriv=1, delta=dt, mode="interp")
            A = savgol_filter(S, window, max(smooth_polyorder, 2), deriv=2, delta=dt,
                              mode="interp")
        else:
            V, A = spline(t, 1), spline(t, 2)
        return np.abs(V[pick]), (np.sign(V) * A)[pick]

    def solve(o: float):
        V, A = commanded_at(o)
        X = np.stack([V, -V * A], axis=1)
        coef, *_ = np.linalg.lstsq(X, vts, rcond=None)
        resid = vts - X @ coef
        return float(np.dot(resid, resid)), coef, resid

    scan = o_coarse + np.arange(-refine_range_s, refine_range_s + 0.5 * FINE_STEP_S, FINE_STEP_S)
    cost = np.array([solve(o)[0] for o in scan])
    i = int(np.argmin(cost))
    o_best = float(scan[i])
    curvature = None
    if 0 < i < scan.size - 1:
        c0, c1, c2 = cost[i - 1], cost[i], cost[i + 1]
        denom = c0 - 2 * c1 + c2
        if denom > 0:
            o_best = float(scan[i] + 0.5 * FINE_STEP_S * (c0 - c2) / denom)
            curvature = denom / FINE_STEP_S ** 2
    else:
        log.warning("fine sync scan hit its edge (coarse %.4f s, fine %.4f s)", o_coarse, o_best)
    ssr, coef, resid = solve(o_best)
    n = resid.size
    n_eff = max(4.0, n * effective_sample_fraction(resid))
    sigma2 = ssr / max(n_eff - 3.0, 1.0)
    if curvature is None or curvature <= 0:
        uncertainty = refine_range_s
    else:
        # profile cost of n samples has curvature 2 * sum(J^2); var = sigma^2 / sum(J^2)
        uncertainty = math.sqrt(2.0 * sigma2 / curvature)
    result = dict(offset_s=o_best, method="xcorr+slip-lsq", uncertainty_s=float(uncertainty),
                  coarse_offset_s=o_coarse, correlation=corr, speed_gain=float(coef[0]),
                  slip_accel_coef_s=float(coef[1]), n_samples=int(n), slip_fit_offset_s=o_best,
                  slip_fit_uncertainty_s=float(uncertainty))
    candidates = [{"method": "xcorr", "offset_s": float(o_coarse),
                   "uncertainty_s": float(coarse_step_s)},
                  {"method": "slip-fit", "offset_s": float(o_best),
                   "uncertainty_s": float(uncertainty)}]
    decision = "no start of motion found in both recordings: slip fit"
    # 3. the start of motion: a pure timing feature, whatever the slip
    onset = (onset_offset(tv, xs, ys, tl, s_log, reach_body_m=onset_reach_body_m,
                          reach_wheels_m=onset_reach_wheels_m, max_rise_s=onset_max_rise_s)
             if have_xy else None)
    if onset is not None:
        o_on, se_on, t_wheels = onset
        shift = o_on - o_best
        spread = abs(shift)
        catch_up = catch_up_time(tv, vt, tl, vc, offset_s=o_best, t_wheels_onset_s=t_wheels,
                                 speed_gain=float(coef[0]))
        result.update(onset_offset_s=float(o_on), onset_uncertainty_s=float(se_on),
                      edge_spread_s=float(spread), catch_up_s=catch_up)
        # a spin-up delays the body's speed curve behind the wheels' (the slip fit then lands
        # early, the start of motion later), by at most the time the body needs to catch up
        upper = (catch_up if catch_up is not None else 0.0) + edge_tolerance_s
        # The two agree when the start of motion is within its own noise of the slip fit
        # (3 standard errors, never less than AGREE_FLOOR_S). The slip fit's own uncertainty
        # does not widen this: under a spin-up its misfit grows with the very bias in question,
        # so a loose slip fit would "agree" with anything.
        agree = max(3.0 * se_on, AGREE_FLOOR_S)
        candidates.append({"method": "start-of-motion", "offset_s": float(o_on),
                           "uncertainty_s": float(se_on)})
        if spread <= agree:
            decision = (f"slip fit and start of motion agree ({shift:+.4f} s, within "
                        f"{agree:.4f} s): slip fit")
        elif 0 < shift <= upper:
            # the start of motion later than the slip fit by up to the catch-up time is what a
            # spin-up does to the slip fit (it lands early); which fit is tighter does not decide
            decision = (f"start of motion {shift:+.4f} s from the slip fit: within the "
                        f"spin-up's reach (0, {upper:+.3f}] s (the body starts with the wheels, "
                        f"then lags them until it catches up): start of motion")
            if spread > edge_tolerance_s:
                log.warning("slip fit (%.4f s) and start of motion (%.4f s) disagree by %.3f s: "
                            "the slip model cannot explain the start; using the start of motion",
                            o_best, o_on, spread)
            result.update(offset_s=float(o_on), method="xcorr+onset",
                          uncertainty_s=float(max(se_on, spread)))
        else:
            why = (f"start of motion ({o_on:.4f} s) is {shift:+.3f} s from the slip fit "
                   f"({o_best:.4f} s), outside the physically possible "
                   f"(0, {upper:+.3f}] s (the body starts with the wheels "
                   f"and catches up with them within "
                   + (f"{catch_up:.3f} s" if catch_up is not None else "the edge tolerance")
                   + "): a spurious start (robot moved by hand? wheels turned before the "
                   "drive? a first motion that is a turn on the spot, which the start of "
                   "motion, following the wheels' mean travel, does not see?) is not used; "
                   "the slip fit is kept. If it is wrong, set "
                   "sync.offset_s in drive.yaml")
            log.warning(why)
            result.update(warning=why)
            decision = why
    result.update(candidates=candidates, decision=decision)
    return SyncResult(**result)


VECTOR_GRID_S = 0.01     # grid of the velocity-vector match (s)


def vector_offset(t_source_s, x_m, y_m, yaw_rad, t_log_s, vx_cmd, vy_cmd, omega_cmd, *,
                  around_s: float, half_range_s: float = 0.1, window_s: float = 0.25,
                  max_gap_s: float = 0.05) -> tuple[float, float] | None:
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

    Returns
    -------
    (offset_s, uncertainty_s) or None when the data do not allow it.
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
        for a, m, w in ((a_xy, m_xy, sel), (cm[2], meas[2], inside)):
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


def sync_from_meta(meta: Mapping) -> SyncResult | None:
    """The offset given in ``drive.yaml`` (``sync.offset_s``), or None to estimate it."""
    given = (meta.get("sync") or {}).get("offset_s")
    if given is None:
        return None
    return SyncResult(offset_s=float(given), method="given", uncertainty_s=0.0)


def tracked_speed(measured: pd.DataFrame, *, window_s: float, polyorder: int,
                  max_gap_s: float | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Measured speed on the source's clock, as the trajectory stage computes it (the
    ``trajectory:`` section's ``savgol_window_s``, ``savgol_polyorder`` and ``max_gap_s``).

    Parameters
    ----------
    measured : DataFrame
        ``measured.csv`` (``t_source_s, x_m, y_m``), from any motion source.

    Returns ``(t_source_s, v_mps, x_m, y_m)``, measured samples only (positions unsmoothed).
    """
    from pipeline.trajectory import smooth_trajectory

    t, x, y = (measured[c].to_numpy(float) for c in ("t_source_s", "x_m", "y_m"))
    smooth = smooth_trajectory(t, x, y, window_s=window_s, polyorder=polyorder,
                               max_gap_s=max_gap_s)
    return t, smooth["v_mps"].to_numpy(float), x, y


def main(argv: Sequence[str] | None = None) -> None:
    from pipeline.checks import CheckParams, checks_json, log_checks
    from pipeline.io import read_csv_table, read_yaml_object, write_json
    from pipeline.motion_checks import sync_checks

    parser = stage_parser(__doc__)
    parser.add_argument("--meta", required=True)
    parser.add_argument("--measured", required=True)
    parser.add_argument("--commanded", required=True)
    parser.add_argument("--wheel-log", help="the drive's raw wheel log, named when it shows no motion")
    parser.add_argument("--out-sync", required=True)
    args = parser.parse_args(argv)
    meta = read_yaml_object(args.meta, drive=args.drive)
    result = sync_from_meta(meta)
    extent = wheel_distance = None
    if result is None:
        p = SyncParams.from_config(args.params)
        measured = read_csv_table(args.measured, columns=("t_source_s", "x_m", "y_m"),
                                  drive=args.drive)
        commanded = read_csv_table(args.commanded, columns=("t_s", "v_cmd_mps"),
                                   drive=args.drive)
        t_video, v_track, x_m, y_m = tracked_speed(measured, window_s=p.smooth_window_s or 0.25,
                                                   polyorder=p.smooth_polyorder,
                                                   max_gap_s=p.smooth_max_gap_s)
        if len(x_m):
            extent = float(np.max(np.hypot(x_m - x_m[0], y_m - y_m[0])))
        if "s_cmd_m" in commanded.columns:
            wheel_distance = float(np.ptp(commanded["s_cmd_m"].to_numpy(float)))
        try:
            result = estimate_offset(
                t_video, v_track, commanded["t_s"].to_numpy(float),
                commanded["v_cmd_mps"].to_numpy(float),
                s_cmd_m=(commanded["s_cmd_m"].to_numpy(float) if "s_cmd_m" in commanded.columns
                         else None),
                max_offset_s=p.max_offset_s,
                motion_threshold_mps=p.motion_threshold_mps, min_correlation=p.min_correlation,
                coarse_step_s=p.coarse_step_s, refine_range_s=p.refine_range_s,
                smooth_window_s=p.smooth_window_s, smooth_polyorder=p.smooth_polyorder,
                x_m=x_m, y_m=y_m, onset_reach_wheels_m=p.onset_reach_wheels_m,
                onset_max_rise_s=p.onset_max_rise_s,
                onset_reach_body_m=p.onset_reach_body_m, edge_tolerance_s=p.edge_tolerance_s,
                drive=args.drive)
        except PipelineError as exc:
            about_log = exc.key == "FL_rad"          # the wheels show no motion: their log is wrong
            log_file = args.wheel_log or args.commanded
            raise exc.with_context(drive=args.drive,
                                   file=log_file if about_log else args.meta) from None
        body = ("vx_cmd_mps", "vy_cmd_mps", "omega_cmd_rads")
        if "yaw_rad" in measured.columns and all(c in commanded.columns for c in body):
            # motion capture: the velocity vector too, reported as a candidate beside the others
            vec = vector_offset(measured["t_source_s"], measured["x_m"], measured["y_m"],
                                measured["yaw_rad"], commanded["t_s"],
                                *(commanded[c] for c in body), around_s=result.offset_s)
            if vec is not None:
                result = replace(result, candidates=list(result.candidates or []) + [
                    {"method": "velocity-vector", "offset_s": vec[0], "uncertainty_s": vec[1]}])
    log.info("%s: offset %.4f s (%s, +- %.4f s)", args.drive, result.offset_s, result.method,
             result.uncertainty_s)
    out = result.to_json()
    out["checks"] = checks_json(found := sync_checks(
        out, CheckParams.from_config(args.params.get("checks")), tracked_extent_m=extent,
        wheel_distance_m=wheel_distance))
    log_checks(log, found)
    write_json(args.out_sync, out)


if __name__ == "__main__":
    run_stage(main, stage="sync")
