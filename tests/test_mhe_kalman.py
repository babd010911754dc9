"""The Kalman passes: the C recursion equals the numpy one, and the passes about a fixed
linearisation solve the linearised full-horizon least squares (the Gauss-Newton step)."""
import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from mhe import kalman, kalman_c
from mhe.ekf import stage_model
from mhe.initialise import initialise
from mhe.problem import ProblemConfig, vehicle_problem
from models.compiled import CompiledFallbackWarning
from models.sim import SimConfig, simulate

C_VS_NUMPY_SIGMA = 1e-7     # agreement of the two recursions, in posterior sigmas
C_VS_NUMPY_REL = 1e-7       # ... and of the variances, relative


@pytest.fixture(scope="module")
def setup():
    drive = simulate(SimConfig(scenario="plain", duration_s=16.0, n_sensors=3, seed=6))
    problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig(compile=False))
    bundle = problem.bundle(drive)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]))
    model = stage_model(problem)
    ekf = kalman.forward_backward(model, bundle, x0, p0)
    _PROBLEMS[id(model)] = problem
    return model, bundle, x0, p0, ekf


_PROBLEMS = {}


def vehicle_problem_of(setup):
    return _PROBLEMS[id(setup[0])]


def node_at(bundle, t_s: float) -> int:
    """The node at ``t_s`` seconds into the drive (the grid's rate is the problem's)."""
    return int(np.searchsorted(bundle.t_nodes, bundle.t_nodes[0] + t_s))


def stages_in(bundle, s: float) -> int:
    """Stages spanning ``s`` seconds."""
    return int(round(s / np.median(bundle.dt)))


def test_c_pass_equals_numpy_pass(c_compiler, setup):
    model, bundle, x0, p0, ekf = setup
    k0, n = node_at(bundle, 3.0), stages_in(bundle, 6.0)
    ref, fast = _both_passes(model, bundle, ekf.x_smooth[k0], p0, ekf.x_smooth[k0:],
                             ekf.ws_smooth[k0:], k0=k0, n=n, cov_at=stages_in(bundle, 0.4))
    sig = np.sqrt(ref.var_smooth)
    assert np.max(np.abs(fast.x_smooth - ref.x_smooth) / sig) < C_VS_NUMPY_SIGMA
    assert np.max(np.abs(fast.x_filt - ref.x_filt) / np.sqrt(ref.var_filt)) < C_VS_NUMPY_SIGMA
    assert np.max(np.abs(fast.var_smooth / ref.var_smooth - 1)) < C_VS_NUMPY_REL
    assert np.max(np.abs(fast.ws_smooth - ref.ws_smooth)) < C_VS_NUMPY_SIGMA
    assert np.max(np.abs(fast.at[1] - ref.at[1])) < C_VS_NUMPY_REL * np.max(np.abs(ref.at[1]))


FIXED_POINT_SIGMA = 1e-6    # the step at the fixed point, in posterior sigmas
FIXED_POINT_ITER = 12       # passes allowed to reach it
CONTRACTION = 0.5           # each step at most this fraction of the one before


def test_fixed_point_of_the_pass_has_zero_step(setup):
    """Iterating the pass about its own output (Gauss-Newton) contracts at every step and
    reaches a fixed point: a pass about it moves no state by more than 1e-6 sigma."""
    model, bundle, x0, p0, ekf = setup
    prev, steps = ekf, []
    while len(steps) < FIXED_POINT_ITER and (not steps or steps[-1] >= FIXED_POINT_SIGMA):
        res = kalman.forward_backward(model, bundle, x0, p0, prev.x_smooth, prev.ws_smooth)
        steps.append(np.max(np.abs(res.x_smooth - prev.x_smooth) / np.sqrt(res.var_smooth)))
        prev = res
    assert steps[-1] < FIXED_POINT_SIGMA, steps
    assert all(b < CONTRACTION * a for a, b in zip(steps, steps[1:])), steps


COV_REL = 1e-4      # relative agreement of the two covariances (IPOPT stops at tol 1e-6)


