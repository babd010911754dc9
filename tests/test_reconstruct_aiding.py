"""``swarmnav reconstruct --aiding``: the gyro and CAN-speed channels from the command line, bad
input in one line with exit 2, and the GNSS alignment carrying the gyros and the odometer."""
import json
import shutil
from dataclasses import replace

import numpy as np
import pytest

from mhe.reconstruct import outage_mask
from models.sim import SimConfig
from models.sim.simulator import simulate
from swarmnav.alignment import align
from swarmnav.cli import main
from swarmnav.io import write_drive, write_swarm

ATOL_AXIS = 1e-12       # unit vectors turned by the same rotation
ATOL_TIME_S = 1e-12


@pytest.fixture(scope="module")
def drive_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("aided")
    drive = simulate(SimConfig(scenario="plain", duration_s=20.0, seed=2, gyro="z",
                               odometry=True))
    write_drive(drive, root / "drive")
    write_swarm(drive.swarm_truth, root / "swarm.json")
    return root


def _run(capsys, *argv):
    code = main(["reconstruct", *map(str, argv)])
    out = capsys.readouterr()
    return code, out.out, out.err


def _without(drive_dir, tmp_path, name):
    copy = tmp_path / "drive"
    shutil.copytree(drive_dir / "drive", copy)
    (copy / name).unlink()
    doc = json.loads((copy / "drive.json").read_text())
    doc.pop(name.split(".")[0])
    (copy / "drive.json").write_text(json.dumps(doc))
    return copy


def test_aided_reconstruction_runs_and_says_so(drive_dir, capsys, tmp_path):
    out = tmp_path / "t.csv"
    code, text, err = _run(capsys, drive_dir / "drive", "--swarm", drive_dir / "swarm.json",
                           "--out", out, "--method", "ekf", "--outage", "8:5",
                           "--aiding", "gyro,odometry")
    assert code == 0, err
    assert "aided by 1 gyro axis and the CAN speed" in text
    assert out.is_file()


@pytest.mark.parametrize("name, option", [("gyro.csv", "gyro"), ("odometry.csv", "odometry")])
def test_aiding_without_its_file_is_refused(drive_dir, capsys, tmp_path, name, option):
    drive = _without(drive_dir, tmp_path, name)
    out = tmp_path / "t.csv"
    code, _, err = _run(capsys, drive, "--swarm", drive_dir / "swarm.json", "--out", out,
                        "--aiding", option)
    assert code == 2
    assert name in err and f"--aiding {option}" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


def test_gyro_aiding_without_gyro_entries_in_the_swarm_is_refused(drive_dir, capsys, tmp_path):
    doc = json.loads((drive_dir / "swarm.json").read_text())
    doc["sensors"] = [s for s in doc["sensors"] if s.get("kind", "accel") == "accel"]
    swarm = tmp_path / "accel_only.json"
    swarm.write_text(json.dumps(doc))
    code, _, err = _run(capsys, drive_dir / "drive", "--swarm", swarm, "--out",
                        tmp_path / "t.csv", "--aiding", "gyro")
    assert code == 2 and "accel_only.json" in err and "gyro entries" in err
    assert len(err.strip().splitlines()) == 1


def test_unknown_aiding_sensor_is_refused(drive_dir, capsys, tmp_path):
    code, _, err = _run(capsys, drive_dir / "drive", "--swarm", drive_dir / "swarm.json",
                        "--out", tmp_path / "t.csv", "--aiding", "gyro,compass")
    assert code == 2 and "compass" in err and "gyro, odometry" in err
    assert not (tmp_path / "t.csv").exists()


def test_standstill_aiding_runs_and_says_so(drive_dir, capsys, tmp_path):
    out = tmp_path / "t.csv"
    code, text, err = _run(capsys, drive_dir / "drive", "--swarm", drive_dir / "swarm.json",
                           "--out", out, "--method", "ekf", "--aiding", "odometry,standstill")
    assert code == 0, err
    assert "the CAN speed and 1 standstill(s) of" in text and "(from the CAN speed)" in text


def test_wheels_without_odometry_is_refused(drive_dir, capsys, tmp_path):
    code, _, err = _run(capsys, drive_dir / "drive", "--swarm", drive_dir / "swarm.json",
                        "--out", tmp_path / "t.csv", "--aiding", "wheels")
    assert code == 2 and "wheels needs odometry" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_wheels_without_wheel_columns_are_refused(drive_dir, capsys, tmp_path):
    """The fixture's odometry.csv has the speed only."""
    out = tmp_path / "t.csv"
    code, _, err = _run(capsys, drive_dir / "drive", "--swarm", drive_dir / "swarm.json",
                        "--out", out, "--aiding", "odometry,wheels")
    assert code == 2 and "odometry.csv" in err and "no wheel speed columns" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not out.exists()


def test_alignment_turns_the_gyros_and_moves_the_aiding_times():
    """The gyros share the accelerometers' mounting and clock: the alignment's rotation and
    offset apply to them too."""
    drive = simulate(SimConfig(scenario="plain", duration_s=40.0, seed=3, placement="triad",
                               gyro="xyz", odometry=True))
    swarm = drive.swarm_truth
    result_drive = align(drive, swarm, outage_mask(drive.gps.t, []), "gnss")
    res = result_drive.result
    assert res is not None and res.success, result_drive.decision
    for s in swarm.of_kind("gyro").sensors:
        turned = result_drive.swarm.by_id(s.id)
        np.testing.assert_allclose(turned.axis, res.mat_bd @ s.axis, rtol=0, atol=ATOL_AXIS)
        assert turned.bias_ms2 == s.bias_ms2 and turned.scale == s.scale
    dt = res.time_offset_s
    assert dt != 0
    moved = result_drive.drive
    np.testing.assert_allclose(moved.gyro.t, drive.gyro.t + dt, rtol=0, atol=ATOL_TIME_S)
    np.testing.assert_allclose(moved.odometry.t, drive.odometry.t + dt, rtol=0,
                               atol=ATOL_TIME_S)
    np.testing.assert_allclose(moved.accel_t, drive.accel_t + dt, rtol=0, atol=ATOL_TIME_S)
    assert moved.gyro.rate is drive.gyro.rate or np.array_equal(moved.gyro.rate, drive.gyro.rate)


def test_alignment_without_aiding_files_leaves_them_absent():
    drive = simulate(SimConfig(scenario="plain", duration_s=40.0, seed=3, placement="triad"))
    out = align(replace(drive), drive.swarm_truth, outage_mask(drive.gps.t, []), "gnss")
    assert out.result.success and out.drive.gyro is None and out.drive.odometry is None
