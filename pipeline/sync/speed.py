"""Speed-curve estimators of the clock offset: the coarse cross-correlation of the speeds and
the fine least-squares fit with slip modelled (see :mod:`pipeline.sync`)."""
from __future__ import annotations

import logging
import math
from typing import Callable

import numpy as np
import pandas as pd
from scipy.interpolate import CubicSpline
from scipy.signal import correlate, correlation_lags, savgol_filter

from pipeline.stats import effective_sample_fraction
from pipeline.sync.params import FINE_STEP_S

log = logging.getLogger("slipstudy")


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






def slip_fit_offset(tv: np.ndarray, vt: np.ndarray, tl: np.ndarray, s_log: np.ndarray, *,
                    o_coarse: float, refine_range_s: float, coarse_step_s: float,
                    smooth_window_s: float | None, smooth_polyorder: int,
                    motion_threshold_mps: float, fail: Callable[[str], None]):
    """The fine step: least squares of the tracked speed against the commanded one with slip
    modelled, ``v_track = g V - k V A`` (see :mod:`pipeline.sync`), scanned in 1 ms steps over
    ``o_coarse +- refine_range_s``.

    Returns
    -------
    (offset_s, uncertainty_s, coef, n_samples)
        ``coef = (g, k)``; ``fail(why)`` is called (it raises) when the recordings barely
        overlap or the robot does not move while both run.
    """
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
    return o_best, float(uncertainty), coef, int(n)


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


