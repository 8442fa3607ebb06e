"""The offset estimate: input checks, the candidates, and the decision between them (see
:mod:`pipeline.sync`)."""
from __future__ import annotations

import logging
import math
from dataclasses import replace

import numpy as np

from pipeline.errors import PipelineError
from pipeline.sync.onset import catch_up_time, onset_offset, onset_window_spread
from pipeline.sync.params import SyncResult
from pipeline.sync.speed import coarse_offset, slip_fit_offset

log = logging.getLogger("slipstudy")

AGREE_FLOOR_S = 0.005    # slip fit and start of motion closer than this always agree


def estimate_offset(t_video_s, v_track_mps, t_log_s, v_cmd_mps, *, s_cmd_m=None,
                    max_offset_s: float = 10.0, motion_threshold_mps: float = 0.03,
                    min_correlation: float = 0.5, coarse_step_s: float = 0.01,
                    refine_range_s: float = 0.1, smooth_window_s: float | None = 0.25,
                    smooth_polyorder: int = 3, x_m=None, y_m=None, yaw_rad=None,
                    wheels_m=None, lever_m: float | None = None,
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
    yaw_rad : array_like, shape (n,), optional
        Measured heading (rad) at ``t_video_s`` (motion capture); with ``lever_m`` the body's
        start of motion sees a turn on the spot too.
    wheels_m : array_like, shape (m, 4), optional
        The four wheels' travel (m) at ``t_log_s`` (``FL_m, FR_m, RL_m, RR_m``); the wheels'
        start of motion is then that of any wheel motion, not only of their mean travel.
    lever_m : float, optional
        Wheel travel per radian of yaw (m/rad), see :func:`~pipeline.sync.onset.onset_offset`.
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
        yaw = np.asarray(yaw_rad, dtype=float)[ok] if yaw_rad is not None else None
    tl = np.asarray(t_log_s, dtype=float)
    vc = np.abs(np.asarray(v_cmd_mps, dtype=float))
    okl = np.isfinite(tl) & np.isfinite(vc)
    tl, vc = tl[okl], vc[okl]
    wheels = np.asarray(wheels_m, dtype=float)[okl] if wheels_m is not None else None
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
    o_best, uncertainty, coef, n = slip_fit_offset(
        tv, vt, tl, s_log, o_coarse=o_coarse, refine_range_s=refine_range_s,
        coarse_step_s=coarse_step_s, smooth_window_s=smooth_window_s,
        smooth_polyorder=smooth_polyorder, motion_threshold_mps=motion_threshold_mps, fail=fail)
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
                          reach_wheels_m=onset_reach_wheels_m, max_rise_s=onset_max_rise_s,
                          wheels_m=wheels, yaw_rad=yaw, lever_m=lever_m)
             if have_xy else None)
    if onset is not None:
        o_on, se_on, t_wheels = onset
        window_spread = onset_window_spread(
            tv, xs, ys, tl, s_log, offset_s=o_on, reach_body_m=onset_reach_body_m,
            reach_wheels_m=onset_reach_wheels_m, max_rise_s=onset_max_rise_s, wheels_m=wheels,
            yaw_rad=yaw, lever_m=lever_m)
        result.update(onset_window_spread_s=window_spread)
        # the candidate's uncertainty counts how much the fit window moves it
        se_on_total = math.hypot(se_on, window_spread or 0.0)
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
                           "uncertainty_s": float(se_on_total)})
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
                          uncertainty_s=float(max(se_on_total, spread)))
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



def decide_by_twist(result: SyncResult, components: dict) -> SyncResult:
    """The offset of a motion-capture drive from its twist components (``components``:
    ``{"vx" | "vy" | "omega": (offset_s, uncertainty_s)}``, from
    :func:`~pipeline.sync.twist.twist_component_offsets`) and its start of motion.

    The body follows each component of its wheels' motion with its own lag, and a lag puts a
    curve match early (the body cannot lead its wheels). Measured on the polimi_omni bags, the
    components disagree beyond their errors: forward -9.4 and -4.9 ms, sideways -27.2 ms
    (bag1), yaw rate +9.5 ms (bag2). The start of motion has no lag; it decides when
    :func:`estimate_offset` chose it (within a spin-up's reach of the slip fit) and it lies
    later than the forward match by more than ``ONSET_OVER_TWIST_SE`` of its own uncertainty
    (the fit-window spread counted): a lag that large is evident (a spin-up on a slippery floor:
    74 ms on the synthetic motion-capture drive). Otherwise (the real bags: their starts move by
    ~30 ms with the fit window) the offset is the forward component's: forward rolling is the
    motion every drive has and in which the wheels drive the body most directly (a mecanum
    wheel's rollers stand still), so its lag is the same from drive to drive and the offsets of
    drives of one robot compare. Its uncertainty is the spread of the twist components around
    it, at least its own error: the lags are not known, the spread bounds them. Without a
    forward component (a robot that only turns) the decision of :func:`estimate_offset` stays.
    """
    if "vx" not in components:
        return result
    o, u = components["vx"]
    onset = next((c for c in result.candidates or [] if c["method"] == "start-of-motion"), None)
    if (result.method == "xcorr+onset" and onset is not None
            and onset["offset_s"] - o > ONSET_OVER_TWIST_SE * onset["uncertainty_s"]):
        return replace(result, decision=(
            f"{result.decision}; the start of motion is {1e3 * (onset['offset_s'] - o):+.1f} ms "
            f"from the forward twist component, beyond {ONSET_OVER_TWIST_SE:g} of its "
            f"uncertainty ({1e3 * onset['uncertainty_s']:.1f} ms): the body's lag behind its "
            f"wheels is evident, and the start of motion, which has none, stays"))
    spread = max(abs(c[0] - o) for c in components.values())
    others = ", ".join(f"{k} {1e3 * c[0]:+.1f} ms" for k, c in components.items() if k != "vx")
    decision = (f"motion capture: the forward twist component ({1e3 * o:+.1f} +- {1e3 * u:.1f} "
                f"ms); the other components ({others or 'none'}) lag differently, their spread "
                f"({1e3 * spread:.1f} ms) is in the uncertainty"
                + (f"; the start of motion ({1e3 * (onset['offset_s'] - o):+.1f} ms from it, "
                   f"+- {1e3 * onset['uncertainty_s']:.1f} ms) does not resolve a lag"
                   if onset is not None else "")
                + f"; previously: {result.decision}")
    return replace(result, offset_s=float(o), method="twist-forward",
                   uncertainty_s=float(max(u, spread)), twist_spread_s=float(spread),
                   decision=decision)


#: the start of motion overrides the forward twist match when later by this many of its errors
ONSET_OVER_TWIST_SE = 3.0
