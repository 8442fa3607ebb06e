"""Broken variants of a good drive, one fault each, for the error-behaviour tests (issue 8).

Each builder copies the good drive folder to ``raw/<case>/`` and breaks one thing. ``DATA_CASES``
are data errors (only that drive's job fails); ``METADATA_CASES`` refuse the run up front.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import yaml


def _copy(good: Path, raw: Path, case: str) -> Path:
    folder = raw / case
    shutil.copytree(good, folder)
    for path in folder.rglob("*"):
        path.chmod(0o755 if path.is_dir() else 0o644)
    shutil.rmtree(folder / "truth", ignore_errors=True)
    return folder


def _edit_meta(folder: Path, edit) -> None:
    meta = yaml.safe_load((folder / "drive.yaml").read_text())
    edit(meta)
    (folder / "drive.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))


def _edit_log(folder: Path, edit) -> None:
    log = pd.read_csv(folder / "wheels.csv")
    log = edit(log)
    log.to_csv(folder / "wheels.csv", index=False)


def truncated_video(folder: Path) -> None:
    data = (folder / "video.mp4").read_bytes()
    (folder / "video.mp4").write_bytes(data[: len(data) // 3])


def empty_video(folder: Path) -> None:
    (folder / "video.mp4").write_bytes(b"")


def not_a_video(folder: Path) -> None:
    (folder / "video.mp4").write_text("this is a shopping list, not a video\n" * 50)


def t_not_increasing(folder: Path) -> None:
    def edit(log):
        log.loc[10, "t_s"] = log.loc[9, "t_s"] - 0.01
        return log
    _edit_log(folder, edit)


def missing_wheel_column(folder: Path) -> None:
    _edit_log(folder, lambda log: log.drop(columns=[c for c in log.columns if c.startswith("RR_")]))


def nan_in_log(folder: Path) -> None:
    def edit(log):
        angle = [c for c in log.columns if c.startswith("FL_") and c.endswith(("_rad", "_ticks"))][0]
        log[angle] = log[angle].astype(float)
        log.loc[15, angle] = np.nan
        return log
    _edit_log(folder, edit)


def marker_outside_image(folder: Path) -> None:
    _edit_meta(folder, lambda m: m["marker"].update(center_px=[5000.0, 20.0]))


def marker_never_visible(folder: Path) -> None:
    """The same video length and size, but plain grey frames: the marker is never seen."""
    cap = cv2.VideoCapture(str(folder / "video.mp4"))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    fps = cap.get(cv2.CAP_PROP_FPS)
    cap.release()
    writer = cv2.VideoWriter(str(folder / "video.tmp.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    rng = np.random.default_rng(1)
    for _ in range(n):
        writer.write(np.clip(128 + rng.normal(0, 2, (h, w, 3)), 0, 255).astype(np.uint8))
    writer.release()
    (folder / "video.tmp.mp4").replace(folder / "video.mp4")


def collinear_calibration(folder: Path) -> None:
    def edit(meta):
        meta["calibration"] = {"image_points": [[10, 10], [20, 20], [30, 30], [40, 40]],
                               "world_points": [[0, 0], [1, 1], [2, 2], [3, 3]]}
    _edit_meta(folder, edit)


def no_motion_in_log(folder: Path) -> None:
    """Wheels that never turn while the marker moves: the sync stage names the wheel log."""
    def edit(log):
        for col in log.columns:
            if col != "t_s":
                log[col] = log[col].iloc[0] * 0 + (log[col].iloc[0] if col.endswith(("_rad", "_ticks")) else 0)
        return log
    _edit_log(folder, edit)


def wrapping_ticks(folder: Path) -> None:
    """Not a fault: angles as 12-bit tick counters that wrap several times; must give the same result."""
    ticks_per_rev = 2048

    def edit(log):
        for wheel in ("FL", "FR", "RL", "RR"):
            angle = log.pop(f"{wheel}_rad")
            counts = np.round(angle / (2 * np.pi) * ticks_per_rev).astype(np.int64) + 3000
            log.insert(1, f"{wheel}_ticks", np.mod(counts, 2 ** 12))
        return log
    _edit_log(folder, edit)
    _edit_meta(folder, lambda m: m.update(encoder={"ticks_per_rev": ticks_per_rev, "counter_bits": 12}))


# case -> (builder, failing rule, file the message names, words it must contain besides drive and file)
DATA_CASES = {
    "truncated_video": (truncated_video, "track", "video.mp4", "video"),
    "empty_video": (empty_video, "track", "video.mp4", "video"),
    "not_a_video": (not_a_video, "track", "video.mp4", "video"),
    "t_not_increasing": (t_not_increasing, "commanded", "wheels.csv", "t_s must be strictly increasing"),
    "missing_wheel_column": (missing_wheel_column, "commanded", "wheels.csv", "missing column"),
    "nan_in_log": (nan_in_log, "commanded", "wheels.csv", "key/column 'FL_"),
    "marker_outside_image": (marker_outside_image, "track", "drive.yaml", "marker.center_px"),
    "marker_never_visible": (marker_never_visible, "track", "drive.yaml", "marker.center_px"),
    "collinear_calibration": (collinear_calibration, "track", "drive.yaml", "calibration.image_points"),
    "no_motion_in_log": (no_motion_in_log, "sync", "wheels.csv", "the wheel log shows no motion"),
}
GOOD_CASES = {"wrapping_ticks": wrapping_ticks}


def build(good: Path, raw: Path, case: str) -> Path:
    folder = _copy(good, raw, case)
    builder = DATA_CASES[case][0] if case in DATA_CASES else GOOD_CASES[case]
    builder(folder)
    return folder
