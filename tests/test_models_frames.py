"""Rotations, Euler rates and geodesy against independent computations and published values."""
import casadi as ca
import numpy as np
import pymap3d
import pytest

from models import frames

ATOL_ROT = 1e-12          # rotation-matrix entries
ATOL_RATE = 1e-12         # rad/s
ATOL_ECEF_M = 1e-6        # 1 micrometre
ATOL_LAT_RAD = 1e-10      # ~0.6 mm on the ground
ATOL_ALT_M = 1e-4         # 0.1 mm

# Published values reused from pymap3d's own tests (src/pymap3d/tests/test_geodetic.py and
# test_ned.py, BSD-2-Clause): lla0 and its ECEF position, an ECEF vector and its ENU components.
LLA0 = (42.0, -82.0, 200.0)
XYZ0 = (660675.2518247, -4700948.68316, 4245737.66222)
VEC_ECEF = (5.0, 3.0, 2.0)
VEC_ENU = (5.368859646588048, 3.008520763668120, -0.352347711524077)


def random_angles(rng, n):
    return (rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.2, 1.2, n), rng.uniform(-np.pi, np.pi, n))


def test_mat_nb_matches_scipy_and_is_rz_ry_rx():
    rng = np.random.default_rng(1)
    yaw, pitch, roll = random_angles(rng, 20)
    a = ca.SX.sym("a", 3)
    f = ca.Function("r", [a], [frames.mat_nb(a[0], a[1], a[2])])
    mats = frames.mat_nb_np(yaw, pitch, roll)
    for k in range(20):
        cy, sy, cp, sp, cr, sr = (np.cos(yaw[k]), np.sin(yaw[k]), np.cos(pitch[k]),
                                  np.sin(pitch[k]), np.cos(roll[k]), np.sin(roll[k]))
        rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        np.testing.assert_allclose(mats[k], rz @ ry @ rx, atol=ATOL_ROT)
        np.testing.assert_allclose(np.array(f([yaw[k], pitch[k], roll[k]])), rz @ ry @ rx,
                                   atol=ATOL_ROT)


def test_positive_pitch_is_nose_down_and_positive_roll_lifts_left():
    nose = frames.mat_nb_np(0.0, 0.1, 0.0) @ np.array([1.0, 0, 0])
    assert nose[2] < 0                      # x axis points below the horizon
    left = frames.mat_nb_np(0.0, 0.0, 0.1) @ np.array([0, 1.0, 0])
    assert left[2] > 0                      # y axis (left) points up
    north = frames.mat_nb_np(np.pi / 2, 0.0, 0.0) @ np.array([1.0, 0, 0])
    np.testing.assert_allclose(north, [0, 1, 0], atol=ATOL_ROT)   # yaw 90 deg: heading North


def test_euler_from_mat_round_trip():
    rng = np.random.default_rng(2)
    yaw, pitch, roll = random_angles(rng, 50)
    y2, p2, r2 = frames.euler_from_mat_np(frames.mat_nb_np(yaw, pitch, roll))
    np.testing.assert_allclose(np.stack([y2, p2, r2]), np.stack([yaw, pitch, roll]), atol=1e-10)


def test_euler_rate_round_trip():
    rng = np.random.default_rng(3)
    p, r, w = ca.SX.sym("p"), ca.SX.sym("r"), ca.SX.sym("w", 3)
    there = frames.euler_rates_from_body_rate(p, r, w)
    back = frames.body_rate_from_euler_rates(p, r, there)
    f = ca.Function("f", [p, r, w], [back])
    for _ in range(20):
        pitch, roll = rng.uniform(-1.2, 1.2), rng.uniform(-np.pi, np.pi)
        omega = rng.normal(size=3)
        np.testing.assert_allclose(np.array(f(pitch, roll, omega)).ravel(), omega, atol=ATOL_RATE)
        rates = np.array(ca.Function("g", [p, r, w], [there])(pitch, roll, omega)).ravel()
        np.testing.assert_allclose(
            frames.body_rate_from_euler_rates_np(pitch, roll, *rates), omega, atol=ATOL_RATE)


def test_eq2_body_rate_equals_vee_of_rotation_derivative():
    """omega_b = vee(mat_bn d/dt mat_nb) along an analytic attitude history (AD in time)."""
    t = ca.SX.sym("t")
    yaw, pitch, roll = 0.3 * t + 0.2 * ca.sin(t), 0.1 * ca.sin(1.3 * t), 0.15 * ca.cos(0.7 * t)
    mat = frames.mat_nb(yaw, pitch, roll)
    dmat = ca.reshape(ca.jacobian(ca.vec(mat), t), 3, 3)
    skew = ca.mtimes(mat.T, dmat)
    vee = ca.vertcat(skew[2, 1], skew[0, 2], skew[1, 0])
    eq2 = frames.body_rate_from_euler_rates(
        pitch, roll, ca.vertcat(ca.jacobian(yaw, t), ca.jacobian(pitch, t), ca.jacobian(roll, t)))
    f = ca.Function("f", [t], [vee, eq2])
    for tk in np.linspace(0, 10, 11):
        a, b = f(tk)
        np.testing.assert_allclose(np.array(b).ravel(), np.array(a).ravel(), atol=ATOL_RATE)


def test_geodetic_to_ecef_published_value():
    lat, lon = np.radians(LLA0[0]), np.radians(LLA0[1])
    xyz = np.array(frames.geodetic_to_ecef(lat, lon, LLA0[2])).ravel()
    np.testing.assert_allclose(xyz, XYZ0, atol=1e-3)   # published to the millimetre


def test_mat_en_published_vector():
    lat, lon = np.radians(LLA0[0]), np.radians(LLA0[1])
    enu = np.array(frames.mat_en(lat, lon)).T @ np.array(VEC_ECEF)
    np.testing.assert_allclose(enu, VEC_ENU, atol=1e-12)


@pytest.mark.parametrize("alt", [-100.0, 0.0, 2000.0, 9000.0])
def test_bowring_geodetic_matches_pymap3d(alt):
    rng = np.random.default_rng(4)
    for _ in range(10):
        lat, lon = rng.uniform(-80, 80), rng.uniform(-180, 180)
        xyz = pymap3d.geodetic2ecef(lat, lon, alt)
        lat2, lon2, alt2 = (float(v) for v in frames.ecef_to_geodetic(ca.DM(xyz)))
        assert abs(lat2 - np.radians(lat)) < ATOL_LAT_RAD
        assert abs(lon2 - np.radians(lon)) < ATOL_LAT_RAD
        assert abs(alt2 - alt) < ATOL_ALT_M


def test_enu_numpy_round_trip_and_symbolic_agree():
    origin = (45.4064, 11.8768, 12.0)
    rng = np.random.default_rng(5)
    p_n = rng.uniform(-5000, 5000, (30, 3)) * [1, 1, 0.02]
    lat, lon, alt = frames.enu_to_geodetic_np(p_n, origin)
    np.testing.assert_allclose(frames.geodetic_to_enu_np(lat, lon, alt, origin), p_n, atol=ATOL_ECEF_M)
    o = [np.radians(origin[0]), np.radians(origin[1]), origin[2]]
    for k in range(5):
        lat_s, lon_s, alt_s = (float(v) for v in frames.enu_to_geodetic_sym(ca.DM(p_n[k]), o))
        assert abs(lat_s - np.radians(lat[k])) < ATOL_LAT_RAD
        assert abs(lon_s - np.radians(lon[k])) < ATOL_LAT_RAD
        assert abs(alt_s - alt[k]) < ATOL_ALT_M
