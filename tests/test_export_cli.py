"""``swarmnav export-c``: writes the generated folder (sources, build files, README with the
API) for a swarm and a drive; bad arguments give one line and exit 2."""
import pytest

from mhe.synthetic import SyntheticDrive, synthesise
from swarmnav.cli import main
from swarmnav.io import write_drive, write_swarm

EXPECTED = ("mhe.h", "mhe.c", "mhe_casadi.c", "mhe_casadi.h", "mhe_config.h", "mhe_run.c",
            "Makefile", "CMakeLists.txt", "README.md", "problem.sha256")


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    root = tmp_path_factory.mktemp("export_cli")
    drive = synthesise(SyntheticDrive(duration_s=3.0, n_sensors=3, seed=4))
    write_drive(drive, root / "drive")
    write_swarm(drive.swarm_truth, root / "swarm.json")
    return root


def _run(capsys, *argv):
    code = main(["export-c", *map(str, argv)])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_export_writes_the_folder(rig, capsys):
    out = rig / "c_sqp"
    code, stdout, err = _run(capsys, "--swarm", rig / "swarm.json", "--drive", rig / "drive",
                             "--out", out, "--window", 4, "--shift", 2)
    assert code == 0, err
    for name in EXPECTED:
        assert (out / name).is_file(), name
    readme = (out / "README.md").read_text()
    assert "mhe_create" in readme and "make" in readme and "mhe_run" in readme
    assert "mhe_run:" in (out / "Makefile").read_text()
    assert "add_executable(mhe_run" in (out / "CMakeLists.txt").read_text()
    config = (out / "mhe_config.h").read_text()
    assert "#define MHE_N 4" in config and "#define MHE_SHIFT 2" in config
    assert '#define MHE_SOLVER "sqp"' in config
    assert "#define MHE_RUN_SENSOR_IDS" in config
    assert "-> " + str(out) in stdout


@pytest.mark.parametrize("extra, needle", [
    (("--window", 5, "--shift", 2), "multiple of shift"),
    (("--window", 4, "--shift", 0), "shift"),
    (("--solver", "cplex"), "invalid choice"),
])
def test_bad_arguments_exit_2(rig, capsys, extra, needle):
    with pytest.raises(SystemExit) as exc:   # argparse choices exit by itself
        raise SystemExit(main(["export-c", "--swarm", str(rig / "swarm.json"), "--drive",
                               str(rig / "drive"), "--out", str(rig / "bad"),
                               *map(str, extra)]))
    assert exc.value.code == 2
    assert needle in capsys.readouterr().err
    assert not (rig / "bad" / "mhe_casadi.c").exists()


def test_missing_drive_is_refused(rig, capsys):
    code, _, err = _run(capsys, "--swarm", rig / "swarm.json", "--drive", rig / "nowhere",
                        "--out", rig / "c_none")
    assert code == 2 and "nowhere" in err


def test_export_gn_writes_the_kalman_pass(rig, capsys):
    """``--solver gn``: the folder holds the Kalman pass source of the Python package, and its
    build files compile and link it with a BLAS."""
    from mhe import kalman_c
    out = rig / "c_gn"
    code, _, err = _run(capsys, "--swarm", rig / "swarm.json", "--drive", rig / "drive",
                        "--out", out, "--window", 4, "--shift", 2, "--solver", "gn")
    assert code == 0, err
    assert (out / "mhe_kalman_pass.c").read_text() == kalman_c.SOURCE.lstrip()
    config = (out / "mhe_config.h").read_text()
    assert '#define MHE_SOLVER "gn"' in config and "#define MHE_GAUSS_NEWTON 1" in config
    assert "mhe_kalman_pass.o" in (out / "Makefile").read_text()
    assert "BLAS_LIBS" in (out / "CMakeLists.txt").read_text()


@pytest.mark.parametrize("extra, where, needle", [
    (("--aiding", "gyro"), "gyro.csv", "--aiding gyro"),
    (("--aiding", "odometry"), "odometry.csv", "--aiding odometry"),
    (("--aiding", "standstill"), "odometry.csv", "CAN speed only"),
    (("--gnss-velocity",), "gps.csv", "--gnss-velocity"),
])
def test_aiding_without_its_data_is_refused(rig, capsys, extra, where, needle):
    """The drive has no gyro.csv, no odometry.csv and no velocities in gps.csv: each option that
    needs one is one line naming the file, exit 2, nothing written."""
    out = rig / "c_aided"
    code, _, err = _run(capsys, "--swarm", rig / "swarm.json", "--drive", rig / "drive",
                        "--out", out, "--window", 4, "--shift", 2, "--solver", "gn", *extra)
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert where in err and needle in err, err
    assert not (out / "mhe_casadi.c").exists()


def test_unknown_aiding_sensor_is_refused(rig, capsys):
    code, _, err = _run(capsys, "--swarm", rig / "swarm.json", "--drive", rig / "drive",
                        "--out", rig / "c_unknown", "--aiding", "gyro,lidar")
    assert code == 2 and "lidar" in err and len(err.strip().splitlines()) == 1
