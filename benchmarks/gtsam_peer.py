"""One IMU with gyros against a peer: swarmnav's smoother beside GTSAM's batch smoother with
IMU preintegration, on the same simulated drives.

Each drive is the plain road with the driver on, one IMU (``placement="triad"``: three
accelerometer axes at one point, plus three gyro axes there), RTK fixes at 10 Hz: 60 s of
fixes, the outage, 60 s of fixes (a 300-s outage makes the 420-s drive of Table I). On it run

* swarmnav's full-horizon smoother with the drive's true swarm (``drive.swarm_truth``: the
  axes, scales and turn-on biases as the simulator drew them), gyro-free and with the gyros
  (``ProblemConfig(aiding=("gyro",))``);
* GTSAM (``pip install gtsam``, the ``peers`` extra): keyframes at 10 Hz, one
  ``CombinedImuFactor`` between consecutive keyframes (``PreintegratedCombinedMeasurements``,
  accelerometer and gyro bias as random walks), a ``GPSFactorArm`` per fix (the antenna's lever
  arm from the IMU), priors on the first keyframe, Levenberg-Marquardt over the whole drive.
  No vehicle model: GTSAM sees what an INS sees; and again with a nonholonomic factor per
  keyframe (a ``CustomFactor``: the lateral and vertical body velocity of ``O_B``, the rear
  axle's centre, is zero within :data:`NHC_SIGMA_MS`), the one piece of swarmnav's vehicle
  model that a GNSS/INS smoother commonly adds.

GTSAM gets the same sensor knowledge as swarmnav: the readings turned into the IMU's specific
force and inertial rate with the true axes and scales (:func:`imu_measurements`), the true
turn-on biases removed, bias priors of swarmnav's own sigmas for a swarm without std
(:data:`mhe.problem.BIAS_SIGMA_UNKNOWN_MS2`, :data:`mhe.aiding_channels.GYRO_BIAS_SIGMA_UNKNOWN_RADS`),
and the simulator's data-sheet noise densities and bias random walks. Its navigation frame is
the drive's ENU frame and its body frame the IMU's FLU axes at the IMU point. Earth rotation
is GTSAM's ``omegaCoriolis`` (the Earth rate in the fixed ENU axes; the gyros measure the
inertial rate); normal gravity, which in the fixed ENU frame tilts with the distance from the
origin (:mod:`models.gravity`), is given per keyframe interval where the vehicle is: first at
the fixes interpolated through the gap, then again at the solution, until it settles.
GTSAM treats the fixes' errors as white (their total sigma; the simulator adds a 30-s
Gauss-Markov part).

Before the outages a drive without outage checks the GTSAM pipeline: its errors must stay at
the fixes' noise level (:data:`CHECK_RMS_M`), else the benchmark stops, since a frame error
would otherwise pass for a result.

Reported per drive and as means: the max planimetric and altimetric error of ``O_B`` in the
outage against the truth, for swarmnav gyro-free, swarmnav + gyro, GTSAM and GTSAM + NHC, and
the wall time of each; ``benchmarks/results/gtsam_peer.json`` holds every row.

    python benchmarks/gtsam_peer.py [--seeds 1 2] [--outages 30 300] [--gyro-class consumer]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import dataclass

import numpy as np

from models import frames
from models.gravity import gravity_n_np
from models.records import Drive, NavTrack, Swarm, Trajectory

LEAD_S = 60.0           # s of fixes before the outage
TAIL_S = 60.0           # s of fixes after it
KEYFRAME_HZ = 10.0      # GTSAM's keyframe rate (the fixes' rate)
CHECK_S = 120.0         # s, the drive without outage that checks the GTSAM pipeline
CHECK_RMS_M = 0.05      # m, its largest allowed RMS planimetric / altimetric error (RTK: 2 cm)
GRAVITY_TOL_MS2 = 1e-6  # m/s^2, normal gravity's change between passes that ends them
MAX_PASSES = 4          # LM passes with gravity re-evaluated at the solution
NHC_SIGMA_MS = (0.05, 0.1)  # m/s, the optional nonholonomic factor on O_B's lateral / vertical
#                             body velocity (the simulator's plain road: max 0.035 / 0.14 m/s)


# --- the drive as GTSAM sees it: numpy only (tests/test_gtsam_peer_frames.py) -------------------
@dataclass(frozen=True)
class ImuCalibration:
    """One IMU of a swarm: three accelerometer and three gyro axes at one point.

    Attributes
    ----------
    position_b : (3,) m, the IMU point in body FLU from ``O_B``
    accel_matrix : (3, 3), rows ``s_i beta_i``: readings ``xi = A f + b`` (m/s^2)
    accel_bias : (3,) m/s^2, the accelerometers' turn-on biases ``b``
    gyro_matrix : (3, 3), rows ``s_j beta_j``: readings ``w = G omega_ib + c`` (rad/s)
    gyro_bias : (3,) rad/s, the gyros' turn-on biases ``c``
    accel_ids, gyro_ids : tuple of str, the columns of ``accel.csv`` / ``gyro.csv``
    """

    position_b: np.ndarray
    accel_matrix: np.ndarray
    accel_bias: np.ndarray
    gyro_matrix: np.ndarray
    gyro_bias: np.ndarray
    accel_ids: tuple
    gyro_ids: tuple


def imu_calibration(swarm: Swarm, tol_m: float = 1e-6) -> ImuCalibration:
    """The :class:`ImuCalibration` of a swarm of three accelerometer and three gyro axes;
    ``ValueError`` unless it is one IMU (every accelerometer within ``tol_m`` of the first)."""
    acc, gyr = swarm.of_kind("accel"), swarm.of_kind("gyro")
    if len(acc.sensors) != 3 or len(gyr.sensors) != 3:
        raise ValueError(f"one IMU needs 3 accelerometer and 3 gyro axes, got "
                         f"{len(acc.sensors)} and {len(gyr.sensors)}")
    p = acc.positions()
    if np.max(np.linalg.norm(p - p[0], axis=1)) > tol_m:
        raise ValueError("the accelerometer axes are not at one point")
    return ImuCalibration(p[0].copy(), acc.axes() * acc.scales()[:, None], acc.biases(),
                          gyr.axes() * gyr.scales()[:, None], gyr.biases(),
                          tuple(acc.ids), tuple(gyr.ids))


def imu_measurements(drive: Drive, cal: ImuCalibration):
    """The IMU's specific force and inertial rate in its FLU axes, turn-on biases removed.

    Returns
    -------
    t : (N,) s, the accelerometer time stamps
    f_b : (N, 3) m/s^2, ``A^-1 (xi - b)``: the specific force at the IMU point
    omega_b : (N, 3) rad/s, ``G^-1 (w - c)``: the inertial rate (gyros interpolated to ``t``)
    """
    cols = [drive.sensor_ids.index(i) for i in cal.accel_ids]
    xi = np.asarray(drive.accel, float)[:, cols]
    f_b = np.linalg.solve(cal.accel_matrix, (xi - cal.accel_bias).T).T
    gcols = [drive.gyro.sensor_ids.index(i) for i in cal.gyro_ids]
    w = np.asarray(drive.gyro.rate, float)[:, gcols]
    t = np.asarray(drive.accel_t, float)
    if w.shape[0] != t.size or not np.allclose(drive.gyro.t, t):
        w = np.column_stack([np.interp(t, drive.gyro.t, w[:, i]) for i in range(3)])
    omega_b = np.linalg.solve(cal.gyro_matrix, (w - cal.gyro_bias).T).T
    return t, f_b, omega_b


def attitude_matrices(euler) -> np.ndarray:
    """(N, 3, 3) ``mat_nb`` of ZYX Euler angles (N, 3) rad ``(yaw, pitch, roll)``."""
    return np.array([frames.mat_nb_np(*e) for e in np.asarray(euler, float)])


def imu_point_truth(truth: NavTrack, position_b):
    """The truth at the IMU point: positions (N, 3) m, velocities (N, 3) m/s (ENU) and
    ``mat_nb`` (N, 3, 3), from the truth of ``O_B`` (``v_P = v_O + mat_nb (omega_nb x p)``)."""
    mat = attitude_matrices(truth.euler)
    pb = np.asarray(position_b, float)
    p = truth.p_n + mat @ pb
    v = truth.v_n + np.einsum("nij,nj->ni", mat, np.cross(truth.omega_b, pb))
    return p, v, mat


def body_origin(p_imu_n, mat_nb, position_b) -> np.ndarray:
    """(N, 3) m ENU positions of ``O_B`` from those of the IMU point and ``mat_nb`` (N, 3, 3)."""
    return np.asarray(p_imu_n, float) - np.asarray(mat_nb, float) @ np.asarray(position_b, float)


def earth_rate_enu(origin_deg) -> np.ndarray:
    """(3,) rad/s, the Earth's rotation in the fixed ENU axes of the drive's origin."""
    return np.asarray(frames.earth_rate_n(np.radians(origin_deg[0])), float).ravel()


def interval_samples(n_samples: int, step: int, k: int):
    """Sample indices and weights (fractions of one sample interval) covering keyframe interval
    ``k`` (samples ``k step .. (k + 1) step``): each sample holds over its own centred interval,
    so the two end samples count half (the trapezoid rule)."""
    idx = np.arange(k * step, min((k + 1) * step, n_samples - 1) + 1)
    w = np.ones(idx.size)
    w[0] = w[-1] = 0.5
    return idx, w


# --- GTSAM ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ImuNoise:
    """What GTSAM is told about the IMU: white-noise densities (per sqrt(Hz)), bias random
    walks (per sqrt(s)) and the turn-on bias sigmas of its prior."""

    accel_density: float        # m/s^2/sqrt(Hz)
    gyro_density: float         # rad/s/sqrt(Hz)
    accel_walk: float           # m/s^2/sqrt(s)
    gyro_walk: float            # rad/s/sqrt(s)
    accel_bias_sigma: float     # m/s^2
    gyro_bias_sigma: float      # rad/s


def _gtsam():
    try:
        import gtsam
    except ImportError:
        return None
    return gtsam


class GtsamSmoother:
    """GTSAM's batch IMU + GNSS smoother of one drive (module docstring)."""

    def __init__(self, drive: Drive, cal: ImuCalibration, noise: ImuNoise, keep: np.ndarray,
                 nonholonomic: bool = False):
        import gtsam
        self.g = gtsam
        self.nonholonomic = nonholonomic
        self.drive, self.cal, self.noise = drive, cal, noise
        self.t, self.f_b, self.omega_b = imu_measurements(drive, cal)
        self.dt = 1.0 / float(drive.accel_rate_hz)
        self.step = int(round(drive.accel_rate_hz / KEYFRAME_HZ))
        self.n_key = (self.t.size - 1) // self.step + 1
        self.t_key = self.t[::self.step][:self.n_key]
        fixes = drive.gps.slice(keep)
        k = np.rint((fixes.t - self.t[0]) * KEYFRAME_HZ).astype(int)
        on = (k >= 0) & (k < self.n_key) & (np.abs(self.t_key[np.clip(k, 0, self.n_key - 1)]
                                                   - fixes.t) < 0.5 * self.dt)
        self.fix_key, self.fixes = k[on], fixes.slice(on)
        self.lever = np.asarray(drive.antenna_b, float) - cal.position_b   # IMU -> antenna, b
        self.omega_e = earth_rate_enu(drive.origin_deg)

    def params(self, gravity_n):
        p = self.g.PreintegrationCombinedParams(np.asarray(gravity_n, float))
        nz = self.noise
        p.setAccelerometerCovariance(np.eye(3) * nz.accel_density ** 2)
        p.setGyroscopeCovariance(np.eye(3) * nz.gyro_density ** 2)
        p.setIntegrationCovariance(np.eye(3) * 1e-10)
        p.setBiasAccCovariance(np.eye(3) * nz.accel_walk ** 2)
        p.setBiasOmegaCovariance(np.eye(3) * nz.gyro_walk ** 2)
        p.setOmegaCoriolis(self.omega_e)
        return p

    def preintegrate(self, gravity_key):
        """One PIM per keyframe interval, gravity (n_key, 3) m/s^2 at each interval's start."""
        g, zero = self.g, self.g.imuBias.ConstantBias()
        pims = []
        for k in range(self.n_key - 1):
            pim = g.PreintegratedCombinedMeasurements(self.params(gravity_key[k]), zero)
            idx, w = interval_samples(self.t.size, self.step, k)
            for i, wi in zip(idx, w):
                pim.integrateMeasurement(self.f_b[i], self.omega_b[i], wi * self.dt)
            pims.append(pim)
        return pims

    def graph(self, pims, first: int, last: int, x0):
        """Factors of keyframes ``first..last`` with priors at ``first`` about ``x0`` (a
        ``NavState``)."""
        g = self.g
        X, V, B = g.symbol_shorthand.X, g.symbol_shorthand.V, g.symbol_shorthand.B
        nz = self.noise
        graph = g.NonlinearFactorGraph()
        graph.add(g.PriorFactorPose3(X(first), x0.pose(), g.noiseModel.Diagonal.Sigmas(
            np.array([0.1, 0.1, 0.3, 1.0, 1.0, 1.0]))))
        graph.add(g.PriorFactorVector(V(first), x0.velocity(),
                                      g.noiseModel.Isotropic.Sigma(3, 1.0)))
        graph.add(g.PriorFactorConstantBias(B(first), g.imuBias.ConstantBias(),
                                            g.noiseModel.Diagonal.Sigmas(np.r_[
                                                [nz.accel_bias_sigma] * 3,
                                                [nz.gyro_bias_sigma] * 3])))
        for k in range(first, last):
            graph.add(g.CombinedImuFactor(X(k), V(k), X(k + 1), V(k + 1), B(k), B(k + 1),
                                          pims[k]))
        sel = (self.fix_key >= first) & (self.fix_key <= last)
        for k, p, sh, sv in zip(self.fix_key[sel], self.fixes.p_n[sel],
                                self.fixes.sigma_h[sel], self.fixes.sigma_v[sel]):
            graph.add(g.GPSFactorArm(X(int(k)), p, self.lever,
                                     g.noiseModel.Diagonal.Sigmas(np.array([sh, sh, sv]))))
        if self.nonholonomic:
            model = g.noiseModel.Diagonal.Sigmas(np.array(NHC_SIGMA_MS, float))
            for k in range(first, last + 1):
                graph.add(self.nonholonomic_factor(k, model))
        return graph

    def nonholonomic_factor(self, k: int, model):
        """A ``CustomFactor`` on keyframe ``k``: the lateral and vertical body velocity of
        ``O_B``, ``S (R^T v_P - omega x p_imu)`` (the gyros' rate at the keyframe), is zero."""
        g = self.g
        X, V = g.symbol_shorthand.X, g.symbol_shorthand.V
        offset = np.cross(self.omega_b[k * self.step], self.cal.position_b)

        def error(factor, values, jacobians):
            rot = values.atPose3(factor.keys()[0]).rotation().matrix()
            u = rot.T @ values.atVector(factor.keys()[1])
            if jacobians is not None:     # right perturbation: d(R^T v)/d theta = [R^T v]x
                ux = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
                jacobians[0] = np.hstack([ux, np.zeros((3, 3))])[1:]
                jacobians[1] = rot.T[1:]
            return (u - offset)[1:]
        return g.CustomFactor(model, [X(k), V(k)], error)

    def from_fixes(self, k: int, v_n, yaw: float):
        """A ``NavState`` at keyframe ``k`` with a fix: level, heading ``yaw``."""
        g = self.g
        rot = g.Rot3(frames.mat_nb_np(yaw, 0.0, 0.0))
        j = int(np.flatnonzero(self.fix_key == k)[0])
        p = self.fixes.p_n[j] - rot.matrix() @ self.lever
        return g.NavState(rot, p, np.asarray(v_n, float))

    def initial(self, pims, lm):
        """Initial values: LM over the keyframes up to the first gap, then the PIMs' prediction
        forward from there (position and velocity reset to the fixes where there are fixes)."""
        g = self.g
        X, V, B = g.symbol_shorthand.X, g.symbol_shorthand.V, g.symbol_shorthand.B
        has = np.zeros(self.n_key, bool)
        has[self.fix_key] = True
        p_fix = np.full((self.n_key, 3), np.nan)
        p_fix[self.fix_key] = self.fixes.p_n
        v_fix = np.full((self.n_key, 3), np.nan)
        vk = np.gradient(self.fixes.p_n, self.fixes.t, axis=0)
        v_fix[self.fix_key] = vk
        gap = np.flatnonzero(~has)
        last = int(gap[0]) - 1 if gap.size else self.n_key - 1
        first = int(self.fix_key[0])
        yaw = lambda k: float(np.arctan2(v_fix[k, 1], v_fix[k, 0]))     # noqa: E731
        values = g.Values()
        states = {}
        for k in range(first, last + 1):
            states[k] = self.from_fixes(k, v_fix[k], yaw(k)) if has[k] else states[k - 1]
            values.insert(X(k), states[k].pose())
            values.insert(V(k), states[k].velocity())
            values.insert(B(k), g.imuBias.ConstantBias())
        sol = lm(self.graph(pims, first, last, states[first]), values)
        state = g.NavState(sol.atPose3(X(last)), sol.atVector(V(last)))
        bias = sol.atConstantBias(B(last))
        for k in range(last + 1, self.n_key):
            state = pims[k - 1].predict(state, bias)
            if has[k]:
                rot = state.attitude()
                state = g.NavState(rot, p_fix[k] - rot.matrix() @ self.lever, v_fix[k])
            sol.insert(X(k), state.pose())
            sol.insert(V(k), state.velocity())
            sol.insert(B(k), bias)
        return sol, first, states[first]

    def solve(self) -> dict:
        """The smoothed keyframes: ``t`` (K,), ``p_imu`` (K, 3), ``mat_nb`` (K, 3, 3), ``v_n``
        (K, 3), ``bias`` (K, 6) and ``info`` (passes, LM iterations, final error)."""
        g = self.g
        X, V, B = g.symbol_shorthand.X, g.symbol_shorthand.V, g.symbol_shorthand.B
        iterations = []

        def lm(graph, values):
            params = g.LevenbergMarquardtParams()
            params.setMaxIterations(100)
            params.setRelativeErrorTol(1e-6)
            opt = g.LevenbergMarquardtOptimizer(graph, values, params)
            out = opt.optimize()
            iterations.append(int(opt.iterations()))
            return out

        fix_t, fix_p = self.fixes.t, self.fixes.p_n        # gravity where the fixes say
        guess = np.column_stack([np.interp(self.t_key, fix_t, fix_p[:, i]) for i in range(3)])
        gravity = gravity_n_np(guess, self.drive.origin_deg)
        pims = self.preintegrate(gravity)
        values, first, x0 = self.initial(pims, lm)
        passes = 0
        while True:
            passes += 1
            values = lm(self.graph(pims, first, self.n_key - 1, x0), values)
            p = np.array([values.atPose3(X(k)).translation() for k in range(first, self.n_key)])
            new = gravity.copy()
            new[first:] = gravity_n_np(p, self.drive.origin_deg)
            change = float(np.max(np.abs(new - gravity)))
            if change < GRAVITY_TOL_MS2 or passes >= MAX_PASSES:
                break
            gravity = new
            pims = self.preintegrate(gravity)
        ks = range(first, self.n_key)
        graph = self.graph(pims, first, self.n_key - 1, x0)
        return {"t": self.t_key[first:],
                "p_imu": np.array([values.atPose3(X(k)).translation() for k in ks]),
                "mat_nb": np.array([values.atPose3(X(k)).rotation().matrix() for k in ks]),
                "v_n": np.array([values.atVector(V(k)) for k in ks]),
                "bias": np.array([values.atConstantBias(B(k)).vector() for k in ks]),
                "info": {"passes": passes, "lm_iterations": iterations,
                         "gravity_change_ms2": change, "error": float(graph.error(values)),
                         "keyframes": self.n_key - first, "factors": int(graph.size())}}


