"""The window machinery against a textbook Kalman filter on a linear-Gaussian model."""
import numpy as np
import pytest

from mhe.filter import FilterConfig, SlidingWindow, _window_starts
from mhe.linear import (kalman_filter, linear_bundle, linear_case, linear_spec, simulate_linear,
                        transition)
from mhe.window import build_window

ATOL_STATE = 1e-6          # m, m/s: MHE vs Kalman filter (the figure)
RTOL_VAR = 1e-6            # relative, marginal variances
N_STAGES = 8
DT_S = 0.1
SIGMA_M = 0.3
Q = np.array([0.5, 0.2])   # (m/s^2)^2 / Hz, acceleration noise intensity per axis


def _record(seed, k=40, missing=(17,)):
    case = linear_case(2)
    t, y = simulate_linear(case, k, DT_S, Q, SIGMA_M, np.random.default_rng(seed))
    y[list(missing)] = np.nan
    return case, t, y


def _kalman_variances(case, t, y, p0):
    h = np.hstack([np.eye(2), np.zeros((2, 2))])
    p, out = p0, [np.diag(p0)]
    for k in range(len(t) - 1):
        if np.all(np.isfinite(y[k])):
            s = h @ p @ h.T + SIGMA_M ** 2 * np.eye(2)
            p = (np.eye(4) - p @ h.T @ np.linalg.inv(s) @ h) @ p
        a, qd = transition(case, t[k + 1] - t[k], Q)
        p = a @ p @ a.T + qd
        out.append(np.diag(p))
    return np.array(out)


@pytest.mark.parametrize("arrival", ["linearised", "second-order"])
@pytest.mark.parametrize("solver", ["ipopt", "gauss-newton"])
@pytest.mark.parametrize("shift", [1, 3])
def test_mhe_reproduces_the_kalman_filter(shift, solver, arrival):
    """Either arrival update (mhe.second_order's is exact on a linear model too)."""
    case, t, y = _record(seed=3)
    x0, p0 = np.zeros(4), np.diag([4.0, 4.0, 1.0, 1.0])
    _, pred = kalman_filter(case, t, y, SIGMA_M, Q, x0, p0)
    win = build_window(linear_spec(case, N_STAGES, n_report=3))
    ok = np.all(np.isfinite(y), axis=1)
    bundle = linear_bundle(case, t, t[:-1][ok], y[ok], SIGMA_M, Q)
    est = SlidingWindow(win, FilterConfig(shift=shift, solver=solver, arrival=arrival)).run(
        bundle, x0, p0)
    ends = [k0 + N_STAGES for k0 in _window_starts(len(t) - 1, N_STAGES, shift)]
    # the window's last node has seen the measurements of every earlier stage: KF prediction
    np.testing.assert_allclose(est.x[ends], pred[ends], atol=ATOL_STATE)
    np.testing.assert_allclose(est.var[ends], _kalman_variances(case, t, y, p0)[ends],
                               rtol=RTOL_VAR)
    assert all(r.success for r in est.windows)


def test_a_wrong_arrival_prior_is_visible():
    """The comparison can fail: a prior mean off by 1 m moves the estimate beyond tolerance."""
    case, t, y = _record(seed=4, missing=())
    x0, p0 = np.zeros(4), np.diag([4.0, 4.0, 1.0, 1.0])
    _, pred = kalman_filter(case, t, y, SIGMA_M, Q, x0, p0)
    win = build_window(linear_spec(case, N_STAGES))
    bundle = linear_bundle(case, t, t[:-1], y, SIGMA_M, Q)
    est = SlidingWindow(win, FilterConfig(shift=1, solver="ipopt")).run(bundle, x0 + 1.0, p0)
    assert np.abs(est.x[N_STAGES] - pred[N_STAGES]).max() > 100 * ATOL_STATE
