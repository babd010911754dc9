"""The second-order divided-difference arrival update (mhe.second_order): exact where the
closed form is known, and the Kalman filter on a linear-Gaussian model (inside the MHE:
tests/test_mhe_linear.py)."""
import numpy as np
import pytest

from mhe.filter import FilterConfig
from mhe.kalman import StageModel
from mhe.linear import kalman_filter, linear_bundle, linear_spec
from mhe.second_order import STEP, StageValues, _differences, dd2_pass
from mhe.window import stage_linearisation
from test_mhe_linear import Q, SIGMA_M, _kalman_variances, _record


def _points(m, chol):
    return np.hstack([m[:, None], m[:, None] + STEP * chol, m[:, None] - STEP * chol])


def test_differences_are_exact_for_separable_quadratics():
    """y = sum_i c_i z_i^2 + b' z, z ~ N(m, diag(s^2)): E[y] = sum c_i (m_i^2 + s_i^2) + b'm and
    Var[y] = sum (2 c_i m_i + b_i)^2 s_i^2 + 2 c_i^2 s_i^4 (closed form)."""
    rng = np.random.default_rng(0)
    m, s = rng.normal(size=4), rng.uniform(0.2, 2.0, 4)
    c, b = rng.normal(size=4), rng.normal(size=4)
    z = _points(m, np.diag(s))
    y = (c[:, None] * z ** 2 + b[:, None] * z).sum(axis=0)[None, :]
    mean, s1, s2 = _differences(y, 4)
    var = (s1 @ s1.T + s2 @ s2.T)[0, 0]
    assert mean[0] == pytest.approx(np.sum(c * (m ** 2 + s ** 2) + b * m), rel=1e-12)
    assert var == pytest.approx(np.sum((2 * c * m + b) ** 2 * s ** 2 + 2 * c ** 2 * s ** 4),
                                rel=1e-12)


def test_differences_see_a_product_of_correlated_factors():
    """y = a b with corr(a, b) = rho: Var = ma^2 sb^2 + mb^2 sa^2 + 2 rho ma mb sa sb
    + sa^2 sb^2 (1 + rho^2). The first-order part misses the last term; the second differences
    hold the part of it along each column of the Cholesky factor (DD2 keeps no cross terms)."""
    ma, mb, sa, sb, rho = 3.0, 0.1, 2.0, 0.05, -0.8
    p = np.array([[sa ** 2, rho * sa * sb], [rho * sa * sb, sb ** 2]])
    chol = np.linalg.cholesky(p)
    z = _points(np.array([ma, mb]), chol)
    mean, s1, s2 = _differences((z[0] * z[1])[None, :], 2)
    first = (s1 @ s1.T)[0, 0]
    second = (s2 @ s2.T)[0, 0]
    assert mean[0] == pytest.approx(ma * mb + rho * sa * sb, rel=1e-12)     # exact: E[ab]
    assert first == pytest.approx(ma ** 2 * sb ** 2 + mb ** 2 * sa ** 2
                                  + 2 * rho * ma * mb * sa * sb, rel=1e-12)
    # along the columns: (L_1' H L_1)^2 / 2 = 2 (rho sa sb)^2 with H = [[0, 1], [1, 0]]
    assert second == pytest.approx(2 * (rho * sa * sb) ** 2, rel=1e-12)
    assert 0 < second < (sa * sb) ** 2 * (1 + rho ** 2)


def test_dd2_is_the_kalman_filter_on_a_linear_model():
    case, t, y = _record(seed=3, missing=())
    x0, p0 = np.zeros(4), np.diag([4.0, 4.0, 1.0, 1.0])
    _, pred = kalman_filter(case, t, y, SIGMA_M, Q, x0, p0)
    bundle = linear_bundle(case, t, t[:-1], y, SIGMA_M, Q)
    values = StageValues(StageModel(stage_linearisation(linear_spec(case, 1))))
    for n in (1, 7, len(t) - 1):
        m, p = dd2_pass(values, bundle, x0, p0, 0, n)
        np.testing.assert_allclose(m, pred[n], atol=1e-9)
        np.testing.assert_allclose(np.diag(p), _kalman_variances(case, t, y, p0)[n], rtol=1e-9)


def test_an_unknown_arrival_is_refused():
    with pytest.raises(ValueError, match="arrival must be one of"):
        FilterConfig(arrival="unscented")
