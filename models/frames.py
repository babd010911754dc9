"""Rotations, Euler-angle rates and geodetic <-> ENU conversions.

Symbolic functions take and return CasADi expressions (SX or MX) and are used to build the
compiled models; the ``*_np`` functions are their vectorised NumPy twins for simulation and
file conversion (rotations through :class:`scipy.spatial.transform.Rotation`, geodesy through
pymap3d). The tests hold each pair against the other.

Conventions are in :mod:`models` (ZYX Euler angles, ``mat_nb = Rz(yaw) Ry(pitch) Rx(roll)``).
"""
from __future__ import annotations

import casadi as ca
import numpy as np
import pymap3d
from scipy.spatial.transform import Rotation

# WGS84 (NIMA TR8350.2)
WGS84_A = 6378137.0                     # semi-major axis, m
WGS84_F = 1.0 / 298.257223563           # flattening
WGS84_B = WGS84_A * (1.0 - WGS84_F)     # semi-minor axis, m
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)    # first eccentricity squared
WGS84_EP2 = WGS84_E2 / (1.0 - WGS84_E2)  # second eccentricity squared
EARTH_RATE = 7.292115e-5                # Earth rotation rate, rad/s


# --- symbolic --------------------------------------------------------------------------------
def skew(v):
    """The cross-product matrix ``[v x]`` of a 3-vector, shape (3, 3)."""
    return ca.vertcat(ca.horzcat(0, -v[2], v[1]),
                      ca.horzcat(v[2], 0, -v[0]),
                      ca.horzcat(-v[1], v[0], 0))


