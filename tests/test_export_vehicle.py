"""The C export of the vehicle window (the structured NLP on ``map``, not expanded): the
generated window solve reproduces the same NLP solved by CasADi in Python, for both solvers, on
several windows of a short simulated drive; the generated code stays small. The driver program
``mhe_run`` reproduces the Python sliding-window MHE on a drive read from its CSVs, refuses bad
input with one message and a non-zero exit, and runs clean under valgrind.

Both variants are compiled once per session at -O0 into pytest's cache folder (rebuilt only when
the problem's hash changes; two xdist workers take turns on a lock): IPOPT with make, sqp with
cmake where cmake is installed (so both build files are exercised by one compile each).
Skipped without gcc/make."""
import json
import os
import shutil
import subprocess

import numpy as np
import pytest

from mhe import kalman
from mhe.arrival import sqrt_information
from mhe.ekf import stage_model
from mhe.export.build import build
from mhe.export.load import CStep
from mhe.export.vehicle import export_vehicle, export_window
from mhe.filter import FilterConfig, SlidingWindow
from mhe.initialise import initialise
from mhe.problem import ProblemConfig, state_scale, vehicle_problem
from mhe.result import to_trajectory
from mhe.stages import stage_index
from models.sim import SimConfig, simulate
from swarmnav.io import read_drive, write_drive, write_trajectory
from swarmnav.io.trajectory import read_trajectory
from test_io_factories import cut_drive, program_error

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None,
                                reason="needs gcc and make")

ATOL_C_PY = 1e-8          # scaled variables, m, m/s: C step vs Python step (the figure)
ATOL_SQP_IPOPT = 1e-5     # m, m/s: the sqp and IPOPT optima of one window (independent solvers)
EXPORT_VS_GN_SIGMA = 1e-6  # an exported optimum against Gauss-Newton's, in posterior sigmas
GN_TOL_SIGMA, GN_MAX_ITER = 1e-8, 30
MAX_C_BYTES = 8e6         # the expanded build made 32 MB; the map build emits stages once
PRIMAL_TOL, DUAL_TOL = 1e-8, 1e-5   # KKT of the returned point (scaled units)
N_STAGES, SHIFT = 10, 5
WINDOWS = (0, 120, 280)   # first stage of each checked window (20 Hz nodes)
SQP_WINDOWS = (280,)    # sqpmethod + qrqp takes ~20 iterations of ~0.1 s from a cold start
# The program against the Python driver (IPOPT, same NLP, same start, same options): IPOPT
# stops within its tol (1e-6 in scaled units: 10 m positions, 0.1 rad yaw, 0.05 rad/s yaw
# rate), and round-off of the two evaluations (compiled C vs CasADi's virtual machine) moves
# where it stops by up to that much; trajectory.csv writes metres with 5 decimals (5e-6 m).
ATOL_RUN_M = 5e-5          # m: 10 m x 1e-6 = 1e-5, plus two roundings of 5e-6
ATOL_RUN_DEG = 1e-4        # deg: 0.1 rad x 1e-6 = 6e-6 deg, with a margin for the prior chain
ATOL_RUN_RATE = 5e-5       # rad/s, m/s: rates and speed at the same relative level
RTOL_RUN_SIGMA = 1e-4      # the Kalman pass at two solutions that agree to the above
# sqpmethod + qrqp against IPOPT: independent solvers of one NLP (sqp converges to 1e-10, IPOPT
# to 1e-6 scaled; the prior chain carries the difference on)
SQP_FACTOR = 10.0
SHORT_FROM_S, SHORT_S = 10.0, 1.0   # the program's drive: a 1-s piece of the drive, in motion
ONE_S = 0.49     # its first 0.49 s: 50 samples, 10 nodes of 5, 5 fixes, one window; the sqp
                 # variant (slow: qrqp adds one active bound per QP iteration) and valgrind
                 # run on this one


@pytest.fixture(scope="module")
def drive_problem():
    drive = simulate(SimConfig(scenario="plain", duration_s=20, n_sensors=3, seed=1))
    problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig(compile=False))
    return drive, problem, problem.bundle(drive)


def _export(request, drive_problem, solver):
    """The export of one solver, built once per session (sqp with cmake where there is one)."""
    drive, problem, bundle = drive_problem
    out = request.config.cache.mkdir(f"export_vehicle_{solver}")
    ex = export_vehicle(problem, bundle, out, N_STAGES, SHIFT, solver, drive=drive)
    tool = "cmake" if solver == "sqp" and shutil.which("cmake") else "make"
    built = build(ex.generated, opt="-O0", tool=tool)
    return ex, CStep(out, library=built.library), built, tool


