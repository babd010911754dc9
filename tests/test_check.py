"""``swarmnav check``: a valid drive exits 0 and its summary states what the drive holds."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from swarmnav import io
from swarmnav.cli import main
from test_io_factories import make_drive

TIME_ATOL_S = 1e-6
RATE_RTOL = 1e-6


@pytest.fixture
def gappy_drive():
    """20 s at 100 Hz from t = 100 s, with a 0.5 s accelerometer gap at 105 s, GPS at 10 Hz with
    an outage 108 .. 112 s and no fixes after 118 s."""
    drive = make_drive(seed=7, sensors=6, duration_s=20.0, outage=(8.0, 12.0))
    keep = (drive.accel_t < 105.0) | (drive.accel_t >= 105.5)
    drive.accel_t, drive.accel = drive.accel_t[keep], drive.accel[keep]
    drive.gps = drive.gps.slice(drive.gps.t < 118.0)
    return drive


def test_summary_finds_gaps_outages_and_coverage(gappy_drive, tmp_path):
    io.write_drive(gappy_drive, tmp_path / "d")
    s = io.summarize_drive(io.read_drive(tmp_path / "d"))
    a = s["accel"]
    assert a["sensors"] == 6 and a["sensor_ids"] == gappy_drive.sensor_ids
    assert a["samples"] == len(gappy_drive.accel_t)
    np.testing.assert_allclose(s["duration_s"], 19.99, atol=TIME_ATOL_S)
    np.testing.assert_allclose(a["rate_hz_measured"], 100.0, rtol=RATE_RTOL)
    assert a["rate_hz_nominal"] == 100.0
    assert len(a["gaps"]) == 1
    np.testing.assert_allclose([a["gaps"][0]["start_s"], a["gaps"][0]["end_s"]], [104.99, 105.5],
                               atol=TIME_ATOL_S)
    g = s["gps"]
    np.testing.assert_allclose(g["rate_hz"], 10.0, rtol=RATE_RTOL)
    assert g["fixes"] == len(gappy_drive.gps.t) and g["velocity"]
    outages = [(o["start_s"], o["end_s"]) for o in g["outages"]]
    assert len(outages) == 2
    np.testing.assert_allclose(outages[0], [107.9, 112.1], atol=1e-3)       # the outage
    np.testing.assert_allclose(outages[1], [117.9, 119.99], atol=1e-3)      # the uncovered end
    uncovered = (112.1 - 107.9) + (119.99 - 117.9)
    np.testing.assert_allclose(g["coverage"], 1 - uncovered / 19.99, atol=1e-4)
    ref = s["reference"]
    assert ref["rows"] == len(gappy_drive.reference.t)
    np.testing.assert_allclose(ref["rate_hz"], 50.0, rtol=RATE_RTOL)
    np.testing.assert_allclose(ref["overlap_with_accel"]["fraction"], 1.0, atol=1e-3)
    assert s["truth"] is not None and s["swarm_truth"] == {"sensors": 6}


def test_summary_of_partial_overlap(tmp_path):
    drive = make_drive(seed=8, sensors=3, duration_s=10.0)
    drive.reference = drive.reference.slice(drive.reference.t >= 106.0)
    s = io.summarize_drive(drive)
    ov = s["reference"]["overlap_with_accel"]
    np.testing.assert_allclose([ov["start_s"], ov["end_s"]], [106.0, 109.98], atol=TIME_ATOL_S)
    np.testing.assert_allclose(ov["fraction"], 3.98 / 9.99, atol=1e-6)


def test_check_prints_a_readable_summary(gappy_drive, tmp_path, capsys):
    io.write_drive(gappy_drive, tmp_path / "d")
    assert main(["check", str(tmp_path / "d")]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    assert "valid" in out.splitlines()[0]
    assert "accelerometers: 6 (a00, a01, a02, a03, a04, a05)" in out
    assert "gaps > 2.5 periods: 1" in out
    assert "outages: 2" in out and "coverage" in out
    assert "reference: 1000 rows" in out


def test_check_json_is_the_summary(gappy_drive, tmp_path, capsys):
    io.write_drive(gappy_drive, tmp_path / "d")
    assert main(["check", "--json", str(tmp_path / "d")]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads(json.dumps(io.summarize_drive(io.read_drive(tmp_path / "d"))))


def test_check_minimal_drive(tmp_path, capsys):
    drive = make_drive(seed=9, sensors=3, duration_s=2.0, full=False)
    drive.gps = None
    io.write_drive(drive, tmp_path / "d")
    assert main(["check", str(tmp_path / "d")]) == 0
    out = capsys.readouterr().out
    assert "gps: absent" in out and "reference: absent" in out


def test_check_through_python_m(tmp_path):
    io.write_drive(make_drive(seed=10, sensors=12, duration_s=3.0), tmp_path / "d")
    run = subprocess.run([sys.executable, "-m", "swarmnav", "check", str(tmp_path / "d")],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "accelerometers: 12" in run.stdout


def test_check_missing_directory(tmp_path, capsys):
    assert main(["check", str(tmp_path / "nowhere")]) == 2
    assert "no such drive directory" in capsys.readouterr().err


def test_check_single_rows_and_warnings(tmp_path, capsys):
    drive = make_drive(seed=11, sensors=3, duration_s=0.01)       # one accelerometer sample
    drive.gps = drive.gps.slice(np.arange(len(drive.gps)) < 1) if len(drive.gps) else None
    drive.reference = make_drive(seed=12, sensors=3, duration_s=1.0).reference
    drive.reference.t = drive.reference.t + 50.0                  # after the accelerometers
    io.write_drive(drive, tmp_path / "d")
    assert main(["check", str(tmp_path / "d")]) == 0
    out = capsys.readouterr().out
    assert "warning: accel.csv has a single sample" in out
    assert "warning: reference.csv does not overlap the accelerometer span" in out


def test_warning_on_rate_mismatch(tmp_path):
    drive = make_drive(seed=13, sensors=3, duration_s=2.0, full=False)
    drive.accel_rate_hz = 200.0
    assert any("drive.json says 200 Hz" in w for w in io.summarize_drive(drive)["warnings"])
    drive.accel_rate_hz = 100.0
    assert io.summarize_drive(drive)["warnings"] == []
