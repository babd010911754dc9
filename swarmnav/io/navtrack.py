"""``gps.csv``, ``reference.csv`` / ``truth.csv`` <-> :class:`GpsFixes` / :class:`NavTrack`.

Geodetic positions become ENU about the drive's origin (``origin_deg = (lat0_deg, lon0_deg,
alt0_m)``) through :func:`models.frames.geodetic_to_enu_np`; degrees become radians. Column names
and order come from :mod:`models.names` (../shared/FORMATS.md).
"""
from __future__ import annotations

import numpy as np

from models import names
from models.frames import enu_to_geodetic_np, geodetic_to_enu_np
from models.records import GpsFixes, NavTrack
from swarmnav.io.columns import formats
from swarmnav.io.csvtable import Table, check_increasing, read_table, write_table

_LLA = ("lat_deg", "lon_deg", "alt_m")


def _check_latlon(table: Table) -> None:
    for name, limit in (("lat_deg", 90.0), ("lon_deg", 360.0)):
        bad = np.flatnonzero(np.abs(table[name]) > limit)
        if bad.size:
            raise table.error(f"{table[name][bad[0]]:.9g} is not a {name[:3]}itude in degrees "
                              f"(|value| <= {limit:g})", bad[0], name)


def _enu(table: Table, origin_deg):
    if origin_deg is None:
        origin_deg = tuple(float(table[c][0]) for c in _LLA)
    return geodetic_to_enu_np(table["lat_deg"], table["lon_deg"], table["alt_m"], origin_deg)


def _check_sigma(table: Table, name: str) -> None:
    bad = np.flatnonzero(~(table[name] > 0))
    if bad.size:
        raise table.error(f"{table[name][bad[0]]:.9g} is not a standard deviation; expected a "
                          "positive number of metres", bad[0], name)


def read_gps_csv(path, origin_deg=None) -> GpsFixes:
    """Read ``gps.csv``.

    Parameters
    ----------
    path : str or Path
    origin_deg : (3,) (lat_deg, lon_deg, alt_m), optional
        ENU origin; default the first fix.

    Returns
    -------
    GpsFixes
        ``p_n`` (N, 3) m ENU of the antenna; ``v_n`` (N, 3) m/s when the file has the optional
        ``ve_ms, vn_ms, vu_ms`` columns (all three or none), else None.
    """
    table = read_table(path, required=names.GPS_COLUMNS, optional=names.GPS_VELOCITY_COLUMNS,
                       extra="error")
    have = [c for c in names.GPS_VELOCITY_COLUMNS if c in table]
    if have and len(have) != 3:
        missing = [c for c in names.GPS_VELOCITY_COLUMNS if c not in table]
        raise table.error(f"velocity columns come as a set: {', '.join(missing)} missing beside "
                          f"{', '.join(have)}", None, have[0])
    t = check_increasing(table)
    _check_latlon(table)
    for c in ("sigma_h_m", "sigma_v_m"):
        _check_sigma(table, c)
    v_n = table.stack(names.GPS_VELOCITY_COLUMNS) if have else None
    return GpsFixes(t=t, p_n=_enu(table, origin_deg), sigma_h=table["sigma_h_m"].copy(),
                    sigma_v=table["sigma_v_m"].copy(), v_n=v_n)


def write_gps_csv(gps: GpsFixes, path, origin_deg) -> None:
    """Write ``gps.csv`` (atomically); the velocity columns only when ``gps.v_n`` is set."""
    lat, lon, alt = enu_to_geodetic_np(np.asarray(gps.p_n, float).reshape(-1, 3), origin_deg)
    cols = {"t_s": gps.t, "lat_deg": lat, "lon_deg": lon, "alt_m": alt,
            "sigma_h_m": gps.sigma_h, "sigma_v_m": gps.sigma_v}
    columns = list(names.GPS_COLUMNS)
    if gps.v_n is not None:
        v = np.asarray(gps.v_n, float).reshape(-1, 3)
        cols.update(ve_ms=v[:, 0], vn_ms=v[:, 1], vu_ms=v[:, 2])
        columns += list(names.GPS_VELOCITY_COLUMNS)
    _check_lengths(path, cols)
    write_table(path, columns, cols, formats(columns))


def read_navtrack(path, origin_deg=None) -> NavTrack:
    """Read ``reference.csv`` or ``truth.csv`` (extra columns are ignored).

    Returns
    -------
    NavTrack
        ``euler`` (N, 3) rad as (yaw, pitch, roll); ``v_n`` from ``ve_ms, vn_ms, vu_ms``;
        ``omega_b`` from ``w*_rads``; ``f_b`` from ``f*_ms2``.
    """
    table = read_table(path, required=names.REFERENCE_COLUMNS, extra="ignore")
    t = check_increasing(table)
    _check_latlon(table)
    euler = np.radians(table.stack(("yaw_deg", "pitch_deg", "roll_deg")))
    return NavTrack(t=t, p_n=_enu(table, origin_deg), euler=euler,
                    v_n=table.stack(("ve_ms", "vn_ms", "vu_ms")),
                    omega_b=table.stack(("wx_rads", "wy_rads", "wz_rads")),
                    f_b=table.stack(("fx_ms2", "fy_ms2", "fz_ms2")))


def write_navtrack(track: NavTrack, path, origin_deg) -> None:
    """Write ``reference.csv`` / ``truth.csv`` (atomically), the columns of FORMATS.md in order."""
    lat, lon, alt = enu_to_geodetic_np(np.asarray(track.p_n, float).reshape(-1, 3), origin_deg)
    deg = np.degrees(np.asarray(track.euler, float).reshape(-1, 3))
    v, w, f = (np.asarray(a, float).reshape(-1, 3) for a in (track.v_n, track.omega_b, track.f_b))
    cols = {"t_s": track.t, "lat_deg": lat, "lon_deg": lon, "alt_m": alt,
            "roll_deg": deg[:, 2], "pitch_deg": deg[:, 1], "yaw_deg": deg[:, 0],
            "ve_ms": v[:, 0], "vn_ms": v[:, 1], "vu_ms": v[:, 2],
            "wx_rads": w[:, 0], "wy_rads": w[:, 1], "wz_rads": w[:, 2],
            "fx_ms2": f[:, 0], "fy_ms2": f[:, 1], "fz_ms2": f[:, 2]}
    _check_lengths(path, cols)
    write_table(path, names.REFERENCE_COLUMNS, cols, formats(names.REFERENCE_COLUMNS))


def _check_lengths(path, cols: dict) -> None:
    lengths = {k: len(np.atleast_1d(v)) for k, v in cols.items()}
    n = lengths["t_s"]
    bad = [k for k, m in lengths.items() if m != n]
    if bad:
        raise ValueError(f"cannot write {path}: column {bad[0]} has {lengths[bad[0]]} rows, "
                         f"t_s has {n}")
