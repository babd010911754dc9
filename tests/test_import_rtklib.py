"""RTKLIB .pos import: the hand-written fixtures in tests/data against hand-computed values."""
from pathlib import Path

import numpy as np
import pytest

from swarmnav.cli import main
from swarmnav.errors import InputError
from swarmnav.importers import gnss_time
from swarmnav.importers.rtklib import read_rtklib_pos
from swarmnav.importers.solutions import to_gps_fixes
from swarmnav.io import read_gps_csv

DATA = Path(__file__).resolve().parent / "data"
LLH = DATA / "rtklib_llh.pos"
LLH_VEL_TOW = DATA / "rtklib_llh_vel_tow.pos"
ECEF = DATA / "rtklib_ecef.pos"
GEODETIC = DATA / "rtklib_geodetic.pos"

ENU_TOL_M = 1e-3          # 1 mm: the hand formulas below are first order over ~20 m
TIME_TOL_S = 1e-9         # 1 ns
SIGMA_TOL_M = 1e-12       # exact arithmetic on the file's numbers
ECEF_SIGMA_TOL_M = 1e-4   # 0.1 mm: the ECEF fixture's sd columns are rounded to 0.1 mm
ECEF_POS_TOL_DEG = 1e-8   # ~1 mm: the ECEF fixture is rounded to 0.1 mm
VEL_TOL_MS = 1e-4         # local ENU -> origin ENU over 20 m turns velocities by ~2e-6 rad

A, F = 6378137.0, 1 / 298.257223563
E2 = F * (2 - F)
LAT0, LON0, H0 = 37.7209977, -122.4723053, 1.2


def hand_enu(lat_deg, lon_deg, h):
    """East/north/up of nearby points from the meridian and prime-vertical radii of WGS84."""
    phi = np.radians(lat_deg)
    m = A * (1 - E2) / (1 - E2 * np.sin(np.radians(LAT0)) ** 2) ** 1.5
    n = A / np.sqrt(1 - E2 * np.sin(phi) ** 2)
    north = m * np.radians(np.asarray(lat_deg) - LAT0)
    east = (n + h) * np.cos(phi) * np.radians(np.asarray(lon_deg) - LON0)
    up = np.asarray(h) - H0 - (north ** 2 + east ** 2) / (2 * A)
    return np.stack([east, north, up], -1)


FIX_LAT = np.array([37.7209977, 37.7210977, 37.7210977, 37.7211977])
FIX_LON = np.array([-122.4723053, -122.4723053, -122.4722053, -122.4722053])
FIX_H = np.array([1.2, 1.2, 2.2, 2.2])


def test_llh_date_form_gives_hand_enu_sigmas_and_times():
    sol = read_rtklib_pos(LLH)
    gps, origin, epoch_ns = to_gps_fixes(sol)
    assert origin == pytest.approx((LAT0, LON0, H0))
    assert gnss_time.format_iso_gpst(epoch_ns) == "2018-08-02T16:15:06.400"
    np.testing.assert_allclose(gps.t, [0.0, 0.2, 0.4, 0.6], atol=TIME_TOL_S)
    np.testing.assert_allclose(gps.p_n, hand_enu(FIX_LAT, FIX_LON, FIX_H), atol=ENU_TOL_M)
    # sigma_h = sqrt((sdn^2 + sde^2) / 2) per axis, sigma_v = sdu
    np.testing.assert_allclose(
        gps.sigma_h, np.sqrt([(0.03**2 + 0.04**2) / 2] * 2 + [(0.12**2 + 0.09**2) / 2,
                                                          (1.5**2 + 2.0**2) / 2]),
        atol=SIGMA_TOL_M)
    np.testing.assert_allclose(gps.sigma_v, [0.05, 0.05, 0.25, 3.5], atol=SIGMA_TOL_M)
    assert gps.v_n is None
    np.testing.assert_array_equal(sol.quality, [1, 1, 2, 5])
    np.testing.assert_array_equal(sol.lines, [16, 17, 18, 19])


def test_week_tow_form_with_velocities_matches_the_date_form():
    by_date, by_week = read_rtklib_pos(LLH), read_rtklib_pos(LLH_VEL_TOW)
    np.testing.assert_array_equal(by_week.gps_ns, by_date.gps_ns[:3])
    # GPS week 2012, TOW 404106.4 s is Thursday 2018-08-02 16:15:06.4 GPST
    assert by_week.gps_ns[0] == gnss_time.gps_ns_from_week(2012, 404106.4)
    gps, _, _ = to_gps_fixes(by_week)
    np.testing.assert_allclose(gps.v_n, np.tile([1.0, 10.0, 0.1], (3, 1)), atol=VEL_TOL_MS)


