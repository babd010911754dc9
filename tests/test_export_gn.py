"""The structured C export (``--solver gn``): the program ``mhe_run`` runs the sliding-window
Gauss-Newton MHE of :class:`mhe.filter.SlidingWindow` (``solver="gauss-newton"``) and gives its
states to 1e-8 posterior sigmas on a simulated drive read from its CSVs; another prior moves
them far beyond that; bad input gives one message and exit 2; the Makefile and the
CMakeLists.txt both build it. Compiled once per session into pytest's cache folder (make at
-O2; cmake where installed). Skipped without gcc/make."""
import json
import shutil
import subprocess

import numpy as np
import pytest

from mhe.ekf import stage_model
from mhe.export.build import build
from mhe.export.vehicle import export_vehicle
from mhe.filter import FilterConfig, SlidingWindow, SpecOnly
from mhe.initialise import initialise
from mhe.problem import ProblemConfig, vehicle_problem
from models.sim import SimConfig, simulate
from swarmnav.io import read_drive, write_drive

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None,
                                reason="needs gcc and make")

N_STAGES, SHIFT = 10, 5          # 0.5-s windows of 20-Hz nodes
TOL_SIGMA = 1e-8                 # program vs Python, in the Python pass's posterior sigmas
RTOL_VAR = 1e-8                  # their marginal variances, relative
PERTURB_M = 1e-3                 # a prior 1 mm further east: far beyond TOL_SIGMA


@pytest.fixture(scope="module")
def drive_dir(tmp_path_factory):
    drive = simulate(SimConfig(scenario="plain", duration_s=12, n_sensors=3, seed=1))
    root = tmp_path_factory.mktemp("gn")
    write_drive(drive, root / "drive")
    return root / "drive", drive.swarm_truth


def _problem(folder, swarm):
    drive = read_drive(folder)
    return drive, vehicle_problem(drive, swarm, ProblemConfig(compile=False,
                                                              window_stages=N_STAGES,
                                                              shift=SHIFT))


@pytest.fixture(scope="module", params=["make", "cmake"])
def program(request, drive_dir):
    if request.param == "cmake" and shutil.which("cmake") is None:
        pytest.skip("cmake is not installed")
    drive, problem = _problem(*drive_dir)
    out = request.config.cache.mkdir(f"export_gn_{request.param}")
    ex = export_vehicle(problem, problem.bundle(drive), out, N_STAGES, SHIFT, "gn",
                        drive=drive)
    return build(ex.generated, tool=request.param).program


@pytest.fixture(scope="module")
def python_gn(drive_dir):
    """The Python Gauss-Newton MHE of the drive (the same window and shift)."""
    drive, problem = _problem(*drive_dir)
    bundle = problem.bundle(drive)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]))
    est = SlidingWindow(SpecOnly(problem.spec(N_STAGES)),
                        FilterConfig(shift=SHIFT, solver="gauss-newton"),
                        stage_model(problem)).run(bundle, x0, p0)
    return est, problem.model.nx


def _run(prog, folder, out, *extra):
    o = json.loads((folder / "drive.json").read_text())["origin"]
    return subprocess.run([str(prog), str(folder), str(out), "--origin",
                           f"{o['lat_deg']!r},{o['lon_deg']!r},{o['alt_m']!r}", *extra],
                          capture_output=True, text=True, timeout=300)


def _states(path, nx):
    a = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    return a[:, 0], a[:, 1:1 + nx], a[:, 1 + nx:]


def test_program_reproduces_the_python_gauss_newton_mhe(program, drive_dir, python_gn,
                                                        tmp_path):
    est, nx = python_gn
    proc = _run(program, drive_dir[0], tmp_path / "t.csv", "--states", tmp_path / "s.csv")
    assert proc.returncode == 0, proc.stderr
    assert "gn solver" in proc.stdout
    assert f"{est.info['windows']} windows (0 retried, 0 predicted)" in proc.stdout
    t, x, var = _states(tmp_path / "s.csv", nx)
    np.testing.assert_array_equal(t, est.t)
    err = np.abs(x - est.x) / np.sqrt(est.var)
    assert err.max() < TOL_SIGMA, (err.max(), np.unravel_index(err.argmax(), err.shape))
    np.testing.assert_allclose(var, est.var, rtol=RTOL_VAR, atol=0)
    # a real estimate: the van moved along the road
    assert np.ptp(x[:, 0]) + np.ptp(x[:, 1]) > 0.5 * np.ptp(t)


def test_the_comparison_can_fail(program, drive_dir, python_gn, tmp_path):
    """The Python MHE from a prior 1 mm further east is beyond the tolerance of the program."""
    est, nx = python_gn
    drive, problem = _problem(*drive_dir)
    bundle = problem.bundle(drive)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]))
    x0[problem.model.index("e")[0]] += PERTURB_M
    moved = SlidingWindow(SpecOnly(problem.spec(N_STAGES)),
                          FilterConfig(shift=SHIFT, solver="gauss-newton"),
                          stage_model(problem)).run(bundle, x0, p0)
    proc = _run(program, drive_dir[0], tmp_path / "t.csv", "--states", tmp_path / "s.csv")
    assert proc.returncode == 0, proc.stderr
    _, x, _ = _states(tmp_path / "s.csv", nx)
    assert (np.abs(x - moved.x) / np.sqrt(est.var)).max() > 1e3 * TOL_SIGMA


@pytest.mark.parametrize("case", ("missing gps.csv", "nan", "short"))
def test_program_refuses_bad_input(program, drive_dir, tmp_path, case):
    folder = tmp_path / "bad"
    shutil.copytree(drive_dir[0], folder)
    acc = folder / "accel.csv"
    lines = acc.read_text().splitlines()
    head = sum(ln.startswith("#") or ln.startswith("t_s") for ln in lines)
    if case == "missing gps.csv":
        (folder / "gps.csv").unlink()
        where = "gps.csv"
    elif case == "nan":
        fields = lines[head + 3].split(",")
        fields[1] = "nan"
        lines[head + 3] = ",".join(fields)
        acc.write_text("\n".join(lines) + "\n")
        where = f"accel.csv:{head + 4}:"
    else:                           # fewer blocks of samples than the window's stages
        acc.write_text("\n".join(lines[:head + 20]) + "\n")
        where = "stages, fewer than the window's"
    out = tmp_path / "t.csv"
    proc = _run(program, folder, out, "--states", tmp_path / "s.csv")
    assert proc.returncode == 2, proc.stderr
    msg = proc.stderr.strip()
    assert "\n" not in msg and msg.startswith("mhe_run: error: ") and where in msg, msg
    assert not out.exists() and not (tmp_path / "s.csv").exists()


def test_build_files_are_exercised(program):
    """Each build file made the program: make's in the export folder, cmake's in build/."""
    in_build = program.parent.name == "build"
    assert (program.parent / "CMakeCache.txt").is_file() == in_build
    if not in_build:
        proc = subprocess.run(["make", "-q", "-C", str(program.parent), program.name],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr
