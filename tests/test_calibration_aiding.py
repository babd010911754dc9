"""Gyro axes and the odometer in the known-motion calibration: their estimates against the
simulator's truth within their sigmas, the std against the bound, constraints on them
honoured, ``swarm.json`` carrying them, and bad constraints naming them refused (exit 2)."""
import numpy as np
import pytest

from calibration import calibrate
from calibration.constraints import ConstraintSet, Fix, Odometer, RigidBoard
from calibration.parameters import axis_error_in_chart
from models.sim.simulator import SimConfig, simulate
from swarmnav.cli import main
from swarmnav.io import read_swarm, write_drive

SEEDS = (3, 4)               # simulated drives (the calibration scenario, 60 s each)
DURATION_S = 60.0
Z_MAX = 4.0                  # |error| / std allowed for any one parameter
Z_RMS_MAX = 1.6              # RMS of error / std over every gyro and odometer parameter
Z_RMS_MIN = 0.5              # ... and the std not absurdly pessimistic either
STD_CRB_RATIO = (0.8, 1.25)  # std (residual noise) against the bound (class noise)
FIXED_SIGMA = 1e-9           # the std of a fixed parameter (rounding only)
BOUND_TOL = 1e-7             # a bounded odometer scale against its bound
AXIS_TOL_RAD = 1e-7          # a fixed axis against its value
BAD_EXIT = 2


def _drive(seed, odometry=True):
    return simulate(SimConfig(scenario="calibration", duration_s=DURATION_S, seed=seed,
                              gyro="xyz", gyro_class="consumer", odometry=odometry))


@pytest.fixture(scope="module")
def solved():
    out = []
    for seed in SEEDS:
        drive = _drive(seed)
        out.append((drive, calibrate(drive, mode="known")))
    return out


def _z(drive, result):
    """Normalised errors of every gyro parameter and of the odometer's scale and delay."""
    z = []
    for g in result.usable("gyro"):
        t = drive.swarm_truth.by_id(g.id)
        ax = axis_error_in_chart(g.axis, t.axis)
        z += [(t.bias_ms2 - g.bias_ms2) / g.std["bias_rads"], (t.scale - g.scale) / g.std["scale"],
              *(ax / g.std["axis_rad"])]
    o, to = result.odometer, drive.swarm_truth.odometry
    z += [(to["scale"] - o.scale) / o.std["scale"], (to["delay_s"] - o.delay_s) / o.std["delay_s"]]
    return np.array(z)


def test_gyros_and_odometer_within_their_sigmas(solved):
    z = np.concatenate([_z(d, r) for d, r in solved])
    assert len(z) == len(SEEDS) * (3 * 4 + 2)
    assert np.all(np.abs(z) < Z_MAX), z
    assert Z_RMS_MIN < np.sqrt(np.mean(z ** 2)) < Z_RMS_MAX, z


def test_gyro_std_consistent_with_bound(solved):
    for drive, result in solved:
        gyros = result.usable("gyro")
        assert [g.id for g in gyros] == drive.gyro.sensor_ids
        for g in gyros:
            ratios = [g.std["bias_rads"] / g.crb["bias_rads"], g.std["scale"] / g.crb["scale"],
                      *(np.asarray(g.std["axis_rad"]) / np.asarray(g.crb["axis_rad"]))]
            assert np.all((STD_CRB_RATIO[0] < np.array(ratios))
                          & (np.array(ratios) < STD_CRB_RATIO[1])), (g.id, ratios)
            assert np.all(np.isnan(g.position))


def test_constraints_reach_gyros_and_odometer():
    drive = _drive(SEEDS[0])
    truth = drive.swarm_truth
    k_true = truth.odometry["scale"]
    lo = k_true + 0.005                       # a range the truth is outside of: held at lo
    z_axis = truth.by_id("g02").axis
    cs = ConstraintSet((Fix("z gyro", ("g02",), axis=tuple(z_axis)),
                        Odometer("tyres", scale=(lo, lo + 0.01), delay_s=0.04)))
    res = calibrate(drive, _config(cs), mode="known")
    assert res.success, res.message
    g = res.by_id("g02")
    assert np.allclose(g.axis, z_axis / np.linalg.norm(z_axis), atol=AXIS_TOL_RAD)
    assert np.all(np.asarray(g.std["axis_rad"]) < FIXED_SIGMA)
    assert abs(res.odometer.scale - lo) < BOUND_TOL
    assert res.odometer.std["scale"] < FIXED_SIGMA
    assert res.odometer.delay_s == pytest.approx(0.04, abs=BOUND_TOL)
    assert res.odometer.std["delay_s"] < FIXED_SIGMA


