"""GPS fixes: noise presets, time-correlated errors, the antenna lever arm, outages.

A fix at time ``t`` is the antenna position ``p_n + mat_nb antenna_b`` plus white noise and a
first-order Gauss-Markov error per axis (the slowly wandering part of real GNSS errors:
multipath, atmosphere, orbit/clock residuals). The presets' ``sigma_h`` / ``sigma_v`` (the
``sigma_h_m`` / ``sigma_v_m`` columns) are the total per-axis standard deviations.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter


@dataclass(frozen=True)
class GpsSpec:
    """GNSS error model: per-axis white and Gauss-Markov standard deviations (m), horizontal (E
    and N each) and vertical, the Gauss-Markov correlation time ``tau_s`` (s), and the white
    noise of the receiver's Doppler velocity ``velocity_sigma_ms`` (m/s per axis; 0.05, a
    u-blox M8's data sheet, whatever the position's corrections)."""

    name: str
    white_h_m: float
    white_v_m: float
    gm_h_m: float
    gm_v_m: float
    tau_s: float
    velocity_sigma_ms: float = 0.05

    @property
    def sigma_h(self) -> float:
        """Total horizontal standard deviation per axis, m."""
        return float(np.hypot(self.white_h_m, self.gm_h_m))

    @property
    def sigma_v(self) -> float:
        """Total vertical standard deviation, m."""
        return float(np.hypot(self.white_v_m, self.gm_v_m))


GPS_PRESETS = {
    "rtk": GpsSpec("rtk", white_h_m=0.010, white_v_m=0.015, gm_h_m=0.017, gm_v_m=0.026,
                   tau_s=30.0),
    "dgps": GpsSpec("dgps", white_h_m=0.20, white_v_m=0.40, gm_h_m=0.46, gm_v_m=0.92,
                    tau_s=120.0),
    "standalone": GpsSpec("standalone", white_h_m=0.5, white_v_m=1.0, gm_h_m=2.45, gm_v_m=4.9,
                          tau_s=300.0),
}


def gauss_markov(n: int, dt: float, sigma, tau_s: float, rng: np.random.Generator):
    """A stationary first-order Gauss-Markov process on a uniform grid: ``x_{k+1} = phi x_k +
    sqrt(1 - phi^2) sigma w_k``, ``phi = exp(-dt / tau)``, started from its stationary law.

    Parameters
    ----------
    n : int, samples;  dt : float, s;  sigma : (D,) standard deviations;  tau_s : float, s

    Returns
    -------
    (n, D) array
    """
    sigma = np.atleast_1d(np.asarray(sigma, float))
    phi = np.exp(-dt / tau_s)
    w = rng.normal(size=(n, sigma.size)) * sigma * np.sqrt(1 - phi ** 2)
    x0 = rng.normal(size=sigma.size) * sigma
    return lfilter([1.0], [1.0, -phi], w, axis=0, zi=(phi * x0)[None, :])[0]


def outage_windows(outages, period_s: float | None, duration_s: float):
    """The outage windows ``[(start, end), ...]`` (s) of a schedule: each ``(start, length)``,
    repeated every ``period_s`` when given, cut at the end of the drive.

    Raises ``ValueError`` for a negative start, a non-positive length, a window beyond the
    drive, or a period shorter than a window.
    """
    windows = []
    for start, length in outages:
        start, length = float(start), float(length)
        if not (np.isfinite(start) and np.isfinite(length)) or length <= 0 or start < 0:
            raise ValueError(f"outage ({start:g} s, {length:g} s): the start must be >= 0 "
                             "and the length > 0")
        if start + length > duration_s:
            raise ValueError(f"outage {start:g}-{start + length:g} s is beyond the drive's "
                             f"{duration_s:g} s")
        if period_s is None:
            windows.append((start, start + length))
            continue
        if period_s <= length:
            raise ValueError(f"outage period {period_s:g} s must exceed the outage length "
                             f"{length:g} s")
        s = start
        while s < duration_s:
            windows.append((s, min(s + length, duration_s)))
            s += period_s
    return sorted(windows)


def in_outage(t, windows) -> np.ndarray:
    """Boolean mask (N,) of times inside any window ``[start, end)``."""
    t = np.asarray(t, float)
    mask = np.zeros(t.shape, bool)
    for a, b in windows:
        mask |= (t >= a) & (t < b)
    return mask


def gps_errors(n: int, dt: float, spec: GpsSpec, rng: np.random.Generator) -> np.ndarray:
    """ENU errors (n, 3) m of fixes at a uniform rate: Gauss-Markov plus white."""
    gm = gauss_markov(n, dt, [spec.gm_h_m, spec.gm_h_m, spec.gm_v_m], spec.tau_s, rng)
    white = rng.normal(size=(n, 3)) * [spec.white_h_m, spec.white_h_m, spec.white_v_m]
    return gm + white
