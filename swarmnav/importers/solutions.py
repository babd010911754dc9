"""GNSS solutions as parsed from a receiver's file, and their conversion into a drive's fixes.

The RTKLIB and NMEA parsers both produce a :class:`GnssSolutions`: geodetic positions with the
height above the WGS84 ellipsoid, GPS time (integer nanoseconds), per-fix standard deviations
and, where the file has them, velocities in the local ENU axes of each fix.
:func:`to_gps_fixes` puts them into the drive's ENU frame (:class:`models.records.GpsFixes`)
relative to an origin and an epoch.

``sigma_h`` convention (all importers): the standard deviation of *each* horizontal axis, so
that the east and north errors each have variance ``sigma_h**2`` and the horizontal error
``e**2 + n**2`` has mean ``2 sigma_h**2``. From a full ENU covariance ``C`` it is
``sqrt((C_ee + C_nn) / 2)``, which keeps the total horizontal variance.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models import frames
from models.records import GpsFixes
from swarmnav.errors import InputError
from swarmnav.importers import gnss_time


@dataclass
class GnssSolutions:
    """Fixes as read from a file, before they are put into a drive's frame.

    Attributes
    ----------
    gps_ns : (N,) int64, ns, GPS time since 1980-01-06 (:mod:`swarmnav.importers.gnss_time`),
        strictly increasing
    lat_deg, lon_deg : (N,) float, deg, WGS84
    alt_m : (N,) float, m, height above the WGS84 ellipsoid
    sigma_h, sigma_v : (N,) float, m, per-axis horizontal and vertical standard deviations
    v_enu : (N, 3) float or None, m/s, velocity in the local ENU axes *of each fix*
    quality : (N,) int, the file's own solution-quality code
    lines : (N,) int, 1-based line of each fix in its file
    """

    gps_ns: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray
    sigma_h: np.ndarray
    sigma_v: np.ndarray
    v_enu: np.ndarray | None
    quality: np.ndarray
    lines: np.ndarray

    def __len__(self) -> int:
        return len(self.gps_ns)

    def select(self, mask) -> "GnssSolutions":
        """The fixes selected by a boolean mask."""
        return GnssSolutions(self.gps_ns[mask], self.lat_deg[mask], self.lon_deg[mask],
                             self.alt_m[mask], self.sigma_h[mask], self.sigma_v[mask],
                             None if self.v_enu is None else self.v_enu[mask],
                             self.quality[mask], self.lines[mask])


def sigma_from_enu_covariance(cov_enu):
    """Per-axis horizontal and vertical standard deviations (m) of ENU covariances (N, 3, 3)
    m^2: ``sigma_h = sqrt((C_ee + C_nn) / 2)``, ``sigma_v = sqrt(C_uu)``."""
    cov_enu = np.asarray(cov_enu, float)
    return (np.sqrt(0.5 * (cov_enu[:, 0, 0] + cov_enu[:, 1, 1])), np.sqrt(cov_enu[:, 2, 2]))


def check_increasing(path, gps_ns, lines) -> None:
    """Raise :class:`InputError` at the first fix whose time does not increase."""
    bad = np.flatnonzero(np.diff(gps_ns) <= 0)
    if bad.size:
        k = bad[0] + 1
        kind = "duplicated" if gps_ns[k] == gps_ns[k - 1] else "earlier than the one before"
        raise InputError(path, f"fix time {kind} (line {lines[k - 1]} has the previous fix); "
                         "times must be strictly increasing", line=int(lines[k]), column="time")


def rotate_local_enu_to_origin(v_enu, lat_deg, lon_deg, origin_deg):
    """Vectors (N, 3) in each point's local ENU axes -> the ENU axes of ``origin_deg``."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    # mat_en (ENU -> ECEF) column by column, as in models.frames.mat_en
    east = np.stack([-so, co, np.zeros_like(so)], -1)
    north = np.stack([-sl * co, -sl * so, cl], -1)
    up = np.stack([cl * co, cl * so, sl], -1)
    v_e = v_enu[:, :1] * east + v_enu[:, 1:2] * north + v_enu[:, 2:3] * up
    mat_en0 = np.asarray(frames.mat_en(np.radians(origin_deg[0]), np.radians(origin_deg[1])),
                         float)
    return v_e @ mat_en0          # (mat_en0.T @ v_e.T).T


def to_gps_fixes(sol: GnssSolutions, origin_deg=None, epoch_ns: int | None = None):
    """Fixes in a drive's ENU frame.

    Parameters
    ----------
    sol : GnssSolutions
    origin_deg : (lat_deg, lon_deg, alt_m) or None
        The ENU origin; default the first fix.
    epoch_ns : int or None, ns
        GPS time of the drive's ``t = 0``; default the first fix's time floored to the
        millisecond (so that ``epoch_gpst`` in ISO form is exact).

    Returns
    -------
    gps : GpsFixes
    origin_deg : tuple of 3 float
    epoch_ns : int
    """
    if len(sol) == 0:
        raise ValueError("no fixes to convert")
    if origin_deg is None:
        origin_deg = (float(sol.lat_deg[0]), float(sol.lon_deg[0]), float(sol.alt_m[0]))
    if epoch_ns is None:
        epoch_ns = gnss_time.floor_ns(int(sol.gps_ns[0]))
    p_n = frames.geodetic_to_enu_np(sol.lat_deg, sol.lon_deg, sol.alt_m, origin_deg)
    v_n = None
    if sol.v_enu is not None:
        v_n = rotate_local_enu_to_origin(sol.v_enu, sol.lat_deg, sol.lon_deg, origin_deg)
    gps = GpsFixes(t=gnss_time.seconds_since(sol.gps_ns, epoch_ns), p_n=p_n,
                   sigma_h=sol.sigma_h.copy(), sigma_v=sol.sigma_v.copy(), v_n=v_n)
    return gps, tuple(float(x) for x in origin_deg), int(epoch_ns)
