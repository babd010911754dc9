"""The posterior Cramer-Rao bound (mhe.bound): the Kalman smoother's covariance on the
linear-Gaussian model (closed form), its posterior samples, and on a short vehicle drive a
positive bound that more data can only lower and that the smoother's reported sigmas sit on."""
import numpy as np
import pytest

from mhe import bound
from mhe.kalman import StageModel
from mhe.linear import linear_bundle, linear_case, linear_spec, simulate_linear, transition
from mhe.problem import ProblemConfig, vehicle_problem
from mhe.window import stage_linearisation
from models.sim import SimConfig, simulate

DT_S = 0.1
Q = np.array([0.3, 0.5])          # m^2/s^3, acceleration intensities per axis
SIGMA_M = 0.2                     # m, position fixes
K = 120                           # stages
OUTAGE = slice(40, 80)            # stages without a fix
P0 = np.diag([1.0, 1.0, 0.5, 0.5])
CLOSED_FORM_REL = 1e-9            # relative agreement of the variances with the textbook RTS
N_SAMPLES = 4000
SAMPLE_VAR_REL = 6 * np.sqrt(2.0 / N_SAMPLES)   # 6 sigma of a sample variance's spread
MONOTONE_REL = 1e-9               # more data never raises a variance (up to rounding)
SMOOTHER_RATIO = (0.9, 1.1)       # smoother sigma / bound sigma (measured 0.99-1.04)
FLOOR_PER_SIGMA_MAX = 1.6         # mean max error / largest RMS (measured 0.82 on this drive)
FILTER_Z_MAX = 5.0                # largest |error| / sigma of a consistent filter over a drive
OUTAGE_GROWTH = 1.2               # 3 s without GPS: the planimetric sigma grows by > 20 %


def _textbook_rts(case, t, y):
    """Kalman filter + RTS smoother covariances (K+1, nx) of fixes ``y`` at the nodes."""
    nx = case.nx
    h = np.hstack([np.eye(case.dim), np.zeros((case.dim, case.dim))])
    p = P0.copy()
    filt, pred, mats = [], [p], []
    for k in range(len(t) - 1):
        if np.all(np.isfinite(y[k])):
            s = h @ p @ h.T + SIGMA_M ** 2 * np.eye(case.dim)
            gain = p @ h.T @ np.linalg.inv(s)
            p = (np.eye(nx) - gain @ h) @ p
        filt.append(p)
        a, qd = transition(case, t[k + 1] - t[k], Q)
        mats.append(a)
        p = a @ p @ a.T + qd
        pred.append(p)
    ps = pred[-1]
    out = [np.diag(ps)]
    for k in range(len(t) - 2, -1, -1):
        c = filt[k] @ mats[k].T @ np.linalg.inv(pred[k + 1])
        ps = filt[k] + c @ (ps - pred[k + 1]) @ c.T
        out.append(np.diag(ps))
    return np.array(out[::-1])


@pytest.fixture(scope="module")
def linear():
    case = linear_case(2)
    t, y = simulate_linear(case, K, DT_S, Q, SIGMA_M, np.random.default_rng(11))
    y[OUTAGE] = np.nan
    ok = np.all(np.isfinite(y), axis=1)
    bundle = linear_bundle(case, t, t[:-1][ok], y[ok], SIGMA_M, Q)
    model = StageModel(stage_linearisation(linear_spec(case, 1)))
    return case, t, y, bundle, model


def test_linear_bound_is_the_kalman_smoother_covariance(linear):
    case, t, y, bundle, model = linear
    x_true = np.zeros((K + 1, case.nx))            # a linear model: any point is the truth
    b = bound.posterior_bound(model, bundle, x_true, P0, step=1)
    expected = _textbook_rts(case, t, y)
    np.testing.assert_array_equal(b.nodes, np.arange(K + 1))
    np.testing.assert_allclose(b.var, expected, rtol=CLOSED_FORM_REL)
    coarse = bound.posterior_bound(model, bundle, x_true, P0, step=7)   # anchors every 7 nodes
    np.testing.assert_allclose(coarse.var, expected[coarse.nodes], rtol=CLOSED_FORM_REL)
    assert coarse.nodes[-1] == K


