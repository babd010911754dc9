"""The GTSAM peer benchmark's mapping of a drive into GTSAM's terms, checked with numpy alone
(no gtsam needed): the IMU's calibrated specific force and inertial rate, integrated with the
model GTSAM's preintegration uses, carry the truth at the IMU point along the drive."""
import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from models.gravity import gravity_n_np
from models.records import SensorCalibration, Swarm
from models.sim import SimConfig, simulate

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "gtsam_peer.py"
SEED = 3
SPAN_S = 10.0                 # s integrated from the truth state
POSITION_TOL_M = 0.03         # m after 10 s (ADXL355 noise and bias walk: some 5 mm)
ROUND_OFF_M = 1e-9            # m, O_B <-> IMU point and back
VELOCITY_TOL_MS = 1e-3        # m/s, the IMU point's velocity against the derivative of its track


def _load():
    spec = importlib.util.spec_from_file_location("gtsam_peer", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules["gtsam_peer"] = module          # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


gp = _load()


@pytest.fixture(scope="module")
def drive():
    """A short plain-road drive of one low-noise IMU (ADXL355 axes, a tactical gyro triad)."""
    return simulate(SimConfig(scenario="plain", duration_s=SPAN_S + 2.0, placement="triad",
                              gyro="xyz", gyro_class="tactical", accel="adxl355",
                              reference=None, seed=SEED))


def strapdown(f_b, omega_b, mat0, v0, p0, gravity_n, omega_e, dt, coriolis=True):
    """Integrate samples (N, 3) with the trapezoid weights of the benchmark's keyframe
    intervals: ``R' = R [omega_ib - R^T Omega]x``, ``v' = R f + gamma - 2 Omega x v``, gravity
    held at ``gravity_n`` (GTSAM's model). Returns the final ``(mat, v, p)``."""
    mat, v, p = mat0.copy(), v0.copy(), p0.copy()
    omega_e = omega_e if coriolis else np.zeros(3)
    for i in range(len(f_b) - 1):
        for j in (i, i + 1):
            h = 0.5 * dt
            a = mat @ f_b[j] + gravity_n - 2 * np.cross(omega_e, v)
            p = p + v * h + 0.5 * a * h * h
            v = v + a * h
            mat = mat @ Rotation.from_rotvec((omega_b[j] - mat.T @ omega_e) * h).as_matrix()
    return mat, v, p


def _carry(drive, f_b, omega_b, coriolis=True):
    """Position error (m) after :data:`SPAN_S` integrated from the truth at the IMU point."""
    cal = gp.imu_calibration(drive.swarm_truth)
    p, v, mat = gp.imu_point_truth(drive.truth, cal.position_b)
    i0, n = 100, int(round(SPAN_S * drive.accel_rate_hz))
    g = gravity_n_np(p[i0 + n // 2], drive.origin_deg)[0]
    _, _, p_end = strapdown(f_b[i0:i0 + n + 1], omega_b[i0:i0 + n + 1], mat[i0], v[i0], p[i0],
                            g, gp.earth_rate_enu(drive.origin_deg), 1.0 / drive.accel_rate_hz,
                            coriolis)
    return float(np.linalg.norm(p_end - p[i0 + n]))


def test_calibrated_imu_carries_the_truth_through_ten_seconds(drive):
    cal = gp.imu_calibration(drive.swarm_truth)
    t, f_b, omega_b = gp.imu_measurements(drive, cal)
    assert np.array_equal(t, drive.accel_t)
    assert _carry(drive, f_b, omega_b) < POSITION_TOL_M


def test_without_the_calibration_or_the_earth_rate_the_truth_is_lost(drive):
    """The check above can fail: the raw accelerometer readings (axes, scales, biases not
    undone) or the Earth rate left out miss by more than its tolerance."""
    cal = gp.imu_calibration(drive.swarm_truth)
    _, f_b, omega_b = gp.imu_measurements(drive, cal)
    raw_f = np.asarray(drive.accel, float)[:, :3]
    assert _carry(drive, raw_f, omega_b) > POSITION_TOL_M
    assert _carry(drive, f_b, omega_b, coriolis=False) > POSITION_TOL_M


def test_imu_point_and_body_origin(drive):
    cal = gp.imu_calibration(drive.swarm_truth)
    p, v, mat = gp.imu_point_truth(drive.truth, cal.position_b)
    assert np.allclose(cal.position_b, [1.0, 0.0, 0.5])
    assert np.max(np.abs(gp.body_origin(p, mat, cal.position_b) - drive.truth.p_n)) < ROUND_OFF_M
    assert np.max(np.abs(p - drive.truth.p_n)) > 0.5          # the lever arm is there
    dp = np.gradient(p, drive.truth.t, axis=0)[1:-1]
    assert np.max(np.abs(dp - v[1:-1])) < VELOCITY_TOL_MS


def test_interval_samples_cover_each_interval_once():
    step, n = 10, 101
    total = np.zeros(n)
    for k in range(10):
        idx, w = gp.interval_samples(n, step, k)
        assert idx[0] == k * step and idx[-1] == (k + 1) * step
        assert w.sum() == pytest.approx(step)          # one keyframe interval in sample units
        total[idx] += w
    assert np.allclose(total[1:-1], 1.0) and total[0] == total[-1] == 0.5


def test_only_one_imu_is_accepted():
    axes = np.eye(3)
    acc = [SensorCalibration(f"a{i}", np.array([i, 0.0, 0.0]), axes[i]) for i in range(3)]
    gyr = [SensorCalibration(f"g{i}", np.zeros(3), axes[i], kind="gyro") for i in range(3)]
    with pytest.raises(ValueError, match="one point"):
        gp.imu_calibration(Swarm(acc + gyr))
    with pytest.raises(ValueError, match="3 accelerometer and 3 gyro"):
        gp.imu_calibration(Swarm(acc))


def test_without_gtsam_the_benchmark_says_so_and_fails(tmp_path):
    code = ("import runpy, sys; sys.modules['gtsam'] = None; sys.argv = [sys.argv[1]]; "
            "runpy.run_path(sys.argv[0], run_name='__main__')")
    proc = subprocess.run([sys.executable, "-c", code, str(SCRIPT)], capture_output=True,
                          text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2
    assert "pip install gtsam" in proc.stderr
    assert "Traceback" not in proc.stderr