def gtsam_trajectory(sol: dict, cal: ImuCalibration, keep_t: np.ndarray) -> Trajectory:
    """GTSAM's keyframes as a :class:`Trajectory` of ``O_B`` (no sigmas)."""
    n = sol["t"].size
    p = body_origin(sol["p_imu"], sol["mat_nb"], cal.position_b)
    euler = np.array([frames.euler_from_mat_np(m) for m in sol["mat_nb"]])
    used = np.isin(np.round(sol["t"], 6), np.round(keep_t, 6))
    nan = np.full((n, 3), np.nan)
    return Trajectory(sol["t"], p, euler, np.linalg.norm(sol["v_n"], axis=1), nan, nan, nan,
                      used, np.array(["ok"] * n, dtype=object))


# --- the benchmark -------------------------------------------------------------------------------
def sim_config(seed: int, duration_s: float, accel: str, gyro_class: str):
    from models.sim.simulator import SimConfig
    return SimConfig(scenario="plain", duration_s=duration_s, placement="triad", gyro="xyz",
                     gyro_class=gyro_class, accel=accel, gps="rtk", gps_rate_hz=10.0,
                     reference=None, seed=seed)


def imu_noise(sim, drive: Drive) -> ImuNoise:
    """The simulator's data-sheet figures and swarmnav's turn-on bias sigmas."""
    from mhe.aiding_channels import GYRO_BIAS_SIGMA_UNKNOWN_RADS
    from mhe.problem import BIAS_SIGMA_UNKNOWN_MS2
    return ImuNoise(float(drive.noise_density_ms2_rthz),
                    float(drive.gyro.noise_density_rads_rthz),
                    float(sim.accel_spec.bias_walk_ms2_rts), float(sim.gyro_spec.bias_walk_rads_rts),
                    BIAS_SIGMA_UNKNOWN_MS2, GYRO_BIAS_SIGMA_UNKNOWN_RADS)


