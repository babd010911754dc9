"""Every kind of bad input gives one line naming the file, line and column, and exit status 2.

Each case corrupts one file of a valid drive the way real files go wrong, runs ``swarmnav
check`` on it (``swarmnav.cli.main``, and for two cases the real ``python -m swarmnav`` in a
subprocess) and checks the message.
"""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarmnav import io
from swarmnav.cli import main
from swarmnav.errors import InputError
from test_io_factories import GRAVITY_MS2, make_accel, make_drive, random_axes

N_SENSORS = 12
HEADER = 1          # line of the header in the files write_drive writes (no comments)


def row_line(k: int) -> int:
    """File line of data row k (0-based) as written by write_drive."""
    return HEADER + 1 + k


@pytest.fixture
def drive_dir(tmp_path) -> Path:
    drive = make_drive(seed=5, sensors=N_SENSORS, duration_s=5.0)
    return io.write_drive(drive, tmp_path / "drive")


# --- text surgery ----------------------------------------------------------------------------
def lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


def put(path: Path, rows: list[str], final_newline: bool = True) -> None:
    path.write_text("\n".join(rows) + ("\n" if final_newline else ""))


def set_cell(path: Path, line: int, column: str, value: str) -> None:
    rows = lines(path)
    j = rows[0].split(",").index(column)
    cells = rows[line - 1].split(",")
    cells[j] = value
    rows[line - 1] = ",".join(cells)
    put(path, rows)


def cell(path: Path, line: int, column: str) -> str:
    rows = lines(path)
    return rows[line - 1].split(",")[rows[0].split(",").index(column)]


def drop_column(path: Path, column: str) -> None:
    rows = [r.split(",") for r in lines(path)]
    j = rows[0].index(column)
    put(path, [",".join(r[:j] + r[j + 1:]) for r in rows])


def add_column(path: Path, column: str, value: str = "1.0") -> None:
    rows = lines(path)
    put(path, [rows[0] + "," + column] + [r + "," + value for r in rows[1:]])


def edit_json(path: Path, edit) -> None:
    doc = json.loads(path.read_text())
    edit(doc)
    io.write_json(doc, path)


# --- the cases: (id, corrupt(drive_dir), file, line, column, words in the message) -----------
def _dup_time(d):
    f = d / "accel.csv"
    set_cell(f, row_line(9), "t_s", cell(f, row_line(8), "t_s"))


def _back_time(d):
    f = d / "gps.csv"
    set_cell(f, row_line(4), "t_s", cell(f, row_line(2), "t_s"))


