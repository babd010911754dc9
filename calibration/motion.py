"""Motion terms of eq. (7) from a reference navigation track, at any sample times.

``xi = s beta . (f_O + M p) + b`` needs, at each accelerometer sample's own time, the specific
force ``f_O`` (3,) of ``O_B`` and ``M = [alpha_ib x] + [omega_ib x]^2`` (3, 3) (see
:mod:`models.swarm`). From a reference GPS/INS (:class:`models.records.NavTrack`):

* ``f_O`` is the reference's own specific force ``f_b`` (it already holds gravity where the
  vehicle is and the Coriolis term), interpolated by a cubic spline;
* ``omega`` is the reference body rate, interpolated by a cubic spline;
* ``alpha = d omega / dt``: by default (``derivative="central8"``) the eighth-order central
  difference of the rates (eq. (D1) below), whose gain is within 0.7 % of the exact derivative up
  to 20 Hz at 100 Hz, so the road-roughness content of roll and pitch (up to ~20 Hz) is kept; its
  noise, the reference gyro's white noise times ``|D(f)|``, grows with frequency and is *not*
  smoothed away here: the calibration weighs every frequency band by its true error (the
  sensor's noise plus the reference's, :class:`ReferenceNoise`, :mod:`calibration.statistics`)
  and removes the bias such regressor noise causes. Smoothing instead (``derivative="savgol"``,
  a local cubic fit over ``smoothing_s`` per body axis) trades noise for lost signal, an error
  the noise model cannot describe (it limited the former formulation to 10-20 times its bound);
* the Earth's rate is added as in :mod:`models.swarm`: ``omega_ib = omega + mat_bn Omega_n``,
  ``alpha_ib = alpha - omega x (mat_bn Omega_n)``.

The time offset convention: the reference time of an accelerometer sample stamped ``t`` is
``t + dt`` (``dt`` = ``time_offset_s``). For the first-order expansion in ``dt`` the
time derivatives ``f_O'`` and ``M'`` are returned too (smoothed the same way; they only steer
the offset's Gauss-Newton step, the solution itself is re-interpolated at each new offset).

The derivative filter (eq. (D1)), on rates sampled every ``h``::

    alpha_k = sum_{j=1..4} c_j (omega_{k+j} - omega_{k-j}) / h,   c = (4/5, -1/5, 4/105, -1/280)
    D(f) = 2 sum_j c_j sin(2 pi f j h) / h           (its gain; the exact derivative is 2 pi f)

so white gyro noise of per-sample variance ``sigma_g^2`` gives an angular-acceleration error of
spectral density ``sigma_g^2 |D(f)|^2`` (per-sample units), which :func:`derivative_gain2`
returns for the error model.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import savgol_filter

from models import frames
from models.records import NavTrack

UNIFORM_TOLERANCE = 1e-3     # relative spread of reference steps still treated as uniform
EARTH_STEP = 10              # reference samples between evaluations of the Earth's body rate
CENTRAL8 = np.array([4 / 5, -1 / 5, 4 / 105, -1 / 280])     # eq. (D1)
DEG = np.pi / 180
UG = 9.80665e-6              # micro-g, m/s^2


@dataclass(frozen=True)
class ReferenceNoise:
    """The reference GPS/INS's error model (what the known-motion formulation treats as errors
    in its variables). Defaults: a tactical-grade unit (0.1 deg/sqrt(h) angle random walk,
    1 deg/h gyro bias, 50 ug/sqrt(Hz) and 100 ug for its accelerometers).

    Attributes
    ----------
    gyro_density_rads_rthz : float, rad/s/sqrt(Hz), white noise of the body rate
    gyro_bias_rads : float, rad/s, constant bias (enters only through ``omega x omega x p``,
        below 1e-5 m/s^2 per metre of lever arm: not modelled)
    accel_density_ms2_rthz : float, m/s^2/sqrt(Hz), white noise of the specific force
    accel_bias_ms2 : float, m/s^2, constant bias of the specific force (per axis; it is
        indistinguishable from the sensors' biases and bounds them)
    rate_hz : float or None, Hz, the rate the densities are sampled at (None: the reference's)
    velocity_ms : float, m/s, the slowly varying error of its velocity (per axis; constant over
        a calibration window, it scales into the odometer's scale, :mod:`calibration.aiding`)

    The reference's attitude noise does not enter: ``f_O`` is the reference's own specific
    force and the attitude only rotates the Earth's rate (1e-9 m/s^2 effects).
    """

    gyro_density_rads_rthz: float = 0.1 * DEG / 60
    gyro_bias_rads: float = 1.0 * DEG / 3600
    accel_density_ms2_rthz: float = 50 * UG
    accel_bias_ms2: float = 100 * UG
    rate_hz: float | None = None
    velocity_ms: float = 0.005

    def __post_init__(self):
        for name in ("gyro_density_rads_rthz", "gyro_bias_rads", "accel_density_ms2_rthz",
                     "accel_bias_ms2", "velocity_ms"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"ReferenceNoise {name} must be finite and >= 0, got {v!r}")
        if self.rate_hz is not None and not self.rate_hz > 0:
            raise ValueError(f"ReferenceNoise rate_hz must be > 0, got {self.rate_hz!r}")


REFERENCE_GRADES = {
    "navigation": ReferenceNoise(gyro_density_rads_rthz=0.002 * DEG / 60,
                                 gyro_bias_rads=0.01 * DEG / 3600,
                                 accel_density_ms2_rthz=10 * UG, accel_bias_ms2=25 * UG,
                                 velocity_ms=0.002),
    "tactical": ReferenceNoise(),
    "industrial": ReferenceNoise(gyro_density_rads_rthz=0.3 * DEG / 60,
                                 gyro_bias_rads=10.0 * DEG / 3600,
                                 accel_density_ms2_rthz=100 * UG, accel_bias_ms2=1000 * UG,
                                 velocity_ms=0.02),
    "exact": None,
}
"""Reference error models by grade (datasheet classes: navigation 0.002 deg/sqrt(h), 0.01 deg/h,
10 ug/sqrt(Hz), 25 ug; tactical the defaults; industrial 0.3 deg/sqrt(h), 10 deg/h,
100 ug/sqrt(Hz), 1 mg; ``exact``: None, a reference without errors, such as a simulator's
truth: the motion-known bounds)."""


@dataclass(frozen=True)
class MotionNoise:
    """Per-sample errors of the motion terms at the accelerometer samples (see
    :meth:`ReferenceMotion.noise`): ``f_var`` (m/s^2)^2 white specific-force variance per axis,
    ``f_bias_var`` (m/s^2)^2 its constant bias, ``gyro_var`` (rad/s)^2 the rate's white variance
    per sample of the reference, ``h_ref`` s the reference's step (for ``D(f)`` of eq. (D1)),
    ``derivative`` the filter that made ``alpha``."""

    f_var: float
    f_bias_var: float
    gyro_var: float
    h_ref: float
    derivative: str = "central8"

    def alpha_gain2(self, freq_hz) -> np.ndarray:
        """``|D(f)|^2`` (1/s^2) of the derivative filter at ``freq_hz``."""
        return derivative_gain2(freq_hz, self.h_ref, self.derivative)


def derivative_gain2(freq_hz, h: float, derivative: str = "central8") -> np.ndarray:
    """Squared gain ``|D(f)|^2`` (1/s^2) of eq. (D1) (``"central8"``) at ``freq_hz`` for step
    ``h`` s; for ``"savgol"`` the exact derivative's ``(2 pi f)^2`` (an approximation: the
    local fit's own gain is lower at high frequency)."""
    f = np.asarray(freq_hz, float)
    if derivative == "central8":
        th = 2 * np.pi * f * h
        d = 2 * sum(c * np.sin((j + 1) * th) for j, c in enumerate(CENTRAL8)) / h
        return d ** 2
    return (2 * np.pi * f) ** 2


def central8(x: np.ndarray, h: float) -> np.ndarray:
    """Eq. (D1) along axis 0 of ``x`` (N, k); the first and last four samples from
    ``numpy.gradient`` (second order)."""
    x = np.asarray(x, float)
    y = np.gradient(x, h, axis=0)
    n = len(x)
    if n > 2 * len(CENTRAL8):
        inner = np.zeros_like(x[4:n - 4])
        for j, c in enumerate(CENTRAL8, 1):
            inner += c * (x[4 + j:n - 4 + j] - x[4 - j:n - 4 - j])
        y[4:n - 4] = inner / h
    return y


@dataclass(frozen=True)
class MotionConfig:
    """How the reference is turned into motion terms.

    Attributes
    ----------
    smoothing_s : (3,) float, s
        Windows of the local cubic fits of the derivative terms of the time-offset expansion
        (and of the angular acceleration with ``derivative="savgol"``), body x, y, z.
    earth_rotation : bool
        Add the Earth's rate to the body rate (as :mod:`models.swarm` does by default).
    derivative : {"central8", "savgol"}
        How ``alpha`` is obtained from the rates (see the module docstring).
    reference_noise : ReferenceNoise or None
        The reference's error model; None treats the motion as exact (no error weighting, the
        bounds are the motion-known ones).
    attenuation_correction : bool
        Remove the bias the regressor noise causes (eq. (B2)'s ``E_b``); off only to measure
        what it buys.
    """

    smoothing_s: tuple = (0.09, 0.09, 0.21)
    earth_rotation: bool = True
    derivative: str = "central8"
    reference_noise: ReferenceNoise | None = field(default_factory=ReferenceNoise)
    attenuation_correction: bool = True

    def __post_init__(self):
        if self.derivative not in ("central8", "savgol"):
            raise ValueError(f"MotionConfig derivative must be 'central8' or 'savgol', got "
                             f"{self.derivative!r}")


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
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def _outer(a, b) -> np.ndarray:
    """``a b^T`` (N, 3, 3) of vectors (N, 3)."""
    return a[:, :, None] * b[:, None, :]


def motion_matrix_np(omega_ib, alpha_ib) -> np.ndarray:
    """``M = [alpha x] + [omega x]^2 = [alpha x] + omega omega^T - |omega|^2 I`` (N, 3, 3)
    (models.swarm, eq. (7))."""
    w = np.asarray(omega_ib, float)
    m = skew_np(alpha_ib) + _outer(w, w)
    m -= np.einsum("ni,ni->n", w, w)[:, None, None] * np.eye(3)
    return m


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
        self.h = float(np.median(np.diff(t)))
        self.t_start, self.t_end = float(t[0]), float(t[-1])
        yaw = np.unwrap(reference.euler[:, 0])
        euler = np.column_stack([yaw, reference.euler[:, 1:]])
        raw = np.column_stack([reference.f_b, reference.omega_b, euler])
        tu, vals, h = _uniform(t, raw)
        windows = [max(5, int(round(w / h)) | 1) for w in np.broadcast_to(config.smoothing_s, 3)]
        wide = max(windows)
        f_rate = savgol_filter(vals[:, 0:3], wide, 3, deriv=1, delta=h, axis=0)
        smooth_alpha = np.column_stack([savgol_filter(vals[:, 3 + j], windows[j], 3, deriv=1,
                                                      delta=h) for j in range(3)])
        alpha = central8(vals[:, 3:6], h) if config.derivative == "central8" else smooth_alpha
        alpha_rate = savgol_filter(vals[:, 3:6], wide, 3, deriv=2, delta=h, axis=0)
        # one spline over the (uniform) grid: f_O, omega, f_O', alpha, alpha', smoothed alpha
        self._spline = CubicSpline(tu, np.column_stack([vals[:, 0:6], f_rate, alpha, alpha_rate,
                                                        smooth_alpha]), axis=0)
        lat0 = np.radians(origin_deg[0])
        earth_n = (frames.EARTH_RATE * np.array([0.0, np.cos(lat0), np.sin(lat0)])
                   if config.earth_rotation else np.zeros(3))
        # the Earth's rate in body axes, mat_bn Omega_n, on every EARTH_STEP-th reference sample
        # (the attitude is slow next to the 7e-5 rad/s it rotates)
        sub = np.unique(np.r_[np.arange(0, len(t), EARTH_STEP), len(t) - 1])
        mat_nb = frames.mat_nb_np(euler[sub, 0], euler[sub, 1], euler[sub, 2])
        self._earth_b = CubicSpline(t[sub], np.einsum("nji,j->ni", mat_nb, earth_n), axis=0)
        self._reference, self._forward = reference, None

    def body_rates(self, t, time_offset_s: float = 0.0):
        """The inertial body rate ``omega_ib`` (N, 3) rad/s and its derivative ``alpha_ib``
        (N, 3) rad/s^2 (the local cubic fits') at reference times ``t + time_offset_s``: what a
        gyro axis reads (eq. (G) of :mod:`models.aiding`) and its time-offset term."""
        tr = np.asarray(t, float) + float(time_offset_s)
        v = self._spline(tr)
        omega, alpha = v[:, 3:6], v[:, 15:18]
        earth_b = self._earth_b(tr)
        return omega + earth_b, alpha - np.cross(omega, earth_b)

    def forward_speed(self, t, time_offset_s: float = 0.0, direction: bool = False):
        """The forward speed ``v_bx`` (N,) m/s of ``O_B`` (the reference's velocity in body
        axes) and its derivative (N,) m/s^2 (a local cubic fit over the widest smoothing
        window) at reference times ``t + time_offset_s``: what the odometer reads (eq. (O));
        with ``direction`` also the body's x axis in ENU (N, 3) (``d v_bx / d v_n``)."""
        if self._forward is None:
            ref = self._reference
            t_ref = np.asarray(ref.t, float)
            mat_nb = frames.mat_nb_np(ref.euler[:, 0], ref.euler[:, 1], ref.euler[:, 2])
            vx = np.einsum("nj,nj->n", mat_nb[:, :, 0], np.asarray(ref.v_n, float))
            tu, vals, h = _uniform(t_ref, vx[:, None])
            wide = max(5, int(round(max(self.config.smoothing_s) / h)) | 1)
            rate = savgol_filter(vals[:, 0], wide, 3, deriv=1, delta=h)
            _, axis_x, _ = _uniform(t_ref, mat_nb[:, :, 0])
            self._forward = CubicSpline(tu, np.column_stack([vals[:, 0], rate, axis_x]), axis=0)
        v = self._forward(np.asarray(t, float) + float(time_offset_s))
        if direction:
            return v[:, 0], v[:, 1], v[:, 2:5]
        return v[:, 0], v[:, 1]

    def noise(self) -> MotionNoise | None:
        """The per-sample error model of the motion terms (None without a reference noise
        model): the white variances from the densities at the reference's rate."""
        rn = self.config.reference_noise
        if rn is None:
            return None
        rate = rn.rate_hz or 1.0 / self.h
        return MotionNoise(rn.accel_density_ms2_rthz ** 2 * rate, rn.accel_bias_ms2 ** 2,
                           rn.gyro_density_rads_rthz ** 2 * rate, self.h, self.config.derivative)

    def covers(self, t) -> np.ndarray:
        """Boolean mask of the times inside the reference's span."""
        t = np.asarray(t, float)
        return (t >= self.t_start) & (t <= self.t_end)

    def at(self, t, time_offset_s: float = 0.0, smoothed: bool = False) -> MotionSamples:
        """Motion terms at accelerometer times ``t`` (N,) s, i.e. reference times
        ``t + time_offset_s``; times outside the reference are the caller's to exclude.
        ``smoothed``: the angular acceleration of the local cubic fits whatever
        ``config.derivative`` says (for residuals looked at without the error weighting)."""
        t = np.asarray(t, float)
        tr = t + float(time_offset_s)
        v = self._spline(tr)
        f_o, omega, f_rate, alpha_rate = v[:, 0:3], v[:, 3:6], v[:, 6:9], v[:, 12:15]
        alpha = v[:, 15:18] if smoothed else v[:, 9:12]
        earth_b = self._earth_b(tr)                                     # mat_bn Omega_n
        omega_ib = omega + earth_b
        alpha_ib = alpha - np.cross(omega, earth_b)
        m = motion_matrix_np(omega_ib, alpha_ib)
        # d/dt ([alpha x] + [omega x]^2) = [alpha' x] + [alpha x][omega x] + [omega x][alpha x]
        #                                = [alpha' x] + omega alpha^T + alpha omega^T - 2 (alpha.omega) I
        m_rate = skew_np(alpha_rate) + _outer(omega_ib, alpha_ib) + _outer(alpha_ib, omega_ib)
        m_rate -= 2 * np.einsum("ni,ni->n", alpha_ib, omega_ib)[:, None, None] * np.eye(3)
        return MotionSamples(t, f_o, m, f_rate, m_rate)
