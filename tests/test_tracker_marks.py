"""Simulated Tracker hand marks: Tracker's export layout, pixel convention and click error."""
from __future__ import annotations

import numpy as np
import pandas as pd

from pipeline.synth.tracker_marks import simulated_hand_marks, tracker_export_text
from pipeline.tracker_io import read_tracker_text, tracker_marks_from_text


def test_marks_round_trip_through_the_tracker_text_reader():
    n = 90
    truth = pd.DataFrame({"frame": np.arange(n), "t_video_s": 5.0 + np.arange(n) / 30.0,
                          "u_px": np.linspace(40, 200, n), "v_px": np.linspace(100, 90, n),
                          "x_m": np.linspace(0, 2, n), "y_m": np.zeros(n),
                          "visible_fraction": np.where(np.arange(n) == 30, 0.4, 1.0)})
    marks = simulated_hand_marks(truth, every=3, click_sigma_px=0.4, seed=3)
    assert len(marks) == 29                          # every 3rd frame, minus the half-hidden one
    df = read_tracker_text(text=tracker_export_text(marks, name="mass A"))
    assert df.attrs["track_name"] == "mass A" and list(df.columns) == ["t", "x", "y", "pixel_x", "pixel_y"]
    ours = truth.assign(score=1.0, lost=False, t_video_s=truth["t_video_s"])
    back, method = tracker_marks_from_text(df, ours)
    assert method == "pixel columns of the export"
    merged = back.merge(truth, on="frame", suffixes=("_mark", ""))
    err = np.hypot(merged["u_px_mark"] - merged["u_px"], merged["v_px_mark"] - merged["v_px"])
    assert 0.3 < np.sqrt(np.mean(err ** 2)) < 0.9   # 0.4 px per axis: RMS 0.57 px expected
    assert abs(float(np.mean(merged["u_px_mark"] - merged["u_px"]))) < 0.2   # no half-pixel bias
