"""NMEA 0183 logs: GGA fixes, dated by RMC sentences.

What is read
    ``$--GGA`` (any talker: GP, GN, GL, GA, BD...) gives the time of day (UTC), position, fix
    quality, HDOP, the altitude above the geoid and the geoid separation. ``$--RMC`` gives the
    date (a GGA carries none); a GGA takes the date of the RMC of the same time of day, else the
    last date seen, advanced at midnight. Without any RMC the date must be given. Other
    sentences are ignored. Text before the ``$`` of a line (a logger's timestamp) is skipped.

Checksums
    Every sentence must end in ``*hh``, the XOR of the characters between ``$`` and ``*``.
    Lines with a wrong or missing checksum are skipped and counted, with one warning naming the
    count and the first such line. A sentence with a good checksum whose fields cannot be read
    is an error (:class:`InputError` with file, line and field).

Heights
    GGA altitude is above the geoid (mean sea level); the drive wants the height above the
    WGS84 ellipsoid, so ``h = altitude + geoid separation`` (GGA field 11). A receiver that
    leaves the separation empty needs ``geoid_sep_m``.

Standard deviations (a model: GGA has no covariance)
    ``sigma_h = HDOP * UERE / sqrt(2)`` per horizontal axis (HDOP * UERE is the usual
    horizontal DRMS, the root of the sum of the east and north variances; see
    :mod:`swarmnav.importers.solutions` for the per-axis convention) and
    ``sigma_v = VDOP_OVER_HDOP * HDOP * UERE``, with the user range error ``UERE`` chosen by fix
    quality (:data:`UERE_BY_QUALITY_M`). Fixes of quality 0 (invalid), 6 (dead reckoning),
    7 (manual) and 8 (simulator) are dropped.

Times are UTC in the file; they become GPS time with the leap-second table of
:mod:`swarmnav.importers.gnss_time`.
"""
from __future__ import annotations

import datetime as dt
import logging
import math
from pathlib import Path

import numpy as np

from swarmnav.errors import InputError
from swarmnav.importers import gnss_time
from swarmnav.importers.solutions import GnssSolutions, check_increasing

log = logging.getLogger(__name__)

# user range error (m, 1 sigma) by GGA fix quality: 1 GPS, 2 DGPS, 3 PPS, 4 RTK fixed,
# 5 RTK float, 9 SBAS (some receivers)
UERE_BY_QUALITY_M = {1: 3.0, 2: 0.7, 3: 3.0, 4: 0.02, 5: 0.3, 9: 0.7}
VDOP_OVER_HDOP = 1.5            # typical VDOP / HDOP of an open-sky constellation
DROPPED_QUALITIES = {0: "invalid", 6: "dead reckoning", 7: "manual", 8: "simulator"}
GGA_FIELDS = ("id", "time", "latitude", "N/S", "longitude", "E/W", "quality", "satellites",
              "hdop", "altitude", "altitude unit", "geoid separation", "separation unit")
RMC_FIELDS = ("id", "time", "status", "latitude", "N/S", "longitude", "E/W", "speed_kn",
              "course_deg", "date")


def checksum_ok(sentence: str) -> bool:
    """Whether ``$body*hh`` carries the right XOR checksum of ``body``."""
    if not sentence.startswith("$") or "*" not in sentence:
        return False
    body, _, given = sentence[1:].rpartition("*")
    value = 0
    for ch in body:
        value ^= ord(ch)
    try:
        return int(given[:2], 16) == value and len(given.strip()) == 2
    except ValueError:
        return False


def _seconds_of_day(path, lineno, text):
    try:
        hh, mm, ss = int(text[0:2]), int(text[2:4]), float(text[4:])
    except ValueError:
        hh = None
    if hh is None or len(text) < 6 or not (hh < 24 and mm < 60 and ss < 61):
        raise InputError(path, f"expected a time hhmmss.ss, got {text!r}", line=lineno,
                         column="time")
    return hh * 3600.0 + mm * 60.0 + ss


