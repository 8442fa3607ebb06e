"""The calibration plane: homography helpers and the drive's plane (ideal px -> the marker's
plane)."""
from __future__ import annotations

import numpy as np


def apply_h3(H: np.ndarray, u, v):
    """Apply a homography (3, 3) to points (scalars or arrays)."""
    w = H[2, 0] * u + H[2, 1] * v + H[2, 2]
    return (H[0, 0] * u + H[0, 1] * v + H[0, 2]) / w, (H[1, 0] * u + H[1, 1] * v + H[1, 2]) / w


def homography_jacobian(H: np.ndarray, u: float, v: float) -> np.ndarray:
    """The Jacobian (2, 2) of the homography ``H`` at (u, v)."""
    x, y = apply_h3(H, u, v)
    w = H[2, 0] * u + H[2, 1] * v + H[2, 2]
    return np.array([[H[0, 0] - x * H[2, 0], H[0, 1] - x * H[2, 1]],
                     [H[1, 0] - y * H[2, 0], H[1, 1] - y * H[2, 1]]]) / w


def plane_of(meta: dict, drive: str | None, meta_path, video=None) -> np.ndarray | None:
    """The calibration's homography (ideal px -> the marker's plane), or None for a scale
    stick or no calibration (the alignment then runs in the image)."""
    if not meta.get("calibration"):
        return None
    from pipeline.calibration import calibration_from_meta

    cal = calibration_from_meta(meta, drive=drive, file=meta_path, video=video)
    return cal.H if cal.kind == "homography" else None
