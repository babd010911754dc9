"""Calibration against GNSS alone and the vibration floor, on simulated drives whose truth is
known and on the shared real segment.

A one-IMU drive is simulated with its triad mounted a few degrees off the van's axes; the
nominal swarm (the axes as if aligned, no biases) is then aligned against the fixes: the
estimated mounting and biases must sit within their own sigmas of the truth.
"""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from calibration.gnss_alignment import (AlignmentConfig, agreement_p_value, align_to_gnss,
                                        mat_mount)
from mhe.noise import HIGH_BAND_HZ, excess_noise_sigma, model_high_band_sigma
from mhe.problem import NoiseIntensities
from models.records import SensorCalibration, Swarm
from models.sim.simulator import SimConfig, simulate

SEEDS = (1, 2, 3)
MOUNT_RAD = np.radians([1.0, 3.0, -2.0])     # roll, pitch, yaw of the triad on the van
K_SIGMA = 3.5                                # |error| / sigma per parameter and seed
SEGMENT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / \
    "comma2k19-rav4-seg40"

Q = NoiseIntensities()
JERK, ALPHA = [Q.jerk_x, Q.jerk_y, Q.jerk_z], [Q.alpha_x, Q.alpha_y, Q.alpha_z]


def triad(axes=np.eye(3), position=(1.5, 0.0, 0.8)) -> Swarm:
    return Swarm([SensorCalibration(f"a{i}", np.array(position, float), np.asarray(a, float))
                  for i, a in enumerate(axes)])


def mounted_drive(seed: int):
    """A 120-s plain drive with an ADXL345 triad mounted by MOUNT_RAD; its nominal swarm."""
    mat = mat_mount(MOUNT_RAD)
    true = triad(axes=(mat @ np.eye(3)).T)
    drive = simulate(SimConfig(scenario="plain", duration_s=120.0, accel="adxl345",
                               gps="dgps", placement=true, same_sensors=True, seed=seed,
                               reference=None))
    return drive, triad()


@pytest.fixture(scope="module")
def aligned():
    out = []
    for seed in SEEDS:
        drive, nominal = mounted_drive(seed)
        out.append((drive, nominal, align_to_gnss(drive, nominal)))
    return out


def test_alignment_finds_the_mounting_within_its_sigmas(aligned):
    for drive, _, res in aligned:
        assert res.success, res.message
        z = (res.angles_rad - MOUNT_RAD) / res.angles_std_rad
        # the pitch and yaw are what GNSS identifies; the roll is confounded with the bank
        assert np.all(np.abs(z) < K_SIGMA), (np.degrees(res.angles_rad), z)
        assert res.angles_std_rad[1] < np.radians(1.0) and res.angles_std_rad[2] < np.radians(
            1.5), np.degrees(res.angles_std_rad)


def test_alignment_biases_within_their_sigmas_and_clock_found(aligned):
    z_all = []
    for drive, _, res in aligned:
        truth = drive.swarm_truth.biases()
        z = (res.bias_ms2 - truth) / res.bias_std_ms2
        z_all.extend(z)
        assert abs(res.time_offset_s) < K_SIGMA * res.time_offset_std_s
    z_all = np.array(z_all)
    assert np.all(np.abs(z_all) < K_SIGMA), z_all
    # sigmas neither inflated nor overconfident over the seeds' nine biases
    assert 0.2 < np.sqrt(np.mean(z_all ** 2)) < 1.8, z_all


