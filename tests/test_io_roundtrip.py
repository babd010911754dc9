"""Write/read round trips of every file of FORMATS.md, and the exact column layout."""
from __future__ import annotations

import json

import numpy as np
import pytest

from models import names
from models.frames import geodetic_to_enu_np
from swarmnav import io
from test_io_factories import ORIGIN_DEG, make_drive, make_gps, make_navtrack, make_swarm, make_trajectory

POSITION_ATOL_M = 1e-3          # 1 mm: what the formats promise for positions
FORCE_ATOL_MS2 = 1e-7           # specific force
TIME_ATOL_S = 1e-6              # 1 us (t_s is written with 6 decimals)
ANGLE_ATOL_RAD = 1e-8           # attitude
VALUE_RTOL = 1e-9               # every other number (10 significant digits)

# The headers, copied from ../shared/FORMATS.md (independent of models.names).
FORMATS_GPS = "t_s,lat_deg,lon_deg,alt_m,sigma_h_m,sigma_v_m"
FORMATS_REFERENCE = ("t_s,lat_deg,lon_deg,alt_m,roll_deg,pitch_deg,yaw_deg,ve_ms,vn_ms,vu_ms,"
                     "wx_rads,wy_rads,wz_rads,fx_ms2,fy_ms2,fz_ms2")
FORMATS_TRAJECTORY = ("t_s,lat_deg,lon_deg,alt_m,e_m,n_m,u_m,roll_deg,pitch_deg,yaw_deg,speed_ms,"
                      "wx_rads,wy_rads,wz_rads,sigma_e_m,sigma_n_m,sigma_u_m,sigma_roll_deg,"
                      "sigma_pitch_deg,sigma_yaw_deg,gps_used,status")


def assert_navtrack_equal(a, b):
    np.testing.assert_allclose(a.t, b.t, rtol=0, atol=TIME_ATOL_S)
    np.testing.assert_allclose(a.p_n, b.p_n, rtol=0, atol=POSITION_ATOL_M)
    np.testing.assert_allclose(a.euler, b.euler, rtol=0, atol=ANGLE_ATOL_RAD)
    np.testing.assert_allclose(a.v_n, b.v_n, rtol=VALUE_RTOL, atol=1e-12)
    np.testing.assert_allclose(a.omega_b, b.omega_b, rtol=VALUE_RTOL, atol=1e-12)
    np.testing.assert_allclose(a.f_b, b.f_b, rtol=0, atol=FORCE_ATOL_MS2)


def assert_swarm_equal(a, b):
    assert a.ids == b.ids
    for sa, sb in zip(a.sensors, b.sensors):
        np.testing.assert_allclose(sa.position_m, sb.position_m, rtol=0, atol=1e-15)
        np.testing.assert_allclose(sa.axis, sb.axis, rtol=0, atol=1e-15)
        assert (sa.bias_ms2, sa.scale, sa.validation_rms_ms2) == (sb.bias_ms2, sb.scale,
                                                                  sb.validation_rms_ms2)
        assert (sa.status, sa.reason) == (sb.status, sb.reason)
        for key in ("std", "crb"):
            da, db = getattr(sa, key), getattr(sb, key)
            assert (da is None) == (db is None)
            if da is not None:
                assert set(da) == set(db)
                for k in da:
                    np.testing.assert_array_equal(da[k], db[k])


def test_drive_round_trip_every_part(tmp_path):
    drive = make_drive(seed=11)
    io.write_drive(drive, tmp_path / "d")
    back = io.read_drive(tmp_path / "d")
    assert back.origin_deg == drive.origin_deg
    assert back.sensor_ids == drive.sensor_ids
    assert (back.accel_rate_hz, back.epoch_gpst, back.noise_density_ms2_rthz, back.range_ms2,
            back.bias_walk_ms2_rts) == (drive.accel_rate_hz, drive.epoch_gpst,
                                        drive.noise_density_ms2_rthz, drive.range_ms2,
                                        drive.bias_walk_ms2_rts)
    np.testing.assert_array_equal(back.antenna_b, drive.antenna_b)
    np.testing.assert_allclose(back.accel_t, drive.accel_t, rtol=0, atol=TIME_ATOL_S)
    np.testing.assert_allclose(back.accel, drive.accel, rtol=0, atol=FORCE_ATOL_MS2)
    np.testing.assert_allclose(back.gps.p_n, drive.gps.p_n, rtol=0, atol=POSITION_ATOL_M)
    np.testing.assert_allclose(back.gps.v_n, drive.gps.v_n, rtol=VALUE_RTOL)
    np.testing.assert_allclose(back.gps.sigma_h, drive.gps.sigma_h, rtol=VALUE_RTOL)
    np.testing.assert_allclose(back.gps.sigma_v, drive.gps.sigma_v, rtol=VALUE_RTOL)
    assert_navtrack_equal(back.reference, drive.reference)
    assert_navtrack_equal(back.truth, drive.truth)
    assert_swarm_equal(back.swarm_truth, drive.swarm_truth)


