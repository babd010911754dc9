"""Normal gravity where the vehicle is, in the origin's ENU axes.

Somigliana's closed formula for normal gravity on the WGS84 ellipsoid with the second-order
free-air correction for height (NIMA TR8350.2, eqs. 4-1 and 4-3). Its direction is the
ellipsoid normal at the vehicle's own position, so in the fixed ENU frame of the drive's origin
the plumb line tilts by about 0.16 mrad per km travelled (DESIGN.md): over a 5-minute outage
that is 0.7 mg, far above the sensors' noise, and it is why gravity is a function of position.

Normal gravity already contains the centrifugal acceleration of the Earth's rotation, so the
specific force relative to the rotating ENU frame is ``a_rel + 2 Omega x v - gamma``
(:mod:`models.swarm`).
"""
from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from models import frames

GAMMA_EQUATOR = 9.7803253359        # normal gravity at the equator, m/s^2
GAMMA_POLE = 9.8321849378           # normal gravity at the poles, m/s^2
SOMIGLIANA_K = (frames.WGS84_B * GAMMA_POLE - frames.WGS84_A * GAMMA_EQUATOR) / (
    frames.WGS84_A * GAMMA_EQUATOR)
GM = 3.986004418e14                 # Earth's gravitational constant, m^3/s^2
GRAVITY_M = frames.EARTH_RATE ** 2 * frames.WGS84_A ** 2 * frames.WGS84_B / GM


def normal_gravity(lat, alt):
    """Magnitude of normal gravity (m/s^2) at geodetic latitude ``lat`` (rad) and ellipsoidal
    height ``alt`` (m). Works on floats, arrays and CasADi expressions."""
    sin2 = ca.sin(lat) ** 2 if isinstance(lat, (ca.SX, ca.MX)) else np.sin(lat) ** 2
    sqrt = ca.sqrt if isinstance(lat, (ca.SX, ca.MX)) else np.sqrt
    gamma0 = GAMMA_EQUATOR * (1 + SOMIGLIANA_K * sin2) / sqrt(1 - frames.WGS84_E2 * sin2)  # eq. 4-1
    a, f = frames.WGS84_A, frames.WGS84_F
    return gamma0 * (1 - 2 / a * (1 + f + GRAVITY_M - 2 * f * sin2) * alt
                     + 3 / a ** 2 * alt ** 2)  # eq. 4-3


def gravity_n_sym(p_n, origin):
    """Normal gravity vector (m/s^2, (3,)) at ENU position ``p_n`` (m) in the ENU axes of
    ``origin = (lat0, lon0, alt0)`` (rad, rad, m): magnitude from :func:`normal_gravity`,
    direction minus the ellipsoid normal at the point."""
    lat, lon, alt = frames.enu_to_geodetic_sym(p_n, origin)
    up_e = ca.vertcat(ca.cos(lat) * ca.cos(lon), ca.cos(lat) * ca.sin(lon), ca.sin(lat))
    up_n = ca.mtimes(frames.mat_en(origin[0], origin[1]).T, up_e)
    return -normal_gravity(lat, alt) * up_n


@functools.lru_cache(maxsize=None)
def gravity_function() -> ca.Function:
    """Compiled ``gravity_n(p_n[3], origin[3]) -> gamma_n[3]`` (see :func:`gravity_n_sym`)."""
    p_n, origin = ca.SX.sym("p_n", 3), ca.SX.sym("origin", 3)
    return ca.Function("gravity_n", [p_n, origin], [gravity_n_sym(p_n, origin)],
                       ["p_n", "origin"], ["gamma_n"])


def gravity_n_np(p_n, origin_deg):
    """Normal gravity (N, 3) m/s^2 at ENU points ``p_n`` (N, 3) m; ``origin_deg = (lat0_deg,
    lon0_deg, alt0_m)``."""
    p_n = np.atleast_2d(np.asarray(p_n, float))
    origin = np.array([np.radians(origin_deg[0]), np.radians(origin_deg[1]), origin_deg[2]])
    f = gravity_function().map(p_n.shape[0])
    return np.asarray(f(p_n.T, np.tile(origin[:, None], (1, p_n.shape[0])))).T
