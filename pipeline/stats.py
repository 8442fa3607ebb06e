"""Small statistics shared by the stages that fit to time series (sync, kinematic calibration)."""

from __future__ import annotations

import numpy as np


def effective_sample_fraction(residual: np.ndarray) -> float:
    """N_eff / N of a residual series from its autocorrelation.

    Neighbouring residuals of a smoothed time series are correlated, so N samples carry the
    information of fewer independent ones; standard errors scale with 1 / sqrt(N_eff).

    Parameters
    ----------
    residual : ndarray, shape (N,)
        Fit residuals in time order.

    Returns
    -------
    float
        N_eff / N in (0, 1]: 1 / (1 + 2 * sum of the autocorrelations up to their first
        non-positive lag) (Bartlett); 1 for fewer than 4 samples or a constant series.
    """
    r = residual - residual.mean()
    denom = float(np.dot(r, r))
    if denom == 0.0 or r.size < 4:
        return 1.0
    total = 0.0
    for lag in range(1, r.size // 2):
        rho = float(np.dot(r[:-lag], r[lag:])) / denom
        if rho <= 0.0:
            break
        total += rho
    return 1.0 / (1.0 + 2.0 * total)