def test_linear_bound_up_to_a_node_is_the_smoother_of_the_data_before_it(linear):
    """``n_stages`` stops the data: the bound given the first 60 stages (the middle of the
    outage) is the textbook RTS of those stages alone, and far above the whole drive's."""
    case, t, y, bundle, model = linear
    stop = 60
    x_true = np.zeros((K + 1, case.nx))
    b = bound.posterior_bound(model, bundle, x_true, P0, step=1, n_stages=stop)
    np.testing.assert_array_equal(b.nodes, np.arange(stop + 1))
    np.testing.assert_allclose(b.var, _textbook_rts(case, t[:stop + 1], y[:stop + 1]),
                               rtol=CLOSED_FORM_REL)
    whole = bound.posterior_bound(model, bundle, x_true, P0, step=1)
    assert b.var[stop, 0] > OUTAGE_GROWTH * whole.var[stop, 0]
    with pytest.raises(ValueError, match="n_stages"):
        bound.posterior_bound(model, bundle, x_true, P0, n_stages=K + 1)


def test_linear_posterior_samples_have_the_smoothed_variance(linear):
    case, t, y, bundle, model = linear
    names = ("e", "n", "ve", "vn")
    b = bound.posterior_bound(model, bundle, np.zeros((K + 1, case.nx)), P0, step=5,
                              n_samples=N_SAMPLES, seed=3, sample_states=names,
                              state_names=names)
    for i, n in enumerate(names):
        s = b.samples[n]
        assert s.shape == (N_SAMPLES, b.nodes.size)
        np.testing.assert_allclose(s.var(axis=0), b.var[:, i], rtol=SAMPLE_VAR_REL)
    # the samples are a joint law: the lag-1 correlation of the position through the outage
    # is that of a smooth random walk, far from independent draws
    mid = np.flatnonzero((b.nodes > OUTAGE.start) & (b.nodes < OUTAGE.stop))
    r = np.corrcoef(b.samples["e"][:, mid[0]], b.samples["e"][:, mid[1]])[0, 1]
    assert r > 0.9


def test_bad_inputs_are_named(linear):
    case, t, y, bundle, model = linear
    with pytest.raises(ValueError, match="x_true"):
        bound.posterior_bound(model, bundle, np.zeros((K, case.nx)), P0)
    with pytest.raises(ValueError, match="p0"):
        bound.posterior_bound(model, bundle, np.zeros((K + 1, case.nx)), np.eye(3))
    with pytest.raises(ValueError, match="state_names"):
        bound.posterior_bound(model, bundle, np.zeros((K + 1, case.nx)), P0, n_samples=5)


@pytest.fixture(scope="module")
def vehicle():
    # 10 s: the van leaves its standstill by more than InitialisationConfig.depart_m within
    # the drive, so the start knows its heading (with sigma pi, the EKF start of a 3-sensor
    # swarm can end at the mirrored solution: reversing, yaw + pi, pitch -19 deg). The yaw's
    # random walk: under the lateral line `auto` takes for these three sensors the yaw rate is
    # a_lat / v, and linearised at the truth or at the estimate from the standstill it differs
    # (the smoother's roll sigma 1.29 x the bound's at worst)
    sim = SimConfig(scenario="plain", duration_s=10.0, n_sensors=3, seed=4)
    drive = simulate(sim)
    return sim, drive, vehicle_problem(drive, drive.swarm_truth, ProblemConfig(vehicle_model="kinematic"))


def test_vehicle_bound_is_positive_and_falls_with_more_data(vehicle):
    sim, drive, problem = vehicle
    outage = (3.0, 3.0)
    b_out, info = bound.drive_bound(problem, drive, [outage], sim=sim, n_samples=50)
    b_all, _ = bound.drive_bound(problem, drive, [], sim=sim)
    assert info["source"]["kinematic"].startswith("simulator")
    assert np.all(np.isfinite(b_out.var)) and np.all(b_out.var > 0)
    assert np.all(b_all.var <= b_out.var * (1 + MONOTONE_REL))
    inside = (b_out.t > outage[0] + 1) & (b_out.t < outage[0] + outage[1])
    growth = b_out.planimetric_sigma()[inside] / b_all.planimetric_sigma()[inside]
    assert growth.max() > OUTAGE_GROWTH
    fig = info["outages"][0]
    for q in ("planimetric_m", "altimetric_m", "roll_deg", "pitch_deg", "yaw_deg"):
        assert fig[q]["max_sigma"] > 0 and fig[q]["expected_max"] > 0


