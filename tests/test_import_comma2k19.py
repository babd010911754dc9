"""comma2k19 import on the real segment in ../shared/data: the drive reads back, its frames
and clocks agree with the raw arrays, and the GNSS track agrees with the poses."""
import json
from pathlib import Path

import numpy as np
import pymap3d
import pytest

from models.frames import mat_nb_np
from models.gravity import normal_gravity
from swarmnav.cli import main
from swarmnav.errors import InputError
from swarmnav.io import looks_like_g, read_drive, read_swarm, summarize_drive

SEGMENT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "comma2k19-rav4-seg40"
pytestmark = pytest.mark.skipif(not SEGMENT.is_dir(),
                                reason=f"the comma2k19 segment is not at {SEGMENT}")

# The data note: u-blox fixes and poses differ by ~1.4 m median (lever arms, clocks); measured
# with this importer: median 1.43 m, 95th percentile 1.87 m, max 2.46 m.
FIX_POSE_MEDIAN_M = 2.0
FIX_POSE_P95_M = 3.0
POSITION_TOL_M = 1e-3       # reference.csv vs the raw ECEF poses (5 um CSV rounding)
TIME_TOL_S = 2e-6           # t_s is written with 1 us resolution
GRAVITY_REL_TOL = 0.03      # |accel| median within 3 % of normal gravity (phone-grade scale)
AXIS_TOL_DEG = 8.0          # camera axes vs velocity / vertical (pitch 0.3-6.2 deg seen)
MEAN_F_TOL_MS2 = 0.2        # accelerometer mean vs the pose-derived specific force mean
GYRO_MIN_CORRELATION = 0.8  # gyro (FRD->FLU) vs the pose-derived body rates, per axis


def raw(rel):
    return np.load(SEGMENT / rel, allow_pickle=False)


@pytest.fixture(scope="module")
def imported(tmp_path_factory):
    out = tmp_path_factory.mktemp("comma") / "drive"
    assert main(["import", "comma2k19", str(SEGMENT), "--out", str(out)]) == 0
    return out


def test_drive_reads_back_and_summarises(imported):
    drive = read_drive(imported)
    s = summarize_drive(drive)
    assert drive.sensor_ids == ["acc_x", "acc_y", "acc_z"]
    assert s["accel"]["samples"] == len(raw("processed_log/IMU/accelerometer/t"))
    assert s["gps"]["fixes"] == len(raw("processed_log/GNSS/live_gnss_ublox/t"))
    assert s["reference"]["rows"] == len(raw("global_pose/frame_times"))
    assert s["gps"]["coverage"] > 0.99 and not s["accel"]["gaps"]
    assert min(drive.accel_t[0], drive.gps.t[0], drive.reference.t[0]) >= 0.0
    nominal = read_swarm(imported / "nominal_swarm.json")
    np.testing.assert_allclose(nominal.of_kind("accel").axes(), np.eye(3))
    assert "guess" in json.loads((imported / "nominal_swarm.json").read_text())["note"]


def test_accelerometer_is_in_ms2_and_flu(imported):
    drive = read_drive(imported)
    in_g, _, _ = looks_like_g(drive.accel)
    assert not in_g
    g0 = normal_gravity(np.radians(drive.origin_deg[0]), drive.origin_deg[2])
    assert np.median(np.linalg.norm(drive.accel, axis=1)) == pytest.approx(g0,
                                                                         rel=GRAVITY_REL_TOL)
    # FLU: an upright vehicle's z axis reads +g; FRD z (raw) reads -g
    assert np.median(drive.accel[:, 2]) > 0.9 * g0
    np.testing.assert_allclose(drive.accel, raw("processed_log/IMU/accelerometer/value")
                               * [1, -1, -1])


def test_clocks_map_boot_time_to_the_poses_gps_time(imported):
    drive = read_drive(imported)
    meta = json.loads((imported / "drive.json").read_text())
    assert meta["epoch_gpst"].startswith("2018-08-02T16:15:06.")
    # the reference rows at epoch + t_s are the poses' GPS week/TOW
    week_tow = raw("global_pose/frame_gps_times")
    epoch_tow = (16 * 3600 + 15 * 60 + float(meta["epoch_gpst"][17:])) + 4 * 86400  # Thursday
    assert np.all(week_tow[:, 0] == 2012)
    np.testing.assert_allclose(drive.reference.t + epoch_tow, week_tow[:, 1], atol=TIME_TOL_S)
    # the boot clock is one offset for every stream
    boot_acc = raw("processed_log/IMU/accelerometer/t")
    boot_pose = raw("global_pose/frame_times")
    np.testing.assert_allclose(drive.accel_t - boot_acc, drive.reference.t[0] - boot_pose[0],
                               atol=TIME_TOL_S)
    # the UTC stamps of the fixes agree with their boot stamps to the receiver latency
    report = json.loads((imported / "comma2k19_import.json").read_text())
    assert abs(report["fix_utc_minus_boot_s"]["median"]) < 0.5