def scored(traj: Trajectory, truth: NavTrack, window) -> dict:
    """Max planimetric / altimetric error (m) of ``O_B`` in ``window`` (or over the whole
    trajectory when None), and the RMS."""
    from swarmnav import metrics
    m = metrics.evaluate(traj, truth, [window] if window else [])
    s = m["outages"][0] if window else m["overall"]
    return {"planimetric_max_m": s["planimetric_m"]["max"],
            "altimetric_max_m": s["altimetric_m"]["max"],
            "planimetric_rms_m": s["planimetric_m"]["rms"],
            "altimetric_rms_m": s["altimetric_m"]["rms"],
            "yaw_max_deg": s["yaw_deg"]["max"]}


def run_gtsam(drive, sim, outages, nonholonomic: bool = False) -> dict:
    from mhe.reconstruct import outage_mask
    cal = imu_calibration(drive.swarm_truth)
    keep = outage_mask(drive.gps.t, outages)
    tic = time.perf_counter()
    sol = GtsamSmoother(drive, cal, imu_noise(sim, drive), keep, nonholonomic).solve()
    wall = time.perf_counter() - tic
    traj = gtsam_trajectory(sol, cal, drive.gps.t[keep])
    return {"wall_s": wall, "info": sol["info"],
            **scored(traj, drive.truth, tuple(outages[0]) if outages else None)}


