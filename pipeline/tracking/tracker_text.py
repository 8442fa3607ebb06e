"""The track as a Tracker-importable data track (``track_tracker.txt``)."""
from __future__ import annotations

import pandas as pd


def to_tracker_text(track: pd.DataFrame, *, width: int, height: int,
                    name: str = "slipstudy marker") -> str:
    """Our track as delimited text that Tracker imports as a data track.

    Tracker's data-track format: an optional first line with the track's name, then a header
    row of column names (``t``, ``x``, ``y``), then one tab-separated row per step. Positions
    are in Tracker's *default* coordinate system of the video (origin at the image centre,
    y up, 1 unit = 1 pixel), so the imported track lies on the marker in a fresh Tracker tab.
    Tracker's image positions put pixel corners on integers (pixel centres at ``+0.5``);
    ours (OpenCV's) put pixel centres on integers. Lost frames are left out (no invented
    positions); ``frame`` and ``score`` columns follow for reference.
    """
    ok = ~track["lost"].astype(bool)
    t = track.loc[ok, "t_video_s"].to_numpy(float)
    x = track.loc[ok, "u_px"].to_numpy(float) + 0.5 - width / 2.0
    y = height / 2.0 - (track.loc[ok, "v_px"].to_numpy(float) + 0.5)
    lines = [name, "t\tx\ty\tframe\tscore"]
    for ti, xi, yi, fi, si in zip(t, x, y, track.loc[ok, "frame"], track.loc[ok, "score"]):
        lines.append(f"{ti:.6f}\t{xi:.4f}\t{yi:.4f}\t{int(fi)}\t{si:.4f}")
    return "\n".join(lines) + "\n"
