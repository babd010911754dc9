"""The CAN speed's clock against the fixes (:mod:`calibration.odometer_clock`): on
simulated drives whose odometer delay is known, eq. (C) must find ``-delay`` within its sigma;
on the shared segment its two halves must agree; and ``align(..., odometer=True)`` and
``calibrate --against gnss`` must give the odometer the delay ``dt - d`` behind the
accelerometers' clock offset ``dt``."""
import logging

import numpy as np
import pytest

from calibration.odometer_clock import odometer_clock
from models.sim.simulator import SimConfig, simulate

SEEDS = (1, 2, 3, 4, 5)
K_SIGMA = 3.5                   # |error| / sigma per drive
RMS_Z_MAX = 2.0                 # the normalised errors' RMS over the drives
MAX_STD_S = 0.05                # s: a sigma below the accelerometers' tens of ms, or no use


def odometry_drive(seed: int):
    return simulate(SimConfig(scenario="plain", duration_s=120.0, odometry=True, gps="rtk",
                              seed=seed, reference=None))


@pytest.fixture(scope="module")
def clocks():
    out = []
    for seed in SEEDS:
        drive = odometry_drive(seed)
        out.append((drive, odometer_clock(drive.odometry, drive.gps)))
    return out


def test_the_odometer_delay_is_found_within_its_sigma(clocks):
    """No clock offset is simulated, so (C)'s ``d = dt - tau`` is minus the CAN's delay."""
    z = []
    for drive, clock in clocks:
        assert clock.success, clock.message
        assert clock.offset_std_s < MAX_STD_S
        z.append((clock.offset_s + drive.swarm_truth.odometry["delay_s"]) / clock.offset_std_s)
        scale = drive.swarm_truth.odometry["scale"]
        assert abs(clock.scale * scale - 1) < 0.01, (clock.scale, scale)
    z = np.array(z)
    assert np.all(np.abs(z) < K_SIGMA), z
    assert np.sqrt(np.mean(z ** 2)) < RMS_Z_MAX, z


def test_a_shift_of_the_speed_stamps_moves_the_offset():
    from dataclasses import replace
    drive = odometry_drive(1)
    base = odometer_clock(drive.odometry, drive.gps)
    moved = odometer_clock(replace(drive.odometry, t=drive.odometry.t + 0.1), drive.gps)
    assert moved.offset_s - base.offset_s == pytest.approx(-0.1, abs=base.offset_std_s)


def test_too_few_fixes_fail_with_the_reason():
    drive = odometry_drive(1)
    clock = odometer_clock(drive.odometry, drive.gps.slice(drive.gps.t < drive.gps.t[0] + 5))
    assert not clock.success
    assert "samples" in clock.message and "not found" in clock.summary()


def test_the_shared_segments_halves_agree(comma2k19_segment, caplog):
    from swarmnav.importers.comma2k19 import import_segment
    caplog.set_level(logging.ERROR, logger="swarmnav")     # restored after the test
    drive = import_segment(comma2k19_segment).drive
    mid = 0.5 * (drive.gps.t[0] + drive.gps.t[-1])
    halves = [odometer_clock(drive.odometry, drive.gps.slice(m))
              for m in (drive.gps.t < mid, drive.gps.t >= mid)]
    assert all(h.success and h.offset_std_s < MAX_STD_S for h in halves), halves
    a, b = halves
    assert abs(a.offset_s - b.offset_s) < K_SIGMA * np.hypot(a.offset_std_s, b.offset_std_s)


def test_the_alignment_sets_the_odometers_delay():
    """``align(..., odometer=True)`` leaves the accelerometers' fit as it is and gives the
    odometer the delay ``dt - d``: on a simulated drive (no clock offset, a CAN latency drawn
    by the simulator) the delay found is the CAN's within the two offsets' sigmas."""
    from calibration.gnss_alignment import mat_mount
    from models.records import SensorCalibration, Swarm
    from swarmnav.alignment import align

    def triad(axes):
        return Swarm([SensorCalibration(f"a{i}", np.array([1.5, 0.0, 0.8]), np.asarray(a, float))
                      for i, a in enumerate(axes)])

    mounted = triad((mat_mount(np.radians([1.0, 3.0, -2.0])) @ np.eye(3)).T)
    drive = simulate(SimConfig(scenario="plain", duration_s=120.0, accel="adxl345", gps="dgps",
                               placement=mounted, same_sensors=True, odometry=True, seed=1,
                               reference=None))
    keep = np.ones(len(drive.gps), bool)
    aligned = align(drive, triad(np.eye(3)), keep, "gnss", odometer=True)
    plain = align(drive, triad(np.eye(3)), keep, "gnss")
    clock = odometer_clock(drive.odometry, drive.gps)
    assert aligned.clock == clock and clock.success and plain.clock is None
    res = aligned.result
    assert res.time_offset_s == plain.result.time_offset_s
    np.testing.assert_allclose(aligned.drive.accel_t - drive.accel_t, res.time_offset_s,
                               atol=1e-9)
    delay = aligned.swarm.odometry["delay_s"]
    assert delay == pytest.approx(res.time_offset_s - clock.offset_s, abs=1e-12)
    true = drive.swarm_truth.odometry["delay_s"]
    assert abs(delay - true) < K_SIGMA * np.hypot(res.time_offset_std_s, clock.offset_std_s)
    assert not (plain.swarm.odometry or {}).get("delay_s")     # without it: none


def test_calibrate_against_gnss_writes_the_odometers_delay(comma2k19_segment, tmp_path):
    """``calibrate --against gnss`` on a drive with ``odometry.csv`` writes the odometer's
    delay behind the accelerometers' clock offset, ``dt - d``, and its sigma."""
    import json
    from swarmnav.cli import main
    from swarmnav.io import read_drive, read_swarm
    drive_dir = tmp_path / "c2k"
    assert main(["import", "comma2k19", str(comma2k19_segment), "--out", str(drive_dir)]) == 0
    path = tmp_path / "swarm.json"
    assert main(["calibrate", str(drive_dir), "--against", "gnss", "--guess",
                 str(drive_dir / "nominal_swarm.json"), "--out", str(path)]) == 0
    swarm, provenance = read_swarm(path), json.loads(path.read_text())["calibration"]
    drive = read_drive(drive_dir)
    can = odometer_clock(drive.odometry, drive.gps)
    assert swarm.odometry["delay_s"] == pytest.approx(swarm.time_offset_s - can.offset_s,
                                                      abs=1e-9)
    assert provenance["odometer_delay_std_s"] == pytest.approx(
        np.hypot(provenance["time_offset_std_s"], can.offset_std_s), abs=1e-9)
