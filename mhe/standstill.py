"""Standstill detection: the intervals in which the vehicle stands, for eq. (Z) of
:mod:`models.aiding` (zero body velocity and zero rate as pseudo-measurements).

Two detectors, the first where the drive has a CAN speed:

- **CAN speed** (:func:`from_can`): a run of zero readings (``|speed| <=`` half the resolution).
  Wheel-speed sensors read 0 below a dead band, so a run's ends next to a moving reading are cut
  by ``edge_s`` (the vehicle may still roll there); the ends of the record are kept.
- **Swarm variance** (:func:`from_variance`): over a centred window of ``window_s``, each
  accelerometer's sample variance over its own per-sample noise variance ``sigma^2``; the
  statistic is the median over the sensors (one noisy or stuck sensor does not decide). A
  standing vehicle shows its sensors' white noise only: the ratio is then ``chi2(n-1)/(n-1)``
  (mean 1, standard deviation ``sqrt(2/(n-1))``, 0.2 at 51 samples), while in motion the road,
  the driver and the suspension add variance far above the noise. A sample stands where every
  window that holds it is below ``variance_ratio`` (the flags are eroded by half a window), and
  a run must last ``min_duration_s``.

An idling engine's vibration is not in the data sheets' sigma: on such a drive the variance
test finds no standstill (it fails safe), and the CAN speed is the detector to use.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d


@dataclass(frozen=True)
class StandstillConfig:
    """How standstills are detected (all documented defaults).

    Parameters
    ----------
    min_duration_s : float, s, shortest interval kept (after its ends are cut)
    edge_s : float, s, cut from a zero-speed run's end next to a moving reading (the
        wheel-speed sensors' dead band as the vehicle stops or starts: the simulator's van,
        driving off gently, reads 0 for 1.3 s after it has started to roll)
    window_s : float, s, the variance window
    variance_ratio : float, the threshold on the median normalised variance (5.5 standard
        deviations above 1 at a 0.5-s window of 100-Hz samples)
    """

    min_duration_s: float = 2.0
    edge_s: float = 1.5
    window_s: float = 0.5
    variance_ratio: float = 2.0

    def __post_init__(self):
        for name in ("min_duration_s", "edge_s", "window_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.variance_ratio > 1:
            raise ValueError(f"variance_ratio must be > 1, got {self.variance_ratio}")


def runs(flag: np.ndarray) -> list[tuple[int, int]]:
    """``(first, last)`` indices (inclusive) of every run of True in ``flag`` (N,)."""
    f = np.concatenate([[False], np.asarray(flag, bool), [False]])
    d = np.diff(f.astype(int))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1))


def _keep(intervals, min_duration_s: float) -> np.ndarray:
    out = [(a, b) for a, b in intervals if b - a >= min_duration_s]
    return np.array(out, float).reshape(-1, 2)


def from_can(t, speed, resolution_ms: float | None = None,
             config: StandstillConfig = StandstillConfig()) -> np.ndarray:
    """Standstill intervals (I, 2) s (start, end) from a CAN speed: ``t``, ``speed`` (N,) s,
    m/s; ``resolution_ms`` the speed's quantum (None: exact zeros)."""
    t, speed = np.asarray(t, float), np.asarray(speed, float)
    zero = np.abs(speed) <= 0.5 * float(resolution_ms or 0.0)
    out = []
    for i, j in runs(zero):
        a = t[i] + (config.edge_s if i > 0 else 0.0)
        b = t[j] - (config.edge_s if j < t.size - 1 else 0.0)
        out.append((a, b))
    return _keep(out, config.min_duration_s)


def variance_ratio(accel, sigma, rate_hz: float, window_s: float) -> np.ndarray:
    """The detector's statistic (N,): the median over the sensors of each one's variance over a
    centred window of ``window_s`` divided by its ``sigma^2``. ``accel`` (N, S) m/s^2,
    ``sigma`` (S,) m/s^2 per sample; NaN samples count as their window's mean."""
    a = np.asarray(accel, float).reshape(len(accel), -1)
    sigma = np.broadcast_to(np.asarray(sigma, float), (a.shape[1],))
    n = max(3, int(round(window_s * rate_hz)) | 1)       # odd, so that it is centred
    ok = np.isfinite(a)
    a = np.where(ok, a - np.nanmedian(a, axis=0), 0.0)   # centred: no cancellation below
    count = uniform_filter1d(ok.astype(float), n, axis=0, mode="nearest")
    mean = uniform_filter1d(a, n, axis=0, mode="nearest") / np.maximum(count, 1e-12)
    square = uniform_filter1d(a * a, n, axis=0, mode="nearest") / np.maximum(count, 1e-12)
    var = np.maximum(square - mean ** 2, 0.0) * n / (n - 1)
    return np.median(var / sigma ** 2, axis=1)


def from_variance(t, accel, sigma, rate_hz: float,
                  config: StandstillConfig = StandstillConfig()) -> np.ndarray:
    """Standstill intervals (I, 2) s from the swarm's variance (the module docstring): ``t``
    (N,) s, ``accel`` (N, S) m/s^2, ``sigma`` (S,) m/s^2 per-sample noise, ``rate_hz``."""
    t = np.asarray(t, float)
    still = variance_ratio(accel, sigma, rate_hz, config.window_s) < config.variance_ratio
    half = int(round(0.5 * config.window_s * rate_hz))
    if half:            # a sample stands where every window over it does
        still = uniform_filter1d(still.astype(float), 2 * half + 1, mode="nearest") > 1 - 1e-9
    return _keep([(t[i], t[j]) for i, j in runs(still)], config.min_duration_s)


def pseudo_times(intervals, rate_hz: float) -> np.ndarray:
    """Times (M,) s of eq. (Z)'s pseudo-measurements: a grid at ``rate_hz`` inside each
    interval (I, 2), its ends included."""
    out = [np.linspace(a, b, int(np.floor((b - a) * rate_hz)) + 1)
           for a, b in np.asarray(intervals, float).reshape(-1, 2)]
    return np.concatenate(out) if out else np.zeros(0)


def covered(t, intervals) -> np.ndarray:
    """Whether each time (N,) lies inside one of the intervals (I, 2)."""
    t = np.asarray(t, float)
    out = np.zeros(t.shape, bool)
    for a, b in np.asarray(intervals, float).reshape(-1, 2):
        out |= (t >= a) & (t <= b)
    return out
