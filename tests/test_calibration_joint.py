"""Joint (errors-in-variables) calibration: the pieces that are finished and checked.

The spline of the motion against closed-form polynomials, and the NLP's hand-assembled sparse
Jacobian (the Gauss-Newton Hessian IPOPT gets is built from it) against finite differences.
The end-to-end accuracy tests wait for the solver's convergence (see calibration/joint.py).
"""
import numpy as np

from calibration.joint_nlp import JointData, JointProblem
from calibration.joint_spline import UniformSpline
from calibration.parameters import SensorParameters

POLY_TOL = 1e-9          # a cubic is reproduced exactly by a cubic spline (units of the data)
JAC_REL_TOL = 1e-5       # finite-difference step 1e-6 on O(1) residuals


def test_spline_reproduces_a_cubic_and_its_derivatives():
    spline = UniformSpline.covering(0.0, 2.0, 0.1)
    t = np.linspace(0.0, 2.0, 301)
    x = 1.0 - 2.0 * t + 0.5 * t ** 2 + 0.3 * t ** 3
    coef = spline.fit(t, x[:, None], smoothing=0.0)
    np.testing.assert_allclose(spline.evaluate(coef, t)[:, 0], x, atol=POLY_TOL)
    np.testing.assert_allclose(spline.evaluate(coef, t, 1)[:, 0], -2.0 + t + 0.9 * t ** 2,
                               atol=1e-7)
    np.testing.assert_allclose(spline.evaluate(coef, t, 2)[:, 0], 1.0 + 1.8 * t, atol=1e-6)


def test_spline_refuses_times_outside_its_domain():
    spline = UniformSpline.covering(0.0, 1.0, 0.1)
    try:
        spline.basis([1.5])
    except ValueError as err:
        assert "domain" in str(err)
    else:
        raise AssertionError("a time outside the domain was accepted")


def test_sparse_jacobian_matches_finite_differences():
    n, s = 30, 2
    rng = np.random.default_rng(0)
    data = JointData(n + 4, np.arange(n), rng.normal(size=(n, 12)),
                     rng.normal(size=(n, 3)) * 1e-2, rng.normal(size=(n, s)), np.ones((n, s)),
                     np.zeros(n, int), np.arange(n), rng.normal(size=(n, 4)),
                     rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), 3.0, 2.0)
    centres = [SensorParameters(rng.normal(size=3), rng.normal(size=3)) for _ in range(s)]
    prob = JointProblem(data, centres, 1, threads=1)
    x = rng.normal(size=prob.n_x) * 0.3
    x[-1] = 0.01
    r, jac = prob.residual_jacobian(x)
    eps = 1e-6
    num = np.empty(jac.shape)
    for c in range(prob.n_x):
        xp = x.copy()
        xp[c] += eps
        num[:, c] = (prob.residual_jacobian(xp)[0] - r) / eps
    err = np.abs(jac.toarray() - num).max()
    assert err < JAC_REL_TOL * np.abs(num).max(), err
