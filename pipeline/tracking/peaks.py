"""Sub-pixel peak fits on a correlation score map."""
from __future__ import annotations

import numpy as np


def quadratic_peak(score: np.ndarray, iy: int, ix: int) -> tuple[float, float]:
    """Sub-pixel peak offset (dx, dy) from a least-squares 2-D quadratic on the 3x3 neighbourhood.

    Returns (0, 0) at the edge of the score map (no neighbourhood to fit) or when the fit has
    no maximum; offsets are clipped to half a pixel.
    """
    h, w = score.shape
    if iy < 1 or ix < 1 or iy > h - 2 or ix > w - 2:
        return 0.0, 0.0
    z = score[iy - 1:iy + 2, ix - 1:ix + 2].tolist()   # plain floats: 9 values, no numpy overhead
    col = [z[0][j] + z[1][j] + z[2][j] for j in range(3)]
    row = [sum(z[i]) for i in range(3)]
    # f = a + b x + c y + d x^2 + e x y + f y^2 on x, y in {-1, 0, 1}
    b = (col[2] - col[0]) / 6.0
    c = (row[2] - row[0]) / 6.0
    d = (col[0] + col[2]) / 6.0 - col[1] / 3.0
    f = (row[0] + row[2]) / 6.0 - row[1] / 3.0
    e = (z[2][2] + z[0][0] - z[0][2] - z[2][0]) / 4.0
    det = 4 * d * f - e * e
    if det <= 0 or d >= 0:
        return 0.0, 0.0
    dx = (e * c - 2 * f * b) / det
    dy = (e * b - 2 * d * c) / det
    return min(max(dx, -0.5), 0.5), min(max(dy, -0.5), 0.5)


def gaussian_peak(score: np.ndarray, iy: int, ix: int) -> tuple[float, float]:
    """Sub-pixel peak offset (dx, dy) from separable 3-point Gaussian fits (log-parabola)."""
    h, w = score.shape
    if iy < 1 or ix < 1 or iy > h - 2 or ix > w - 2:
        return 0.0, 0.0
    eps = 1e-6
    z = np.log(np.clip(score[iy - 1:iy + 2, ix - 1:ix + 2].astype(np.float64), eps, None))

    def one(lm: float, c0: float, rp: float) -> float:
        den = lm - 2 * c0 + rp
        return 0.0 if den >= 0 else float(np.clip(0.5 * (lm - rp) / den, -0.5, 0.5))

    return one(z[1, 0], z[1, 1], z[1, 2]), one(z[0, 1], z[1, 1], z[2, 1])