def test_gyro_board_turns_with_its_rotation():
    """Three gyros on one board with known axes: the estimated axes stay mutually orthogonal
    (the board's rotation carries them)."""
    drive = _drive(SEEDS[1], odometry=False)
    cs = ConstraintSet((RigidBoard("imu", ("g00", "g01", "g02"), ((0, 0, 0),) * 3,
                                   tuple(map(tuple, np.eye(3)))),))
    res = calibrate(drive, _config(cs), mode="known")
    assert res.success, res.message
    axes = np.array([res.by_id(i).axis for i in ("g00", "g01", "g02")])
    assert np.allclose(axes @ axes.T, np.eye(3), atol=AXIS_TOL_RAD)
    assert res.odometer is None


def _config(cs):
    from calibration import CalibrationConfig
    return CalibrationConfig(constraints=cs)


# --- the command line -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def drive_dir(tmp_path_factory):
    path = tmp_path_factory.mktemp("aiding") / "drive"
    write_drive(_drive(SEEDS[0]), path)
    return path


def test_swarm_json_has_gyros_and_odometer(drive_dir, tmp_path):
    out = tmp_path / "swarm.json"
    assert main(["calibrate", str(drive_dir), "--out", str(out), "--mode", "known"]) == 0
    sw = read_swarm(out)
    gyros = sw.of_kind("gyro").sensors
    assert [g.id for g in gyros] == ["g00", "g01", "g02"]
    for g in gyros:
        assert set(g.std) == {"axis_rad", "bias_rads", "scale"} and set(g.crb) == set(g.std)
        assert np.all(np.isnan(g.position_m))
    assert set(sw.odometry) == {"scale", "delay_s", "std", "crb"}
    assert set(sw.odometry["std"]) == {"scale", "delay_s"}
    assert len(sw.of_kind("accel").sensors) == 12


@pytest.mark.parametrize("text, line, message", [
    ('[[fix]]\nsensors = ["g09"]\naxis = [0, 0, 1]\n', 1, "unknown sensor id(s) g09"),
    ('[[odometer]]\nname = "tyres"\nscale = [0.99, 1.0, 1.01]\n', 3,
     "'scale' must be a number (fixed) or [low, high]"),
    ('[[odometer]]\ndelay_s = "40 ms"\n', 2, "'delay_s' must be a number (fixed) or [low, high]"),
    ('[[odometer]]\nscale = [1.02, 0.98]\n', 1, "scale range is empty"),
    ('[[bounds]]\nsensors = ["g00"]\nbias_ms2 = [-0.1, 0.1]\n', 1, "give bias_rads"),
    ('[[fix]]\nsensors = ["g00"]\npz_m = 0.4\n', 1, "gyro g00 has no position"),
    ('[[fix]]\nsensors = ["a00"]\nbias_rads = 0.0\n', 1, "bias_rads is a gyro's"),
    ('[[bounds]]\nsensors = ["g01"]\nbias_rads = [0.1]\n', 3, "'bias_rads' must be [low, high]"),
])
def test_bad_aiding_constraints_refused(drive_dir, tmp_path, capsys, text, line, message):
    cfile = tmp_path / "bad.toml"
    cfile.write_text(text)
    out = tmp_path / "swarm.json"
    code = main(["calibrate", str(drive_dir), "--out", str(out), "--constraints", str(cfile)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == BAD_EXIT
    assert len(err) == 1 and f"{cfile}:{line}:" in err[0] and message in err[0], err
    assert not out.exists()


def test_odometer_constraint_needs_an_odometer(tmp_path, capsys):
    path = tmp_path / "drive"
    write_drive(_drive(SEEDS[1], odometry=False), path)
    cfile = tmp_path / "odo.toml"
    cfile.write_text('[[odometer]]\nname = "tyres"\nscale = [0.98, 1.02]\n')
    out = tmp_path / "swarm.json"
    code = main(["calibrate", str(path), "--out", str(out), "--constraints", str(cfile)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == BAD_EXIT
    assert len(err) == 1 and f"{cfile}:1:" in err[0] and "no odometer" in err[0], err
    assert not out.exists()
