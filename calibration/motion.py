"""Motion terms of eq. (7) from a reference navigation track, at any sample times.

``xi = s beta . (f_O + M p) + b`` needs, at each accelerometer sample's own time, the specific
force ``f_O`` (3,) of ``O_B`` and ``M = [alpha_ib x] + [omega_ib x]^2`` (3, 3) (see
:mod:`models.swarm`). From a reference GPS/INS (:class:`models.records.NavTrack`):

* ``f_O`` is the reference's own specific force ``f_b`` (it already holds gravity where the
  vehicle is and the Coriolis term), interpolated by a cubic spline;
* ``omega`` is the reference body rate, interpolated by a cubic spline;
* ``alpha = d omega / dt`` is *not* obtained by differencing the noisy rates: a local
  polynomial (Savitzky-Golay, cubic over ``smoothing_s``, one window per body axis) fit to the
  rates gives the smoothed derivative, which a cubic spline then interpolates. Roll and pitch
  rates carry road-roughness content up to ~20 Hz, yaw is driver-slow, hence a short window on
  x/y and a longer one on z (on the simulator's tactical reference these windows gave the least
  error against the exact alpha: about 0.017, 0.012, 0.003 rad/s^2 RMS; a raw spline
  derivative gave 0.035 on every axis). That residual error of ``alpha``, times the lever arm,
  is what limits the known-motion formulation with a noisy reference;
* the Earth's rate is added as in :mod:`models.swarm`: ``omega_ib = omega + mat_bn Omega_n``,
  ``alpha_ib = alpha - omega x (mat_bn Omega_n)``.

The time offset convention: the reference time of an accelerometer sample stamped ``t`` is
``t + dt`` (``dt`` = ``time_offset_s``). For the first-order expansion in ``dt`` the
time derivatives ``f_O'`` and ``M'`` are returned too (smoothed the same way; they only steer
the offset's Gauss-Newton step, the solution itself is re-interpolated at each new offset).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import savgol_filter

from models import frames
from models.records import NavTrack

UNIFORM_TOLERANCE = 1e-3     # relative spread of reference steps still treated as uniform


@dataclass(frozen=True)
class MotionConfig:
    """How the reference is turned into motion terms.

    Attributes
    ----------
    smoothing_s : (3,) float, s
        Windows of the local cubic fits that give the angular acceleration about the body x, y,
        z axes (and the derivative terms of the time-offset expansion).
    earth_rotation : bool
        Add the Earth's rate to the body rate (as :mod:`models.swarm` does by default).
    """

    smoothing_s: tuple = (0.09, 0.09, 0.21)
    earth_rotation: bool = True


@dataclass
class MotionSamples:
    """Motion terms at N sample times.

    Attributes
    ----------
    t : (N,) s, accelerometer time stamps
    f_o : (N, 3) m/s^2, specific force of ``O_B``, body axes
    m : (N, 3, 3) 1/s^2, ``[alpha_ib x] + [omega_ib x]^2``
    f_rate : (N, 3) m/s^3, time derivative of ``f_o``
    m_rate : (N, 3, 3) 1/s^3, time derivative of ``m``
    """

    t: np.ndarray
    f_o: np.ndarray
    m: np.ndarray
    f_rate: np.ndarray
    m_rate: np.ndarray

    def __len__(self) -> int:
        return len(self.t)

    def slice(self, mask) -> "MotionSamples":
        return MotionSamples(self.t[mask], self.f_o[mask], self.m[mask], self.f_rate[mask],
                             self.m_rate[mask])


def skew_np(v) -> np.ndarray:
    """Cross-product matrices (N, 3, 3) of vectors (N, 3)."""
    v = np.asarray(v, float)
    z = np.zeros(v.shape[:-1])
    return np.stack([np.stack([z, -v[..., 2], v[..., 1]], -1),
                     np.stack([v[..., 2], z, -v[..., 0]], -1),
                     np.stack([-v[..., 1], v[..., 0], z], -1)], -2)


def motion_matrix_np(omega_ib, alpha_ib) -> np.ndarray:
    """``M = [alpha x] + [omega x]^2`` (N, 3, 3) (models.swarm, eq. (7))."""
    w = skew_np(omega_ib)
    return skew_np(alpha_ib) + w @ w


def _uniform(t: np.ndarray, values: np.ndarray):
    """Resample ``values`` (N, k) onto a uniform grid if ``t`` is not uniform already."""
    steps = np.diff(t)
    h = float(np.median(steps))
    if np.max(np.abs(steps - h)) <= UNIFORM_TOLERANCE * h:
        return t, values, h
    grid = np.arange(t[0], t[-1] + 0.5 * h, h)
    grid = grid[grid <= t[-1]]
    return grid, CubicSpline(t, values, axis=0)(grid), h


class ReferenceMotion:
    """Interpolators of the motion terms built once from a reference track.

    Parameters
    ----------
    reference : NavTrack
        The high-grade navigation solution at ``O_B`` (at least 10 samples).
    origin_deg : (lat_deg, lon_deg, alt_m)
        The drive's ENU origin (for the Earth's rate in ENU axes).
    config : MotionConfig
    """

    def __init__(self, reference: NavTrack, origin_deg, config: MotionConfig = MotionConfig()):
        t = np.asarray(reference.t, float)
        if len(t) < 10:
            raise ValueError(f"reference has {len(t)} samples; at least 10 are needed")
        if np.any(np.diff(t) <= 0):
            raise ValueError("reference times must be strictly increasing")
        self.config = config
        self.t_start, self.t_end = float(t[0]), float(t[-1])
        yaw = np.unwrap(reference.euler[:, 0])
        euler = np.column_stack([yaw, reference.euler[:, 1:]])
        raw = np.column_stack([reference.f_b, reference.omega_b, euler])
        tu, vals, h = _uniform(t, raw)
        windows = [max(5, int(round(w / h)) | 1) for w in np.broadcast_to(config.smoothing_s, 3)]
        wide = max(windows)
        f_rate = savgol_filter(vals[:, 0:3], wide, 3, deriv=1, delta=h, axis=0)
        alpha = np.column_stack([savgol_filter(vals[:, 3 + j], windows[j], 3, deriv=1, delta=h)
                                 for j in range(3)])
        alpha_rate = savgol_filter(vals[:, 3:6], wide, 3, deriv=2, delta=h, axis=0)
        self._f = CubicSpline(t, reference.f_b, axis=0)
        self._omega = CubicSpline(t, reference.omega_b, axis=0)
        self._smooth = CubicSpline(tu, np.column_stack([f_rate, alpha, alpha_rate]), axis=0)
        self._euler = CubicSpline(t, euler, axis=0)
        lat0 = np.radians(origin_deg[0])
        self._earth_n = (frames.EARTH_RATE * np.array([0.0, np.cos(lat0), np.sin(lat0)])
                         if config.earth_rotation else np.zeros(3))

    def covers(self, t) -> np.ndarray:
        """Boolean mask of the times inside the reference's span."""
        t = np.asarray(t, float)
        return (t >= self.t_start) & (t <= self.t_end)

    def at(self, t, time_offset_s: float = 0.0) -> MotionSamples:
        """Motion terms at accelerometer times ``t`` (N,) s, i.e. reference times
        ``t + time_offset_s``; times outside the reference are the caller's to exclude."""
        t = np.asarray(t, float)
        tr = t + float(time_offset_s)
        f_o = self._f(tr)
        omega = self._omega(tr)
        smooth = self._smooth(tr)
        f_rate, alpha, alpha_rate = smooth[:, 0:3], smooth[:, 3:6], smooth[:, 6:9]
        euler = self._euler(tr)
        mat_nb = frames.mat_nb_np(euler[:, 0], euler[:, 1], euler[:, 2])
        earth_b = np.einsum("nji,j->ni", mat_nb, self._earth_n)       # mat_bn Omega_n
        omega_ib = omega + earth_b
        alpha_ib = alpha - np.cross(omega, earth_b)
        m = motion_matrix_np(omega_ib, alpha_ib)
        w, a = skew_np(omega_ib), skew_np(alpha_ib)
        # d/dt ([alpha x] + [omega x]^2) = [alpha' x] + [alpha x][omega x] + [omega x][alpha x]
        m_rate = skew_np(alpha_rate) + a @ w + w @ a
        return MotionSamples(t, f_o, m, f_rate, m_rate)