@pytest.fixture(scope="module", params=["sqp", "ipopt"])
def exported(request, drive_problem):
    ex, cstep, _, _ = _export(request, drive_problem, request.param)
    return ex, cstep


@pytest.fixture(scope="module", params=["sqp", "ipopt"])
def program(request, drive_problem):
    ex, _, built, tool = _export(request, drive_problem, request.param)
    return request.param, built.program, tool


@pytest.fixture(scope="module")
def ipopt_program(request, drive_problem):
    return _export(request, drive_problem, "ipopt")[2].program


@pytest.fixture(scope="module")
def sqp_program(request, drive_problem):
    return _export(request, drive_problem, "sqp")[2].program


def _window_args(ex, drive, k0):
    """Inputs of one window: the prior from the initialisation at its first node, a cold start
    at that state."""
    win, bundle = ex.window, ex.bundle
    keep = np.ones(len(drive.gps), bool)
    x0, p0 = initialise(ex.problem, drive, float(bundle.t_nodes[k0]), keep)
    args = bundle.window(k0, N_STAGES)
    args.update(x_prior=x0, prior_sqrt_info=sqrt_information(p0),
                z0=win.pack(np.tile(x0, (N_STAGES + 1, 1)), np.zeros((N_STAGES, win.spec.nw))),
                lam_x0=np.zeros(win.spec.nz), lam_g0=np.zeros(win.spec.ng))
    return args


@pytest.fixture(scope="module")
def solved(exported, drive_problem):
    ex, cstep = exported
    drive = drive_problem[0]
    runs = []
    for k0 in (SQP_WINDOWS if ex.functions.solver_name == "sqp" else WINDOWS):
        args = _window_args(ex, drive, k0)
        runs.append((args, ex.functions.step(**args), cstep.window_solve(**args)))
    return runs


def test_generated_code_is_not_expanded(exported):
    ex, _ = exported
    size = (ex.generated.out_dir / "mhe_casadi.c").stat().st_size
    assert size < MAX_C_BYTES, size


def test_c_window_solve_equals_python(solved):
    for args, ref, (out, flag) in solved:
        assert flag == 0
        for name in ("z", "lam_x", "lam_g", "x_nodes", "ws", "kkt"):
            np.testing.assert_allclose(out[name], np.array(ref[name]), atol=ATOL_C_PY, rtol=0,
                                       err_msg=name)
        assert out["kkt"][0, 0] < PRIMAL_TOL and out["kkt"][1, 0] < DUAL_TOL
        # a real solution: moved from the cold start, near the window's GPS
        assert np.abs(out["z"].ravel() - args["z0"]).max() > 1e-3


def test_exported_nlp_is_the_window_nlp(exported, solved, drive_problem):
    """The exported solver solves the window's own least squares: Gauss-Newton on the Kalman
    passes (no NLP, no IPOPT) reaches the same optimum from the same prior; the sqp variant
    also matches the window's IPOPT (an independent solver of the same NLP)."""
    ex, _ = exported
    drive = drive_problem[0]
    model = stage_model(ex.problem)
    scale = state_scale(ex.problem.model)
    windows = SQP_WINDOWS if ex.functions.solver_name == "sqp" else WINDOWS
    for k0, (args, ref, _) in zip(windows, solved, strict=True):
        x0, p0 = initialise(ex.problem, drive, float(ex.bundle.t_nodes[k0]),
                            np.ones(len(drive.gps), bool))          # the prior of _window_args
        np.testing.assert_array_equal(x0, args["x_prior"])
        start = kalman.forward_backward(model, ex.bundle, x0, p0, k0=k0, n=N_STAGES,
                                        smooth=False).x_filt
        ok, steps, res, x_gn, _ = kalman.gauss_newton(
            model, ex.bundle, x0, p0, start, np.zeros((N_STAGES, model.nw)), scale,
            GN_TOL_SIGMA, GN_MAX_ITER, k0=k0, n=N_STAGES)
        assert ok, steps
        diff = (np.array(ref["x_nodes"]).T - x_gn) / np.sqrt(res.var_smooth)
        assert np.abs(diff).max() < EXPORT_VS_GN_SIGMA, np.abs(diff).max()
        if ex.functions.solver_name == "sqp":
            np.testing.assert_allclose(np.array(ref["x_nodes"]),
                                       np.array(ex.window.step(**args)["x_nodes"]),
                                       atol=ATOL_SQP_IPOPT, rtol=0)


