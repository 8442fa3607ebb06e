"""The video track measured against a motion-capture reference (a drive with both).

With a video and a motion source, the motion source is the reference: the downstream stages
(sync, trajectory, slip, models) use it (``measured.csv``), and the video track is measured
against it. Two figures (``validation.json``):

* ``track_rmse_m``: RMS distance between the video's marker position (the track through the
  calibration) and the motion source's tracked point at the same instant, after the video clock
  is mapped onto the motion clock (:func:`align_video_to_motion`) and the calibration's world
  frame onto the capture's by the best rigid motion (rotation + shift: the two systems are set
  up independently; the fitted rotation and shift are reported, ~0 when they share the frame).
* ``sync_error_s``: the clock offset the video alone gives against the wheel log (the sync
  stage run on the video track) minus the reference: video -> motion clock (from the positions,
  here) plus motion -> log clock (``sync.json``).

The video -> motion offset is found in two steps: the cross-correlation of the two speed curves
(:func:`pipeline.sync.coarse_offset`), then a 1 ms scan of the position residual with the rigid
motion solved in closed form at every shift (Kabsch), refined by a parabola; its uncertainty is
the profile-likelihood error with the residuals' autocorrelation counted. Video instants inside a
motion-capture dropout (a gap longer than ``max_gap_s``) are not compared: nothing is invented.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.stats import effective_sample_fraction

FINE_STEP_S = 0.001       # step of the fine offset scan (s)


@dataclass(frozen=True)
class VideoAlignment:
    """The video clock and frame on the motion source's (``t_motion = t_video + offset_s``)."""

    offset_s: float
    uncertainty_s: float
    coarse_offset_s: float
    track_rmse_m: float
    track_max_error_m: float
    samples: int                  # video samples compared (inside the capture, not in a dropout)
    rotation_deg: float           # calibration frame -> capture frame
    shift_m: tuple[float, float]


def _rigid_fit(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotation R (2, 2) and shift t (2,) minimising ``|R a + t - b|``; returns (R, t, residuals)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ca).T @ (b - cb)
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, d]) @ u.T
    t = cb - r @ ca
    return r, t, (a @ r.T + t) - b


def _inside_capture(t_query: np.ndarray, t_motion: np.ndarray, max_gap_s: float) -> np.ndarray:
    """Which query times the capture covers: inside its span, not inside a gap > max_gap_s."""
    ok = (t_query >= t_motion[0]) & (t_query <= t_motion[-1])
    j = np.clip(np.searchsorted(t_motion, t_query), 1, t_motion.size - 1)
    return ok & (t_motion[j] - t_motion[j - 1] <= max_gap_s)


def align_video_to_motion(t_video_s, x_video_m, y_video_m, t_motion_s, x_motion_m, y_motion_m, *,
                          v_video_mps, v_motion_mps, max_offset_s: float = 10.0,
                          half_range_s: float = 0.1, max_gap_s: float = 0.05,
                          coarse_step_s: float = 0.01) -> VideoAlignment:
    """Map the video track onto the motion source: clock offset, rigid frame, residual.

    Parameters
    ----------
    t_video_s, x_video_m, y_video_m : ndarray, shape (n,)
        The video's visible samples (video clock, calibration frame).
    t_motion_s, x_motion_m, y_motion_m : ndarray, shape (m,)
        The motion source's samples (its clock and frame), increasing times, gaps as gaps.
    v_video_mps, v_motion_mps : ndarray
        Their smoothed speeds (for the coarse cross-correlation).
    max_offset_s : float
        Coarse search half-width around the offset that aligns the two starts.
    half_range_s : float
        Fine scan half-width around the coarse offset.
    max_gap_s : float
        Motion-capture gaps longer than this are dropouts: video instants inside are skipped.

    Returns
    -------
    VideoAlignment

    Raises
    ------
    ValueError
        When fewer than 10 video samples fall inside the capture at the coarse offset, or the
        position residual has no minimum inside the fine scan.
    """
    from pipeline.sync import coarse_offset

    tv, xv, yv = (np.asarray(a, float) for a in (t_video_s, x_video_m, y_video_m))
    tm, xm, ym = (np.asarray(a, float) for a in (t_motion_s, x_motion_m, y_motion_m))
    coarse, _ = coarse_offset(tv, np.asarray(v_video_mps, float), tm,
                              np.asarray(v_motion_mps, float), max_offset_s=max_offset_s,
                              step_s=coarse_step_s)
    video_xy = np.column_stack([xv, yv])

    # the compared set is fixed over the whole scan (covered at every shift), so the cost is
    # smooth in the shift
    ok = np.ones(tv.size, dtype=bool)
    for shift in np.linspace(-half_range_s, half_range_s, 9):
        ok &= _inside_capture(tv + coarse + shift, tm, max_gap_s)
    if ok.sum() < 10:
        raise ValueError(f"only {int(ok.sum())} video samples fall inside the motion capture "
                         f"(at the speed match {coarse:.3f} s); at least 10 are needed")

    def residual(o: float):
        tq = tv + o
        b = np.column_stack([np.interp(tq[ok], tm, xm), np.interp(tq[ok], tm, ym)])
        fit = _rigid_fit(video_xy[ok], b)
        return float(np.sum(fit[2] ** 2)), fit

    scan = coarse + np.arange(-half_range_s, half_range_s + 0.5 * FINE_STEP_S, FINE_STEP_S)
    cost = np.array([residual(o)[0] for o in scan])
    i = int(np.argmin(cost))
    if not 0 < i < scan.size - 1:
        raise ValueError("the video track and the motion capture do not align: the position "
                         f"residual has no minimum within +-{half_range_s} s of the speed match "
                         f"({coarse:.3f} s)")
    c0, c1, c2 = cost[i - 1:i + 2]
    denom = c0 - 2 * c1 + c2
    o = float(scan[i] + 0.5 * FINE_STEP_S * (c0 - c2) / denom) if denom > 0 else float(scan[i])
    ssr, (rot, shift, res) = residual(o)
    err = np.hypot(res[:, 0], res[:, 1])
    # profile-likelihood error, sqrt(2 sigma^2 / SSR''), sigma^2 over the effective number of
    # independent residuals (the track's errors are correlated from frame to frame)
    n_eff = max(5.0, res.size * min(effective_sample_fraction(res[:, 0]),
                                    effective_sample_fraction(res[:, 1])))
    sigma2 = ssr / (n_eff - 4.0)
    curvature = denom / FINE_STEP_S ** 2
    unc = math.sqrt(2.0 * sigma2 / curvature) if curvature > 0 else half_range_s
    return VideoAlignment(offset_s=o, uncertainty_s=unc, coarse_offset_s=float(coarse),
                          track_rmse_m=float(np.sqrt(np.mean(err ** 2))),
                          track_max_error_m=float(err.max()), samples=int(ok.sum()),
                          rotation_deg=math.degrees(math.atan2(rot[1, 0], rot[0, 0])),
                          shift_m=(float(shift[0]), float(shift[1])))