def run_swarmnav(drive, outages, aiding) -> dict:
    from mhe.problem import ProblemConfig
    from mhe.reconstruct import reconstruct
    from mhe.result import to_trajectory
    tic = time.perf_counter()
    rec = reconstruct(drive, drive.swarm_truth, "smoother", outages,
                      config=ProblemConfig(aiding=aiding))
    wall = time.perf_counter() - tic
    out = {"wall_s": wall, "status": rec.smoothed.info.get("status", "ok"),
           "output_rows": {str(k): int(v) for k, v in
                           zip(*np.unique(rec.output.status, return_counts=True))}}
    out.update(scored(to_trajectory(rec.smoothed), drive.truth, tuple(outages[0])))
    return out


def check_pipeline(seed: int, accel: str, gyro_class: str) -> dict:
    """GTSAM on a drive without outage: its errors must be at the fixes' noise level."""
    from models.sim.simulator import simulate
    sim = sim_config(seed, CHECK_S, accel, gyro_class)
    r = run_gtsam(simulate(sim), sim, [])
    r["ok"] = bool(r["planimetric_rms_m"] < CHECK_RMS_M and r["altimetric_rms_m"] < CHECK_RMS_M)
    return r


def run_one(seed: int, outage_s: float, accel: str, gyro_class: str) -> dict:
    from models.sim.simulator import simulate
    sim = sim_config(seed, LEAD_S + outage_s + TAIL_S, accel, gyro_class)
    drive = simulate(sim)
    outages = [(LEAD_S, outage_s)]
    row = {"seed": seed, "outage_s": outage_s, "accel": accel, "gyro_class": gyro_class,
           "duration_s": sim.duration_s}
    row["gtsam"] = run_gtsam(drive, sim, outages)
    row["gtsam_nhc"] = run_gtsam(drive, sim, outages, nonholonomic=True)
    row["swarmnav"] = run_swarmnav(drive, outages, ())
    row["swarmnav_gyro"] = run_swarmnav(drive, outages, ("gyro",))
    return row