def test_the_comparison_can_fail(exported, solved, drive_problem):
    """A prior 0.5 m further east moves the C solution by far more than the tolerance."""
    ex, cstep = exported
    args, ref, _ = solved[0]
    prior = np.array(args["x_prior"], float).copy()
    prior[0] += 0.5
    other = dict(args, x_prior=prior)
    out, _ = cstep.window_solve(**other)
    assert np.abs(out["x_nodes"] - np.array(ref["x_nodes"])).max() > 1e3 * ATOL_C_PY


def test_unchanged_vehicle_problem_is_not_rebuilt(exported):
    ex, _ = exported
    tool = "cmake" if ex.functions.solver_name == "sqp" and shutil.which("cmake") else "make"
    assert not build(ex.generated, opt="-O0", tool=tool).rebuilt


# --- the program ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def drives(drive_problem, tmp_path_factory):
    """The full drive on disk, the program's 1-s piece and its one-window piece."""
    root = tmp_path_factory.mktemp("program")
    write_drive(drive_problem[0], root / "full")
    cut_drive(root / "full", root / "short", SHORT_FROM_S, SHORT_S)
    cut_drive(root / "full", root / "tiny", SHORT_FROM_S, ONE_S)
    return root


def _python_mhe(drives, drive_problem, name):
    """``swarmnav reconstruct --method mhe --mhe-solver ipopt`` of a drive, as the library call
    it makes (the same window length and shift as the export; the uncompiled structured window,
    the NLP the export was generated from, with its noise: the level-road grade's spread the
    exported drive's fixes gave), written as trajectory.csv and read back."""
    drive = read_drive(drives / name)
    problem = vehicle_problem(drive, drive_problem[0].swarm_truth,
                              ProblemConfig(compile=False, window_stages=N_STAGES, shift=SHIFT,
                                            noise=drive_problem[1].config.noise))
    bundle = problem.bundle(drive)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]))
    est = SlidingWindow(export_window(problem, N_STAGES), FilterConfig(shift=SHIFT,
                                                                       solver="ipopt"),
                        stage_model(problem)).run(bundle, x0, p0)
    est.state_names = problem.model.state_names
    used = np.zeros(bundle.t_nodes.size, bool)
    k = stage_index(bundle.t_nodes, drive.gps.t)
    used[k[k >= 0]] = True
    out = drives / f"python_{name}.csv"
    write_trajectory(to_trajectory(est, used), out, drive.origin_deg)
    return read_trajectory(out), est


@pytest.fixture(scope="module")
def python_mhe(drives, drive_problem):
    return {name: _python_mhe(drives, drive_problem, name) for name in ("short", "tiny")}


def _origin_args(folder):
    o = json.loads((folder / "drive.json").read_text())["origin"]
    return ["--origin", f"{o['lat_deg']!r},{o['lon_deg']!r},{o['alt_m']!r}"]


def _run_program(prog, folder, out, wrapper=()):
    return subprocess.run([*wrapper, str(prog), str(folder), str(out), *_origin_args(folder)],
                          capture_output=True, text=True, timeout=600)


def test_program_reproduces_the_python_mhe(program, drives, python_mhe, tmp_path):
    solver, prog, _ = program
    name = "short" if solver == "ipopt" else "tiny"
    ref, est = python_mhe[name]
    out = tmp_path / "trajectory.csv"
    proc = _run_program(prog, drives / name, out)
    assert proc.returncode == 0, proc.stderr
    assert "windows" in proc.stdout and "real time" in proc.stdout
    got = read_trajectory(out)
    f = 1.0 if solver == "ipopt" else SQP_FACTOR
    np.testing.assert_array_equal(got.t, ref.t)
    np.testing.assert_array_equal(got.gps_used, ref.gps_used)
    np.testing.assert_allclose(got.p_n, ref.p_n, atol=f * ATOL_RUN_M, rtol=0)
    np.testing.assert_allclose(np.degrees(got.euler), np.degrees(ref.euler),
                               atol=f * ATOL_RUN_DEG, rtol=0)
    np.testing.assert_allclose(got.speed, ref.speed, atol=f * ATOL_RUN_RATE, rtol=0)
    np.testing.assert_allclose(got.omega_b, ref.omega_b, atol=f * ATOL_RUN_RATE, rtol=0)
    np.testing.assert_allclose(got.sigma_p, ref.sigma_p, rtol=f * RTOL_RUN_SIGMA)
    np.testing.assert_allclose(got.sigma_euler, ref.sigma_euler, rtol=f * RTOL_RUN_SIGMA)
    assert list(got.status == "ok") == list(ref.status == "ok")
    assert est.info["windows"] == int(proc.stdout.split(" windows")[0].split()[-1])
    # a real estimate: the van moved along the road (about 12 m/s)
    assert np.ptp(got.p_n[:, 0]) + np.ptp(got.p_n[:, 1]) > 0.5 * np.ptp(got.t)


