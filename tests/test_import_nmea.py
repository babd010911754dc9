"""NMEA 0183 import: checksums, dates, ellipsoidal heights and the HDOP sigma model."""
import datetime as dt
import logging
import math
from pathlib import Path

import numpy as np
import pytest

from swarmnav.cli import main
from swarmnav.errors import InputError
from swarmnav.importers import gnss_time
from swarmnav.importers.nmea import checksum_ok, read_nmea
from swarmnav.importers.solutions import to_gps_fixes
from swarmnav.io import read_gps_csv

DATA = Path(__file__).resolve().parent / "data"
LOG = DATA / "nmea_gga_rmc.nmea"

ENU_TOL_M = 1e-3       # 1 mm: first-order hand formula over ~40 m
TIME_TOL_S = 1e-9
SIGMA_TOL_M = 1e-12

A, F = 6378137.0, 1 / 298.257223563
E2 = F * (2 - F)


def sentence(body: str) -> str:
    """``$body*hh`` with the XOR checksum, written out independently of the parser."""
    value = 0
    for byte in body.encode("ascii"):
        value ^= byte
    return f"${body}*{value:02X}"


def test_checksum_of_the_textbook_gga_example():
    # the GGA example of the NMEA 0183 literature carries checksum 47
    good = "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47"
    assert checksum_ok(good)
    assert not checksum_ok(good[:-2] + "48")
    assert not checksum_ok(good[:-3])            # no checksum at all


def test_fixture_gives_hand_values(caplog):
    with caplog.at_level(logging.WARNING):
        sol = read_nmea(LOG)
    # one bad checksum (line 7) is skipped and counted in one warning
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "skipped 1 line" in warnings[0] and "line 7" in warnings[0]
    # line 6 has quality 0 (no fix): dropped; GSA and RMC lines are not fixes
    np.testing.assert_array_equal(sol.lines, [2, 4, 8])
    np.testing.assert_array_equal(sol.quality, [1, 4, 5])
    # 3743.2600 N = 37 + 43.26/60 deg; 12228.3000 W = -(122 + 28.3/60) deg
    np.testing.assert_allclose(sol.lat_deg, [37.721, 37.7211, 37.7213], atol=1e-12)
    np.testing.assert_allclose(sol.lon_deg, [-(122 + 28.3 / 60), -(122 + 28.3 / 60),
                                             -(122 + 28.288 / 60)], atol=1e-12)
    # altitude above the geoid + geoid separation = height above the ellipsoid
    np.testing.assert_allclose(sol.alt_m, [33.4 - 32.2, 33.9 - 32.2, 34.4 - 32.2], atol=1e-12)
    # sigma_h = HDOP * UERE / sqrt(2) per axis, sigma_v = 1.5 * HDOP * UERE;
    # UERE 3 m (GPS), 0.02 m (RTK fixed), 0.3 m (RTK float)
    hdop_uere = np.array([0.9 * 3.0, 0.8 * 0.02, 1.2 * 0.3])
    np.testing.assert_allclose(sol.sigma_h, hdop_uere / math.sqrt(2), atol=SIGMA_TOL_M)
    np.testing.assert_allclose(sol.sigma_v, 1.5 * hdop_uere, atol=SIGMA_TOL_M)
    # 16:14:48.00 UTC on 2018-08-02 is 16:15:06.00 GPST (18 leap seconds)
    gps, origin, epoch_ns = to_gps_fixes(sol)
    assert gnss_time.format_iso_gpst(epoch_ns) == "2018-08-02T16:15:06.000"
    np.testing.assert_allclose(gps.t, [0.0, 0.2, 0.6], atol=TIME_TOL_S)
    # ENU by the meridian / prime-vertical radii
    phi0 = math.radians(37.721)
    m = A * (1 - E2) / (1 - E2 * math.sin(phi0) ** 2) ** 1.5
    north = m * np.radians(sol.lat_deg - 37.721)
    n = A / np.sqrt(1 - E2 * np.sin(np.radians(sol.lat_deg)) ** 2)
    east = (n + sol.alt_m) * np.cos(np.radians(sol.lat_deg)) * np.radians(sol.lon_deg
                                                                          - sol.lon_deg[0])
    up = sol.alt_m - 1.2 - (north ** 2 + east ** 2) / (2 * A)
    np.testing.assert_allclose(gps.p_n, np.stack([east, north, up], -1), atol=ENU_TOL_M)