def angle_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles (rad) between the rows of two arrays of unit vectors (S, 3)."""
    return np.arccos(np.clip(np.sum(a * b, axis=1), -1.0, 1.0))


def test_aligned_axes_are_the_rotated_nominal_ones_tilted_within_their_sigmas(aligned):
    for _, nominal, res in aligned:
        axes = res.swarm.axes()
        np.testing.assert_allclose(np.linalg.norm(axes, axis=1), 1.0, atol=1e-12)
        tilt = angle_between(axes, (res.mat_bd @ nominal.axes().T).T)
        tilt_sd = np.array([max(s.std["axis_rad"]) for s in res.swarm.sensors])
        assert np.all(tilt < K_SIGMA * tilt_sd), (tilt, tilt_sd)
    drive, nominal, _ = aligned[0]
    common = align_to_gnss(drive, nominal, config=AlignmentConfig(per_axis=False))
    np.testing.assert_allclose(common.swarm.axes(), (common.mat_bd @ nominal.axes().T).T,
                               atol=1e-12)


def two_triads() -> Swarm:
    return Swarm([SensorCalibration(f"t{k}{a}", np.array(site, float), axis)
                  for k, site in enumerate(((1.5, 0.0, 0.8), (0.2, 0.6, 0.5)))
                  for a, axis in zip("xyz", np.eye(3))])


def test_each_axis_of_two_consumer_triads_is_found_nearer_than_by_a_common_rotation():
    """Each MPU6050-class axis sits about a degree off its nominal direction (drawn per axis by
    the simulator); the per-axis tilts take the aligned axes nearer the true ones than the
    common mounting alone, and their errors stay within the reported sigmas."""
    drive = simulate(SimConfig(scenario="plain", duration_s=180.0, accel="mpu6050", gps="rtk",
                               placement=two_triads(), seed=7, reference=None))
    truth = drive.swarm_truth.axes()
    own = align_to_gnss(drive, two_triads())
    common = align_to_gnss(drive, two_triads(), config=AlignmentConfig(per_axis=False))
    err_own = angle_between(own.swarm.axes(), truth)
    err_common = angle_between(common.swarm.axes(), truth)
    assert np.mean(err_own) < 0.7 * np.mean(err_common), (np.degrees(err_own),
                                                         np.degrees(err_common))
    sd = np.array([np.hypot(*s.std["axis_rad"]) for s in own.swarm.sensors])
    assert np.all(err_own < K_SIGMA * sd), (np.degrees(err_own), np.degrees(sd))


def test_the_true_swarm_agrees_with_gnss_and_the_nominal_one_does_not(aligned):
    for drive, nominal, res in aligned:
        assert agreement_p_value(nominal, res) < 1e-3
        truth = drive.swarm_truth
        res_true = align_to_gnss(drive, truth)
        assert agreement_p_value(truth, res_true) > 1e-3, res_true.summary()


def test_a_clock_offset_is_found():
    drive, nominal = mounted_drive(4)
    offset = 0.12
    shifted = replace(drive, accel_t=drive.accel_t - offset)   # the IMU's clock runs early
    res = align_to_gnss(shifted, nominal)
    assert abs(res.time_offset_s - offset) < K_SIGMA * res.time_offset_std_s, res.summary()
    assert res.time_offset_std_s < 0.05


def test_noise_floor_zero_on_the_simulator_and_found_when_added():
    drive, nominal = mounted_drive(5)
    truth = drive.swarm_truth
    floor = excess_noise_sigma(drive.accel, drive.accel_rate_hz, truth.positions(),
                               truth.axes(), JERK, ALPHA)
    class_sigma = drive.noise_density_ms2_rthz * np.sqrt(drive.accel_rate_hz)
    assert np.all(floor < 2 * class_sigma), floor       # the model explains the simulator
    rng = np.random.default_rng(5)
    added = np.array([0.3, 0.15, 0.2])                  # m/s^2 per sample, white vibration
    noisy = drive.accel + rng.normal(size=drive.accel.shape) * added
    found = excess_noise_sigma(noisy, drive.accel_rate_hz, truth.positions(), truth.axes(),
                               JERK, ALPHA)
    # the model's own high-band budget is taken as present: the floor lies between the added
    # noise less that budget (in quadrature) and the added noise
    f_hi = drive.accel_rate_hz / 2
    budget = model_high_band_sigma(truth.positions(), truth.axes(), JERK, ALPHA,
                                   drive.accel_rate_hz) * np.sqrt(f_hi / (f_hi - HIGH_BAND_HZ))
    low = np.sqrt(np.maximum(added ** 2 - budget ** 2, 0))
    assert np.all(found <= 1.1 * added) and np.all(found >= 0.9 * low), (found, low, added)
    assert np.all(found >= 0.5 * added), found


@pytest.mark.skipif(not SEGMENT.parent.parent.is_dir(), reason="no ../shared beside the repo")
def test_real_segment_alignment_and_vibration(tmp_path):
    """The shared segment's phone sits pitched ~3.8 deg down on its mount (the recording's own
    poses: body-z velocity / forward velocity); GNSS alone finds it within its sigma."""
    from swarmnav.importers.comma2k19 import import_segment
    assert SEGMENT.is_dir(), f"{SEGMENT} is missing from ../shared"
    imported = import_segment(SEGMENT)
    drive, nominal = imported.drive, imported.nominal_swarm.of_kind("accel")
    res = align_to_gnss(drive, nominal)
    assert res.success
    assert abs(np.degrees(res.angles_rad[1]) - 3.8) < K_SIGMA * np.degrees(res.angles_std_rad[1])
    assert agreement_p_value(nominal, res) < 1e-3
    floor = excess_noise_sigma(drive.accel, drive.accel_rate_hz, nominal.positions(),
                               nominal.axes(), JERK, ALPHA)
    assert np.all(floor > 0.1), floor                   # the phone's vibration


@pytest.mark.skipif(not SEGMENT.parent.parent.is_dir(), reason="no ../shared beside the repo")
def test_calibrate_against_gnss_cli_and_the_clock_offset_reaches_reconstruct(tmp_path, capsys):
    from swarmnav.alignment import align
    from swarmnav.cli import main
    from swarmnav.io import read_drive, read_swarm
    assert SEGMENT.is_dir(), f"{SEGMENT} is missing from ../shared"
    drive_dir, out = tmp_path / "c2k", tmp_path / "swarm.json"
    assert main(["import", "comma2k19", str(SEGMENT), "--out", str(drive_dir)]) == 0
    nominal = drive_dir / "nominal_swarm.json"
    assert main(["calibrate", str(drive_dir), "--against", "gnss", "--out", str(out)]) == 2
    assert "--guess" in capsys.readouterr().err
    assert main(["calibrate", str(drive_dir), "--against", "gnss", "--guess", str(nominal),
                 "--out", str(out)]) == 0
    swarm = read_swarm(out)
    assert swarm.time_offset_s is not None and abs(swarm.time_offset_s) < 0.3
    assert all(s.std and "bias_ms2" in s.std for s in swarm.of_kind("accel").sensors)
    gyros, accels = swarm.of_kind("gyro").sensors, swarm.of_kind("accel").sensors
    assert len(gyros) == 3
    for g, a in zip(gyros, accels):     # one IMU: its gyro axes turn with its accelerometers'
        # mounting; each accelerometer axis is tilted about it by its own few tenths of a degree
        tilt = float(angle_between(np.atleast_2d(g.axis), np.atleast_2d(a.axis))[0])
        assert tilt < K_SIGMA * max(a.std["axis_rad"]), (np.degrees(tilt), a.std)
    drive = read_drive(drive_dir)
    aligned = align(drive, swarm, np.ones(len(drive.gps), bool), "auto")
    assert aligned.result is None                           # calibrated: used as it is
    np.testing.assert_allclose(aligned.drive.accel_t, drive.accel_t + swarm.time_offset_s)


@pytest.mark.skipif(not SEGMENT.parent.parent.is_dir(), reason="no ../shared beside the repo")
def test_a_nominal_placement_is_aligned_even_where_the_fixes_cannot_reject_it(tmp_path):
    """With 40:10 hidden the fixes reject the importer's guess only at p ~ 2e-3, yet its z bias
    is 0.14 m/s^2 off; a placement marked nominal is aligned whatever the test says."""
    from mhe.reconstruct import outage_mask
    from swarmnav.alignment import align
    from swarmnav.importers.comma2k19 import import_segment
    from swarmnav.io import read_swarm, write_swarm
    assert SEGMENT.is_dir(), f"{SEGMENT} is missing from ../shared"
    imported = import_segment(SEGMENT)
    drive, nominal = imported.drive, imported.nominal_swarm
    assert nominal.nominal
    write_swarm(nominal, tmp_path / "nominal.json")
    assert read_swarm(tmp_path / "nominal.json").nominal
    keep = outage_mask(drive.gps.t, [(40.0, 10.0)])
    aligned = align(drive, nominal, keep, "auto")
    assert aligned.decision.startswith("aligned to GNSS (a nominal placement"), aligned.decision
    unmarked = replace(nominal, nominal=False)
    assert align(drive, unmarked, keep, "none").result is None


def test_swarm_json_nominal_must_be_a_boolean(tmp_path):
    from swarmnav.errors import InputError
    from swarmnav.io import read_swarm, write_swarm
    write_swarm(triad(), tmp_path / "s.json")
    text = (tmp_path / "s.json").read_text().replace('"sensors"', '"nominal": "yes",\n  "sensors"', 1)
    (tmp_path / "s.json").write_text(text)
    with pytest.raises(InputError, match="nominal must be true or false"):
        read_swarm(tmp_path / "s.json")


def test_a_swarm_with_unknown_turn_on_biases_disagrees_despite_the_per_axis_tilts():
    """Six spread MPU6050-class axes with their true geometry but their turn-on biases unknown
    (0 in the swarm, 0.3 m/s^2 in truth): the tilts trade against the biases, so the agreement
    test reads the common-mounting fit's biases, which reject the swarm."""
    drive = simulate(SimConfig(scenario="plain", duration_s=120.0, n_sensors=6, accel="mpu6050",
                               gps="rtk", seed=3, reference=None))
    guess = Swarm([replace(s, bias_ms2=0.0, std=None) for s in drive.swarm_truth.sensors])
    res = align_to_gnss(drive, guess)
    assert agreement_p_value(guess, res) < 1e-3
    truth = drive.swarm_truth.biases()
    z = (res.common_bias_ms2 - truth) / res.common_bias_std_ms2
    assert np.all(np.abs(z) < K_SIGMA), z
