"""The slip fit's checks on what a person set up: a tape-measured marker place and a drive's clock
sync, each against what the fit across the drives found (``checks`` of the fit's outcome, in
``study/surfaces.json`` and the fold fits; docs/formats.md, "Checks")."""
from __future__ import annotations

from typing import Mapping

import numpy as np

#: a tape-measured marker place further than this many of its uncertainties from the fitted place is
#: a ``marker_place_disagrees`` warning
MARKER_PLACE_SIGMAS = 3.0
#: a drive's fitted clock shift beyond this many of its sync's uncertainties is a
#: ``clock_shift_disagrees`` warning
CLOCK_SHIFT_SIGMAS = 3.0


def marker_place_checks(marker_measured: Mapping[str, Mapping], limit_sigmas: float = MARKER_PLACE_SIGMAS) -> list:
    """A ``marker_place_disagrees`` warning for each drive whose tape-measured marker place is more
    than ``limit_sigmas`` of its uncertainty from the place the fit found (``marker_measured`` as in
    the fit's outcome: drive id -> measured, uncertainty_m, fitted, sigmas)."""
    from pipeline.checks import Check

    out = []
    for drive_id, m in sorted(marker_measured.items()):
        if not m["sigmas"] > limit_sigmas:
            continue
        (mx, my), (fx, fy) = m["measured"], m["fitted"]
        dist_mm = 1000.0 * float(np.hypot(fx - mx, fy - my))
        out.append(Check(
            "marker_place_disagrees", "warning",
            f"drive {drive_id}: marker.body_xy_m [{mx:.3f}, {my:.3f}] m, but the fit across the drives puts the "
            f"marker at [{fx:.3f}, {fy:.3f}] m, {dist_mm:.0f} mm away ({m['sigmas']:.1f} times "
            f"marker.body_xy_uncertainty_m {1000 * m['uncertainty_m']:.0f} mm)",
            "re-measure marker.body_xy_m in drive.yaml from the robot's geometric centre (midway between the "
            "axles and between the wheels; x forward, y left), and check that the drive names the marker it "
            "tracks (marker.aruco id or round mark)",
            figures={"drive_id": drive_id, "measured_m": list(m["measured"]), "fitted_m": list(m["fitted"]),
                     "distance_mm": dist_mm, "sigmas": float(m["sigmas"])}))
    return out


def clock_shift_checks(clock_shift: Mapping[str, Mapping], max_shift_s: float,
                       limit_sigmas: float = CLOCK_SHIFT_SIGMAS) -> list:
    """A ``clock_shift_disagrees`` warning for each drive whose clock the fit across the drives shifts
    by more than ``limit_sigmas`` of its sync's uncertainty, or to the fit's bound ``max_shift_s``
    (``clock_shift`` as in the fit's outcome: drive id -> value (s), prior_sd (the sync's
    ``uncertainty_s``)). The sync and the wheels then disagree: a wrong offset, a wheel log of another
    drive, or a track whose time stamps drift."""
    from pipeline.checks import Check

    out = []
    for drive_id, c in sorted(clock_shift.items()):
        value_s, sd_s = float(c["value"]), float(c["prior_sd"])
        sigmas = abs(value_s) / sd_s
        at_bound = abs(value_s) >= 0.999 * max_shift_s
        if not (sigmas > limit_sigmas or at_bound):
            continue
        why = (f"the fit's bound of +-{1000 * max_shift_s:.0f} ms, so the clocks may be further apart" if at_bound
               else f"{sigmas:.1f} times the sync's uncertainty_s {1000 * sd_s:.1f} ms")
        out.append(Check(
            "clock_shift_disagrees", "warning",
            f"drive {drive_id}: the slip fit across the drives shifts its clock by {1000 * value_s:+.1f} ms from "
            f"sync.json's offset (clock_shift_s), {why}",
            "look at the drive's sync (sync.json: its method, candidates and checks) and at its distance and speed "
            "figures; where the offset is known, give it as sync.offset_s in drive.yaml",
            figures={"drive_id": drive_id, "clock_shift_s": value_s, "sync_uncertainty_s": sd_s,
                     "sigmas": float(sigmas), "at_bound": bool(at_bound)}))
    return out
