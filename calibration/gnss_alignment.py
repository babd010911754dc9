"""Calibration against GNSS alone: the swarm's mounting rotation, each sensor's bias, the
accelerometer-to-GNSS time offset and each sensor's noise, from a drive without a reference.

A car moves along its body x axis (the nonholonomic constraint), so the fixes give its
attitude up to the roll: yaw from the course, pitch from the climb, ``u' = -v sin(pitch)``
(FLU/ZYX). With the acceleration from a smoothing spline through the fixes, the specific force
of ``O_B`` in body axes is ``f_b = mat_bn (a_n + 2 Omega_n x v_n - gamma_n)`` (eq. (7) without
the lever-arm terms, which the fixes cannot resolve), and every sensor reads::

    xi_i(t) = s_i (mat_bd beta_i) . f_b(t + dt) + b_i + noise        (eq. (7) with a mounting)

with ``mat_bd = Rz(yaw_m) Ry(pitch_m) Rx(roll_m)`` the rotation of the nominal (device) axes
into the car's. Both sides are low-passed identically to the fixes' bandwidth and fitted by
robust least squares (scipy) in the three mounting angles, the biases and ``dt``.

What GNSS alone identifies: the mounting pitch and yaw (the gravity and the along/across
accelerations seen on the wrong axes), each bias along an axis that sees changing specific
force, and ``dt`` where the speed changes. The mounting roll is confounded with the road's mean
bank and the lateral biases (the car's roll is taken as zero, its spread as noise): its
reported sigma says so. Positions (lever arms) are not estimated: the fixes do not resolve the
angular accelerations they need.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import make_smoothing_spline
from scipy.optimize import least_squares
from scipy.signal import butter, sosfiltfilt
from threadpoolctl import threadpool_limits

from models import frames
from models.frames import EARTH_RATE
from models.gravity import gravity_n_np
from models.records import Drive, Swarm


@dataclass(frozen=True)
class AlignmentConfig:
    """Parameters of :func:`align_to_gnss` (SI units).

    Parameters
    ----------
    bandwidth_hz : float, Hz, low-pass of both sides of the fit (the fixes' bandwidth)
    fit_rate_hz : float, Hz, rate of the fitted samples (the covariance is inflated by
        ``fit_rate / (2 bandwidth)``, the samples per independent one)
    min_speed_ms : float, m/s, slower samples are left out (the course is undefined)
    max_fix_gap_s : float, s, stretches between fixes further apart are left out
    edge_s : float, s, left out at each end of a stretch (the filter's transient)
    roll_sigma_rad : float, rad, the car's unmodelled roll (bank and body roll)
    angle_prior_rad, bias_prior_ms2, time_offset_prior_s : prior sigmas (the nominal
        mounting known to a few degrees, MEMS turn-on biases up to 0.3 m/s^2)
    estimate_time_offset : bool
    noise_band_hz : float, Hz, a sensor's noise is its content above this (vibration and
        white noise that the vehicle model does not follow)
    per_axis : bool, also each sensor's own axis tilt (two angles in the plane normal to its
        nominal axis) about the common mounting: each axis of a consumer chip sits about a
        degree off its nominal direction, which between two chips reads as an angular
        acceleration through their lever arm. (Not the scales: the fixes' vertical
        acceleration is too noisy a regressor, and a fitted scale shrinks towards it.)
    axis_prior_rad : prior sigma of those tilts, rad
    """

    bandwidth_hz: float = 0.5
    fit_rate_hz: float = 5.0
    min_speed_ms: float = 3.0
    max_fix_gap_s: float = 0.5
    edge_s: float = 2.0
    roll_sigma_rad: float = 0.01
    angle_prior_rad: float = 0.1
    bias_prior_ms2: float = 0.3
    time_offset_prior_s: float = 0.3
    estimate_time_offset: bool = True
    noise_band_hz: float = 5.0
    per_axis: bool = True
    axis_prior_rad: float = 0.02


@dataclass
class AlignmentResult:
    """What :func:`align_to_gnss` found.

    Attributes
    ----------
    angles_rad, angles_std_rad : (3,) rad, mounting ``(roll, pitch, yaw)`` of the nominal axes in
        the car's, and their sigmas
    mat_bd : (3, 3), the mounting rotation (nominal axes -> car body axes)
    bias_ms2, bias_std_ms2 : (S,) m/s^2
    time_offset_s, time_offset_std_s : float, s; GNSS time = accelerometer time + offset
    noise_sigma_ms2 : (S,) m/s^2, each sensor's content above ``noise_band_hz`` scaled to the
        full band (the body's motion included): the fit's starting weights
    residual_rms_ms2 : (S,) m/s^2, the low-passed fit's residual
    n_samples : int, fitted samples per sensor;  success : bool;  message : str
    common_bias_ms2, common_bias_std_ms2 : (S,) m/s^2, the biases of the fit with every axis
        nominal about the common mounting (before the per-axis tilts, which trade against
        the biases), what :func:`agreement_p_value` tests
    swarm : Swarm, the whole swarm aligned: the accelerometers with the rotated axes, the
        biases and their sigmas (first, in the order of the other arrays), the gyros turned by
        the same rotation, the rejected sensors as they were, and the clock offset. The noise
        is left to the estimator's own floor (:mod:`mhe.noise`): content above
        ``noise_band_hz`` is partly the body's motion
    """

    angles_rad: np.ndarray
    angles_std_rad: np.ndarray
    mat_bd: np.ndarray
    bias_ms2: np.ndarray
    bias_std_ms2: np.ndarray
    time_offset_s: float
    time_offset_std_s: float
    noise_sigma_ms2: np.ndarray
    residual_rms_ms2: np.ndarray
    n_samples: int
    success: bool
    message: str
    swarm: Swarm = field(repr=False, default=None)
    common_bias_ms2: np.ndarray | None = None
    common_bias_std_ms2: np.ndarray | None = None

    def summary(self) -> str:
        """One line per finding."""
        r, p, y = np.degrees(self.angles_rad)
        rs, ps, ys = np.degrees(self.angles_std_rad)
        lines = [f"mounting against GNSS: roll {r:+.2f} +- {rs:.2f} deg, pitch {p:+.2f} +- "
                 f"{ps:.2f} deg, yaw {y:+.2f} +- {ys:.2f} deg; time offset "
                 f"{self.time_offset_s * 1e3:+.0f} +- {self.time_offset_std_s * 1e3:.0f} ms "
                 f"({self.n_samples} samples)"]
        for s, b, bs in zip(self.swarm.sensors, self.bias_ms2, self.bias_std_ms2):
            lines.append(f"  {s.id}: bias {b:+.3f} +- {bs:.3f} m/s^2")
        return "\n".join(lines)


BODY_GRADIENTS = (np.radians(5.0) / 9.81, np.radians(2.0) / 9.81)
"""Prior roll per lateral and pitch per longitudinal specific force, rad per m/s^2: a car on
its suspension (5 deg/g, 2 deg/g), which would otherwise be read as a mounting rotation."""
BODY_GRADIENT_SIGMA = np.radians(4.0) / 9.81


def mat_mount(angles) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` of ``angles = (roll, pitch, yaw)`` rad, (3, 3)."""
    roll, pitch, yaw = angles
    return frames.mat_nb_np(yaw, pitch, roll)


def tangent_basis(axes: np.ndarray) -> np.ndarray:
    """(S, 2, 3): two unit vectors normal to each unit axis (S, 3) and to each other."""
    axes = np.asarray(axes, float)
    helper = np.where(np.abs(axes[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    t1 = np.cross(axes, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return np.stack([t1, np.cross(axes, t1)], axis=1)


def tilted(axes: np.ndarray, tangents: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Unit axes (S, 3) turned by small ``angles`` (S, 2) rad towards their ``tangents``."""
    v = axes + np.einsum("sk,skj->sj", angles, tangents)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def dense_stretches(t: np.ndarray, t_fix: np.ndarray, max_gap: float) -> list[np.ndarray]:
    """Index arrays of ``t`` in the stretches where consecutive fixes are at most ``max_gap``
    apart."""
    out = []
    brk = np.flatnonzero(np.diff(t_fix) > max_gap)
    starts = np.concatenate([[0], brk + 1])
    ends = np.concatenate([brk, [t_fix.size - 1]])
    for a, b in zip(starts, ends):
        if b > a:
            idx = np.flatnonzero((t >= t_fix[a]) & (t <= t_fix[b]))
            if idx.size:
                out.append(idx)
    return out


def _gnss_specific_force(t, splines, gamma_n, omega_n):
    """Specific force of ``O_B`` in the car's body axes (N, 3) m/s^2 and the speed (N,) at
    times ``t`` (N,), from the fixes' smoothing splines (eq. (7) without lever arms), with
    normal gravity ``gamma_n`` (N, 3) and the Earth's rate ``omega_n`` (3,)."""
    v = np.column_stack([s.derivative(1)(t) for s in splines])
    a = np.column_stack([s.derivative(2)(t) for s in splines])
    speed = np.linalg.norm(v, axis=1)
    yaw = np.arctan2(v[:, 1], v[:, 0])
    pitch = -np.arcsin(np.clip(v[:, 2] / np.maximum(speed, 1e-6), -1, 1))
    f_n = a + 2 * np.cross(omega_n, v) - gamma_n
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    # mat_bn f_n with roll 0: Ry(pitch)^T Rz(yaw)^T f_n
    x1 = cy * f_n[:, 0] + sy * f_n[:, 1]
    y1 = -sy * f_n[:, 0] + cy * f_n[:, 1]
    f_b = np.column_stack([cp * x1 - sp * f_n[:, 2], y1, sp * x1 + cp * f_n[:, 2]])
    return f_b, speed


def _lowpass(x: np.ndarray, cutoff_hz: float, rate_hz: float) -> np.ndarray:
    sos = butter(2, cutoff_hz / (rate_hz / 2), output="sos")
    return sosfiltfilt(sos, x, axis=0)


def align_to_gnss(drive: Drive, swarm: Swarm, gps_keep=None,
                  config: AlignmentConfig = AlignmentConfig()) -> AlignmentResult:
    """Fit the swarm's mounting, biases and clock offset to the fixes (see :func:`_align`), on
    one BLAS thread so that the same input gives the same bits whatever the machine's load."""
    with threadpool_limits(1):
        return _align(drive, swarm, gps_keep, config)


GCV_FIXES = 3000    # most fixes a spline is fitted to (scipy's cross-validation costs ~1 ms a fix)


def smoothing_spline(t: np.ndarray, y: np.ndarray, w: np.ndarray):
    """The cubic smoothing spline through ``y(t)`` with weights ``w`` (mean 1), its smoothing
    parameter chosen by generalised cross-validation (scipy's ``make_smoothing_spline``), on
    every fix up to :data:`GCV_FIXES` and on evenly taken ones beyond (an hour of 10-Hz fixes
    at 0.8 Hz, still above twice the fit's 0.5-Hz band)."""
    k = int(np.ceil(t.size / GCV_FIXES))
    return make_smoothing_spline(t[::k], y[::k], w=w[::k])


def _align(drive: Drive, swarm: Swarm, gps_keep=None,
           config: AlignmentConfig = AlignmentConfig()) -> AlignmentResult:
    """Fit the swarm's mounting, biases, time offset and noise to the drive's GNSS fixes.

    Parameters
    ----------
    drive : Drive with ``gps``;  swarm : Swarm, the nominal accelerometers (rejected and
        gyro entries are left out)
    gps_keep : (M,) bool or None, the fixes that may be used (outside the outages)

    Returns
    -------
    AlignmentResult (``success`` False, with the reason, when too few usable samples)

    Raises
    ------
    ValueError : the drive has no GNSS fixes or no sensor of the swarm is in it
    """
    cfg = config
    sensors = swarm.of_kind("accel").usable()
    if drive.gps is None or len(drive.gps) < 10:
        raise ValueError("aligning against GNSS needs at least 10 fixes")
    missing = [s.id for s in sensors.sensors if s.id not in drive.sensor_ids]
    if missing or not sensors.sensors:
        raise ValueError(f"swarm sensors {missing or '(none)'} are not in the drive")
    keep = np.ones(len(drive.gps), bool) if gps_keep is None else np.asarray(gps_keep, bool)
    fixes = drive.gps.slice(keep)
    t_fix, p_fix = fixes.t, fixes.p_n
    w = 1.0 / np.column_stack([fixes.sigma_h, fixes.sigma_h, fixes.sigma_v]) ** 2
    cols = [drive.sensor_ids.index(s.id) for s in sensors.sensors]
    t_acc = np.asarray(drive.accel_t, float)
    xi_all = np.asarray(drive.accel, float)[:, cols]
    rate = float(drive.accel_rate_hz)
    axes0 = sensors.axes()
    scales = sensors.scales()
    n_s = len(cols)

    # each sensor's noise: its content above the vehicle model's band, scaled to the full band
    noise = np.zeros(n_s)
    for i in range(n_s):
        x = xi_all[:, i]
        ok = np.isfinite(x)
        hp = x[ok] - _lowpass(x[ok], cfg.noise_band_hz, rate)
        mad = 1.4826 * np.median(np.abs(hp - np.median(hp)))
        noise[i] = mad / np.sqrt(max(1.0 - 2 * cfg.noise_band_hz / rate, 0.1))

    stretches = []
    for idx in dense_stretches(t_acc, t_fix, cfg.max_fix_gap_s):
        tt = t_acc[idx]
        inner = (tt >= tt[0] + cfg.edge_s) & (tt <= tt[-1] - cfg.edge_s)
        if inner.sum() * cfg.fit_rate_hz / rate < 3:
            continue
        xi = xi_all[idx]
        if not np.isfinite(xi).all():
            xi = np.column_stack([np.interp(tt, tt[np.isfinite(c)], c[np.isfinite(c)])
                                  for c in xi.T])
        stretches.append((tt, _lowpass(xi, cfg.bandwidth_hz, rate), inner))
    step = max(1, int(round(rate / cfg.fit_rate_hz)))
    splines = [smoothing_spline(t_fix, p_fix[:, k], w[:, k] / w[:, k].mean()) for k in range(3)]
    lat0 = np.radians(drive.origin_deg[0])
    omega_n = EARTH_RATE * np.array([0.0, np.cos(lat0), np.sin(lat0)])
    gammas = [gravity_n_np(np.column_stack([s(tt) for s in splines]), drive.origin_deg)
              for tt, _, _ in stretches]      # metres of offset move it by nothing that counts

    cache = {}

    def predicted(dt):
        """Low-passed, decimated (f_b, xi, speed) over all stretches at offset ``dt`` (kept per
        offset: the fit's finite differences in the other parameters reuse it)."""
        if float(dt) in cache:
            return cache[float(dt)]
        if len(cache) > 8:
            cache.clear()
        fs, xs, vs = [], [], []
        for (tt, xi_lp, inner), gamma in zip(stretches, gammas):
            f_b, speed = _gnss_specific_force(tt + dt, splines, gamma, omega_n)
            f_lp = _lowpass(f_b, cfg.bandwidth_hz, rate)
            sel = np.flatnonzero(inner)[::step]
            fs.append(f_lp[sel]), xs.append(xi_lp[sel]), vs.append(speed[sel])
        cache[float(dt)] = np.vstack(fs), np.vstack(xs), np.concatenate(vs)
        return cache[float(dt)]

    def fail(message):
        return AlignmentResult(np.zeros(3), np.full(3, np.inf), np.eye(3), sensors.biases(),
                               np.full(n_s, np.inf), 0.0, np.inf, noise, np.full(n_s, np.nan),
                               0, False, message, sensors)

    if not stretches:
        return fail("no stretch of dense GNSS fixes long enough to align against")
    f0, x0, v0 = predicted(0.0)
    moving = v0 >= cfg.min_speed_ms
    if moving.sum() < n_s + 4:
        return fail(f"only {int(moving.sum())} moving samples with GNSS to align against")
    b0 = sensors.biases()
    sig_fit = np.sqrt(noise ** 2 * (2 * cfg.bandwidth_hz / rate) + (9.81 * cfg.roll_sigma_rad)
                      ** 2 * np.maximum(axes0[:, 1] ** 2, 0.1))
    use_dt = cfg.estimate_time_offset

    grad0 = np.array(BODY_GRADIENTS)
    n_base = 3 + n_s + 2 + int(use_dt)
    n_axis = 2 * n_s if cfg.per_axis else 0       # per sensor: two tilts
    n_z = n_base + n_axis
    tangents = tangent_basis(axes0)                 # (S, 2, 3)

    def unpack(z):
        return z[:3], z[3:3 + n_s], z[3 + n_s:5 + n_s], (z[5 + n_s] if use_dt else 0.0)

    def axes_of(z):
        """(S, 3) nominal axes tilted by each sensor's own angles."""
        if not n_axis:
            return axes0
        return tilted(axes0, tangents, z[n_base:].reshape(n_s, 2))

    def model_of(z):
        """(N_moving, S) predicted low-passed readings: the body rolled and pitched on its
        suspension by the gradients, then the mounting (eq. (7))."""
        ang, b, grad, dt = unpack(z)
        f, x, _ = predicted(dt) if use_dt else (f0, x0, v0)
        f, x = f[moving], x[moving]
        roll, pitch = grad[0] * f[:, 1], -grad[1] * f[:, 0]
        cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
        fx, fz = cp * f[:, 0] - sp * f[:, 2], sp * f[:, 0] + cp * f[:, 2]    # Ry(pitch)^T
        fb = np.column_stack([fx, cr * f[:, 1] + sr * fz, -sr * f[:, 1] + cr * fz])  # Rx^T
        beta = (mat_mount(ang) @ axes_of(z).T).T            # (S, 3) axes in the car's axes
        return x, scales * (fb @ beta.T) + b

    def residual(z, sig):
        ang, b, grad, dt = unpack(z)
        x, model = model_of(z)
        r = ((x - model) / sig).ravel()
        prior = np.concatenate([ang / cfg.angle_prior_rad, (b - b0) / cfg.bias_prior_ms2,
                                (grad - grad0) / BODY_GRADIENT_SIGMA,
                                [dt / cfg.time_offset_prior_s] if use_dt else []])
        if n_axis:
            prior = np.concatenate([prior, z[n_base:] / cfg.axis_prior_rad])
        return np.concatenate([r, prior])

    z0 = np.concatenate([np.zeros(3), b0, grad0, [0.0] if use_dt else [], np.zeros(n_axis)])
    x_scale = np.full(n_z, 0.01)

    def solve(free, z, sig):
        """Robust least squares in ``z[free]``, the rest held; the full vector and the fit."""
        def fun(zf):
            zz = z.copy()
            zz[free] = zf
            return residual(zz, sig)
        sol = least_squares(fun, z[free], loss="soft_l1", f_scale=3.0, x_scale=x_scale[free])
        zz = z.copy()
        zz[free] = sol.x
        return zz, sol

    def covariance(sol):
        inflate = max(1.0, cfg.fit_rate_hz / (2 * cfg.bandwidth_hz))
        return np.linalg.pinv(sol.jac.T @ sol.jac) * inflate

    # the common mounting first (each axis nominal about it), re-weighted by the residual
    base = np.arange(n_base)
    z, sol = solve(base, z0, sig_fit)
    x, model = model_of(z)
    sig2 = np.maximum(np.sqrt(np.mean((x - model) ** 2, axis=0)), 0.2 * sig_fit)
    z, sol = solve(base, z, sig2)
    sd = np.zeros(n_z)
    sd[base] = np.sqrt(np.diag(covariance(sol)))
    common_b, common_sd = z[3:3 + n_s].copy(), sd[3:3 + n_s].copy()
    if n_axis:
        # then each axis's own tilt about it, with the biases (the common mounting
        # held: the two are told apart only by their priors)
        free = np.concatenate([np.arange(3, 3 + n_s), np.arange(n_base, n_z)])
        z, sol_axes = solve(free, z, sig2)
        sd_free = np.sqrt(np.diag(covariance(sol_axes)))
        sd[n_base:] = sd_free[n_s:]
        sd[3:3 + n_s] = np.maximum(sd[3:3 + n_s], sd_free[:n_s])
        if not sol_axes.success:
            sol = sol_axes                  # its failure is the one to report
    x, model = model_of(z)
    rms = np.sqrt(np.mean((x - model) ** 2, axis=0))
    m = moving
    ang, b, _, dt = unpack(z)
    mat = mat_mount(ang)
    own_axes = axes_of(z)
    own_sd = sd[n_base:].reshape(n_s, 2) if n_axis else np.zeros((n_s, 2))
    out = []
    for k, s in enumerate(sensors.sensors):
        std = dict(s.std or {})
        std["bias_ms2"] = float(sd[3 + k])
        std["axis_rad"] = [float(np.sqrt(sd[0] ** 2 + sd[1] ** 2 + own_sd[k, 0] ** 2)),
                           float(np.sqrt(sd[1] ** 2 + sd[2] ** 2 + own_sd[k, 1] ** 2))]
        out.append(replace(s, axis=mat @ own_axes[k], bias_ms2=float(b[k]), std=std))
    # the rest of the swarm: gyros on the same mount turn with it; rejected sensors stay
    out += [replace(s, axis=mat @ np.asarray(s.axis, float)) if s.kind == "gyro" else s
            for s in swarm.sensors if s.id not in sensors.ids]
    return AlignmentResult(np.asarray(ang), sd[:3], mat, np.asarray(b), sd[3:3 + n_s],
                           float(dt), float(sd[5 + n_s]) if use_dt else 0.0, noise, rms,
                           int(m.sum()), bool(sol.success), str(sol.message),
                           Swarm(out, swarm.odometry, float(dt)), common_b, common_sd)


def agreement_p_value(swarm: Swarm, result: AlignmentResult) -> float:
    """Chi-square p-value of the swarm's own mounting (no rotation) and biases against what
    GNSS found, each difference over the combined sigma (the swarm's ``std`` where it has one):
    small when the swarm is not the one on the car."""
    from scipy.stats import chi2
    if not result.success:
        return 1.0
    sensors = swarm.of_kind("accel").usable().sensors
    sb = np.array([float((s.std or {}).get("bias_ms2", 0.0)) for s in sensors])
    sa = np.array([np.mean((s.std or {}).get("axis_rad", [0.0, 0.0])) for s in sensors])
    b, b_sd = ((result.bias_ms2, result.bias_std_ms2) if result.common_bias_ms2 is None
               else (result.common_bias_ms2, result.common_bias_std_ms2))
    d_b = (b - np.array([s.bias_ms2 for s in sensors])) / np.hypot(b_sd, sb)
    d_a = result.angles_rad / np.hypot(result.angles_std_rad, float(np.median(sa)))
    stat = float(np.sum(d_b ** 2) + np.sum(d_a ** 2))
    return float(chi2.sf(stat, d_b.size + d_a.size))