def test_reference_positions_and_axes_match_the_raw_poses(imported):
    drive = read_drive(imported)
    ref = drive.reference
    lat, lon, h = pymap3d.ecef2geodetic(*raw("global_pose/frame_positions").T)
    e, n, u = pymap3d.geodetic2enu(lat, lon, h, *drive.origin_deg)
    np.testing.assert_allclose(ref.p_n, np.stack([e, n, u], -1), atol=POSITION_TOL_M)
    mat = mat_nb_np(ref.euler[:, 0], ref.euler[:, 1], ref.euler[:, 2])
    heading = ref.v_n / np.linalg.norm(ref.v_n, axis=1, keepdims=True)
    cos_tol = np.cos(np.radians(AXIS_TOL_DEG))
    assert np.all(np.einsum("ni,ni->n", mat[:, :, 0], heading) > cos_tol)   # x forward
    assert np.all(mat[:, 2, 2] > cos_tol)                                   # z up
    speed = np.linalg.norm(raw("global_pose/frame_velocities"), axis=1)
    np.testing.assert_allclose(np.linalg.norm(ref.v_n, axis=1), speed, rtol=1e-9)


def test_reference_motion_agrees_with_the_device_imu(imported):
    drive = read_drive(imported)
    ref = drive.reference
    acc = np.stack([np.interp(ref.t, drive.accel_t, drive.accel[:, k]) for k in range(3)], -1)
    np.testing.assert_allclose(acc.mean(0), ref.f_b.mean(0), atol=MEAN_F_TOL_MS2)
    gyro = raw("processed_log/IMU/gyro/value") * [1, -1, -1]
    t_gyro = drive.accel_t      # the gyro shares the accelerometer's stamps
    np.testing.assert_array_equal(raw("processed_log/IMU/gyro/t"),
                                  raw("processed_log/IMU/accelerometer/t"))
    w = np.stack([np.interp(ref.t, t_gyro, gyro[:, k]) for k in range(3)], -1)
    for k in range(3):
        assert np.corrcoef(w[:, k], ref.omega_b[:, k])[0, 1] > GYRO_MIN_CORRELATION


def test_gnss_track_agrees_with_the_poses(imported):
    """Fixes against the raw poses interpolated to the fixes' boot times, lever arms ignored."""
    drive = read_drive(imported)
    t_fix = raw("processed_log/GNSS/live_gnss_ublox/t")
    t_pose = raw("global_pose/frame_times")
    r_pose = raw("global_pose/frame_positions")
    inside = (t_fix >= t_pose[0]) & (t_fix <= t_pose[-1])
    r_at_fix = np.stack([np.interp(t_fix[inside], t_pose, r_pose[:, k]) for k in range(3)], -1)
    e, n, _ = pymap3d.ecef2enu(*r_at_fix.T, *drive.origin_deg)
    dist = np.hypot(drive.gps.p_n[inside, 0] - e, drive.gps.p_n[inside, 1] - n)
    assert inside.sum() > 500
    assert np.median(dist) < FIX_POSE_MEDIAN_M
    assert np.percentile(dist, 95) < FIX_POSE_P95_M
    report = json.loads((imported / "comma2k19_import.json").read_text())
    assert report["fix_boot_agreement"]["horizontal_median_m"] == pytest.approx(np.median(dist),
                                                                                abs=0.01)


def test_missing_array_is_named(tmp_path, capsys):
    assert main(["import", "comma2k19", str(tmp_path), "--out", str(tmp_path / "d")]) == 2
    err = capsys.readouterr().err
    assert "processed_log/IMU/accelerometer/t" in err and "missing" in err
    with pytest.raises(InputError, match="no such segment"):
        from swarmnav.importers.comma2k19 import load_segment
        load_segment(tmp_path / "nowhere")


def test_fix_sigmas_are_measured_against_the_poses(imported):
    """Without --gps-sigma-h/-v every fix gets the scatter of the fixes about the poses (their
    mean difference left out), recomputed here from gps.csv's latitudes and longitudes with
    pymap3d and reference.csv."""
    drive = read_drive(imported)
    gps, ref = drive.gps, drive.reference
    table = np.genfromtxt(imported / "gps.csv", delimiter=",", names=True)
    e, n, u = pymap3d.geodetic2enu(table["lat_deg"], table["lon_deg"], table["alt_m"],
                                   *drive.origin_deg)
    inside = (gps.t >= ref.t[0]) & (gps.t <= ref.t[-1])
    pose = np.column_stack([np.interp(gps.t[inside], ref.t, ref.p_n[:, i]) for i in range(3)])
    d = np.column_stack([e, n, u])[inside] - pose
    d -= d.mean(axis=0)
    np.testing.assert_allclose(gps.sigma_h, np.sqrt(np.mean(d[:, :2] ** 2)), rtol=1e-6)
    np.testing.assert_allclose(gps.sigma_v, np.sqrt(np.mean(d[:, 2] ** 2)), rtol=1e-6)
    # a decimetre-class receiver here, not the metre its fixes' mean offset suggests
    assert 0.1 < gps.sigma_h[0] < 0.5 and 0.1 < gps.sigma_v[0] < 1.0
    report = json.loads((imported / "comma2k19_import.json").read_text())
    assert report["gps_sigma"]["source"]["sigma_h_m"] == "measured against the poses"


def test_utc_fix_times_are_the_receiver_epochs(tmp_path, imported):
    out = tmp_path / "utc"
    assert main(["import", "comma2k19", str(SEGMENT), "--out", str(out), "--fix-time", "utc",
                 "--gps-sigma-h", "0.8"]) == 0
    boot, utc = read_drive(imported).gps, read_drive(out).gps
    # UTC ms of the record, + 18 leap seconds, against the boot-time arrival: ~0.2 s earlier
    latency = boot.t - utc.t
    assert 0.1 < np.median(latency) < 0.3 and np.all(latency > 0)
    np.testing.assert_allclose(utc.sigma_h, 0.8)
    np.testing.assert_allclose(utc.p_n, boot.p_n)