def test_ecef_form_gives_the_same_points_and_rotated_sigmas():
    sol = read_rtklib_pos(ECEF)
    np.testing.assert_allclose(sol.lat_deg, FIX_LAT[:3], atol=ECEF_POS_TOL_DEG)
    np.testing.assert_allclose(sol.lon_deg, FIX_LON[:3], atol=ECEF_POS_TOL_DEG)
    np.testing.assert_allclose(sol.alt_m, FIX_H[:3], atol=ENU_TOL_M)
    # the fixture's ECEF covariance is diag(0.04, 0.03, 0.05)^2 in ENU, rotated into ECEF
    np.testing.assert_allclose(sol.sigma_h, np.sqrt((0.04**2 + 0.03**2) / 2), atol=ECEF_SIGMA_TOL_M)
    np.testing.assert_allclose(sol.sigma_v, 0.05, atol=ECEF_SIGMA_TOL_M)
    np.testing.assert_allclose(sol.v_enu, np.tile([1.0, 10.0, 0.1], (3, 1)), atol=VEL_TOL_MS)


def test_quality_filter_keeps_the_listed_flags():
    sol = read_rtklib_pos(LLH, quality={1, 2})
    np.testing.assert_array_equal(sol.quality, [1, 1, 2])
    with pytest.raises(InputError, match="no solution has quality"):
        read_rtklib_pos(LLH, quality={4})


def test_geodetic_heights_need_the_geoid_separation():
    with pytest.raises(InputError, match="geoid") as err:
        read_rtklib_pos(GEODETIC)
    assert err.value.column == "height"
    sol = read_rtklib_pos(GEODETIC, geoid_sep_m=-32.2)
    np.testing.assert_allclose(sol.alt_m, [1.2, 1.2], atol=1e-9)


def _with_line(tmp_path, lineno, new_text):
    lines = LLH.read_text().splitlines()
    lines[lineno - 1] = new_text
    path = tmp_path / "bad.pos"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("lineno, edit, column, message", [
    (17, lambda s: s.replace("37.721097700", "37.72I0977"), "latitude", "expected a number"),
    (18, lambda s: s.replace("  2   9", "  2  "), None, "expected 15 fields"),
    (17, lambda s: s.replace("16:15:06.600", "16:15:06.400"), "time", "duplicated"),
    (19, lambda s: s.replace("2018/08/02 16:15:07.000", "2018/08/02 16:1x:07"), "time",
     "expected a time"),
    (17, lambda s: s.replace("0.0300", "nan", 1), "sdn", "not a finite number"),
])
def test_bad_lines_name_file_line_and_column(tmp_path, lineno, edit, column, message):
    text = LLH.read_text().splitlines()[lineno - 1]
    path = _with_line(tmp_path, lineno, edit(text))
    with pytest.raises(InputError, match=message) as err:
        read_rtklib_pos(path)
    assert err.value.path == path
    assert err.value.line == lineno
    assert err.value.column == column


def test_a_file_without_the_column_header_is_refused(tmp_path):
    path = tmp_path / "nohead.pos"
    path.write_text("\n".join(LLH.read_text().splitlines()[15:]) + "\n")
    with pytest.raises(InputError, match="column header") as err:
        read_rtklib_pos(path)
    assert err.value.line == 1


def test_command_writes_a_gps_csv_the_reader_accepts(tmp_path, capsys):
    out = tmp_path / "gps.csv"
    assert main(["import", "rtklib", str(LLH_VEL_TOW), "--out", str(out),
                 "--epoch", "2018-08-02T16:15:06.000"]) == 0
    assert "epoch_gpst: 2018-08-02T16:15:06.000" in capsys.readouterr().out
    gps = read_gps_csv(out, origin_deg=(LAT0, LON0, H0))
    np.testing.assert_allclose(gps.t, [0.4, 0.6, 0.8], atol=TIME_TOL_S)
    np.testing.assert_allclose(gps.p_n, hand_enu(FIX_LAT[:3], FIX_LON[:3], FIX_H[:3]),
                               atol=ENU_TOL_M)
    assert gps.v_n is not None
    # an existing output is not replaced silently
    assert main(["import", "rtklib", str(LLH), "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err


def test_command_reports_bad_input_in_one_line(tmp_path, capsys):
    assert main(["import", "rtklib", str(GEODETIC), "--out", str(tmp_path / "g.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "rtklib_geodetic.pos: column 'height'" in err[0]
    assert not (tmp_path / "g.csv").exists()
    assert main(["import", "rtklib", str(GEODETIC), "--out", str(tmp_path / "g.csv"),
                 "--geoid-sep", "-32.2"]) == 0
