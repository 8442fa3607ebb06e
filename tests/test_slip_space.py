"""The slip fit's coordinates (log(mu B C), log mu, ...) and its noise-judged tolerance."""
from __future__ import annotations

import numpy as np
import pytest

from pipeline.models import slip_space as space
from pipeline.models.slip import PARAM_NAMES, Slip

ROBOT = dict(wheel_radius_m=0.064)
#: the lab floor's truth (mu 0.7, B 10, C 1.9: K 13.3), then two nuisances (a heading, a clock shift)
Z = np.array([0.7, 10.0, 1.9, 0.97, 0.0615, 0.03, -0.04, 0.01, 0.3, 0.004])


def test_the_fit_coordinates_are_the_stiffness_and_the_friction_limit_and_round_trip():
    q = space.to_fit(Z)
    assert q[0] == pytest.approx(np.log(0.7 * 10.0 * 1.9)) and q[1] == pytest.approx(np.log(0.7))
    assert np.array_equal(q[2:], Z[2:])                      # everything else as it is
    assert space.from_fit(q) == pytest.approx(Z, rel=1e-14)
    assert len(space.FIT_NAMES) == len(PARAM_NAMES) and space.FIT_NAMES[2:] == PARAM_NAMES[2:]


def test_the_chain_rule_matrix_is_the_derivative_of_the_physical_parameters():
    q = space.to_fit(Z)
    T = space.physical_jacobian(q)
    step = 1e-6
    fd = np.column_stack([(space.from_fit(q + step * e) - space.from_fit(q - step * e)) / (2 * step)
                          for e in np.eye(q.size)])
    # central differences of exp: their error ~ step^2 B / 6 ~ 2e-12, rounding ~ 1e-16 B / step ~ 1e-9
    assert np.max(np.abs(fd - T)) < 1e-8
    J = np.arange(3.0 * q.size).reshape(3, q.size)
    assert space.fit_columns(J, q) == pytest.approx(J @ fd, abs=1e-6)


def test_the_covariance_is_carried_to_the_physical_names_by_the_delta_method():
    """A fit whose coordinates are known to 1 % in K and 10 % in mu, independently: B = K / (mu C)
    is then known to sqrt(1 % ^2 + 10 % ^2) (the 10 % in mu cancels in K, not in B)."""
    q = space.to_fit(Z)
    cov_q = np.diag(np.r_[0.01 ** 2, 0.1 ** 2, np.full(q.size - 2, 1e-12)])
    se = np.sqrt(np.diag(space.physical_covariance(cov_q, q)))
    assert se[0] == pytest.approx(0.1 * 0.7, rel=1e-9)
    assert se[1] == pytest.approx(np.hypot(0.01, 0.1) * 10.0, rel=1e-4)


def test_the_fit_box_holds_mu_and_the_stiffness_within_the_physical_bounds_and_its_cap():
    lo, hi = Slip().bounds(ROBOT)
    qlo, qhi = space.fit_bounds(lo, hi)
    assert np.exp(qlo[1]) == pytest.approx(lo[0]) and np.exp(qhi[1]) == pytest.approx(hi[0])
    assert np.exp(qlo[0]) == pytest.approx(lo[0] * lo[1] * lo[2])
    # the stiffness capped below the bounds' product (796): tread stiffer than a tyre costs steps
    assert hi[0] * hi[1] * hi[2] > space.STIFFNESS_MAX
    assert np.exp(qhi[0]) == pytest.approx(space.STIFFNESS_MAX)
    assert np.array_equal(qlo[2:], lo[2:]) and np.array_equal(qhi[2:], hi[2:])
    assert np.all(qlo < space.to_fit(Z[:len(lo)])) and np.all(space.to_fit(Z[:len(lo)]) < qhi)


def test_the_cost_tolerance_is_a_tenth_of_a_standard_error_of_the_residuals():
    # 4000 residuals (2 per tracked sample): 0.1^2 / 4000
    assert space.cost_tolerance(4000) == pytest.approx(2.5e-6)
    assert space.cost_tolerance(0) == pytest.approx(0.01)


def test_docs_quote_the_stiffness_cap():
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parent.parent / "docs" / "model.md").read_text(encoding="utf-8")
    quoted = re.search(r"up to (\d+(?:\.\d+)?) \(`STIFFNESS_MAX`", text)
    assert quoted and float(quoted.group(1)) == space.STIFFNESS_MAX
