"""RTKLIB solution files (``.pos``, the output of rtkpost/rnx2rtkp/rtknavi).

What is read
    The ``%`` header lines, then one solution per line. The last header line names the
    columns; its first word is the time system (``GPST``, ``UTC`` or ``JST``). Time is either
    ``YYYY/MM/DD HH:MM:SS.sss`` or ``WEEK TOW``. Positions are either geodetic
    (``latitude(deg) longitude(deg) height(m)``, or the ``d'"`` form with degrees, minutes and
    seconds) or ECEF (``x-ecef(m) y-ecef(m) z-ecef(m)``). Baseline outputs (``e-baseline``...)
    are refused: they need the base position; output geodetic or ECEF positions instead.

Heights
    ``% ... height=WGS84/ellipsoidal`` (RTKLIB's default) is what a drive wants. With
    ``WGS84/geodetic`` the height is above the geoid and the geoid separation ``N`` of the area
    must be given (``geoid_sep_m``; ``h = H + N``); without it the file is refused rather than
    writing heights off by tens of metres. ECEF positions are ellipsoidal by construction.

Standard deviations
    RTKLIB writes ``sdn sde sdu`` (m) and the signed square roots of the covariances ``sdne sdeu
    sdun`` (or ``sdx ... sdzx`` in ECEF). The drive's ``sigma_h`` is the per-axis horizontal
    standard deviation ``sqrt((sdn**2 + sde**2) / 2)`` (see :mod:`swarmnav.importers.solutions`),
    ``sigma_v = sdu``; for ECEF the covariance is first rotated into the fix's ENU axes.

Quality
    ``Q`` (1 fix, 2 float, 3 SBAS, 4 DGPS, 5 single, 6 PPP) is kept in the parsed solutions and
    can filter them (``quality=(1, 2)`` keeps fixed and float); the sigmas are RTKLIB's own and
    are not inflated by quality.

Velocities
    ``vn ve vu`` (m/s, local ENU at the fix) or ``vx vy vz`` (ECEF) when rtkpost was run with
    velocity output; they become the ``ve_ms, vn_ms, vu_ms`` columns of ``gps.csv``.
"""
from __future__ import annotations

import datetime as dt
import logging
import re
from pathlib import Path

import numpy as np
import pymap3d

from swarmnav.errors import InputError
from swarmnav.importers import gnss_time
from swarmnav.importers.solutions import GnssSolutions, check_increasing, sigma_from_enu_covariance

log = logging.getLogger(__name__)

TIME_SYSTEMS = ("GPST", "UTC", "JST")
QUALITY_NAMES = {1: "fix", 2: "float", 3: "sbas", 4: "dgps", 5: "single", 6: "ppp"}
_DATE = re.compile(r"^(\d{4})/(\d{1,2})/(\d{1,2})$")
_TIME = re.compile(r"^(\d{1,2}):(\d{1,2}):(\d{1,2}(?:\.\d*)?)$")


def _column_names(header_tokens):
    """Names of the data fields after the two time fields (``latitude(d'")`` expands to its
    three fields), without their units."""
    names = []
    for tok in header_tokens:
        base = tok.split("(")[0]
        if base in ("latitude", "longitude") and "d'" in tok:
            names += [f"{base}_d", f"{base}_m", f"{base}_s"]
        else:
            names.append(base)
    return names


def _height_kind(header_lines):
    """``'ellipsoidal'``, ``'geodetic'`` or None from the header's ``height=...`` note."""
    for text in header_lines:
        low = text.lower()
        if "height" in low:
            if "ellipsoidal" in low:
                return "ellipsoidal"
            if "geodetic" in low:
                return "geodetic"
    return None


