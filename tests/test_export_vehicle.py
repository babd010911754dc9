"""The C export of the vehicle window (the structured NLP on ``map``, not expanded): the
generated window solve reproduces the same NLP solved by CasADi in Python, for both solvers, on
several windows of a short simulated drive; the generated code stays small.

Both variants are compiled once per session at -O0 into pytest's cache folder (rebuilt only when
the problem's hash changes). Skipped without gcc/make."""
import shutil

import numpy as np
import pytest

from mhe.arrival import sqrt_information
from mhe.export.build import build
from mhe.export.load import CStep
from mhe.export.vehicle import export_vehicle
from mhe.initialise import initialise
from mhe.problem import ProblemConfig, vehicle_problem
from models.sim import SimConfig, simulate

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None,
                                reason="needs gcc and make")

ATOL_C_PY = 1e-8          # scaled variables, m, m/s: C step vs Python step (the figure)
ATOL_SQP_IPOPT = 1e-5     # m, m/s: the sqp and IPOPT optima of one window (independent solvers)
MAX_C_BYTES = 8e6         # the expanded build made 32 MB; the map build emits stages once
PRIMAL_TOL, DUAL_TOL = 1e-8, 1e-5   # KKT of the returned point (scaled units)
N_STAGES, SHIFT = 10, 5
WINDOWS = (0, 600, 1400)  # first stage of each checked window (100 Hz nodes)
SQP_WINDOWS = (0, 1400)   # sqpmethod + qrqp takes ~20 iterations of ~0.1 s from a cold start


@pytest.fixture(scope="module")
def drive_problem():
    drive = simulate(SimConfig(scenario="plain", duration_s=20, n_sensors=3, seed=1))
    problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig(compile=False))
    return drive, problem, problem.bundle(drive)


@pytest.fixture(scope="module", params=["sqp", "ipopt"])
def exported(request, drive_problem):
    drive, problem, bundle = drive_problem
    out = request.config.cache.mkdir(f"export_vehicle_{request.param}")
    ex = export_vehicle(problem, bundle, out, N_STAGES, SHIFT, request.param)
    build(ex.generated, opt="-O0")
    return ex, CStep(out)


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


def test_exported_nlp_is_the_window_nlp(exported, solved):
    """The exported solver solves the window's own NLP: the window's IPOPT reaches the same
    optimum from the same start (sqp: an independent solver on the same problem)."""
    ex, _ = exported
    for args, ref, _ in solved:
        np.testing.assert_allclose(np.array(ref["x_nodes"]),
                                   np.array(ex.window.step(**args)["x_nodes"]),
                                   atol=ATOL_SQP_IPOPT, rtol=0)


def test_the_comparison_can_fail(exported, solved, drive_problem):
    """Another window's data moves the C solution by far more than the tolerance."""
    ex, cstep = exported
    args, ref, _ = solved[0]
    other = dict(args, data=ex.bundle.window(WINDOWS[1], N_STAGES)["data"])
    out, _ = cstep.window_solve(**other)
    assert np.abs(out["x_nodes"] - np.array(ref["x_nodes"])).max() > 1e3 * ATOL_C_PY


def test_unchanged_vehicle_problem_is_not_rebuilt(exported):
    ex, _ = exported
    assert not build(ex.generated, opt="-O0").rebuilt