def test_window_kkt_covariance_equals_the_kalman_marginal(setup):
    """The structured window's step covariance (the Gauss-Newton KKT system at IPOPT's
    solution) equals the RTS marginal of the same window's last node."""
    from mhe.arrival import sqrt_information
    from mhe.window import build_window
    model, bundle, x0, p0, ekf = setup
    problem = vehicle_problem_of(setup)
    n, k0 = 20, node_at(bundle, 8.0)
    start = kalman.forward_backward(model, bundle, x0, p0, n=k0, smooth=False)
    m, p = start.x_filt[-1], start.p_last
    win = build_window(problem.spec(n, n_report=1, with_covariance=True))
    sp = win.spec
    args = bundle.window(k0, n)
    args.update(x_prior=m, prior_sqrt_info=sqrt_information(p, np.asarray(sp.x_scale)))
    cold = kalman.forward_backward(model, bundle, m, p, k0=k0, n=n, smooth=False).x_filt
    out, stats = win.solve(**args, z0=win.pack(cold, np.zeros((n, sp.nw))),
                           lam_x0=np.zeros(sp.nz), lam_g0=np.zeros(sp.ng))
    assert stats["return_status"] == "Solve_Succeeded"
    xs, ws = win.unpack(np.array(out["z"]).ravel())
    ref = kalman.forward_backward(model, bundle, m, p, xs, ws, k0=k0, n=n)
    np.testing.assert_allclose(np.diag(np.array(out["cov"])), ref.var_smooth[-1], rtol=COV_REL)


SAME_ITERATION_SIGMA = 1e-8     # two routes to the same Gauss-Newton iterates, posterior sigmas


def _window_start(setup, k0, n):
    model, bundle, x0, p0, ekf = setup
    start = kalman.forward_backward(model, bundle, x0, p0, n=k0, smooth=False, cov_at=k0)
    m, p = start.at
    x = kalman.forward_backward(model, bundle, m, p, k0=k0, n=n, smooth=False).x_filt
    return m, p, x, np.zeros((n, model.nw))


def test_skipping_the_first_covariances_keeps_the_iteration(setup):
    """Gauss-Newton with the first pass's smoothed covariances skipped (the filtered-variance
    bound decides that it has not converged) takes the same steps to the same solution."""
    from mhe.problem import state_scale
    model, bundle = setup[0], setup[1]
    scale = state_scale(vehicle_problem_of(setup).model)
    k0, n = node_at(bundle, 7.0), 100
    m, p, x, ws = _window_start(setup, k0, n)
    runs = [kalman.gauss_newton(model, bundle, m, p, x, ws, scale, 0.02, 10, k0=k0, n=n,
                                cov_at=50, skip_first_cov=skip) for skip in (False, True)]
    (ok_a, st_a, res_a, x_a, _), (ok_b, st_b, res_b, x_b, _) = runs
    assert ok_a and ok_b and len(st_a) == len(st_b) >= 2
    assert st_b[0] <= st_a[0]                       # a lower bound in the first place
    np.testing.assert_allclose(st_b[1:], st_a[1:], rtol=1e-6)
    sig = np.sqrt(res_a.var_smooth)
    assert np.max(np.abs(x_b - x_a) / sig) < SAME_ITERATION_SIGMA
    np.testing.assert_allclose(res_b.var_smooth, res_a.var_smooth, rtol=1e-8)


def test_lower_step_bounds_the_normalised_step(setup):
    model, bundle = setup[0], setup[1]
    from mhe.problem import state_scale
    scale = state_scale(vehicle_problem_of(setup).model)
    k0, n = node_at(bundle, 7.0), 100
    m, p, x, ws = _window_start(setup, k0, n)
    res = kalman.forward_backward(model, bundle, m, p, x, ws, k0=k0, n=n)
    lower, step = kalman.lower_step(res, x, scale), kalman.normalised_step(res, x, scale)
    assert 0 < lower <= step * (1 + kalman.BOUND_MARGIN)


def _both_passes(model, bundle, *args, **kwargs):
    """``(numpy pass, C pass)`` with the same arguments, BLAS on one thread (call from a test
    that takes the ``c_compiler`` fixture: our C must then build)."""
    assert kalman_c.available(), "the C Kalman pass did not build"
    with threadpool_limits(1):
        ref = kalman._forward_backward(model, bundle, *args, **kwargs)
        fast = kalman._forward_backward_c(model, bundle, *args, **kwargs)
    assert fast is not None
    return ref, fast