def mat_nb(yaw, pitch, roll):
    """Rotation body (FLU) -> ENU, ``Rz(yaw) Ry(pitch) Rx(roll)``, shape (3, 3)."""
    cy, sy = ca.cos(yaw), ca.sin(yaw)
    cp, sp = ca.cos(pitch), ca.sin(pitch)
    cr, sr = ca.cos(roll), ca.sin(roll)
    return ca.vertcat(
        ca.horzcat(cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        ca.horzcat(sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        ca.horzcat(-sp, cp * sr, cp * cr))


def body_rate_from_euler_rates(pitch, roll, euler_rate):
    """Seed's eq. (2): body angular rate from ``(yaw_dot, pitch_dot, roll_dot)``, rad/s (3,)."""
    yaw_dot, pitch_dot, roll_dot = euler_rate[0], euler_rate[1], euler_rate[2]
    return ca.vertcat(roll_dot - yaw_dot * ca.sin(pitch),
                      pitch_dot * ca.cos(roll) + yaw_dot * ca.cos(pitch) * ca.sin(roll),
                      yaw_dot * ca.cos(pitch) * ca.cos(roll) - pitch_dot * ca.sin(roll))


def euler_rates_from_body_rate(pitch, roll, omega_nb_b):
    """Inverse of eq. (2): ``(yaw_dot, pitch_dot, roll_dot)`` from the body rate (singular at
    ``|pitch| = 90 deg``, far from any road)."""
    wx, wy, wz = omega_nb_b[0], omega_nb_b[1], omega_nb_b[2]
    q = wy * ca.sin(roll) + wz * ca.cos(roll)
    return ca.vertcat(q / ca.cos(pitch),
                      wy * ca.cos(roll) - wz * ca.sin(roll),
                      wx + q * ca.tan(pitch))


def mat_en(lat, lon):
    """Rotation ENU -> ECEF at geodetic ``lat, lon`` (rad), shape (3, 3); works on floats too."""
    sl, cl = ca.sin(lat), ca.cos(lat)
    so, co = ca.sin(lon), ca.cos(lon)
    return ca.vertcat(ca.horzcat(-so, -sl * co, cl * co),
                      ca.horzcat(co, -sl * so, cl * so),
                      ca.horzcat(0, cl, sl))


def geodetic_to_ecef(lat, lon, alt):
    """ECEF position (m, (3,)) of a geodetic point (rad, rad, m above the ellipsoid)."""
    n = WGS84_A / ca.sqrt(1 - WGS84_E2 * ca.sin(lat) ** 2)
    return ca.vertcat((n + alt) * ca.cos(lat) * ca.cos(lon),
                      (n + alt) * ca.cos(lat) * ca.sin(lon),
                      (n * (1 - WGS84_E2) + alt) * ca.sin(lat))


def ecef_to_geodetic(r_e):
    """Geodetic ``(lat, lon, alt)`` of an ECEF point by Bowring's closed form (one step of his
    iteration; error below 1e-9 rad and 1 mm within 10 km of the surface), symbolic-friendly."""
    x, y, z = r_e[0], r_e[1], r_e[2]
    p = ca.sqrt(x ** 2 + y ** 2)
    theta = ca.atan2(z * WGS84_A, p * WGS84_B)
    lat = ca.atan2(z + WGS84_EP2 * WGS84_B * ca.sin(theta) ** 3,
                   p - WGS84_E2 * WGS84_A * ca.cos(theta) ** 3)
    lon = ca.atan2(y, x)
    n = WGS84_A / ca.sqrt(1 - WGS84_E2 * ca.sin(lat) ** 2)
    alt = p / ca.cos(lat) - n
    return lat, lon, alt


def enu_to_geodetic_sym(p_n, origin):
    """Geodetic ``(lat, lon, alt)`` (rad, rad, m) of an ENU point relative to ``origin =
    (lat0, lon0, alt0)`` (rad, rad, m); symbolic."""
    r0 = geodetic_to_ecef(origin[0], origin[1], origin[2])
    return ecef_to_geodetic(r0 + ca.mtimes(mat_en(origin[0], origin[1]), p_n))


# --- numeric, vectorised ---------------------------------------------------------------------
def mat_nb_np(yaw, pitch, roll):
    """``Rz(yaw) Ry(pitch) Rx(roll)`` for arrays of angles (rad), shape (..., 3, 3)."""
    yaw, pitch, roll = np.broadcast_arrays(*(np.asarray(a, float) for a in (yaw, pitch, roll)))
    angles = np.stack([yaw.ravel(), pitch.ravel(), roll.ravel()], axis=-1)
    mats = Rotation.from_euler("ZYX", angles).as_matrix()
    return mats.reshape(yaw.shape + (3, 3))


def euler_from_mat_np(mat):
    """ZYX Euler angles ``(yaw, pitch, roll)`` (rad) of rotation matrices ``(..., 3, 3)``."""
    mat = np.asarray(mat, float)
    ypr = Rotation.from_matrix(mat.reshape(-1, 3, 3)).as_euler("ZYX")
    shape = mat.shape[:-2]
    return ypr[:, 0].reshape(shape), ypr[:, 1].reshape(shape), ypr[:, 2].reshape(shape)


def body_rate_from_euler_rates_np(pitch, roll, yaw_dot, pitch_dot, roll_dot):
    """Eq. (2) on arrays: body rate ``(N, 3)`` rad/s from Euler angles and their rates."""
    sp, cp, sr, cr = np.sin(pitch), np.cos(pitch), np.sin(roll), np.cos(roll)
    return np.stack([roll_dot - yaw_dot * sp,
                     pitch_dot * cr + yaw_dot * cp * sr,
                     yaw_dot * cp * cr - pitch_dot * sr], axis=-1)


def geodetic_to_enu_np(lat_deg, lon_deg, alt_m, origin_deg):
    """ENU coordinates (N, 3) m of geodetic points relative to ``origin_deg = (lat0_deg,
    lon0_deg, alt0_m)`` (pymap3d, WGS84)."""
    e, n, u = pymap3d.geodetic2enu(np.asarray(lat_deg, float), np.asarray(lon_deg, float),
                                   np.asarray(alt_m, float), *origin_deg)
    return np.stack(np.broadcast_arrays(e, n, u), axis=-1)


def enu_to_geodetic_np(p_n, origin_deg):
    """Geodetic ``(lat_deg, lon_deg, alt_m)`` arrays of ENU points (N, 3) m (pymap3d, WGS84)."""
    p_n = np.asarray(p_n, float)
    return pymap3d.enu2geodetic(p_n[..., 0], p_n[..., 1], p_n[..., 2], *origin_deg)


def earth_rate_n(lat0):
    """Earth's rotation vector in the (fixed) ENU axes of an origin at latitude ``lat0`` (rad):
    ``EARTH_RATE * (0, cos lat0, sin lat0)``, rad/s, shape (3,)."""
    return ca.vertcat(0, EARTH_RATE * ca.cos(lat0), EARTH_RATE * ca.sin(lat0))