def _angle(path, lineno, text, hemi, name):
    """Degrees of an NMEA ``(d)ddmm.mmmm`` angle with its hemisphere letter."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    positive, negative = ("N", "S") if name == "latitude" else ("E", "W")
    if not math.isfinite(value) or hemi not in (positive, negative):
        raise InputError(path, f"expected (d)ddmm.mmmm and {positive}/{negative}, got "
                         f"{text!r},{hemi!r}", line=lineno, column=name)
    deg = math.floor(value / 100.0)
    minutes = value - 100.0 * deg
    if minutes >= 60.0 or deg > (90 if name == "latitude" else 180):
        raise InputError(path, f"not an angle: {text!r}", line=lineno, column=name)
    return (deg + minutes / 60.0) * (1.0 if hemi == positive else -1.0)


def _number(path, lineno, text, name):
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise InputError(path, f"expected a number, got {text!r}", line=lineno, column=name)
    return value


def _rmc_date(path, lineno, text):
    try:
        day, month, yy = int(text[0:2]), int(text[2:4]), int(text[4:6])
        if len(text) != 6:
            raise ValueError
        return dt.date(2000 + yy if yy < 80 else 1900 + yy, month, day)
    except ValueError:
        raise InputError(path, f"expected a date ddmmyy, got {text!r}", line=lineno,
                         column="date") from None


def read_nmea(path, date: dt.date | None = None, geoid_sep_m: float | None = None) -> GnssSolutions:
    """Parse the GGA fixes of an NMEA 0183 log.

    Parameters
    ----------
    path : str or Path
    date : datetime.date, optional
        UTC date of the first fix, for logs without RMC sentences.
    geoid_sep_m : float, optional, m
        Geoid separation to use where a GGA leaves it empty.

    Returns
    -------
    GnssSolutions
        Ellipsoidal heights, per-axis sigmas from HDOP, no velocities.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="ascii", errors="replace")
    except OSError as err:
        raise InputError(path, f"cannot read: {err.strerror}") from None
    gga, rmc, bad_lines, dropped = [], {}, [], {}
    rmc_order = []
    for lineno, raw in enumerate(text.splitlines(), start=1):
        start = raw.find("$")
        if start < 0:
            if raw.strip():
                bad_lines.append(lineno)
            continue
        sentence = raw[start:].strip()
        if not checksum_ok(sentence):
            bad_lines.append(lineno)
            continue
        fields = sentence[1:sentence.rindex("*")].split(",")
        kind = fields[0][-3:]
        if kind == "GGA":
            if len(fields) < 12:
                raise InputError(path, f"GGA with {len(fields)} fields, expected at least 12",
                                 line=lineno)
            gga.append((lineno, fields))
        elif kind == "RMC":
            if len(fields) < 10:
                raise InputError(path, f"RMC with {len(fields)} fields, expected at least 10",
                                 line=lineno)
            sod = _seconds_of_day(path, lineno, fields[1])
            day = _rmc_date(path, lineno, fields[9])
            rmc[round(sod, 3)] = day
            rmc_order.append((sod, day))
    if bad_lines:
        log.warning("%s: skipped %d line(s) with a bad or missing NMEA checksum (first: line %d)",
                    path, len(bad_lines), bad_lines[0])
    if not gga:
        raise InputError(path, "no GGA sentence with a valid checksum")

    rows = []
    current = None
    if rmc_order:
        first_sod = _seconds_of_day(path, gga[0][0], gga[0][1][1])
        current = rmc_order[0][1]
        if first_sod - rmc_order[0][0] > 43200.0:     # the first RMC is after midnight
            current -= dt.timedelta(days=1)
    elif date is not None:
        current = date
    else:
        raise InputError(path, "no RMC sentence gives the date of the GGA fixes; give the UTC "
                         "date (--date YYYY-MM-DD)")
    last_sod = None
    for lineno, f in gga:
        sod = _seconds_of_day(path, lineno, f[1])
        if round(sod, 3) in rmc:
            current = rmc[round(sod, 3)]
        elif last_sod is not None and sod < last_sod - 43200.0:
            current += dt.timedelta(days=1)              # passed midnight
        last_sod = sod
        quality = int(_number(path, lineno, f[6] or "nan", "quality"))
        if quality in DROPPED_QUALITIES or quality not in UERE_BY_QUALITY_M:
            name = DROPPED_QUALITIES.get(quality, f"unknown quality {quality}")
            dropped[name] = dropped.get(name, 0) + 1
            continue
        lat = _angle(path, lineno, f[2], f[3], "latitude")
        lon = _angle(path, lineno, f[4], f[5], "longitude")
        hdop = _number(path, lineno, f[8], "hdop")
        alt = _number(path, lineno, f[9], "altitude")
        if f[11].strip():
            sep = _number(path, lineno, f[11], "geoid separation")
        elif geoid_sep_m is not None:
            sep = geoid_sep_m
        else:
            raise InputError(path, "GGA has no geoid separation, so its altitude (above the "
                             "geoid) cannot become a height above the ellipsoid; give the "
                             "area's separation with --geoid-sep M", line=lineno,
                             column="geoid separation")
        uere = UERE_BY_QUALITY_M[quality]
        rows.append((lineno, gnss_time.gps_ns_from_utc(current, sod), lat, lon, alt + sep,
                     hdop * uere / math.sqrt(2.0), VDOP_OVER_HDOP * hdop * uere, quality))
    if dropped:
        log.info("%s: dropped GGA fixes: %s", path,
                 ", ".join(f"{n} {name}" for name, n in dropped.items()))
    if not rows:
        raise InputError(path, f"no usable GGA fix (dropped: {dropped})")
    arr = np.array([r[2:] for r in rows], float)
    ns = np.array([r[1] for r in rows], dtype=np.int64)
    lines = np.array([r[0] for r in rows])
    check_increasing(path, ns, lines)
    log.info("%s: %d GGA fixes", path, len(rows))
    return GnssSolutions(gps_ns=ns, lat_deg=arr[:, 0], lon_deg=arr[:, 1], alt_m=arr[:, 2],
                         sigma_h=arr[:, 3], sigma_v=arr[:, 4], v_enu=None,
                         quality=arr[:, 5].astype(int), lines=lines)
