"""The C export with the aiding channels and the road vehicle model: ``swarmnav export-c
--aiding ... --vehicle-model ...`` builds the window of the problem ``reconstruct`` builds, and
its ``mhe_run`` reads ``gyro.csv`` and ``odometry.csv`` into the same stages, so that it gives
the Python MHE's states to 1e-8 posterior sigmas: the Gauss-Newton export with the gyro and the
CAN speed, and with the road model, the rear wheels, the standstills of zero CAN speed and the
fixes' velocities; the IPOPT export with the gyro, the CAN speed and the road model on a 1-s
piece in motion. Bad aiding input gives one line naming the file, line and column and exit 2.
Each export is built once per module at -O0 with its Makefile; the Python MHE runs on the
uncompiled stage Functions (the same ones the export generates; no compile of its own).
Skipped without gcc/make."""
import dataclasses
import json
import shutil
import subprocess

import numpy as np
import pytest

from mhe.ekf import stage_model
from mhe.export.vehicle import export_window
from mhe.filter import FilterConfig, SlidingWindow, SpecOnly
from mhe.initialise import initialise
from mhe.problem import ProblemConfig, vehicle_problem
from models import names
from models.sim import OdometrySpec, SimConfig, simulate
from swarmnav.cli import main
from swarmnav.io import read_drive, read_swarm, write_drive, write_swarm
from test_io_factories import cut_drive, program_error

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None,
                                reason="needs gcc and make")

N_STAGES, SHIFT = 10, 5          # 0.5-s windows of 20-Hz nodes
TOL_SIGMA = 1e-8                 # program vs Python, in the Python pass's posterior sigmas
RTOL_VAR = 1e-8                  # their marginal variances, relative
PIECE_FROM_S, PIECE_S = 9.0, 1.0  # the IPOPT export's drive: a 1-s piece in motion
MOVED_DEG = 5.0                  # the drive moved north by this much (the gyros' Earth rate)
STAND_FROM_S, STAND_S = 3.0, 2.5  # valgrind's: standing throughout (zero CAN speed)
# (aiding, vehicle model, --gnss-velocity) of each Gauss-Newton export
CASES = {"gyro+can": ("gyro,odometry", "kinematic", False),
         "road+wheels+standstill": ("odometry,wheels,standstill", "road", True)}
IPOPT_CASE = ("gyro,odometry", "road", False)     # in motion: the road's initial curvature


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """A 12-s drive that starts standing (zero CAN speed) and drives off: one consumer z gyro,
    the CAN speed with the wheel speeds, fixes with velocities; a 1-s piece of it in motion,
    a 2.5-s piece standing."""
    sim = simulate(SimConfig(scenario="plain", duration_s=12, n_sensors=3, seed=1, gyro="z",
                             gyro_class="consumer", odometry=OdometrySpec(wheels=True),
                             gps_velocity=True))
    root = tmp_path_factory.mktemp("export_aiding")
    write_drive(sim, root / "drive")
    write_swarm(sim.swarm_truth, root / "swarm.json")
    cut_drive(root / "drive", root / "piece", PIECE_FROM_S, PIECE_S)
    cut_drive(root / "drive", root / "stand", STAND_FROM_S, STAND_S)
    return root


def _config(aiding, vehicle_model, gnss_velocity):
    return ProblemConfig(compile=False, window_stages=N_STAGES, shift=SHIFT,
                         aiding=tuple(aiding.split(",")), vehicle_model=vehicle_model,
                         gnss_velocity=gnss_velocity)


def _export(root, name, drive, solver, aiding, vehicle_model, gnss_velocity):
    """``swarmnav export-c`` of the drive, then its Makefile at -O0: the program."""
    out = root / f"c_{name}"
    argv = ["export-c", "--swarm", str(root / "swarm.json"), "--drive", str(root / drive),
            "--out", str(out), "--window", str(N_STAGES), "--shift", str(SHIFT), "--solver",
            solver, "--aiding", aiding, "--vehicle-model", vehicle_model]
    assert main(argv + (["--gnss-velocity"] if gnss_velocity else [])) == 0
    proc = subprocess.run(["make", "-C", str(out), "-j2", "OPT=-O0"], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out / "mhe_run"


@pytest.fixture(scope="module")
def programs(rig):
    """The program of each Gauss-Newton export (:data:`CASES`), by case."""
    return {name: _export(rig, name, "drive", "gn", *case) for name, case in CASES.items()}


def _gn_mhe(folder, swarm, config):
    """The Python Gauss-Newton MHE of a drive: ``(problem, estimate)``."""
    drive = read_drive(folder)
    problem = vehicle_problem(drive, swarm, config)
    bundle = problem.bundle(drive)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]))
    return problem, SlidingWindow(SpecOnly(problem.spec(N_STAGES)),
                                  FilterConfig(shift=SHIFT, solver="gauss-newton"),
                                  stage_model(problem, compile_=False)).run(bundle, x0, p0)


