"""The coordinates the slip model's joint fit (:mod:`pipeline.models.slip`) moves in, and its tolerance.

The tyre's ``mu, B, C`` are strongly correlated: drives that hardly saturate the tyres determine the
cornering (slip) stiffness per unit load ``K = mu B C`` (the force slope at zero slip) and only weakly
the friction limit ``mu`` and the shape. Along the valley ``mu B C = const`` a trust region in
``(mu, B, C)``, even scaled per column (``x_scale="jac"``), takes short steps (the valley is a curved,
diagonal one there). The fit therefore moves in

    ``log K = log(mu B C)``, ``log mu``, ``C``, ``E``, ``r_e``, ``f``, the point's place

(:data:`FIT_NAMES`): the two combinations the data separate are axes (the column scaling then reaches
along the weak one), a product is a sum, and ``B = K / (mu C)``. Every value, standard error and
bound a fit reports stays in the physical names (:data:`pipeline.models.slip.PARAM_NAMES`); the
standard errors by the delta method (:func:`physical_covariance`).

The box in the fit's coordinates: ``mu``'s bounds, and ``K`` between the product of the physical
lower bounds and :data:`STIFFNESS_MAX`; ``B``'s own bounds (1-200) are not a box there and only checked
afterwards (``parameters_at_bounds``, which names ``mu_B_C``, :data:`STIFFNESS_NAME`, where ``K`` reached its cap).

The tolerance (:func:`cost_tolerance`) is judged against the data's noise, not scipy's 1e-8: a step
that lowers the cost by less than what moving :data:`FTOL_SIGMAS` of a standard error along the best
determined direction is worth ends the fit.
"""
from __future__ import annotations

import numpy as np

#: the physical parameters' order at the head of the fit's vector (:data:`pipeline.models.slip.PARAM_NAMES`)
_MU, _B, _C = 0, 1, 2
#: the fit's coordinates, in the order of the physical parameters they replace
FIT_NAMES = ("log_stiffness", "log_mu", "pacejka_C", "pacejka_E", "effective_radius_m", "rolling_resistance",
             "point_x_m", "point_y_m")
#: the largest slip stiffness per unit load ``K = mu B C`` the fit may reach. Rubber tyres have ~10-30
#: (the example floors' truths: 13.3, 6.2 and 0.45); the physical bounds' product (796) allowed tread
#: stiffer than any tyre, and the model's step rule (RK4's stability, ``h k <= 2.5``, k growing with
#: ``K g / v``) takes ~8 times more steps there than at 100. Measured on three 3-s straight drives on the
#: synthetic ice (``make scale``'s N = 32, wet_ice): their surface fit went to ``K`` 796 (mu 0.48, B 1194,
#: rolling resistance at its bound 0.3) in 561 s; capped at 100 it ends at a lower cost (7.5e-4 against
#: 8.6e-4 m^2) in 11.5 s, still at the cap (the drives do not determine the tyre), which it reports.
STIFFNESS_MAX = 100.0
#: the name ``parameters_at_bounds`` gives the stiffness at its cap
STIFFNESS_NAME = "mu_B_C"
#: the fit stops where a step gains less than this many standard errors' worth of cost: a step of
#: ``d`` standard errors changes the cost ``sum r^2 / 2`` by ``d^2 s^2 / 2`` of a total ``n s^2 / 2``
#: (``n`` residuals, ``s`` their rms), so the relative tolerance is ``d^2 / n`` (0.1: a hundredth of a
#: chi-square unit, far below what the fit's standard errors resolve)
FTOL_SIGMAS = 0.1


def stiffness(theta: np.ndarray) -> float:
    """``K = mu B C`` of physical parameters ``theta`` (their head ``mu, B, C``)."""
    return float(theta[_MU] * theta[_B] * theta[_C])


def stiffness_max(hi: np.ndarray) -> float:
    """The largest ``K`` the fit may reach under the physical upper bounds ``hi``: their product or
    :data:`STIFFNESS_MAX`, the smaller."""
    return min(stiffness(hi), STIFFNESS_MAX)


def to_fit(theta: np.ndarray) -> np.ndarray:
    """The fit's coordinates (:data:`FIT_NAMES`) of physical parameters ``theta`` (n,): its head
    ``mu, B, C, ...``; every entry but the first two as it is (the fit's nuisances follow them)."""
    q = np.array(theta, float)
    mu, b, c = theta[_MU], theta[_B], theta[_C]
    q[_MU], q[_B] = np.log(mu * b * c), np.log(mu)
    return q


def from_fit(q: np.ndarray) -> np.ndarray:
    """The physical parameters of the fit's coordinates ``q`` (n,) (:func:`to_fit`'s inverse)."""
    theta = np.array(q, float)
    mu = np.exp(q[_B])
    theta[_MU], theta[_B] = mu, np.exp(q[_MU]) / (mu * q[_C])
    return theta


def physical_jacobian(q: np.ndarray) -> np.ndarray:
    """``d theta / d q`` (n, n) at the fit's coordinates ``q`` (n,): ``mu = e^{q1}``,
    ``B = e^{q0 - q1} / C``, the identity elsewhere."""
    theta = from_fit(q)
    mu, b, c = theta[_MU], theta[_B], theta[_C]
    T = np.eye(q.size)
    T[_MU, :3] = (0.0, mu, 0.0)
    T[_B, :3] = (b, -b, -b / c)
    return T


def fit_bounds(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box of the fit's coordinates from the physical bounds ``lo, hi`` (n_p,): ``mu``'s, and
    ``K = mu B C`` from the product of the lower bounds to that of the upper ones or
    :data:`STIFFNESS_MAX`, the smaller."""
    qlo, qhi = np.array(lo, float), np.array(hi, float)
    qlo[_MU], qhi[_MU] = np.log(stiffness(lo)), np.log(stiffness_max(hi))
    qlo[_B], qhi[_B] = np.log(lo[_MU]), np.log(hi[_MU])
    return qlo, qhi


def fit_columns(J: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The Jacobian ``J`` (m, n) of residuals by the physical parameters, by the fit's coordinates
    ``q`` (n,) instead (the chain rule: ``J T``, :func:`physical_jacobian`)."""
    return J @ physical_jacobian(q)


def physical_covariance(cov_q: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The covariance (n, n) of the physical parameters from the fit's ``cov_q`` (n, n) at ``q``:
    ``T cov T^T`` (the delta method)."""
    T = physical_jacobian(q)
    return T @ cov_q @ T.T


def cost_tolerance(n_residuals: int) -> float:
    """``least_squares``' ``ftol`` for a fit of ``n_residuals`` residuals (see :data:`FTOL_SIGMAS`)."""
    return float(FTOL_SIGMAS ** 2 / max(int(n_residuals), 1))
