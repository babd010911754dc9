"""Sufficient statistics against the per-sample formulation, and the Cramer-Rao bound against
a closed form."""
import numpy as np
import pytest

from calibration.initial import coarse_parameters
from calibration.motion import ReferenceMotion
from calibration.nlp import build_nlp
from calibration.parameters import (SensorParameters, axis_from_chart, axis_error_in_chart,
                                    tangent_basis)
from calibration.per_sample import solve_per_sample
from calibration.statistics import feature_matrix, sensor_statistics, swarm_statistics
from calibration.uncertainty import covariance, information_matrix
from test_calibration_factory import SynthConfig, synthetic_drive

AGREE_M = 1e-8            # statistics vs per-sample optimum, m (and rad, 1 for scale, m/s^2)
COST_REL = 1e-9           # reduced form (S2) against (S1), relative
CRB_REL = 1e-9            # information matrix block against the closed form, relative
CHART_ATOL = 1e-12


def _motion_and_readings(seconds=10.0, n_sensors=2, seed=4):
    d = synthetic_drive(SynthConfig(duration_s=seconds, n_sensors=n_sensors, seed=seed))
    mo = ReferenceMotion(d.reference, d.origin_deg).at(d.accel_t[50:-50])
    return d, mo, d.accel[50:-50]


def test_statistics_solution_equals_per_sample_least_squares():
    d, mo, x = _motion_and_readings()
    st = swarm_statistics(mo, x, np.isfinite(x), np.zeros(len(mo), int), 1, False)
    start = [coarse_parameters(s)[0] for s in st]
    a = build_nlp(2, 1, False, 200, 1e-12).solve(st, start, [2e-3, 2e-3])
    b = solve_per_sample(mo, x, start, [2e-3, 2e-3], tol=1e-12)
    assert b.success
    for u, v in zip(a.params, b.params):
        np.testing.assert_allclose(u.position, v.position, atol=AGREE_M)
        np.testing.assert_allclose(u.axis, v.axis, atol=AGREE_M)
        assert abs(u.scale - v.scale) < AGREE_M and abs(u.bias[0] - v.bias[0]) < AGREE_M