@pytest.fixture(scope="module", params=list(CASES))
def gn_case(request, rig, programs):
    """A Gauss-Newton export's program and the Python Gauss-Newton MHE of the same problem."""
    problem, est = _gn_mhe(rig / "drive", read_swarm(rig / "swarm.json"),
                           _config(*CASES[request.param]))
    return request.param, programs[request.param], problem, est


def _run(prog, folder, out, *extra, wrapper=()):
    o = json.loads((folder / "drive.json").read_text())["origin"]
    return subprocess.run([*wrapper, str(prog), str(folder), str(out), "--origin",
                           f"{o['lat_deg']!r},{o['lon_deg']!r},{o['alt_m']!r}", *map(str, extra)],
                          capture_output=True, text=True, timeout=600)


def _states(path, nx):
    a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return a[:, 0], a[:, 1:1 + nx], a[:, 1 + nx:]


def test_gn_program_reproduces_the_aided_python_mhe(gn_case, rig, tmp_path):
    name, prog, problem, est = gn_case
    nx = problem.model.nx
    proc = _run(prog, rig / "drive", tmp_path / "t.csv", "--states", tmp_path / "s.csv")
    assert proc.returncode == 0, proc.stderr
    assert f"{est.info['windows']} windows (0 retried, 0 predicted)" in proc.stdout
    t, x, var = _states(tmp_path / "s.csv", nx)
    np.testing.assert_array_equal(t, est.t)
    err = np.abs(x - est.x) / np.sqrt(est.var)
    assert err.max() < TOL_SIGMA, (err.max(), problem.model.state_names[err.argmax() % nx])
    np.testing.assert_allclose(var, est.var, rtol=RTOL_VAR, atol=0)
    if problem.standstill is not None:       # the C detector found the Python's standstills
        st = problem.standstill
        total = float(np.sum(np.diff(st.intervals, axis=1)))
        assert len(st.intervals) >= 1
        assert (f"{len(st.intervals)} standstill(s) of {total:.1f} s in all (from the CAN "
                f"speed)") in proc.stdout
    # a real estimate: the van drove off
    assert np.ptp(x[:, 0]) + np.ptp(x[:, 1]) > 5.0


def test_the_aiding_moves_the_estimate(gn_case, rig, tmp_path):
    """The Python MHE without the aiding channels (the same vehicle model) is far beyond the
    tolerance of the aided program, in the states both have."""
    name, prog, problem, est = gn_case
    plain, ref = _gn_mhe(rig / "drive", read_swarm(rig / "swarm.json"),
                         ProblemConfig(compile=False, window_stages=N_STAGES, shift=SHIFT,
                                       vehicle_model=CASES[name][1]))
    proc = _run(prog, rig / "drive", tmp_path / "t.csv", "--states", tmp_path / "s.csv")
    assert proc.returncode == 0, proc.stderr
    _, x, _ = _states(tmp_path / "s.csv", problem.model.nx)
    sn = problem.model.state_names
    common = [i for i, k in enumerate(plain.model.state_names) if k in sn]
    mine = [sn.index(plain.model.state_names[i]) for i in common]
    diff = np.abs(x[:, mine] - ref.x[:, common]) / np.sqrt(est.var[:, mine])
    assert diff.max() > 1e3 * TOL_SIGMA


def test_the_program_takes_the_drives_origin(programs, rig, tmp_path):
    """A drive 5 deg further north, given with --origin: the program's gyro channel sees the
    Earth's rate there, as the Python MHE of that drive does (and not the export drive's)."""
    drive = read_drive(rig / "drive")
    lat, lon, alt = drive.origin_deg
    write_drive(dataclasses.replace(drive, origin_deg=(lat + MOVED_DEG, lon, alt)),
                tmp_path / "north")
    swarm = read_swarm(rig / "swarm.json")
    config = _config(*CASES["gyro+can"])
    problem, est = _gn_mhe(tmp_path / "north", swarm, config)
    proc = _run(programs["gyro+can"], tmp_path / "north", tmp_path / "t.csv", "--states",
                tmp_path / "s.csv")
    assert proc.returncode == 0, proc.stderr
    _, x, _ = _states(tmp_path / "s.csv", est.x.shape[1])
    err = np.abs(x - est.x) / np.sqrt(est.var)
    assert err.max() < TOL_SIGMA, err.max()
    _, home = _gn_mhe(rig / "drive", swarm, config)
    i = problem.model.index(*names.gyro_bias_names(1))[0]
    assert (np.abs(home.x[:, i] - est.x[:, i]) / np.sqrt(est.var[:, i])).max() > 1e3 * TOL_SIGMA


