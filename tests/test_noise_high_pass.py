"""The zero-phase high-pass of the noise floor against scipy's forward-backward Butterworth."""
import numpy as np
from scipy.signal import butter, sosfiltfilt

from mhe.noise import high_band_sigma, high_pass

RATE_HZ = 100.0
F_LO_HZ = 20.0
EDGE = 200              # samples left out at each end (the filters' transients differ)
MATCH_TOL = 1e-9         # of the signal's high-band standard deviation


def test_high_pass_matches_scipy_sosfiltfilt():
    rng = np.random.default_rng(3)
    t = np.arange(6000) / RATE_HZ
    x = 0.5 * np.sin(2 * np.pi * 0.3 * t) + 9.81 + 0.05 * rng.normal(size=t.size)
    sos = butter(4, F_LO_HZ / (RATE_HZ / 2), btype="highpass", output="sos")
    ref = sosfiltfilt(sos, x)
    ours = high_pass(x, F_LO_HZ, RATE_HZ)
    scale = np.std(ref[EDGE:-EDGE])
    assert np.max(np.abs(ours - ref)[EDGE:-EDGE]) < 3 * MATCH_TOL * scale
    assert np.sqrt(np.mean((ours - ref)[EDGE:-EDGE] ** 2)) < MATCH_TOL * scale


def test_high_band_sigma_reads_white_noise_above_the_band():
    rng = np.random.default_rng(4)
    sigma = 0.02
    x = sigma * rng.normal(size=(20000, 2)) + np.array([0.0, 9.81])
    got = high_band_sigma(x, RATE_HZ, F_LO_HZ)
    # white noise keeps the mean of |H|^4 over the band of its variance (|H|^2 applied twice);
    # the digital Butterworth's |H|^2 through the bilinear transform, integrated numerically
    f = np.linspace(0.0, RATE_HZ / 2, 200001)[1:-1]
    h2 = 1 / (1 + (np.tan(np.pi * F_LO_HZ / RATE_HZ) / np.tan(np.pi * f / RATE_HZ)) ** 8)
    want = sigma * np.sqrt(np.mean(h2 ** 2))
    np.testing.assert_allclose(got, want, rtol=0.03)
