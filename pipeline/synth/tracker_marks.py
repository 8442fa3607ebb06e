"""Simulated Tracker hand marks for a synthetic drive: ``raw/<id>/tracker.txt``.

A Tracker user marks the point by hand on some frames (here every ``every``-th frame) with a click
error of a fraction of a pixel, then exports the data as tab-separated text: a name line, a header
(``t, x, y, pixel x, pixel y``) and one row per marked step. Tracker's pixel coordinates put the
centre of the top-left pixel at (0.5, 0.5), ours at (0, 0). The marks come from the drive's
``truth/marker.csv``, so the pipeline's ``tracker_comparison.json`` measures how far our track lies
from such a user's marks.

``python -m pipeline.synth.tracker_marks raw/paper_straight [--every 3] [--click-sigma-px 0.4]``
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from pipeline.io import atomic_path


def simulated_hand_marks(truth_marker: pd.DataFrame, *, every: int = 3, click_sigma_px: float = 0.4,
                         seed: int = 11) -> pd.DataFrame:
    """Hand marks on every ``every``-th fully visible frame, with Gaussian click error.

    Parameters
    ----------
    truth_marker : DataFrame
        ``truth/marker.csv``: ``frame, t_video_s, u_px, v_px, x_m, y_m`` (and ``visible_fraction``).

    Returns
    -------
    DataFrame
        ``t, x, y, pixel_x, pixel_y``: Tracker's step time (s from the first frame), world position
        (m) and image position in Tracker's pixel convention.
    """
    marks = truth_marker.iloc[::every]
    if "visible_fraction" in marks.columns:
        marks = marks[marks["visible_fraction"] >= 0.999]
    rng = np.random.default_rng(seed)
    click = rng.normal(0.0, click_sigma_px, size=(len(marks), 2))
    return pd.DataFrame({
        "t": marks["t_video_s"].to_numpy() - float(truth_marker["t_video_s"].iloc[0]),
        "x": marks["x_m"].to_numpy(), "y": marks["y_m"].to_numpy(),
        "pixel_x": marks["u_px"].to_numpy() + click[:, 0] + 0.5,
        "pixel_y": marks["v_px"].to_numpy() + click[:, 1] + 0.5,
    })


def tracker_export_text(marks: pd.DataFrame, *, name: str = "mass A") -> str:
    """Tracker's tab-separated data export of ``marks`` (name line, header, rows)."""
    lines = [name, "t\tx\ty\tpixel x\tpixel y"]
    lines += [f"{r.t:.6f}\t{r.x:.6f}\t{r.y:.6f}\t{r.pixel_x:.2f}\t{r.pixel_y:.2f}"
              for r in marks.itertuples()]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("drive_dir", type=Path)
    parser.add_argument("--every", type=int, default=3)
    parser.add_argument("--click-sigma-px", type=float, default=0.4)
    args = parser.parse_args(argv)
    truth = pd.read_csv(args.drive_dir / "truth" / "marker.csv")
    marks = simulated_hand_marks(truth, every=args.every, click_sigma_px=args.click_sigma_px)
    with atomic_path(args.drive_dir / "tracker.txt") as tmp:
        tmp.write_text(tracker_export_text(marks), encoding="utf-8")
    print(f"wrote {args.drive_dir / 'tracker.txt'}: {len(marks)} marks")


if __name__ == "__main__":
    main()
