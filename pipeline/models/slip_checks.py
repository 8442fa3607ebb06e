"""The slip fit's checks on what a person set up: a tape-measured marker place and a drive's clock
sync, each against what the fit across the drives found (``checks`` of the fit's outcome, in
``study/surfaces.json`` and the fold fits; docs/formats.md, "Checks")."""
from __future__ import annotations

from typing import Mapping, Sequence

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


def clock_shift_sigmas(value_s: float, sd_s: float) -> float:
    """A fitted clock shift ``value_s`` (s) in its sync's uncertainties ``sd_s`` (s): ``|value| / sd``."""
    return abs(float(value_s)) / float(sd_s)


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
        sigmas = clock_shift_sigmas(value_s, sd_s)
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


def clock_shift_rows(drive_id: str, sync: Mapping, fits: Sequence[tuple[str, str, Mapping]]) -> list[dict]:
    """What the reports show of a drive's clock: its sync against the clock shift each slip fit that
    used the drive applied to it, in the sync's uncertainties, with the fit's verdict.

    Parameters
    ----------
    drive_id : str
    sync : mapping
        The drive's ``sync.json`` (``offset_s``, ``uncertainty_s``, ``method``).
    fits : sequence of (label, file, content)
        The fits to show, each with a label (``surface fit``, ``prediction fold 0``), the file it is
        read from and its content: a ``study/surfaces/<robot>/<surface>.json`` (or its
        ``surfaces.json`` entry, ``drives``) or a fold fit (``fitted_on``), both with ``models.slip``.
        A fold that holds the drive out gives a row without a shift (``note``: held out); a fit
        the drive is not in at all, none.

    Returns
    -------
    list of dict
        One per fit the drive is in: ``fit``, ``file``, ``offset_s`` and ``uncertainty_s`` (s, the
        sync's), ``clock_shift_s`` (s, the fitted shift, None where the fit has none for the drive),
        ``offset_shifted_s`` (s, ``offset_s + clock_shift_s``: the offset the slip fit's paths match
        at, to first order), ``sigmas`` (``|clock_shift_s| / uncertainty_s``), ``verdict``
        (``agrees``, ``clock_shift_disagrees`` where the fit warned about the drive, or ``none``)
        and ``note`` (the warning's message, or why there is no shift).
    """
    offset_s, sd_s = sync.get("offset_s"), sync.get("uncertainty_s")
    rows = []
    for label, file, content in fits:
        drives = content.get("fitted_on", content.get("drives")) or []
        held_out = drive_id in (content.get("held_out") or []) and drive_id not in drives
        if drive_id not in drives and not held_out:
            continue
        slip = (content.get("models") or {}).get("slip") or {}
        row = {"fit": label, "file": file, "offset_s": offset_s, "uncertainty_s": sd_s, "clock_shift_s": None,
               "offset_shifted_s": None, "sigmas": None, "verdict": "none", "note": ""}
        shift = (slip.get("clock_shift_s") or {}).get(drive_id)
        if held_out:
            row["note"] = "held out: this fold predicts the drive from the others, it fits no clock of it"
        elif not slip:
            row["note"] = "no slip fit in this file"
        elif not slip.get("ok", False):      # the outcome's message says why ("the slip fit failed: ...")
            msg = slip.get("message") or "the slip fit failed"
            row["note"] = f"the slip model {msg}" if msg.startswith("does not apply") else msg
        elif shift is None:
            row["note"] = ("no clock shift fitted: the offset is exact (given in drive.yaml, sync.offset_s)"
                           if not sd_s else "no clock shift fitted for this drive")
        else:
            value_s, prior_sd_s = float(shift["value"]), float(shift["prior_sd"])
            warned = [c for c in slip.get("checks") or [] if c.get("name") == "clock_shift_disagrees"
                      and (c.get("figures") or {}).get("drive_id") == drive_id]
            row.update(clock_shift_s=value_s, sigmas=clock_shift_sigmas(value_s, prior_sd_s),
                       offset_shifted_s=None if offset_s is None else float(offset_s) + value_s,
                       verdict="clock_shift_disagrees" if warned else "agrees",
                       note=warned[0].get("message", "") if warned else "")
        rows.append(row)
    return rows