METHODS = (("swarmnav", "swarmnav gyro-free"), ("swarmnav_gyro", "swarmnav + gyro"),
           ("gtsam", "GTSAM"), ("gtsam_nhc", "GTSAM + NHC"))


def _flag(result: dict) -> str:
    """`` *`` where swarmnav's smoother did not converge (its status is not ``ok``)."""
    return "" if result.get("status", "ok") == "ok" else " *"


def table(rows: list[dict]) -> str:
    """Per drive and mean over seeds: max planimetric / altimetric error (m) in the outage
    and wall time (s) of each method; `` *``: the smoother did not converge (the row's
    ``status``; ``reconstruct`` would write its fallbacks there, ``output_rows``)."""
    head = "| outage s | seed | " + " | ".join(
        f"{name} plan. m | {name} alt. m | {name} s" for _, name in METHODS) + " |"
    lines = [head, "|" + "---|" * (2 + 3 * len(METHODS))]
    for out in sorted({r["outage_s"] for r in rows}):
        sel = [r for r in rows if r["outage_s"] == out]
        for r in sorted(sel, key=lambda r: r["seed"]):
            lines.append(f"| {out:g} | {r['seed']} | " + " | ".join(
                f"{r[k]['planimetric_max_m']:.3g}{_flag(r[k])} | "
                f"{r[k]['altimetric_max_m']:.3g} | {r[k]['wall_s']:.0f}"
                for k, _ in METHODS) + " |")
        lines.append(f"| {out:g} | mean of {len(sel)} | " + " | ".join(
            f"{np.mean([r[k]['planimetric_max_m'] for r in sel]):.3g} | "
            f"{np.mean([r[k]['altimetric_max_m'] for r in sel]):.3g} | "
            f"{np.mean([r[k]['wall_s'] for r in sel]):.0f}" for k, _ in METHODS) + " |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2])
    ap.add_argument("--outages", nargs="+", type=float, default=[30.0, 300.0])
    ap.add_argument("--accel", default="mpu6050", help="accelerometer class (a consumer IMU)")
    ap.add_argument("--gyro-class", default="consumer",
                    choices=["consumer", "industrial", "tactical"])
    ap.add_argument("--rows", default=None,
                    help="JSON lines of finished drives (appended; rerun to resume); default "
                         "benchmarks/results/gtsam_peer_rows.jsonl")
    args = ap.parse_args()
    if _gtsam() is None:
        print("gtsam_peer: GTSAM is not installed; install it with `pip install gtsam` (or "
              "`pip install swarmnav[peers]`)", file=sys.stderr)
        return 2
    import logging
    from _machine import RESULTS, append_row, read_rows, save
    logging.basicConfig(level=logging.WARNING)
    RESULTS.mkdir(exist_ok=True)
    rows_path = args.rows or str(RESULTS / "gtsam_peer_rows.jsonl")
    check = check_pipeline(args.seeds[0], args.accel, args.gyro_class)
    print(f"GTSAM on {CHECK_S:g} s without outage (seed {args.seeds[0]}): planimetric RMS "
          f"{check['planimetric_rms_m']:.4f} m (max {check['planimetric_max_m']:.4f}), "
          f"altimetric RMS {check['altimetric_rms_m']:.4f} m (max "
          f"{check['altimetric_max_m']:.4f}), {check['wall_s']:.1f} s", flush=True)
    if not check["ok"]:
        print(f"gtsam_peer: the GTSAM pipeline misses the fixes' noise level (RMS above "
              f"{CHECK_RMS_M} m) on a drive without outage; not running the outages",
              file=sys.stderr)
        return 1
    done = read_rows(rows_path)
    have = {(r["seed"], r["outage_s"], r["accel"], r["gyro_class"]) for r in done}
    for out in args.outages:
        for seed in args.seeds:
            if (seed, out, args.accel, args.gyro_class) in have:
                continue
            row = run_one(seed, out, args.accel, args.gyro_class)
            print(json.dumps({k: row[k] for k in ("seed", "outage_s")} | {
                k: {q: round(v, 3) for q, v in row[k].items() if isinstance(v, float)}
                for k, _ in METHODS}), flush=True)
            append_row(rows_path, row)
            done.append(row)
    rows = [r for r in done if r["accel"] == args.accel and r["gyro_class"] == args.gyro_class
            and r["seed"] in args.seeds and r["outage_s"] in args.outages]
    text = table(rows)
    print(text)
    save("gtsam_peer", {"check": check, "rows": rows, "table": text,
                        "accel": args.accel, "gyro_class": args.gyro_class})
    return 0


if __name__ == "__main__":
    sys.exit(main())