def test_the_truth_source_and_the_noise_point_hardly_matter(vehicle):
    """Linearising at the recorded truth (spline derivatives, turn-on biases, zero road and GPS
    error states) or at the noise that explains the truth's defects gives the same bound."""
    sim, drive, problem = vehicle
    exact, _ = bound.drive_bound(problem, drive, [(3.0, 3.0)], sim=sim)
    recorded, info = bound.drive_bound(problem, drive, [(3.0, 3.0)])
    noisy, _ = bound.drive_bound(problem, drive, [(3.0, 3.0)], sim=sim, noise_at_truth=True)
    assert info["source"]["road"] == "zero"
    np.testing.assert_allclose(np.sqrt(recorded.var), np.sqrt(exact.var), rtol=1e-2)
    np.testing.assert_allclose(np.sqrt(noisy.var), np.sqrt(exact.var), rtol=1e-2)


def test_smoother_sigmas_sit_on_the_bound(vehicle):
    """The smoother reports the same information about its own solution: its position and
    attitude sigmas are within a factor of the bound's (Huber down-weighting can only raise
    them; measured within 1 % in position, 4 % in attitude)."""
    from mhe.ekf import ekf_rts
    from mhe.initialise import initialise
    from mhe.reconstruct import outage_mask
    from mhe.smoother import smooth_full
    sim, drive, problem = vehicle
    outage = (3.0, 3.0)
    keep = outage_mask(drive.gps.t, [outage])
    bundle = problem.bundle(drive, keep)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]), keep)
    _, rts = ekf_rts(problem, bundle, x0, p0)
    sm = smooth_full(problem, bundle, x0, p0, rts)
    b, _ = bound.drive_bound(problem, drive, [outage], sim=sim)
    for name in ("e", "n", "u", "yaw", "pitch", "roll"):
        ratio = sm.sigma(name)[b.nodes] / b.sigma(name)
        assert SMOOTHER_RATIO[0] < ratio.min() and ratio.max() < SMOOTHER_RATIO[1], name


def test_causal_bound_lies_above_the_smoothing_bound_and_meets_it_at_the_end(vehicle):
    """The filtering bound conditions node k on the stages up to k only: never below the
    posterior (smoothing) bound, equal to it at the last node, and in the outage far above."""
    sim, drive, problem = vehicle
    outage = (3.0, 3.0)
    smooth, _ = bound.drive_bound(problem, drive, [outage], sim=sim, step=1)
    causal, info = bound.causal_bound(problem, drive, [outage], sim=sim)
    np.testing.assert_array_equal(causal.t, smooth.t)
    assert np.all(causal.var >= smooth.var * (1 - MONOTONE_REL))
    np.testing.assert_allclose(causal.var[-1], smooth.var[-1], rtol=MONOTONE_REL)
    inside = (causal.t > outage[0] + 1) & (causal.t < outage[0] + outage[1])
    assert np.max(causal.planimetric_sigma()[inside] / smooth.planimetric_sigma()[inside]) > 1.5
    fig = info["outages"][0]["planimetric_m"]
    assert fig["marginal_floor"] == pytest.approx(np.sqrt(2 / np.pi) * fig["max_sigma"])
    # the floor from the outage's joint posterior lies above the marginal floor (it also counts
    # the max over time and the second axis) and is of the size of the error's largest RMS
    assert (fig["marginal_floor"] < fig["expected_max_lower"]
            < FLOOR_PER_SIGMA_MAX * fig["max_sigma"])
    # the filter about the truth: an estimate of the drive whose errors its own sigmas cover
    est, truth = info["filtered"], drive.truth
    within = est.t <= truth.t[-1]                 # the last node lies past the truth's end
    for i, name in enumerate(("e", "n")):
        err = est.column(name) - np.interp(est.t, truth.t, truth.p_n[:, i])
        assert np.max(np.abs(err[within]) / est.sigma(name)[within]) < FILTER_Z_MAX, name
