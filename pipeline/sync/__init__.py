"""Synchronise the video and log clocks (sync.json).

``offset_s`` is defined by ``t_log = t_video + offset_s`` (docs/formats.md, "Results"). When ``drive.yaml``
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

Modules: :mod:`~pipeline.sync.params` (tunables, result), :mod:`~pipeline.sync.speed` (speed
cross-correlation, slip fit), :mod:`~pipeline.sync.onset` (start of motion),
:mod:`~pipeline.sync.twist` (velocity vector), :mod:`~pipeline.sync.decide` (the decision),
:mod:`~pipeline.sync.stage` (the command line, ``python -m pipeline.sync``).
"""
from pipeline.sync.params import FINE_STEP_S, SyncParams, SyncResult, sync_from_meta
from pipeline.sync.speed import coarse_offset, slip_fit_offset, tracked_speed
from pipeline.sync.onset import (Onset, along_track, catch_up_time, motion_onset, onset_offset,
                                 onset_shape)
from pipeline.sync.twist import vector_offset
from pipeline.sync.decide import estimate_offset
from pipeline.sync.stage import main

__all__ = ["FINE_STEP_S", "SyncParams", "SyncResult", "sync_from_meta", "coarse_offset",
           "slip_fit_offset", "tracked_speed", "Onset", "along_track", "catch_up_time",
           "motion_onset", "onset_offset", "onset_shape", "vector_offset", "estimate_offset",
           "main"]
