"""The aiding-sensor files: ``gyro.csv``, ``odometry.csv``, their ``drive.json`` blocks, and the
gyro entries and odometer of ``swarm.json``: round trips, the summary, and every kind of bad
input as one line naming the file, line and column with exit status 2."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from models.records import GyroSamples, OdometrySamples, SensorCalibration, Swarm
from swarmnav import io
from swarmnav.cli import main
from test_io_errors import (HEADER, add_column, cell, drop_column, edit_json, expected_where,
                            lines, put, row_line, set_cell)
from test_io_factories import make_drive

TIME_ATOL_S = 1e-6          # t_s written with 6 decimals
VALUE_RTOL = 1e-9           # 10 significant digits
SPEED_RATIO_RTOL = 1e-5     # GPS speed from positions good to 10 um over 0.1 s at 12 m/s
GYRO_IDS = ["g00", "g01", "g02"]
TRACK_M = 1.6


def with_aiding(drive, seed: int = 0, wheels: bool = True):
    """``drive`` with three gyro axes at 200 Hz and a CAN speed at 50 Hz that follows its GPS
    (the factory's GPS positions are random, so the speed is taken from the fixes' velocity)."""
    rng = np.random.default_rng(seed)
    t0, t1 = drive.accel_t[0], drive.accel_t[-1]
    tg = np.arange(t0, t1, 0.005)
    drive.gyro = GyroSamples(t=tg, rate=rng.normal(0, 0.2, (len(tg), 3)), sensor_ids=GYRO_IDS,
                             rate_hz=200.0, noise_density_rads_rthz=6.6e-5, range_rads=34.9)
    to = np.arange(t0, t1, 0.02)
    speed = rng.uniform(5, 20, len(to))
    drive.odometry = OdometrySamples(
        t=to, speed=speed, rate_hz=50.0, resolution_ms=0.01,
        wheels=speed[:, None] + rng.normal(0, 0.05, (len(to), 4)) if wheels else None,
        track_m=TRACK_M if wheels else None)
    drive.gps.v_n = None                     # GPS speed from the fix positions
    return drive


@pytest.fixture
def aided_dir(tmp_path) -> Path:
    drive = with_aiding(make_drive(seed=21, sensors=6, duration_s=5.0, outage=None))
    drive.gps.p_n = np.column_stack([np.cumsum(np.full(len(drive.gps), 1.2)),   # 12 m/s east
                                     np.zeros(len(drive.gps)), np.zeros(len(drive.gps))])
    drive.odometry.speed = np.full(len(drive.odometry.t), 11.9)
    return io.write_drive(drive, tmp_path / "drive")


def test_round_trip(tmp_path):
    drive = with_aiding(make_drive(seed=22, sensors=4, duration_s=3.0))
    io.write_drive(drive, tmp_path / "d")
    back = io.read_drive(tmp_path / "d")
    g, bg = drive.gyro, back.gyro
    np.testing.assert_allclose(bg.t, g.t, atol=TIME_ATOL_S)
    np.testing.assert_allclose(bg.rate, g.rate, rtol=VALUE_RTOL, atol=1e-12)
    assert (bg.sensor_ids, bg.rate_hz, bg.noise_density_rads_rthz, bg.range_rads) == \
        (GYRO_IDS, 200.0, 6.6e-5, 34.9)
    o, bo = drive.odometry, back.odometry
    np.testing.assert_allclose(bo.t, o.t, atol=TIME_ATOL_S)
    np.testing.assert_allclose(bo.speed, o.speed, rtol=VALUE_RTOL)
    np.testing.assert_allclose(bo.wheels, o.wheels, rtol=VALUE_RTOL)
    assert (bo.rate_hz, bo.resolution_ms, bo.track_m) == (50.0, 0.01, TRACK_M)
    header = lines(tmp_path / "d" / "odometry.csv")[0]
    assert header == "t_s,speed_ms,wheel_rl_ms,wheel_rr_ms,wheel_fl_ms,wheel_fr_ms"
    assert lines(tmp_path / "d" / "gyro.csv")[0] == "t_s,g00,g01,g02"


def test_speed_only_round_trip(tmp_path):
    drive = with_aiding(make_drive(seed=23, sensors=3, duration_s=2.0), wheels=False)
    drive.gyro = None
    io.write_drive(drive, tmp_path / "d")
    back = io.read_drive(tmp_path / "d")
    assert back.gyro is None and back.odometry.wheels is None and back.odometry.track_m is None
    assert lines(tmp_path / "d" / "odometry.csv")[0] == "t_s,speed_ms"
    meta = json.loads((tmp_path / "d" / "drive.json").read_text())
    assert "gyro" not in meta and meta["odometry"] == {"rate_hz": 50.0, "resolution_ms": 0.01}


def test_drive_without_aiding_is_read_and_written_as_before(tmp_path):
    drive = make_drive(seed=24, sensors=3, duration_s=2.0)
    io.write_drive(drive, tmp_path / "d")
    names = sorted(p.name for p in (tmp_path / "d").iterdir())
    assert names == ["accel.csv", "drive.json", "gps.csv", "reference.csv", "swarm_truth.json",
                     "truth.csv"]
    meta = json.loads((tmp_path / "d" / "drive.json").read_text())
    assert set(meta) == {"format", "origin", "epoch_gpst", "accel", "gps"}
    back = io.read_drive(tmp_path / "d")
    assert back.gyro is None and back.odometry is None
    swarm = json.loads((tmp_path / "d" / "swarm_truth.json").read_text())
    assert "odometry" not in swarm and all("kind" not in s for s in swarm["sensors"])


def test_swarm_gyro_entries_and_odometer_round_trip(tmp_path):
    swarm = Swarm([SensorCalibration("a00", np.array([1.0, 0.2, 0.5]), np.array([0.0, 0.0, 1.0]),
                                     bias_ms2=0.01),
                   SensorCalibration("g00", np.array([1.0, 0.2, 0.5]), np.array([0.0, 0.0, 1.0]),
                                     bias_ms2=0.002, scale=1.01, kind="gyro",
                                     std={"bias_rads": 1e-4, "scale": 1e-3}),
                   SensorCalibration("g01", np.full(3, np.nan), np.array([1.0, 0.0, 0.0]),
                                     kind="gyro")],
                  odometry={"scale": 0.991, "delay_s": 0.02,
                            "std": {"scale": 1e-3, "delay_s": 5e-3}})
    io.write_swarm(swarm, tmp_path / "swarm.json")
    doc = json.loads((tmp_path / "swarm.json").read_text())
    assert doc["sensors"][1] == {"id": "g00", "kind": "gyro", "position_m": [1.0, 0.2, 0.5],
                                 "axis": [0.0, 0.0, 1.0], "bias_rads": 0.002, "scale": 1.01,
                                 "std": {"bias_rads": 1e-4, "scale": 1e-3}, "status": "ok"}
    assert "position_m" not in doc["sensors"][2] and "bias_ms2" not in doc["sensors"][2]
    back = io.read_swarm(tmp_path / "swarm.json")
    assert [s.kind for s in back.sensors] == ["accel", "gyro", "gyro"]
    assert back.of_kind("gyro").ids == ["g00", "g01"]
    assert back.by_id("g00").bias_ms2 == 0.002 and back.by_id("g00").std["bias_rads"] == 1e-4
    assert np.all(np.isnan(back.by_id("g01").position_m))
    assert back.odometry == swarm.odometry
    assert back.usable().odometry == swarm.odometry


def test_check_summarises_gyro_and_odometry(aided_dir, capsys):
    assert main(["check", str(aided_dir)]) == 0
    out = capsys.readouterr().out
    drive = io.read_drive(aided_dir)
    assert "gyro: 3 axes (g00, g01, g02)" in out
    assert f"  {len(drive.gyro.t)} samples, " in out and "200 Hz nominal" in out
    assert f"  {len(drive.odometry.t)} rows, " in out
    assert "odometry: speed 11.900 .. 11.900 m/s, with wheel speeds (track 1.600 m)" in out
    s = io.summarize_drive(io.read_drive(aided_dir))
    # 11.9 m/s over fixes 1.2 m apart at 10 Hz
    assert s["odometry"]["speed_over_gps"] == pytest.approx(11.9 / 12.0, rel=SPEED_RATIO_RTOL)
    assert s["odometry"]["rate_hz_measured"] == pytest.approx(50.0, rel=1e-6)
    assert s["gyro"]["overlap_with_accel"]["fraction"] == pytest.approx(1.0, abs=1e-2)
    assert s["warnings"] == []


def test_check_counts_gyro_saturation_and_rate_mismatch(aided_dir):
    drive = io.read_drive(aided_dir)
    drive.gyro.rate[:7, 1] = 34.9
    drive.odometry.rate_hz = 100.0
    warnings = io.summarize_drive(drive)["warnings"]
    assert "7 gyro samples at the sensors' range" in warnings
    assert any("odometry.csv is sampled at 50 Hz (median), drive.json says 100 Hz" in w
               for w in warnings)


# --- bad input -------------------------------------------------------------------------------
def _kmh(d):
    f = d / "odometry.csv"
    rows = lines(f)
    j = rows[0].split(",").index("speed_ms")
    out = [rows[0]]
    for r in rows[1:]:
        c = r.split(",")
        c[j] = repr(float(c[j]) * 3.6)
        out.append(",".join(c))
    put(f, out)


CASES = [
    ("gyro NaN", lambda d: set_cell(d / "gyro.csv", row_line(5), "g01", "nan"),
     "gyro.csv", row_line(5), "g01", "not a finite number"),
    ("gyro duplicated time", lambda d: set_cell(d / "gyro.csv", row_line(9), "t_s",
                                                cell(d / "gyro.csv", row_line(8), "t_s")),
     "gyro.csv", row_line(9), "t_s", "duplicated time"),
    ("gyro unknown axis", lambda d: add_column(d / "gyro.csv", "g99"),
     "gyro.csv", HEADER, "g99", "g99 are not gyro axes of drive.json"),
    ("gyro missing axis", lambda d: drop_column(d / "gyro.csv", "g02"),
     "gyro.csv", HEADER, None, "gyro axis/axes g02 of drive.json have no column"),
    ("gyro.csv without block", lambda d: edit_json(d / "drive.json", lambda doc: doc.pop("gyro")),
     "drive.json", None, None, "gyro.csv is present but drive.json has no 'gyro' block"),
    ("gyro block without gyro.csv", lambda d: (d / "gyro.csv").unlink(),
     "drive.json", ("gyro", "gyro"), None, "has a 'gyro' block but there is no gyro.csv"),
    ("gyro block missing rate", lambda d: edit_json(d / "drive.json",
                                                    lambda doc: doc["gyro"].pop("rate_hz")),
     "drive.json", ("gyro", "gyro"), None, "missing required key 'rate_hz' in 'gyro'"),
    ("gyro id is an accelerometer", lambda d: edit_json(
        d / "drive.json", lambda doc: doc["gyro"]["sensors"].__setitem__(0, "a01")),
     "drive.json", ("gyro", "sensors"), None, "gyro.sensors a01 are accelerometers too"),
    ("gyro duplicated id", lambda d: edit_json(
        d / "drive.json", lambda doc: doc["gyro"]["sensors"].append("g00")),
     "drive.json", ("gyro", "sensors"), None, "'g00' appear(s) more than once"),
    ("gyro negative range", lambda d: edit_json(
        d / "drive.json", lambda doc: doc["gyro"].update(range_rads=-1.0)),
     "drive.json", ("gyro", "range_rads"), None, "gyro.range_rads must be positive"),
    ("odometry time goes back", lambda d: set_cell(d / "odometry.csv", row_line(6), "t_s",
                                                   cell(d / "odometry.csv", row_line(3), "t_s")),
     "odometry.csv", row_line(6), "t_s", "strictly increasing"),
    ("odometry non-numeric", lambda d: set_cell(d / "odometry.csv", row_line(2), "speed_ms",
                                                "12 km/h"),
     "odometry.csv", row_line(2), "speed_ms", "'12 km/h' is not a number"),
    ("odometry wheel NaN", lambda d: set_cell(d / "odometry.csv", row_line(4), "wheel_rr_ms",
                                              "nan"),
     "odometry.csv", row_line(4), "wheel_rr_ms", "not a finite number"),
    ("odometry wheels incomplete", lambda d: drop_column(d / "odometry.csv", "wheel_fr_ms"),
     "odometry.csv", HEADER, "wheel_rl_ms", "four together: wheel_fr_ms missing"),
    ("odometry unknown column", lambda d: add_column(d / "odometry.csv", "yaw_rate_rads"),
     "odometry.csv", HEADER, "yaw_rate_rads", "unknown column(s) yaw_rate_rads"),
    ("odometry missing speed", lambda d: drop_column(d / "odometry.csv", "speed_ms"),
     "odometry.csv", HEADER, None, "missing required column(s) speed_ms"),
    ("odometry in km/h", _kmh, "odometry.csv", HEADER, "speed_ms", "looks like km/h"),
    ("odometry wheels without track", lambda d: edit_json(
        d / "drive.json", lambda doc: doc["odometry"].pop("track_m")),
     "drive.json", ("odometry", "odometry"), None, "odometry.track_m (the rear track width"),
    ("odometry.csv without block", lambda d: edit_json(d / "drive.json",
                                                       lambda doc: doc.pop("odometry")),
     "drive.json", None, None, "odometry.csv is present but drive.json has no 'odometry'"),
    ("odometry block missing rate", lambda d: edit_json(
        d / "drive.json", lambda doc: doc["odometry"].pop("rate_hz")),
     "drive.json", ("odometry", "odometry"), None, "missing required key 'rate_hz' in 'odometry'"),
    ("odometry resolution not a number", lambda d: edit_json(
        d / "drive.json", lambda doc: doc["odometry"].update(resolution_ms="1 cm/s")),
     "drive.json", ("odometry", "resolution_ms"), None, "must be a finite number"),
]


def _swarm_edit(edit):
    def corrupt(d):
        def change(doc):
            doc["sensors"].append({"id": "g00", "kind": "gyro", "axis": [0, 0, 1],
                                   "bias_rads": 0.001})
            edit(doc)
        edit_json(d / "swarm_truth.json", change)
    return corrupt


SWARM_CASES = [
    ("gyro with bias_ms2", _swarm_edit(lambda doc: doc["sensors"][-1].update(bias_ms2=0.1)),
     "swarm_truth.json", ("g00", "bias_ms2"), None, "whose bias is 'bias_rads', not 'bias_ms2'"),
    ("accel with bias_rads", _swarm_edit(lambda doc: doc["sensors"][0].update(bias_rads=0.1)),
     "swarm_truth.json", ("a00", "bias_rads"), None, "whose bias is 'bias_ms2', not 'bias_rads'"),
    ("unknown kind", _swarm_edit(lambda doc: doc["sensors"][-1].update(kind="magnetometer")),
     "swarm_truth.json", ("g00", "kind"), None, "expected 'accel' or 'gyro'"),
    ("gyro missing axis", _swarm_edit(lambda doc: doc["sensors"][-1].pop("axis")),
     "swarm_truth.json", ("g00", "id"), None, "missing required key 'axis'"),
    ("gyro id twice", _swarm_edit(lambda doc: doc["sensors"][-1].update(id="a02")),
     "swarm_truth.json", None, None, "must be a unique non-empty name"),
    ("odometer scale not positive", _swarm_edit(lambda doc: doc.update(
        odometry={"scale": -1.0, "delay_s": 0.0})),
     "swarm_truth.json", ("odometry", "scale"), None, "odometry.scale must be positive"),
    ("odometer delay not a number", _swarm_edit(lambda doc: doc.update(
        odometry={"scale": 1.0, "delay_s": "late"})),
     "swarm_truth.json", ("odometry", "delay_s"), None, "odometry.delay_s must be a finite"),
    ("odometer std not an object", _swarm_edit(lambda doc: doc.update(
        odometry={"scale": 1.0, "std": 0.1})),
     "swarm_truth.json", ("odometry", "std"), None, "odometry.std must be a JSON object"),
]


@pytest.mark.parametrize("case", CASES + SWARM_CASES, ids=[c[0] for c in CASES + SWARM_CASES])
def test_bad_input_one_line_exit_2(aided_dir, capsys, case):
    _, corrupt, name, line, column, words = case
    corrupt(aided_dir)
    status = main(["check", str(aided_dir)])
    out, err = capsys.readouterr()
    assert status == 2 and out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    message = err[len("swarmnav check: error: "):]
    assert message.startswith(expected_where(aided_dir, name, line, column) + ":"), message
    if isinstance(column, str):
        assert f"column {column!r}" in message
    assert words in message, message