def _write(tmp_path, bodies):
    path = tmp_path / "log.nmea"
    path.write_text("\n".join(sentence(b) for b in bodies) + "\n")
    return path


RMC = "GPRMC,235959.80,A,3743.2600,N,12228.3000,W,15.5,2.1,020818,,,A"
GGA = "GPGGA,{t},3743.2600,N,12228.3000,W,1,09,0.9,33.4,M,-32.2,M,,"


def test_dates_advance_at_midnight_and_can_be_given(tmp_path):
    path = _write(tmp_path, [RMC, GGA.format(t="235959.80"), GGA.format(t="000000.00")])
    sol = read_nmea(path)
    np.testing.assert_allclose(np.diff(sol.gps_ns) / 1e9, [0.2], atol=TIME_TOL_S)
    no_rmc = _write(tmp_path, [GGA.format(t="120000.00")])
    with pytest.raises(InputError, match="--date"):
        read_nmea(no_rmc)
    sol = read_nmea(no_rmc, date=dt.date(2018, 8, 2))
    assert gnss_time.format_iso_gpst(int(sol.gps_ns[0])) == "2018-08-02T12:00:18.000"


@pytest.mark.parametrize("body, column, message", [
    ("GPGGA,161448.00,37x3.2600,N,12228.3000,W,1,09,0.9,33.4,M,-32.2,M,,", "latitude",
     "expected"),
    ("GPGGA,161448.00,3743.2600,Q,12228.3000,W,1,09,0.9,33.4,M,-32.2,M,,", "latitude",
     "N/S"),
    ("GPGGA,161448.00,3743.2600,N,12228.3000,W,1,09,,33.4,M,-32.2,M,,", "hdop", "number"),
    ("GPGGA,1614,3743.2600,N,12228.3000,W,1,09,0.9,33.4,M,-32.2,M,,", "time", "hhmmss"),
    ("GPGGA,161448.00,3743.2600,N,12228.3000,W,1,09,0.9,33.4,M,,M,,", "geoid separation",
     "--geoid-sep"),
])
def test_readable_checksum_but_bad_field_names_line_and_column(tmp_path, body, column, message):
    path = _write(tmp_path, [RMC, GGA.format(t="161447.80"), body])
    with pytest.raises(InputError, match=message) as err:
        read_nmea(path)
    assert err.value.path == path and err.value.line == 3 and err.value.column == column


def test_missing_separation_can_be_supplied(tmp_path):
    path = _write(tmp_path, [RMC, "GPGGA,235959.80,3743.2600,N,12228.3000,W,1,09,0.9,33.4,M,,M,,"])
    sol = read_nmea(path, geoid_sep_m=-32.2)
    np.testing.assert_allclose(sol.alt_m, [1.2], atol=1e-12)


def test_duplicate_epochs_are_an_error(tmp_path):
    path = _write(tmp_path, [RMC, GGA.format(t="235959.80"),
                             GGA.format(t="235959.80").replace("GPGGA", "GNGGA")])
    with pytest.raises(InputError, match="duplicated") as err:
        read_nmea(path)
    assert err.value.line == 3


def test_only_bad_checksums_is_an_error(tmp_path):
    path = tmp_path / "bad.nmea"
    path.write_text(sentence(GGA.format(t="120000.00"))[:-2] + "00\n")
    with pytest.raises(InputError, match="no GGA sentence with a valid checksum"):
        read_nmea(path)


def test_command_writes_gps_csv(tmp_path, capsys):
    out = tmp_path / "gps.csv"
    assert main(["import", "nmea", str(LOG), "--out", str(out)]) == 0
    assert "3 GGA fixes" in capsys.readouterr().out
    gps = read_gps_csv(out)
    np.testing.assert_allclose(gps.t, [0.0, 0.2, 0.6], atol=1e-6)
    np.testing.assert_allclose(gps.sigma_h, np.array([2.7, 0.016, 0.36]) / math.sqrt(2),
                               rtol=1e-9)
    assert main(["import", "nmea", str(LOG), "--out", str(out), "--date", "2018-13-01",
                 "--overwrite"]) == 2
    assert "--date" in capsys.readouterr().err