def _parse_time(path, lineno, tok0, tok1, system):
    """GPS nanoseconds of the two time fields of a data line."""
    mdate, mtime = _DATE.match(tok0), _TIME.match(tok1)
    try:
        if mdate and mtime:
            date = dt.date(*(int(g) for g in mdate.groups()))
            sod = int(mtime.group(1)) * 3600.0 + int(mtime.group(2)) * 60.0 + float(mtime.group(3))
            if system == "GPST":
                return gnss_time.gps_ns(date, sod)
            if system == "JST":           # JST = UTC + 9 h
                sod -= 9 * 3600.0
                if sod < 0:
                    date, sod = date - dt.timedelta(days=1), sod + gnss_time.SECONDS_PER_DAY
            return gnss_time.gps_ns_from_utc(date, sod)
        week, tow = int(tok0), float(tok1)
    except ValueError:
        week = None
    if week is None or not 0.0 <= tow < gnss_time.SECONDS_PER_WEEK + 1.0:
        raise InputError(path, f"expected a time 'YYYY/MM/DD HH:MM:SS.sss' or 'WEEK TOW', got "
                         f"{tok0!r} {tok1!r}", line=lineno, column="time")
    if system != "GPST":
        raise InputError(path, f"week/time-of-week given in {system}; only GPST week/TOW is "
                         "defined", line=lineno, column="time")
    return gnss_time.gps_ns_from_week(week, tow)