def test_ipopt_program_reproduces_the_aided_python_mhe(rig, tmp_path):
    """The IPOPT export with the gyro, the CAN speed and the road model, against the Python
    sliding window with IPOPT on the same window NLP (one piece in motion, three windows)."""
    prog = _export(rig, "ipopt", "piece", "ipopt", *IPOPT_CASE)
    drive = read_drive(rig / "piece")
    problem = vehicle_problem(drive, read_swarm(rig / "swarm.json"),
                              _config(*IPOPT_CASE))
    bundle = problem.bundle(drive)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]))
    est = SlidingWindow(export_window(problem, N_STAGES),
                        FilterConfig(shift=SHIFT, solver="ipopt"),
                        stage_model(problem, compile_=False)).run(bundle, x0, p0)
    proc = _run(prog, rig / "piece", tmp_path / "t.csv", "--states", tmp_path / "s.csv")
    assert proc.returncode == 0, proc.stderr
    assert "ipopt solver" in proc.stdout
    t, x, var = _states(tmp_path / "s.csv", problem.model.nx)
    np.testing.assert_array_equal(t, est.t)
    err = np.abs(x - est.x) / np.sqrt(est.var)
    assert err.max() < TOL_SIGMA, err.max()
    np.testing.assert_allclose(var, est.var, rtol=RTOL_VAR, atol=0)


def _defect(rig, tmp_path, case):
    """A copy of the drive with one defect in an aiding file: (folder, file, line, column,
    words the message must hold)."""
    d = tmp_path / "bad"
    shutil.copytree(rig / "drive", d)
    name = "gyro.csv" if case.startswith("gyro") else "odometry.csv"
    path = d / name
    if case.endswith("missing"):
        path.unlink()
        return d, name, None, None, ("--aiding gyro" if name == "gyro.csv"
                                     else "--aiding odometry")
    lines = path.read_text().splitlines()
    head = sum(ln.startswith("#") or ln.startswith("t_s") for ln in lines)
    k = head + 3                                    # the fourth data row
    fields = lines[k].split(",")
    columns = lines[head - 1].split(",")
    if case == "gyro nan":
        fields[1] = "nan"
        lines[k] = ",".join(fields)
        line, col, words = k + 1, columns[1], ("not a finite number",)
    elif case == "gyro axis renamed":
        lines[head - 1] = ",".join([columns[0], "g99"] + columns[2:])
        line, col, words = head, columns[1], ("missing from the header",)
    elif case == "odometry unknown column":
        lines[head - 1] += ",yaw_rate_rads"
        lines[head:] = [ln + ",0.0" for ln in lines[head:]]
        line, col, words = head, "yaw_rate_rads", ("unknown column",)
    elif case == "odometry time backwards":
        fields[0] = "0.0"
        lines[k] = ",".join(fields)
        line, col, words = k + 1, "t_s", ("strictly increasing",)
    else:
        raise ValueError(case)
    path.write_text("\n".join(lines) + "\n")
    return d, name, line, col, words


BAD_CASES = ("gyro missing", "odometry missing", "gyro nan", "gyro axis renamed",
             "odometry unknown column", "odometry time backwards")


@pytest.mark.parametrize("case", BAD_CASES)
def test_program_refuses_bad_aiding_input(programs, rig, tmp_path, case):
    folder, name, line, col, words = _defect(rig, tmp_path, case)
    out = tmp_path / "t.csv"
    proc = _run(programs["gyro+can"], folder, out, "--states", tmp_path / "s.csv")
    msg = program_error(proc, name, line, col)
    assert all(w in msg for w in words), msg
    assert not out.exists() and not (tmp_path / "s.csv").exists()


VALGRIND = shutil.which("valgrind")


@pytest.mark.skipif(VALGRIND is None, reason="valgrind is not installed")
@pytest.mark.parametrize("case", ("good", "gyro nan", "odometry missing"))
def test_aided_program_under_valgrind(programs, rig, tmp_path, case):
    """No memory error and no leak in the aiding channels' reading and placing: a standstill
    through the export of the CAN speed's channels (wheels, standstills) and the fixes'
    velocities, and two bad inputs to the gyro's."""
    prog = programs["road+wheels+standstill" if case == "good" else "gyro+can"]
    folder = rig / "stand" if case == "good" else _defect(rig, tmp_path, case)[0]
    proc = _run(prog, folder, tmp_path / "t.csv",
                wrapper=(VALGRIND, "--error-exitcode=99", "--leak-check=full", "-q"))
    assert proc.returncode == (0 if case == "good" else 2), proc.stderr
    assert case != "good" or "1 standstill(s)" in proc.stdout, proc.stdout
    assert (tmp_path / "t.csv").exists() == (case == "good")