def _truncate(d):
    rows = lines(d / "accel.csv")
    rows[-1] = rows[-1][: len(rows[-1]) // 2].rsplit(",", 1)[0]
    put(d / "accel.csv", rows, final_newline=False)


def _in_g(d):
    table = io.read_table(d / "accel.csv", extra="ignore")
    data = table.data.copy()
    data[:, 1:] /= GRAVITY_MS2
    io.write_table(d / "accel.csv", table.columns, data, ["%.6f"] + ["%.9g"] * N_SENSORS)


def _no_comma(d):
    rows = lines(d / "drive.json")
    assert rows[1].endswith('"swarmnav.drive/1",')
    rows[1] = rows[1][:-1]
    put(d / "drive.json", rows)


def _blank_line(d):
    rows = lines(d / "gps.csv")
    rows.insert(row_line(3) - 1, "")
    put(d / "gps.csv", rows)


def _version(d):
    edit_json(d / "drive.json", lambda doc: doc.update(format="swarmnav.drive/2"))


def _swarm_version(d):
    edit_json(d / "swarm_truth.json", lambda doc: doc.update(format="swarmnav.swarm/9"))


def _no_rate(d):
    edit_json(d / "drive.json", lambda doc: doc["accel"].pop("rate_hz"))


def _no_sensors(d):
    edit_json(d / "drive.json", lambda doc: doc["accel"].pop("sensors"))


def _axis(d):
    edit_json(d / "swarm_truth.json", lambda doc: doc["sensors"][2].update(axis=[1.0, 1.0, 0.0]))


def _rejected(d):
    edit_json(d / "swarm_truth.json", lambda doc: doc["sensors"][1].update(status="rejected"))


def _status(d):
    edit_json(d / "swarm_truth.json", lambda doc: doc["sensors"][1].update(status="maybe"))


CASES = [
    ("accel time duplicated", _dup_time, "accel.csv", row_line(9), "t_s", "duplicated time"),
    ("gps time goes back", _back_time, "gps.csv", row_line(4), "t_s", "strictly increasing"),
    ("accel NaN", lambda d: set_cell(d / "accel.csv", row_line(6), "a03", "nan"),
     "accel.csv", row_line(6), "a03", "not a finite number"),
    ("reference inf", lambda d: set_cell(d / "reference.csv", row_line(3), "fy_ms2", "-inf"),
     "reference.csv", row_line(3), "fy_ms2", "not a finite number"),
    ("truth decimal comma", lambda d: set_cell(d / "truth.csv", row_line(20), "yaw_deg", "12,5"),
     "truth.csv", row_line(20), None, "expected 16 fields as in the header, found 17"),
    ("truth non-numeric", lambda d: set_cell(d / "truth.csv", row_line(30), "wz_rads", "fast"),
     "truth.csv", row_line(30), "wz_rads", "'fast' is not a number"),
    ("gps non-numeric", lambda d: set_cell(d / "gps.csv", row_line(5), "alt_m", "12.0m"),
     "gps.csv", row_line(5), "alt_m", "'12.0m' is not a number"),
    ("accel empty cell", lambda d: set_cell(d / "accel.csv", row_line(2), "a11", ""),
     "accel.csv", row_line(2), "a11", "empty cell"),
    ("gps missing column", lambda d: drop_column(d / "gps.csv", "sigma_v_m"),
     "gps.csv", HEADER, None, "missing required column(s) sigma_v_m"),
    ("gps unknown column", lambda d: add_column(d / "gps.csv", "hdop"),
     "gps.csv", HEADER, "hdop", "unknown column(s) hdop"),
    ("gps velocity incomplete", lambda d: drop_column(d / "gps.csv", "vu_ms"),
     "gps.csv", HEADER, "ve_ms", "vu_ms missing"),
    ("reference missing column", lambda d: drop_column(d / "reference.csv", "wz_rads"),
     "reference.csv", HEADER, None, "missing required column(s) wz_rads"),
    ("accel unknown sensor", lambda d: add_column(d / "accel.csv", "a99"),
     "accel.csv", HEADER, "a99", "a99 are not sensors of drive.json"),
    ("accel missing sensor", lambda d: drop_column(d / "accel.csv", "a04"),
     "accel.csv", HEADER, None, "sensor(s) a04 of drive.json have no column"),
    ("accel missing time", lambda d: drop_column(d / "accel.csv", "t_s"),
     "accel.csv", HEADER, None, "missing required column(s) t_s"),
    ("accel empty file", lambda d: (d / "accel.csv").write_text(""),
     "accel.csv", None, None, "the file is empty"),
    ("gps header only", lambda d: put(d / "gps.csv", lines(d / "gps.csv")[:1]),
     "gps.csv", HEADER, None, "no data rows"),
    ("truth comments only", lambda d: (d / "truth.csv").write_text("# nothing\n"),
     "truth.csv", 1, None, "only comments"),
    ("accel truncated last line", _truncate, "accel.csv", None, None, "truncated last line"),
    ("gps blank line", _blank_line, "gps.csv", row_line(3), None, "blank line"),
    ("accel in g", _in_g, "accel.csv", HEADER, "?", "look like they are in g"),
    ("drive.json unknown version", _version, "drive.json", 2, None, "unknown format version"),
    ("swarm_truth unknown version", _swarm_version, "swarm_truth.json", 2, None,
     "unknown format version"),
    ("drive.json malformed", _no_comma, "drive.json", 3, 3, "malformed JSON"),
    ("drive.json empty", lambda d: (d / "drive.json").write_text("  \n"),
     "drive.json", None, None, "empty"),
    ("drive.json missing rate", _no_rate, "drive.json", 9, None,
     "missing required key 'rate_hz' in 'accel'"),
    ("drive.json missing sensors", _no_sensors, "drive.json", 9, None,
     "missing required key 'sensors' in 'accel'"),
    ("drive.json missing", lambda d: (d / "drive.json").unlink(), "drive.json", None, None,
     "no such file"),
    ("accel.csv missing", lambda d: (d / "accel.csv").unlink(), "accel.csv", None, None,
     "a drive needs accel.csv"),
    ("swarm axis not unit", _axis, "swarm_truth.json", ("a02", "axis"), None,
     "expected a unit vector"),
    ("swarm rejected without reason", _rejected, "swarm_truth.json", ("a01", "status"), None,
     "without a 'reason'"),
    ("swarm bad status", _status, "swarm_truth.json", ("a01", "status"), None,
     "expected 'ok' or 'rejected'"),
    ("drive.json NaN", lambda d: put(d / "drive.json", [r.replace('"rate_hz": 100.0', '"rate_hz": NaN')
                                                        for r in lines(d / "drive.json")]),
     "drive.json", 10, 16, "NaN is not valid JSON"),
    ("drive.json duplicate sensor", lambda d: edit_json(d / "drive.json", lambda doc:
     doc["accel"]["sensors"].append("a03")), "drive.json", ("accel", "sensors"), None,
     "'a03' appear(s) more than once"),
    ("drive.json not an object", lambda d: (d / "drive.json").write_text("[1, 2]\n"),
     "drive.json", None, None, "must be a JSON object"),
    ("swarm missing axis", lambda d: edit_json(d / "swarm_truth.json", lambda doc:
     doc["sensors"][3].pop("axis")), "swarm_truth.json", ("a03", "id"), None,
     "missing required key 'axis' in 'sensors[3] (a03)'"),
    ("drive.json rate not a number", lambda d: edit_json(d / "drive.json", lambda doc:
     doc["accel"].update(rate_hz="100")), "drive.json", ("accel", "rate_hz"), None,
     "must be a finite number"),
    ("drive.json bias walk not positive", lambda d: edit_json(d / "drive.json", lambda doc:
     doc["accel"].update(bias_walk_ms2_rts=0.0)), "drive.json", ("accel", "bias_walk_ms2_rts"),
     None, "accel.bias_walk_ms2_rts must be positive"),
]


def json_line(path: Path, anchor: str, key: str) -> int:
    """The line of ``"key"`` after the line that holds ``anchor`` (a sensor id, an object)."""
    rows = lines(path)
    first = next(i for i, r in enumerate(rows) if f'"{anchor}"' in r)
    return next(i for i, r in enumerate(rows) if i >= first and f'"{key}"' in r) + 1


def expected_where(d: Path, name: str, line, column) -> str:
    if isinstance(line, tuple):
        line = json_line(d / name, *line)
    where = str(d / name)
    if line is not None:
        where += f":{line}"
    if isinstance(column, int):
        where += f":{column}"
    return where


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_one_line_exit_2(drive_dir, capsys, case):
    _, corrupt, name, line, column, words = case
    corrupt(drive_dir)
    status = main(["check", str(drive_dir)])
    out, err = capsys.readouterr()
    assert status == 2
    assert out == ""
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("swarmnav check: error: ")
    message = err[len("swarmnav check: error: "):]
    assert message.startswith(expected_where(drive_dir, name, line, column) + ":"), message
    if isinstance(column, str) and column != "?":
        assert f"column {column!r}" in message
    if column == "?":
        assert "column 'a" in message
    if line is None and "truncated" in words:
        assert f":{len(lines(drive_dir / name))}:" in message
    assert words in message


SUBPROCESS_CASES = ("accel NaN", "drive.json malformed")


@pytest.mark.parametrize("case", [c for c in CASES if c[0] in SUBPROCESS_CASES],
                         ids=SUBPROCESS_CASES)
def test_bad_input_through_python_m(drive_dir, case):
    _, corrupt, name, line, column, words = case
    corrupt(drive_dir)
    run = subprocess.run([sys.executable, "-m", "swarmnav", "check", str(drive_dir)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert run.stdout == ""
    assert run.stderr.count("\n") == 1 and "Traceback" not in run.stderr
    assert expected_where(drive_dir, name, line, column) in run.stderr
    assert words in run.stderr


def test_input_error_carries_line_and_column(drive_dir):
    set_cell(drive_dir / "gps.csv", row_line(7), "lat_deg", "north")
    with pytest.raises(InputError) as info:
        io.read_gps_csv(drive_dir / "gps.csv")
    assert (info.value.path.name, info.value.line, info.value.column) == \
        ("gps.csv", row_line(7), "lat_deg")


def test_comment_lines_before_header_are_fine(drive_dir):
    for name in ("accel.csv", "gps.csv", "reference.csv", "truth.csv"):
        f = drive_dir / name
        f.write_text("# written by hand\n#\n" + f.read_text())
    assert main(["check", str(drive_dir)]) == 0


def test_error_lines_count_the_comments(drive_dir):
    f = drive_dir / "accel.csv"
    set_cell(f, row_line(4), "a00", "inf")
    f.write_text("# one\n# two\n" + f.read_text())
    with pytest.raises(InputError) as info:
        io.read_drive(drive_dir)
    assert (info.value.line, info.value.column) == (row_line(4) + 2, "a00")


# --- the g-units rule -------------------------------------------------------------------------
G_RULE_SEEDS = range(300)


def test_g_rule_quiet_on_random_swarms_in_ms2():
    """12 random axes in m/s^2 never look like g (300 seeded swarms)."""
    for seed in G_RULE_SEEDS:
        rng = np.random.default_rng(seed)
        accel = make_accel(rng, 400, random_axes(rng, 12))
        assert not io.looks_like_g(accel)[0], seed


def test_g_rule_fires_on_random_swarms_in_g():
    for seed in G_RULE_SEEDS:
        rng = np.random.default_rng(seed)
        accel = make_accel(rng, 400, random_axes(rng, 12)) / GRAVITY_MS2
        assert io.looks_like_g(accel)[0], seed


def test_g_rule_on_the_real_triad(comma2k19_segment):
    """The comma2k19 phone accelerometer (m/s^2, ~1 min of highway) passes; in g it fails."""
    frd = np.load(comma2k19_segment / "processed_log" / "IMU" / "accelerometer" / "value")
    flu = frd * [1, -1, -1]
    assert not io.looks_like_g(flu)[0]
    assert io.looks_like_g(flu / GRAVITY_MS2)[0]