def read_rtklib_pos(path, geoid_sep_m: float | None = None, quality=None) -> GnssSolutions:
    """Parse an RTKLIB ``.pos`` solution file.

    Parameters
    ----------
    path : str or Path
    geoid_sep_m : float, optional, m
        Geoid separation ``N`` to add to heights the header calls ``geodetic`` (above the
        geoid). Required for such files, ignored (with a warning) for ellipsoidal heights.
    quality : iterable of int, optional
        RTKLIB ``Q`` values to keep (e.g. ``(1, 2)``); default all.

    Returns
    -------
    GnssSolutions
        Heights above the ellipsoid, velocities when the file has them.

    Raises
    ------
    InputError
        With the file, line and column of the first field that cannot be read.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as err:
        raise InputError(path, f"cannot read: {err.strerror}") from None
    header, names, system, rows = [], None, None, []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("%"):
            header.append(line)
            tokens = line[1:].split()
            if tokens and tokens[0] in TIME_SYSTEMS and len(tokens) > 3:
                system, names = tokens[0], _column_names(tokens[1:])
            continue
        if names is None:
            raise InputError(path, "data before the column header line ('%  GPST  latitude(deg) "
                             "longitude(deg) height(m) Q ...'); is this an RTKLIB .pos file?",
                             line=lineno)
        rows.append((lineno, line.split()))
    if names is None:
        raise InputError(path, "no column header line ('%  GPST  latitude(deg) ...'); is this an "
                         "RTKLIB .pos file?")
    if not rows:
        raise InputError(path, "no solutions after the header")
    geodetic = "latitude" in names or "latitude_d" in names
    if not geodetic and "x-ecef" not in names:
        raise InputError(path, f"positions given as {names[:3]}; only latitude/longitude/height "
                         "and x/y/z-ecef outputs are supported (a baseline output needs the base "
                         "position: re-run with 'llh' or 'xyz' solution format)",
                         line=None, column=names[0] if names else None)
    for needed in ("Q",) + (("sdn", "sde", "sdu") if geodetic else ("sdx", "sdy", "sdz")):
        if needed not in names:
            raise InputError(path, f"the column header has no {needed!r} column",
                             column=needed)

    values = np.empty((len(rows), len(names)))
    gps_ns = np.empty(len(rows), dtype=np.int64)
    lines = np.array([r[0] for r in rows])
    for k, (lineno, tok) in enumerate(rows):
        if len(tok) != len(names) + 2:
            raise InputError(path, f"expected {len(names) + 2} fields (2 time + {len(names)} as "
                             f"the header names), got {len(tok)}", line=lineno)
        gps_ns[k] = _parse_time(path, lineno, tok[0], tok[1], system)
        for j, (name, field) in enumerate(zip(names, tok[2:])):
            try:
                values[k, j] = float(field)
            except ValueError:
                raise InputError(path, f"expected a number, got {field!r}", line=lineno,
                                 column=name) from None
            if not np.isfinite(values[k, j]):
                raise InputError(path, f"not a finite number: {field!r}", line=lineno,
                                 column=name)
    col = {name: values[:, j] for j, name in enumerate(names)}
    check_increasing(path, gps_ns, lines)

    def signed_square(name):
        return np.sign(col[name]) * col[name] ** 2 if name in col else np.zeros(len(rows))

    if geodetic:
        if "latitude" in col:
            lat, lon = col["latitude"], col["longitude"]
        else:   # d m s; the sign sits on the degrees (RTKLIB writes "-122 28 20.3")
            lat, lon = (np.where(np.signbit(col[f"{c}_d"]), -1.0, 1.0)   # "-0 28 20.3" too
                        * (np.abs(col[f"{c}_d"]) + col[f"{c}_m"] / 60 + col[f"{c}_s"] / 3600)
                        for c in ("latitude", "longitude"))
        height = col["height"]
        kind = _height_kind(header)
        if kind == "geodetic":
            if geoid_sep_m is None:
                raise InputError(path, "heights are geodetic (above the geoid) but a drive needs "
                                 "heights above the WGS84 ellipsoid: give the area's geoid "
                                 "separation with --geoid-sep M, or re-run rtkpost with "
                                 "ellipsoidal heights", column="height")
            height = height + geoid_sep_m
        else:
            if kind is None:
                log.warning("%s: the header does not say which height; assuming RTKLIB's default "
                            "(ellipsoidal)", path)
            if geoid_sep_m is not None:
                log.warning("%s: heights are already ellipsoidal; ignoring --geoid-sep", path)
        # the ENU diagonal is what the sigmas need; the cross terms do not change the trace
        sigma_h = np.sqrt(0.5 * (col["sdn"] ** 2 + col["sde"] ** 2))
        sigma_v = np.abs(col["sdu"])
        v_enu = (np.stack([col["ve"], col["vn"], col["vu"]], -1)
                 if {"ve", "vn", "vu"} <= col.keys() else None)
    else:
        lat, lon, height = pymap3d.ecef2geodetic(col["x-ecef"], col["y-ecef"], col["z-ecef"])
        lat, lon, height = (np.asarray(a, float) for a in (lat, lon, height))
        cov = np.empty((len(rows), 3, 3))
        cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2] = col["sdx"] ** 2, col["sdy"] ** 2, col["sdz"] ** 2
        cov[:, 0, 1] = cov[:, 1, 0] = signed_square("sdxy")
        cov[:, 1, 2] = cov[:, 2, 1] = signed_square("sdyz")
        cov[:, 0, 2] = cov[:, 2, 0] = signed_square("sdzx")
        mat_ne = _mat_ne(lat, lon)                                   # ECEF -> local ENU
        sigma_h, sigma_v = sigma_from_enu_covariance(mat_ne @ cov @ mat_ne.transpose(0, 2, 1))
        v_enu = None
        if {"vx", "vy", "vz"} <= col.keys():
            v_e = np.stack([col["vx"], col["vy"], col["vz"]], -1)
            v_enu = np.einsum("nij,nj->ni", mat_ne, v_e)
    sol = GnssSolutions(gps_ns=gps_ns, lat_deg=np.asarray(lat, float),
                        lon_deg=np.asarray(lon, float), alt_m=np.asarray(height, float),
                        sigma_h=sigma_h, sigma_v=sigma_v, v_enu=v_enu,
                        quality=col["Q"].astype(int), lines=lines)
    counts = {QUALITY_NAMES.get(q, str(q)): int(np.sum(sol.quality == q))
              for q in np.unique(sol.quality)}
    log.info("%s: %d solutions (%s)", path, len(sol),
             ", ".join(f"{n} {name}" for name, n in counts.items()))
    if quality is not None:
        keep = np.isin(sol.quality, list(quality))
        if not keep.any():
            raise InputError(path, f"no solution has quality Q in {sorted(quality)} "
                             f"(the file has {counts})", column="Q")
        if not keep.all():
            log.info("%s: kept %d of %d solutions with Q in %s", path, int(keep.sum()), len(sol),
                     sorted(quality))
        sol = sol.select(keep)
    return sol


def _mat_ne(lat_deg, lon_deg):
    """Rotations ECEF -> local ENU at each point, (N, 3, 3)."""
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    sl, cl, so, co = np.sin(lat), np.cos(lat), np.sin(lon), np.cos(lon)
    zero = np.zeros_like(sl)
    return np.stack([np.stack([-so, co, zero], -1),
                     np.stack([-sl * co, -sl * so, cl], -1),
                     np.stack([cl * co, cl * so, sl], -1)], 1)
