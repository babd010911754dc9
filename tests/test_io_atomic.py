"""Writers never leave a file (or a drive) that looks valid after a failure."""
from __future__ import annotations

import numpy as np
import pytest

from swarmnav import io
from swarmnav.io.atomic import OutputExistsError
from test_io_factories import ORIGIN_DEG, make_drive, make_trajectory


class Interrupted(Exception):
    """Stands for whatever stops a run half-way (a bug, a full disk, Ctrl-C)."""


def leftovers(directory) -> list[str]:
    return sorted(p.name for p in directory.iterdir())


def test_atomic_output_interrupted_leaves_nothing(tmp_path):
    target = tmp_path / "metrics.json"
    with pytest.raises(Interrupted):
        with io.atomic_output(target) as fh:
            fh.write('{"half": ')
            raise Interrupted
    assert leftovers(tmp_path) == []


def test_atomic_output_interrupted_keeps_the_old_file(tmp_path):
    target = tmp_path / "gps.csv"
    target.write_text("old content\n")
    with pytest.raises(KeyboardInterrupt):
        with io.atomic_output(target) as fh:
            fh.write("new")
            raise KeyboardInterrupt
    assert target.read_text() == "old content\n"
    assert leftovers(tmp_path) == ["gps.csv"]


def test_atomic_output_replaces_on_success(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with io.atomic_output(target) as fh:
        fh.write("new")
    assert target.read_text() == "new" and leftovers(tmp_path) == ["a.txt"]


def test_gps_writer_failing_keeps_the_old_file(tmp_path):
    good = make_drive(seed=1, duration_s=2.0, full=False).gps
    io.write_gps_csv(good, tmp_path / "gps.csv", ORIGIN_DEG)
    before = (tmp_path / "gps.csv").read_text()
    bad = make_drive(seed=2, duration_s=2.0, full=False).gps
    bad.sigma_v = bad.sigma_v[:3]
    with pytest.raises(ValueError):
        io.write_gps_csv(bad, tmp_path / "gps.csv", ORIGIN_DEG)
    assert (tmp_path / "gps.csv").read_text() == before
    assert leftovers(tmp_path) == ["gps.csv"]


def test_table_writer_refuses_a_header_only_file(tmp_path):
    with pytest.raises(ValueError, match="no rows"):
        io.write_table(tmp_path / "gps.csv", ["t_s"], np.zeros((0, 1)), "%.6f")
    assert leftovers(tmp_path) == []


def test_drive_writer_leaves_out_empty_parts(tmp_path):
    drive = make_drive(seed=5, duration_s=2.0, full=False)
    drive.gps = drive.gps.slice(drive.gps.t < 0)
    io.write_drive(drive, tmp_path / "d")
    assert leftovers(tmp_path / "d") == ["accel.csv", "drive.json"]


def test_trajectory_writer_rejects_inconsistent_record(tmp_path):
    traj = make_trajectory(np.random.default_rng(1), n=50)
    traj.speed = traj.speed[:-1]                      # inconsistent record: the writer fails
    with pytest.raises(ValueError):
        io.write_trajectory(traj, tmp_path / "trajectory.csv", ORIGIN_DEG)
    assert leftovers(tmp_path) == []


def test_drive_writer_failing_half_way_leaves_no_drive(tmp_path):
    drive = make_drive(seed=2, duration_s=3.0)
    drive.truth.f_b = drive.truth.f_b[:-5]            # fails after accel/gps/reference are written
    with pytest.raises(ValueError):
        io.write_drive(drive, tmp_path / "d")
    assert leftovers(tmp_path) == []


def test_drive_writer_refuses_an_existing_drive(tmp_path):
    drive = make_drive(seed=3, duration_s=2.0, full=False)
    io.write_drive(drive, tmp_path / "d")
    before = (tmp_path / "d" / "accel.csv").read_text()
    with pytest.raises(OutputExistsError, match="exists already"):
        io.write_drive(make_drive(seed=4, duration_s=2.0, full=False), tmp_path / "d")
    assert (tmp_path / "d" / "accel.csv").read_text() == before


def test_drive_writer_overwrites_a_drive_when_asked(tmp_path):
    io.write_drive(make_drive(seed=3, duration_s=2.0), tmp_path / "d")
    new = make_drive(seed=4, duration_s=2.0, full=False)
    io.write_drive(new, tmp_path / "d", overwrite=True)
    assert leftovers(tmp_path) == ["d"]
    assert leftovers(tmp_path / "d") == ["accel.csv", "drive.json", "gps.csv"]   # old parts gone
    np.testing.assert_allclose(io.read_drive(tmp_path / "d").accel, new.accel, atol=1e-7)


def test_drive_writer_failing_overwrite_keeps_the_old_drive(tmp_path):
    io.write_drive(make_drive(seed=3, duration_s=2.0), tmp_path / "d")
    before = (tmp_path / "d" / "truth.csv").read_text()
    bad = make_drive(seed=4, duration_s=2.0)
    bad.truth.t = bad.truth.t[:-1]
    with pytest.raises(ValueError):
        io.write_drive(bad, tmp_path / "d", overwrite=True)
    assert (tmp_path / "d" / "truth.csv").read_text() == before
    assert leftovers(tmp_path) == ["d"]


def test_drive_writer_never_replaces_a_foreign_directory(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "thesis.tex").write_text("precious")
    with pytest.raises(OutputExistsError, match="does not look like"):
        io.write_drive(make_drive(seed=3, duration_s=2.0), tmp_path / "d", overwrite=True)
    assert (tmp_path / "d" / "thesis.tex").read_text() == "precious"


def test_drive_writer_fills_an_empty_directory(tmp_path):
    (tmp_path / "d").mkdir()
    io.write_drive(make_drive(seed=3, duration_s=2.0, full=False), tmp_path / "d")
    assert "drive.json" in leftovers(tmp_path / "d")


def test_drive_writer_extra_json_in_the_same_step(tmp_path):
    drive = make_drive(seed=6, duration_s=2.0, full=False)
    io.write_drive(drive, tmp_path / "d", extra_json={"report.json": {"n": np.int64(3)}})
    assert io.read_json(tmp_path / "d" / "report.json")[0] == {"n": 3}
    with pytest.raises(ValueError, match="plain file name"):
        io.write_drive(drive, tmp_path / "e", extra_json={"drive.json": {}})
    assert leftovers(tmp_path) == ["d"]