def test_the_program_comparison_can_fail(ipopt_program, drives, python_mhe, tmp_path):
    """Another origin moves the positions (and the gravity model) far beyond the tolerance."""
    ref, _ = python_mhe["tiny"]
    o = json.loads((drives / "tiny" / "drive.json").read_text())["origin"]
    out = tmp_path / "moved.csv"
    proc = subprocess.run([str(ipopt_program), str(drives / "tiny"), str(out), "--origin",
                           f"{o['lat_deg'] + 1e-4},{o['lon_deg']},{o['alt_m']}"],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    got = read_trajectory(out)
    assert np.abs(got.p_n - ref.p_n).max() > 100 * ATOL_RUN_M


def _bad(drives, tmp_path, case):
    """A copy of the tiny drive with one defect; the expected file, line and column."""
    d = tmp_path / "bad"
    shutil.copytree(drives / "tiny", d)
    acc, gps = d / "accel.csv", d / "gps.csv"
    if case == "missing accel.csv":
        acc.unlink()
        return d, "accel.csv", None, None
    if case == "missing gps.csv":
        gps.unlink()
        return d, "gps.csv", None, None
    lines = acc.read_text().splitlines()
    head = sum(ln.startswith("#") or ln.startswith("t_s") for ln in lines)
    k = head + 3                                    # the fourth data row
    fields = lines[k].split(",")
    if case == "wrong column count":
        lines[k] = ",".join(fields[:-1])
        col = None
    elif case == "nan":
        fields[2] = "nan"
        lines[k] = ",".join(fields)
        col = lines[head - 1].split(",")[2]
    elif case == "unparsable":
        fields[1] = "1.2.3"
        lines[k] = ",".join(fields)
        col = lines[head - 1].split(",")[1]
    else:
        raise ValueError(case)
    acc.write_text("\n".join(lines) + "\n")
    return d, "accel.csv", k + 1, col


BAD_CASES = ("missing accel.csv", "missing gps.csv", "wrong column count", "nan", "unparsable")


@pytest.mark.parametrize("case", BAD_CASES)
def test_program_refuses_bad_input(sqp_program, drives, tmp_path, case):
    prog = sqp_program
    folder, name, line, col = _bad(drives, tmp_path, case)
    out = tmp_path / "trajectory.csv"
    proc = _run_program(prog, folder, out)
    program_error(proc, name, line, col)
    assert not out.exists() and not (tmp_path / "trajectory.csv.tmp").exists()


VALGRIND = shutil.which("valgrind")


@pytest.mark.skipif(VALGRIND is None, reason="valgrind is not installed")
@pytest.mark.parametrize("case", ("good",) + BAD_CASES)
def test_program_under_valgrind(ipopt_program, sqp_program, drives, tmp_path, case):
    """No memory error and no leak: a good drive (one window, IPOPT: the faster variant, with
    libipopt and MUMPS in the process) and each bad input (sqp)."""
    prog = ipopt_program if case == "good" else sqp_program
    folder = drives / "tiny" if case == "good" else _bad(drives, tmp_path, case)[0]
    out = tmp_path / "trajectory.csv"
    proc = _run_program(prog, folder, out,
                        wrapper=(VALGRIND, "--error-exitcode=99", "--leak-check=full", "-q"))
    assert proc.returncode == (0 if case == "good" else 2), proc.stderr
    assert "ERROR SUMMARY" not in proc.stderr or " 0 errors" in proc.stderr, proc.stderr
    assert out.exists() == (case == "good")


def test_build_files_are_exercised(program):
    """Each build file made its program: the sqp variant's build folder is cmake's, configured
    from the export's CMakeLists.txt (where cmake is installed); the IPOPT program is what the
    export's Makefile makes (``make -q``: nothing left to build)."""
    solver, prog, _ = program
    assert prog.is_file() and os.access(prog, os.X_OK)
    if solver == "sqp" and shutil.which("cmake"):
        cache = prog.parent / "CMakeCache.txt"
        assert cache.is_file(), list(prog.parent.iterdir())
        export_dir = prog.parent.parent
        assert f"CMAKE_HOME_DIRECTORY:INTERNAL={export_dir}" in cache.read_text().splitlines()
        assert (export_dir / "CMakeLists.txt").is_file()
    else:
        assert not (prog.parent / "CMakeCache.txt").exists()
        proc = subprocess.run(["make", "-q", "-C", str(prog.parent), prog.name],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stdout + proc.stderr
