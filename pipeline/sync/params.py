"""Tunables and the result of the clock sync (``sync.json``)."""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Mapping

from pipeline.config import params_from_section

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
    onset_window_spread_s: float | None = None  # how far the start's fit windows move it
    twist_spread_s: float | None = None      # spread of the twist components (motion capture)
    edge_spread_s: float | None = None       # |slip fit - start-of-motion match|
    catch_up_s: float | None = None          # wheels' start until the body is at their speed
    warning: str | None = None               # why an estimate was not used, if one was not
    candidates: list | None = None           # every estimate: method, offset_s, uncertainty_s
    decision: str | None = None              # which candidate was chosen and why

    def to_json(self) -> dict:
        return asdict(self)


def sync_from_meta(meta: Mapping) -> SyncResult | None:
    """The offset given in ``drive.yaml`` (``sync.offset_s``), or None to estimate it."""
    given = (meta.get("sync") or {}).get("offset_s")
    if given is None:
        return None
    return SyncResult(offset_s=float(given), method="given", uncertainty_s=0.0)

