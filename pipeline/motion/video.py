"""The video track as the measured motion: ``track.csv`` through the drive's calibration.

Lost frames are not rows (gaps); ``yaw_rad`` is passed on when the tracker measured it (a
fiducial tag's heading in ``track.csv``).
"""
from __future__ import annotations

from typing import Mapping

import numpy as np
import pandas as pd

from pipeline.errors import PipelineError
from pipeline.motion import YAW_COLUMN


def measured_from_track(track: pd.DataFrame, meta: Mapping, *, drive: str | None = None,
                        file=None) -> pd.DataFrame:
    """``t_source_s, x_m, y_m`` (+ ``yaw_rad``) of the visible frames of ``track.csv``.

    Parameters
    ----------
    track : DataFrame
        ``track.csv`` (``frame, t_video_s, u_px, v_px, score, lost`` [, ``yaw_rad``]).
    meta : mapping
        The drive's metadata (``calibration:``).
    """
    from pipeline.calibration import calibration_from_meta
    from pipeline.trajectory import track_to_world

    world = track_to_world(track, calibration_from_meta(meta, drive=drive, file=file))
    out = pd.DataFrame({"t_source_s": world["t_video_s"].to_numpy(float),
                        "x_m": world["x_m"].to_numpy(float), "y_m": world["y_m"].to_numpy(float)})
    if YAW_COLUMN in track.columns and "frame" in world.columns and "frame" in track.columns:
        # a tag measured the heading (world frame)
        yaw = track.set_index("frame")[YAW_COLUMN].reindex(world["frame"]).to_numpy(float)
        if not np.all(np.isfinite(yaw)):
            raise PipelineError("yaw_rad is empty in a frame that is not lost", drive=drive,
                                key="yaw_rad")
        out[YAW_COLUMN] = np.unwrap(yaw)
    return out
