"""Initial state and covariance from GPS alone (plus the swarm's view of gravity), no truth.

* Position, velocity and acceleration of the antenna: a quadratic fit to the fixes of the first
  ``fit_s`` seconds.
* In motion (speed above ``moving_ms``): yaw from the course over ground, pitch from the climb
  angle (``u' = -v sin(pitch)``, FLU/ZYX convention), ``vx`` the speed.
* At a standstill: the yaw is the direction of the first displacement of more than
  ``depart_m`` from the start (a vehicle leaves forwards); without one it is unknown (sigma pi).
* Roll and pitch then from the swarm: the readings averaged over the first ``level_s`` seconds
  are fitted by eq. (7) with the acceleration from the GPS fit and no rotation (least squares in
  two angles).
* The road model's road: its heading the yaw (sigma the yaw's), its curvature that of the
  GPS fit's path in motion, the lateral offset zero (the reference line passes through the
  start), the bank gain a design rule's (:data:`BANK_GAIN_PRIOR_M`).
* Biases: the calibration's values with its sigmas; everything else zero with generous sigmas.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from models import frames, names
from mhe.problem import VehicleProblem
from mhe.stages import sensor_columns
from models.records import Drive

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class InitialisationConfig:
    """Parameters of :func:`initialise` (s, m, m/s)."""

    fit_s: float = 2.0
    level_s: float = 0.5
    moving_ms: float = 1.0
    depart_m: float = 3.0


SIGMA = {"e": 0.05, "n": 0.05, "u": 0.05, "s": 0.01, "yaw": 0.05, "pitch": 0.01, "roll": 0.01,
         "vx": 0.2, "vy": 0.05, "vz": 0.05, "ax": 0.5, "ay": 0.2, "az": 0.2,
         "wx": 0.02, "wy": 0.02, "wz": 0.05, "alx": 0.2, "aly": 0.2, "alz": 0.1,
         "road_roll": 0.02, "road_pitch": 0.02, "road_roll_rate": 0.01,
         "road_pitch_rate": 0.01, "kappa": 2e-3, "dkappa": 1e-4, "d": 0.5,
         "bank_gain": 10.0, "heave": 0.03}
BANK_GAIN_PRIOR_M = 10.0    # the road model's K = e_max R_min: 0.07 x 140 m, a 20-m/s road
MAX_CLIMB = 0.3             # |climb / speed| of the initial pitch at most: a road's grade


def initialise(problem: VehicleProblem, drive: Drive, t0: float, gps_keep=None,
               config: InitialisationConfig = InitialisationConfig()):
    """Prior mean ``x0`` (nx,) and covariance ``p0`` (nx, nx) at time ``t0`` (s).

    Raises ValueError when no GPS fix lies within ``fit_s`` of ``t0``.
    """
    model = problem.model
    gps = drive.gps
    keep = np.ones(len(gps), bool) if gps_keep is None else np.asarray(gps_keep, bool)
    t_fix, p_fix = gps.t[keep], gps.p_n[keep]
    sel = (t_fix >= t0 - 1e-9) & (t_fix <= t0 + config.fit_s)
    if sel.sum() < 1:
        raise ValueError(f"no GPS fix within {config.fit_s} s of t={t0:.2f} s to initialise from")
    tt, pp = t_fix[sel] - t0, p_fix[sel]
    deg = min(2, sel.sum() - 1)
    coef = [np.polyfit(tt, pp[:, i], deg) if deg > 0 else np.array([pp[0, i]])
            for i in range(3)]
    p_ant = np.array([np.polyval(c, 0.0) for c in coef])
    v_n = np.array([np.polyval(np.polyder(c), 0.0) if deg > 0 else 0.0 for c in coef])
    a_n = np.array([np.polyval(np.polyder(c, 2), 0.0) if deg > 1 else 0.0 for c in coef])
    speed = float(np.linalg.norm(v_n))
    sig = dict(SIGMA)
    h_sig = float(np.median(gps.sigma_h[keep][:max(1, sel.sum())]))
    for k in ("e", "n"):
        sig[k] = max(sig[k], 2 * h_sig)
    sig["u"] = max(sig["u"], 2 * float(np.median(gps.sigma_v[keep][:max(1, sel.sum())])))
    if speed > config.moving_ms:
        yaw = float(np.arctan2(v_n[1], v_n[0]))
        pitch = float(-np.arcsin(np.clip(v_n[2] / speed, -MAX_CLIMB, MAX_CLIMB)))
        sig["yaw"] = max(0.02, 3 * h_sig / max(speed * config.fit_s, 1e-3))
        mode = "in motion"
    else:
        later = p_fix[t_fix >= t0]
        dist = np.linalg.norm(later[:, :2] - p_ant[:2], axis=1)
        far = np.flatnonzero(dist > config.depart_m)
        if far.size:
            d = later[far[0], :2] - p_ant[:2]
            yaw = float(np.arctan2(d[1], d[0]))
            sig["yaw"] = 0.1
        else:
            yaw, sig["yaw"] = 0.0, np.pi
        pitch = 0.0
        speed = 0.0
        mode = "standstill"
    sn = model.state_names
    x0 = np.zeros(model.nx)
    ix = {k: i for i, k in enumerate(sn)}
    x0[ix["yaw"]], x0[ix["pitch"]] = yaw, pitch
    x0[ix["vx"]] = speed
    # along-track acceleration
    if speed > config.moving_ms:
        x0[ix["ax"]] = float(a_n @ v_n / speed)
    if "road_yaw" in ix:
        x0[ix["road_yaw"]], sig["road_yaw"] = yaw, sig["yaw"]
        x0[ix["bank_gain"]] = BANK_GAIN_PRIOR_M
        if speed > config.moving_ms:
            x0[ix["kappa"]] = float((v_n[0] * a_n[1] - v_n[1] * a_n[0]) / speed ** 3)
    b_idx = model.index(*names.bias_names(problem.vehicle.n_sensors))
    x0[b_idx] = problem.bias_cal
    aid_idx, aid_cal, aid_sigma = aiding_prior(problem)
    x0[aid_idx] = aid_cal
    x0 = _level(problem, drive, t0, x0, config)
    # the antenna's lever arm: O_B = p_ant - mat_nb antenna
    mat = frames.mat_nb_np(x0[ix["yaw"]], x0[ix["pitch"]], x0[ix["roll"]])
    x0[names.block(sn, names.POSITION)] = p_ant - mat @ np.asarray(drive.antenna_b, float)
    sd = np.array([sig.get(k, 0.0) for k in sn])
    sd[b_idx] = problem.bias_sigma
    sd[aid_idx] = aid_sigma
    g_idx = [i for i, k in enumerate(sn) if k.startswith("gps_")]
    if g_idx:
        sd[g_idx] = problem.gps_error_sigma(drive)
    log.info("initialised %s at t=%.2f s: speed %.2f m/s, yaw %.1f deg", mode, t0, speed,
             np.degrees(yaw))
    return x0, _bias_axis_correlation(problem, np.diag(sd ** 2))


def bias_error_loads(problem: VehicleProblem) -> tuple[list[int], list[int], list[float]]:
    """The off-diagonal entries ``(rows, cols, values)`` of the prior's transform ``T``: with
    axis-error states, each bias is ``b = b_cal + e - L (k, m_a, m_b)``, since the calibration (a
    GNSS alignment with the nominal axes) fitted ``b + L (k, m_a, m_b)``, the gravity the errors
    put into the reading (:meth:`VehicleProblem.gravity_loadings`); empty without them."""
    rows, cols, vals = [], [], []
    if problem.vehicle.axis_errors:
        n = problem.vehicle.n_sensors
        b_idx = problem.model.index(*names.bias_names(n))
        e_idx = np.array(problem.model.index(*names.axis_error_names(n))).reshape(3, n)
        for i, load in enumerate(problem.gravity_loadings()):
            for j in range(3):
                rows.append(b_idx[i]), cols.append(int(e_idx[j, i])), vals.append(-load[j])
    return rows, cols, vals


def _bias_axis_correlation(problem: VehicleProblem, p0: np.ndarray) -> np.ndarray:
    """``T P0 T'`` (:func:`bias_error_loads`): the biases correlated with the axis errors a
    priori, so that the sum the calibration fitted keeps its sigma (the biases' own entries of
    ``P0``)."""
    rows, cols, vals = bias_error_loads(problem)
    if not rows:
        return p0
    t = np.eye(len(p0))
    t[rows, cols] = vals
    p = t @ p0 @ t.T
    return 0.5 * (p + p.T)


def aiding_prior(problem: VehicleProblem) -> tuple[list[int], np.ndarray, np.ndarray]:
    """State indices, prior means and sigmas of the optional sensor states (gyro biases, the
    odometer's scale: the calibration's values and sigmas; the accelerometers' axis errors:
    zero, with :attr:`ProblemConfig.axis_error_sigma`; empty without them)."""
    idx, cal, sig = [], [], []
    if problem.gyro is not None:
        idx += problem.model.index(*names.gyro_bias_names(len(problem.gyro.ids)))
        cal += list(problem.gyro.bias_cal)
        sig += list(problem.gyro.bias_sigma)
    if problem.odometer is not None:
        idx += problem.model.index(*names.ODOMETER_STATE)
        cal.append(problem.odometer.scale_cal)
        sig.append(problem.odometer.scale_sigma)
    if problem.vehicle.axis_errors:     # scale errors, then the two misalignments
        n = problem.vehicle.n_sensors
        scale_sigma, tilt_sigma = problem.config.axis_error_sigma
        idx += problem.model.index(*names.axis_error_names(n))
        cal += [0.0] * (3 * n)
        sig += [scale_sigma] * n + [tilt_sigma] * (2 * n)
    return idx, np.array(cal, float), np.array(sig, float)


def _level(problem: VehicleProblem, drive: Drive, t0: float, x0: np.ndarray,
           config: InitialisationConfig) -> np.ndarray:
    """Roll and pitch fitted to the averaged swarm readings (eq. (7), no rotation)."""
    model = problem.model
    sel = (drive.accel_t >= t0) & (drive.accel_t <= t0 + config.level_s)
    if not sel.any():
        return x0
    xi = np.nanmean(sensor_columns(drive, problem.sensor_ids)[sel], axis=0)
    ok = np.isfinite(xi)
    origin = np.array([np.radians(drive.origin_deg[0]), np.radians(drive.origin_deg[1]),
                       drive.origin_deg[2]])
    ip, ir = model.index("pitch", "roll")
    pos, axes = problem.positions.T, problem.axes.T
    tangents = [t.T for t in problem.tangents()]

    def resid(angles):
        x = x0.copy()
        x[ip], x[ir] = angles
        return (np.array(model.accel(x, origin, pos, axes, problem.scales, *tangents)).ravel()
                - xi)[ok]

    if ok.sum() < 3:
        return x0
    start = np.clip([x0[ip], x0[ir]], -0.49, 0.49)
    sol = least_squares(resid, start, bounds=([-0.5, -0.5], [0.5, 0.5]))
    x = x0.copy()
    x[ip], x[ir] = sol.x
    road = [i for i, k in enumerate(model.state_names) if k in ("road_pitch", "road_roll")]
    if road:    # body attitude mostly follows the road at the start
        x[model.index("road_pitch")[0]] = x[ip]
        x[model.index("road_roll")[0]] = x[ir]
    return x