def test_drive_round_trip_minimal_parts(tmp_path):
    drive = make_drive(seed=12, full=False)
    drive.gps = None
    drive.epoch_gpst = drive.noise_density_ms2_rthz = drive.range_ms2 = None
    drive.bias_walk_ms2_rts = None
    io.write_drive(drive, tmp_path / "d")
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["accel.csv", "drive.json"]
    meta = json.loads((tmp_path / "d" / "drive.json").read_text())
    assert "epoch_gpst" not in meta and "range_ms2" not in meta["accel"]
    assert "bias_walk_ms2_rts" not in meta["accel"]
    back = io.read_drive(tmp_path / "d")
    assert back.gps is None and back.reference is None and back.truth is None
    assert back.swarm_truth is None and back.epoch_gpst is None
    np.testing.assert_allclose(back.accel, drive.accel, rtol=0, atol=FORCE_ATOL_MS2)


def test_origin_defaults_to_first_gps_fix(tmp_path):
    drive = make_drive(seed=13, full=False)
    io.write_drive(drive, tmp_path / "d")
    meta_path = tmp_path / "d" / "drive.json"
    meta = json.loads(meta_path.read_text())
    del meta["origin"]
    meta_path.write_text(json.dumps(meta))
    back = io.read_drive(tmp_path / "d")
    np.testing.assert_allclose(back.gps.p_n[0], 0.0, atol=POSITION_ATOL_M)
    # the same fixes, now about another origin: the baselines between fixes are unchanged
    # (ENU about any origin is a rigid motion of ECEF: lengths are kept to the file's 1 mm)
    np.testing.assert_allclose(np.linalg.norm(back.gps.p_n - back.gps.p_n[0], axis=1),
                               np.linalg.norm(drive.gps.p_n - drive.gps.p_n[0], axis=1),
                               rtol=0, atol=POSITION_ATOL_M)


@pytest.mark.parametrize("velocity", [False, True])
def test_gps_csv_round_trip(tmp_path, velocity):
    rng = np.random.default_rng(21)
    gps = make_gps(rng, np.arange(300) * 0.2, velocity=velocity)
    io.write_gps_csv(gps, tmp_path / "gps.csv", ORIGIN_DEG)
    header = (tmp_path / "gps.csv").read_text().splitlines()[0]
    assert header == FORMATS_GPS + (",ve_ms,vn_ms,vu_ms" if velocity else "")
    back = io.read_gps_csv(tmp_path / "gps.csv", ORIGIN_DEG)
    np.testing.assert_allclose(back.t, gps.t, rtol=0, atol=TIME_ATOL_S)
    np.testing.assert_allclose(back.p_n, gps.p_n, rtol=0, atol=POSITION_ATOL_M)
    assert (back.v_n is None) == (not velocity)
    if velocity:
        np.testing.assert_allclose(back.v_n, gps.v_n, rtol=VALUE_RTOL)


def test_navtrack_round_trip_and_header(tmp_path):
    rng = np.random.default_rng(22)
    track = make_navtrack(rng, np.arange(1000) * 0.01)
    io.write_navtrack(track, tmp_path / "reference.csv", ORIGIN_DEG)
    assert (tmp_path / "reference.csv").read_text().splitlines()[0] == FORMATS_REFERENCE
    assert ",".join(names.REFERENCE_COLUMNS) == FORMATS_REFERENCE
    assert_navtrack_equal(io.read_navtrack(tmp_path / "reference.csv", ORIGIN_DEG), track)


def test_navtrack_reader_ignores_extra_columns_and_accepts_comments(tmp_path):
    rng = np.random.default_rng(23)
    track = make_navtrack(rng, np.arange(50) * 0.01)
    io.write_navtrack(track, tmp_path / "a.csv", ORIGIN_DEG)
    lines = (tmp_path / "a.csv").read_text().splitlines()
    # an extra column in the middle, comments and a blank line before the header, spaces
    rows = [",".join(r.split(",")[:3] + ["7.5"] + r.split(",")[3:]) for r in lines[1:]]
    header = lines[0].split(",")
    header = ", ".join(header[:3] + ["undulation_m"] + header[3:])
    (tmp_path / "b.csv").write_text("# exported by a GPS/INS\n\n# second comment\n" + header
                                    + "\n" + "\n".join(rows) + "\n\n")
    assert_navtrack_equal(io.read_navtrack(tmp_path / "b.csv", ORIGIN_DEG), track)