def test_reduced_form_and_additivity():
    d, mo, x = _motion_and_readings(seconds=6.0, n_sensors=1, seed=5)
    seg = (np.arange(len(mo)) >= len(mo) // 2).astype(int)
    phi = feature_matrix(mo, seg, 2, True)
    st = sensor_statistics(phi, x[:, 0], None, 2, True)
    w = np.random.default_rng(0).normal(size=phi.shape[1])
    direct = float(np.sum((x[:, 0] - phi @ w) ** 2))
    r, w_star, j_star = st.reduced()
    assert abs(st.cost(w) - direct) < COST_REL * direct
    assert abs(float(np.sum((r @ (w - w_star)) ** 2)) + j_star - direct) < COST_REL * direct
    half = len(mo) // 3
    a = sensor_statistics(phi[:half], x[:half, 0], None, 2, True)
    b = sensor_statistics(phi[half:], x[half:, 0], None, 2, True)
    np.testing.assert_allclose((a + b).gram, st.gram, rtol=1e-12,
                               atol=1e-12 * np.abs(st.gram).max())


def test_crb_of_bias_and_scale_against_closed_form():
    """xi = s g_k + b with g_k = beta.(f + M p) known: I_(s,b) = [[sum g^2, sum g], [sum g, N]] / sigma^2."""
    d, mo, x = _motion_and_readings(seconds=8.0, n_sensors=1, seed=6)
    sw = d.swarm_truth.sensors[0]
    pa = SensorParameters(sw.position_m, sw.axis, sw.scale, [sw.bias_ms2])
    st = sensor_statistics(feature_matrix(mo, np.zeros(len(mo), int), 1, False), x[:, 0],
                           None, 1, False)
    sigma = 2e-3
    info = information_matrix([st], [pa], [sigma], False)
    g = mo.f_o @ pa.axis + np.einsum("nij,j,i->n", mo.m, pa.position, pa.axis)
    closed = np.array([[g @ g, g.sum()], [g.sum(), len(g)]]) / sigma ** 2
    sub = info[np.ix_([5, 6], [5, 6])]
    np.testing.assert_allclose(sub, closed, rtol=CRB_REL)
    var_b = sigma ** 2 * (g @ g) / (len(g) * (g @ g) - g.sum() ** 2)
    assert abs(np.linalg.inv(sub)[1, 1] - var_b) < CRB_REL * var_b
    # the full covariance is the inverse of the full information
    cov = covariance(info)
    np.testing.assert_allclose(cov @ info, np.eye(7), atol=1e-6)


@pytest.mark.parametrize("axis", [[1, 0, 0], [0, 0, 1], [0.3, -0.4, 0.866], [0, -1, 0]])
def test_axis_chart_round_trip(axis):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    e = tangent_basis(a)
    np.testing.assert_allclose(e.T @ a, 0, atol=CHART_ATOL)
    np.testing.assert_allclose(e.T @ e, np.eye(2), atol=CHART_ATOL)
    d = np.array([0.02, -0.05])
    b = axis_from_chart(a, e, d)
    assert abs(np.linalg.norm(b) - 1) < CHART_ATOL
    np.testing.assert_allclose(axis_error_in_chart(a, b), d, atol=CHART_ATOL)


# --- errors-in-variables band statistics (eqs. B1-B4, D1) ------------------------------------
BAND_REL = 1e-9           # unit-weight band sums against eq. (S1), relative
GAIN_REL = 0.01           # eq. (D1) against the exact derivative up to 20 Hz
NOISE_VAR_REL = 0.05      # eq. (D1) on white noise against the mean of |D|^2 (4e4 samples)
SHIFT_REL = 2e-3          # eq. (B4) moments against re-interpolated ones, 0.3 ms step
SIGMA_HAT_REL = 0.2       # eq. (B3) noise estimate against the simulated noise (60 s)


def test_band_statistics_with_unit_weights_are_the_plain_statistics():
    from calibration.statistics import band_statistics, fast_length
    d, mo, x = _motion_and_readings(seconds=20.0, n_sensors=3, seed=7)
    x = x.copy()
    x[100:140, 1] = np.nan                           # one sensor with excluded samples
    seg = (np.arange(len(mo)) >= len(mo) // 2).astype(int)
    bands = band_statistics(mo, x, np.isfinite(x), seg, 2, True)
    n = fast_length(len(mo))
    keep = np.arange(len(mo)) < n
    plain = swarm_statistics(mo.slice(keep), x[:n], np.isfinite(x[:n]), seg[:n], 2, True)
    for i in range(3):
        st = bands.sensor(i)
        scale = np.abs(plain[i].gram).max()
        np.testing.assert_allclose(st.gram, plain[i].gram, atol=BAND_REL * scale)
        np.testing.assert_allclose(st.moment, plain[i].moment,
                                   atol=BAND_REL * np.abs(plain[i].moment).max())
        assert abs(st.sumsq - plain[i].sumsq) < BAND_REL * plain[i].sumsq
        assert st.count == plain[i].count


def test_central8_gain_and_noise_match_the_error_model():
    from calibration.motion import central8, derivative_gain2
    h = 0.01
    t = np.arange(4000) * h
    for f in (1.0, 8.0, 20.0):
        y = np.sin(2 * np.pi * f * t)
        d = central8(y, h)[10:-10]
        exact = 2 * np.pi * f * np.cos(2 * np.pi * f * t)[10:-10]
        assert abs(np.std(d) / np.std(exact) - 1) < GAIN_REL
        assert abs(np.sqrt(derivative_gain2(f, h)) / (2 * np.pi * f) - 1) < GAIN_REL
    noise = np.random.default_rng(3).normal(size=40000)
    var = np.var(central8(noise, h)[10:-10])
    model = np.mean(derivative_gain2(np.fft.rfftfreq(40000, h), h))
    assert abs(var / model - 1) < NOISE_VAR_REL


def test_first_order_shift_matches_reinterpolation():
    from calibration.statistics import band_statistics
    d, mo0, x = _motion_and_readings(seconds=20.0, n_sensors=2, seed=8)
    ref = ReferenceMotion(d.reference, d.origin_deg)
    t = d.accel_t[50:-50]
    step = 3e-4
    seg = np.zeros(len(t), int)
    a = band_statistics(ref.at(t, 0.0), x, np.isfinite(x), seg, 1, True).shifted(step)
    b = band_statistics(ref.at(t, step), x, np.isfinite(x), seg, 1, True)
    base = slice(0, 12)
    diff = np.abs(a.moment[:, base].sum(0) - b.moment[:, base].sum(0))
    assert np.all(diff <= SHIFT_REL * np.abs(b.moment[:, base].sum(0)).max())


def test_noise_estimate_removes_the_reference_share():
    """A sensor's own noise is recovered by eq. (B3) where the raw residual is dominated by
    the reference's angular-acceleration noise times the lever arm; a sensor five times
    noisier is seen as such."""
    from calibration.motion import MotionConfig, ReferenceNoise
    from calibration.statistics import band_statistics
    rate, gyro, noise_ms2 = 100.0, 5e-4, 2e-3
    cfg = SynthConfig(duration_s=60.0, n_sensors=3, noise_ms2=noise_ms2, gyro_noise_rads=gyro,
                      seed=9)
    d = synthetic_drive(cfg)
    d.accel[:, 2] += 4.9 * noise_ms2 * np.random.default_rng(9).normal(size=len(d.accel))
    rn = ReferenceNoise(gyro / np.sqrt(rate), 0.0, 0.0, 0.0)
    ref = ReferenceMotion(d.reference, d.origin_deg, MotionConfig(reference_noise=rn))
    mo = ref.at(d.accel_t[50:-50])
    x = d.accel[50:-50]
    bands = band_statistics(mo, x, np.isfinite(x), np.zeros(len(mo), int), 1, False,
                            ref.noise())
    for i, expected in zip(range(3), (noise_ms2, noise_ms2, 5 * noise_ms2)):
        s = d.swarm_truth.sensors[i]
        pa = SensorParameters(s.position_m, s.axis, s.scale, [s.bias_ms2])
        raw = np.sqrt(bands.residual_power(i, pa.coefficients(with_rate=False)).sum()
                      / bands.n_samples[i])
        est = np.sqrt(bands.noise_estimate(i, pa, ref.noise()))
        assert abs(est / expected - 1) < SIGMA_HAT_REL, (i, est, expected, raw)
        if i < 2:
            assert raw > 1.5 * expected          # the reference's share is really there
