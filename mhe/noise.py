"""The accelerometer noise a drive shows beyond what the vehicle model can produce.

A real car's accelerometers carry vibration (engine, tyres, a phone's mount) far above the
chips' white noise: 0.2-0.4 m/s^2 per sample on the shared comma2k19 segment, against
2.5e-3 m/s^2 that a datasheet would give. The estimator's process noise lets the body's
acceleration and angular acceleration wander as integrated white jerks, so its own motion has a
power spectral density falling as ``q^2 / (2 pi f)^2``; what a sensor shows above that in the
high band is noise to the model. Per sensor ``i`` with axis ``beta_i`` at ``p_i``::

    S_model,i(f) = (sum_k beta_ik^2 q_jerk,k^2 + sum_k (p_i x beta_i)_k^2 q_alpha,k^2) / (2 pi f)^2

integrated over ``[f_lo, rate/2]`` (two-sided), subtracted from the sensor's measured variance
there (robust: MAD of the high-passed samples), and scaled to the full band as white noise.
"""
from __future__ import annotations

import numpy as np

HIGH_BAND_HZ = 20.0     # above the body's modes (heave, roll, pitch: 1-2 Hz) and the road's
#                         roughness that the swarm follows through its lever arms


def high_band_sigma(samples: np.ndarray, rate_hz: float, f_lo: float = HIGH_BAND_HZ
                    ) -> np.ndarray:
    """Robust standard deviation (S,) of each column of ``samples`` (N, S) above ``f_lo`` Hz
    (1.4826 MAD of the high-passed signal; NaN samples left out)."""
    samples = np.asarray(samples, float)
    out = np.zeros(samples.shape[1])
    if f_lo >= rate_hz / 2:
        return out
    for i, x in enumerate(samples.T):
        x = x[np.isfinite(x)]
        if x.size < 64:
            continue
        hp = high_pass(x, f_lo, rate_hz)
        out[i] = 1.4826 * np.median(np.abs(hp - np.median(hp)))
    return out


def high_pass(x: np.ndarray, f_lo: float, rate_hz: float, order: int = 4) -> np.ndarray:
    """``x`` (N,) high-passed at ``f_lo`` Hz with zero phase: the squared magnitude of the
    digital ``order`` Butterworth (bilinear transform), ``|H|^2 = 1 / (1 + (tan(pi f_lo / rate)
    / tan(pi f / rate))^(2 order))``, which a forward-backward pass of the filter applies, on
    the spectrum of the mean-removed samples."""
    n = x.size
    f = np.fft.rfftfreq(n, 1.0 / rate_hz)
    gain = np.zeros_like(f)
    ratio = np.tan(np.pi * f_lo / rate_hz) / np.tan(np.pi * np.minimum(f[1:], 0.4999 * rate_hz)
                                                    / rate_hz)
    gain[1:] = 1.0 / (1.0 + ratio ** (2 * order))
    return np.fft.irfft(np.fft.rfft(x - x.mean()) * gain, n)


def model_high_band_sigma(positions: np.ndarray, axes: np.ndarray, sqrt_q_jerk: np.ndarray,
                          sqrt_q_alpha: np.ndarray, rate_hz: float,
                          f_lo: float = HIGH_BAND_HZ) -> np.ndarray:
    """Standard deviation (S,) m/s^2 of the vehicle model's own motion above ``f_lo`` as each
    sensor sees it (the module's equation).

    Parameters
    ----------
    positions, axes : (S, 3) m and unit vectors, body FLU
    sqrt_q_jerk : (3,) m/s^3/sqrt(Hz);  sqrt_q_alpha : (3,) rad/s^3/sqrt(Hz)
    """
    lever = np.cross(positions, axes)                         # (p x beta), (S, 3)
    q = axes ** 2 @ np.asarray(sqrt_q_jerk) ** 2 + lever ** 2 @ np.asarray(sqrt_q_alpha) ** 2
    f_hi = rate_hz / 2
    band = 2 * (1 / f_lo - 1 / f_hi) / (2 * np.pi) ** 2      # 2 int_{f_lo}^{f_hi} df / (2 pi f)^2
    return np.sqrt(q * band)


def excess_noise_sigma(samples: np.ndarray, rate_hz: float, positions: np.ndarray,
                       axes: np.ndarray, sqrt_q_jerk: np.ndarray, sqrt_q_alpha: np.ndarray,
                       f_lo: float = HIGH_BAND_HZ) -> np.ndarray:
    """Per-sample white-noise sigma (S,) m/s^2 that each sensor shows beyond the model's own
    high-band motion: ``sqrt(measured^2 - model^2)`` above ``f_lo``, scaled to the full band
    ``[0, rate/2]`` (0 where the model explains it all)."""
    f_hi = rate_hz / 2
    if f_lo >= f_hi:
        return np.zeros(np.asarray(samples).shape[1])
    meas = high_band_sigma(samples, rate_hz, f_lo)
    model = model_high_band_sigma(positions, axes, sqrt_q_jerk, sqrt_q_alpha, rate_hz, f_lo)
    excess = np.sqrt(np.maximum(meas ** 2 - model ** 2, 0.0))
    return excess * np.sqrt(f_hi / (f_hi - f_lo))