def test_c_pass_over_blocks_equals_numpy_pass(c_compiler, setup, monkeypatch):
    """Several linearisation blocks, the last one short (read from a full-size call)."""
    model, bundle, x0, p0, ekf = setup
    monkeypatch.setattr(kalman, "LIN_BLOCK", 50)
    k0, n = node_at(bundle, 3.0), stages_in(bundle, 6.0)
    ref, fast = _both_passes(model, bundle, ekf.x_smooth[k0], p0, ekf.x_smooth[k0:],
                             ekf.ws_smooth[k0:], k0=k0, n=n)
    assert np.max(np.abs(fast.x_smooth - ref.x_smooth) / np.sqrt(ref.var_smooth)) < \
        C_VS_NUMPY_SIGMA
    assert np.max(np.abs(fast.var_smooth / ref.var_smooth - 1)) < C_VS_NUMPY_REL


def test_c_ekf_equals_numpy_ekf(c_compiler, setup, monkeypatch):
    """The EKF (each stage linearised at its own prediction, the stage function called from
    C) equals the numpy EKF, over several blocks and with the prior of a node inside one."""
    model, bundle, x0, p0, ekf = setup
    monkeypatch.setattr(kalman, "LIN_BLOCK", 50)
    k0, n = node_at(bundle, 3.0), stages_in(bundle, 6.0)
    ref, fast = _both_passes(model, bundle, ekf.x_filt[k0], p0, k0=k0, n=n, cov_at=52)
    assert np.max(np.abs(fast.x_filt - ref.x_filt) / np.sqrt(ref.var_filt)) < C_VS_NUMPY_SIGMA
    assert np.max(np.abs(fast.var_filt / ref.var_filt - 1)) < C_VS_NUMPY_REL
    assert np.max(np.abs(fast.x_smooth - ref.x_smooth) / np.sqrt(ref.var_smooth)) < \
        C_VS_NUMPY_SIGMA
    assert np.max(np.abs(fast.var_smooth / ref.var_smooth - 1)) < C_VS_NUMPY_REL
    assert np.max(np.abs(fast.ws_smooth - ref.ws_smooth)) < C_VS_NUMPY_SIGMA
    assert np.allclose(fast.nis, ref.nis, rtol=1e-7, atol=1e-9)
    assert np.array_equal(fast.n_meas, ref.n_meas)
    assert np.max(np.abs(fast.at[0] - ref.at[0]) / np.sqrt(np.diag(ref.at[1]))) < \
        C_VS_NUMPY_SIGMA
    assert np.max(np.abs(fast.at[1] - ref.at[1])) < C_VS_NUMPY_REL * np.max(np.abs(ref.at[1]))


def test_a_failed_build_warns_and_the_numpy_pass_runs(setup, monkeypatch):
    """Without a working compiler the pass falls back to numpy, with a warning the tests
    turn into an error wherever a compiler is present (conftest.py)."""
    model, bundle, x0, p0, ekf = setup
    monkeypatch.setattr(kalman_c, "_TRIED", False)
    monkeypatch.setattr(kalman_c, "_LIB", None)
    monkeypatch.setattr(kalman_c, "SOURCE", kalman_c.SOURCE + "\n#error a source that breaks\n")
    with pytest.warns(CompiledFallbackWarning, match="C Kalman pass is unavailable"):
        assert not kalman_c.available()
    res = kalman.forward_backward(model, bundle, x0, p0, n=50)
    assert np.all(np.isfinite(res.x_smooth))


def test_gauss_newton_gives_up_a_start_still_moving_by_sigmas(setup):
    """``give_up=(n, step)`` stops after n iterations when the step is still above ``step``
    sigmas (the smoother then tries its next start), and changes nothing otherwise."""
    from mhe.problem import state_scale
    model, bundle, x0, p0, ekf = setup
    problem = vehicle_problem_of(setup)
    scale = state_scale(problem.model)
    x = ekf.x_filt.copy()           # the filter's pass: the first steps are many sigmas
    ws = np.zeros((bundle.n_stages, model.nw))
    free = kalman.gauss_newton(model, bundle, x0, p0, x, ws, scale, 0.01, 12)
    assert free[0] and free[1][1] > 0.01
    given_up = kalman.gauss_newton(model, bundle, x0, p0, x, ws, scale, 0.01, 12,
                                   give_up=(2, 0.5 * free[1][1]))
    assert not given_up[0] and given_up[2] is None and len(given_up[1]) == 2
    kept = kalman.gauss_newton(model, bundle, x0, p0, x, ws, scale, 0.01, 12,
                               give_up=(2, 2.0 * free[1][1]))
    assert kept[0] and kept[1] == free[1]
    assert np.array_equal(kept[3], free[3])