@pytest.mark.parametrize("uncertain", [True, False])
def test_swarm_round_trip(tmp_path, uncertain):
    swarm = make_swarm(np.random.default_rng(31), 12, uncertain=uncertain)
    io.write_swarm(swarm, tmp_path / "swarm.json")
    doc = json.loads((tmp_path / "swarm.json").read_text())
    assert doc["format"] == "swarmnav.swarm/1"
    assert ("std" in doc["sensors"][0]) == uncertain
    assert_swarm_equal(io.read_swarm(tmp_path / "swarm.json"), swarm)


def test_swarm_optional_fields_default(tmp_path):
    (tmp_path / "s.json").write_text(json.dumps({"format": "swarmnav.swarm/1", "sensors": [
        {"id": "x", "position_m": [1, 2, 3], "axis": [0, 0, 1]}]}))
    s = io.read_swarm(tmp_path / "s.json").sensors[0]
    assert (s.bias_ms2, s.scale, s.status, s.std, s.crb, s.validation_rms_ms2) == \
        (0.0, 1.0, "ok", None, None, None)


def test_trajectory_round_trip(tmp_path):
    traj = make_trajectory(np.random.default_rng(41))
    io.write_trajectory(traj, tmp_path / "trajectory.csv", ORIGIN_DEG)
    assert (tmp_path / "trajectory.csv").read_text().splitlines()[0] == FORMATS_TRAJECTORY
    back = io.read_trajectory(tmp_path / "trajectory.csv")
    np.testing.assert_allclose(back.t, traj.t, rtol=0, atol=TIME_ATOL_S)
    np.testing.assert_allclose(back.p_n, traj.p_n, rtol=0, atol=POSITION_ATOL_M)
    np.testing.assert_allclose(back.euler, traj.euler, rtol=0, atol=ANGLE_ATOL_RAD)
    np.testing.assert_allclose(back.speed, traj.speed, rtol=VALUE_RTOL)
    np.testing.assert_allclose(back.omega_b, traj.omega_b, rtol=VALUE_RTOL)
    np.testing.assert_allclose(back.sigma_p, traj.sigma_p, rtol=VALUE_RTOL)   # NaN == NaN
    np.testing.assert_allclose(back.sigma_euler, traj.sigma_euler, rtol=VALUE_RTOL)
    np.testing.assert_array_equal(back.gps_used, traj.gps_used)
    assert list(back.status) == list(traj.status)


def test_trajectory_lat_lon_agree_with_enu(tmp_path):
    traj = make_trajectory(np.random.default_rng(42), n=20)
    io.write_trajectory(traj, tmp_path / "t.csv", ORIGIN_DEG)
    table = io.read_table(tmp_path / "t.csv", text_columns=("status",), nonfinite_ok=("sigma_e_m",
                          "sigma_n_m", "sigma_u_m"), extra="ignore")
    p = geodetic_to_enu_np(table["lat_deg"], table["lon_deg"], table["alt_m"], ORIGIN_DEG)
    np.testing.assert_allclose(p, traj.p_n, rtol=0, atol=POSITION_ATOL_M)


def test_accel_columns_in_any_order(tmp_path):
    drive = make_drive(seed=14, sensors=4, full=False)
    io.write_drive(drive, tmp_path / "d")
    acc = tmp_path / "d" / "accel.csv"
    table = io.read_table(acc, extra="ignore")
    order = ["t_s", "a03", "a01", "a00", "a02"]
    io.write_table(acc, order, table.stack(order), ["%.6f"] + ["%.10g"] * 4)
    back = io.read_drive(tmp_path / "d")
    assert back.sensor_ids == drive.sensor_ids
    np.testing.assert_allclose(back.accel, drive.accel, rtol=0, atol=FORCE_ATOL_MS2)


def test_write_json_converts_numpy(tmp_path):
    io.write_json({"a": np.arange(3), "b": np.float32(1.5), "c": np.nan, "d": (1, np.int64(2)),
                   "e": np.bool_(True)}, tmp_path / "m.json")
    assert json.loads((tmp_path / "m.json").read_text()) == \
        {"a": [0, 1, 2], "b": 1.5, "c": None, "d": [1, 2], "e": True}
