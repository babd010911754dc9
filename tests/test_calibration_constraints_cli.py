"""``swarmnav calibrate --constraints`` / ``--compare``: the comparison table, and every bad
constraints file is one line naming the file, the line and the constraint, exit 2, nothing
written."""
import json

import numpy as np
import pytest

from swarmnav.cli import main
from swarmnav.io import read_swarm, write_drive
from test_calibration_factory import SynthConfig, synthetic_drive

BAD_EXIT = 2


@pytest.fixture(scope="module")
def drive_dir(tmp_path_factory):
    drive = synthetic_drive(SynthConfig(duration_s=40.0, n_sensors=3, seed=4))
    path = tmp_path_factory.mktemp("cons") / "drive"
    write_drive(drive, path)
    return path, drive


def _toml(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


def _run(drive_path, tmp_path, capsys, *extra):
    out = tmp_path / "swarm.json"
    code = main(["calibrate", str(drive_path), "--out", str(out), *extra])
    cap = capsys.readouterr()
    return code, cap.err.strip().splitlines(), cap.out, out


def test_constraints_file_is_enforced(drive_dir, tmp_path, capsys):
    path, drive = drive_dir
    p0 = drive.swarm_truth.sensors[0].position_m
    cfile = _toml(tmp_path, "cad.toml", f"""name = "cad"
[[fix]]
name = "CAD a00"
sensors = ["a00"]
position_m = [{p0[0]}, {p0[1]}, {p0[2]}]
""")
    code, err, _, out = _run(path, tmp_path, capsys, "--constraints", str(cfile))
    assert code == 0, err
    sw = read_swarm(out)
    assert np.allclose(sw.by_id("a00").position_m, p0, atol=1e-9)
    assert np.all(np.asarray(sw.by_id("a00").std["position_m"]) < 1e-9)


def test_compare_prints_one_table(drive_dir, tmp_path, capsys):
    path, drive = drive_dir
    p0 = drive.swarm_truth.sensors[0].position_m
    a = _toml(tmp_path, "a.toml", f"""name = "cad"
[[fix]]
sensors = ["a00"]
position_m = [{p0[0]}, {p0[1]}, {p0[2]}]
""")
    b = _toml(tmp_path, "b.toml", """name = "lot"
[[common]]
name = "one lot"
sensors = "*"
scale = true
""")
    js = tmp_path / "cmp.json"
    code = main(["calibrate", str(path), "--compare", str(a), str(b), "--out", str(js),
                 "--plot", str(tmp_path / "fig")])
    text = capsys.readouterr().out
    assert code == 0
    head = text.splitlines()[0].split()
    assert head[-3:] == ["none", "cad", "lot"]
    table = json.loads(js.read_text())
    assert table["sets"] == ["none", "cad", "lot"]
    rows = {(r["sensor"], r["parameter"]): r for r in table["rows"]}
    assert len(rows) == 3 * 8                          # 7 parameters + validation, 3 sensors
    px = rows[("a00", "px")]
    assert px["std"][0] > 0 and px["std"][1] < 1e-9    # the fix removes its sigma
    sc = [rows[(s, "scale-1")]["estimate"][2] for s in ("a00", "a01", "a02")]
    assert max(sc) - min(sc) < 1e-7                    # the common scale holds
    assert all(v is not None and v > 0 for v in rows[("a01", "validation_rms")]["estimate"])
    assert (tmp_path / "fig" / "calibration_compare.png").stat().st_size > 0


BAD_FILES = [
    ("unknown sensor", """[[fix]]
name = "cad"
sensors = ["a00"]
scale = 1.0

[[bounds]]
name = "rear shelf"
sensors = ["a07"]
bias_ms2 = [-0.1, 0.1]
""", 6, ["rear shelf", "a07"]),
    ("fix outside its box", """[[bounds]]
name = "van body"
sensors = "*"
position_max_m = [3.5, 1.0, inf]

[[fix]]
name = "CAD a01"
sensors = ["a01"]
position_m = [4.0, 0.0, 1.0]
""", 6, ["CAD a01", "van body", "outside the box"]),
    ("infeasible set", """[[orthogonal]]
name = "triad"
sensors = ["a00", "a01", "a02"]

[[plane]]
name = "flat"
sensors = ["a00", "a01", "a02"]
normal = [0, 0, 1]
""", None, ["infeasible"]),
    ("malformed TOML", """[[fix]]
sensors = ["a00"
scale = 1.0
""", 3, ["not valid TOML"]),              # tomllib's line: where the array fails
    ("unknown key", """[[cone]]
name = "up"
sensors = ["a00"]
direction = [0, 0, 1]
half_angle = 10
""", 5, ["up", "half_angle"]),
    ("unknown kind", """[[glue]]
sensors = ["a00"]
""", 1, ["glue"]),
    ("empty box", """[[bounds]]
name = "bias"
sensors = ["a00"]
bias_ms2 = [0.2, -0.2]
""", 1, ["bias", "empty"]),
    ("wrong type", """[[plane]]
name = "face"
sensors = ["a00"]
normal = [0, 1]
""", 4, ["face", "normal", "3 numbers"]),
]


@pytest.mark.parametrize("label, text, line, words", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_constraints_file(drive_dir, tmp_path, capsys, label, text, line, words):
    path, _ = drive_dir
    cfile = _toml(tmp_path, "bad.toml", text)
    code, err, _, out = _run(path, tmp_path, capsys, "--constraints", str(cfile))
    assert code == BAD_EXIT and len(err) == 1, err
    assert f"{cfile}:" in err[0]
    if line is not None:
        assert f"{cfile}:{line}:" in err[0]
    else:                                      # the line of one of the binding constraints
        assert f"{cfile}:1:" in err[0] or f"{cfile}:5:" in err[0]
    for w in words:
        assert w in err[0]
    assert not out.exists()


def test_compare_refuses_a_bad_file_before_solving(drive_dir, tmp_path, capsys):
    path, _ = drive_dir
    good = _toml(tmp_path, "good.toml", "[[common]]\nsensors = \"*\"\nbias = true\n")
    bad = _toml(tmp_path, "bad.toml", "\n[[fix]]\nname = \"x\"\nsensors = [\"zz\"]\nscale = 1\n")
    code = main(["calibrate", str(path), "--compare", str(good), str(bad)])
    cap = capsys.readouterr()
    assert code == BAD_EXIT and f"{bad}:2:" in cap.err and "zz" in cap.err
    assert cap.out == ""
