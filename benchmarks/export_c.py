"""C export speed: the generated window step against the same step in Python (CasADi), and the
C sliding window's real-time factor on the linear-Gaussian case; and on a vehicle window (the
structured NLP on ``map``, 3 sensors, a simulated plain-road drive): generated code size, build
time, and C step time against the Python step (same NLP, same solver and options); and the
program ``mhe_run`` on a piece of that drive (in motion; 10 s, 1 s for sqp) against the Python
sliding window with IPOPT: its real-time factor and the ratio of the two run times (CPU
times: the machine may be shared). Prints the
machine; JSON to benchmarks/results/export_c.json.

The Gauss-Newton export (``gn``: the structured path) runs on its own drive, 300 s, 12 sensors
at 100 Hz, with the MHE's default window and shift, against the Python Gauss-Newton MHE
(``reconstruct --method mhe``'s solver, without its GPS re-initialisation) in the same run:
real-time factor, run-time ratio and the largest difference in posterior sigmas. ``gn-aiding``
does the same on that drive with one consumer z gyro and the CAN speed (``simulate --gyro z
--gyro-class consumer --odometry``), exported without and with ``--aiding gyro,odometry``.

    python benchmarks/export_c.py [--opt=-O2] [--skip-linear] [--solvers ipopt,sqp,gn,gn-aiding]"""
import argparse
import functools
import json
import os
import platform
import re
import shutil
import subprocess
import tempfile
import time

import numpy as np

from mhe.export.build import build
from mhe.export.functions import step_functions
from mhe.export.generate import Defaults, generate
from mhe.export.load import CStep
from mhe.linear import linear_bundle, linear_case, simulate_linear
from mhe.linear import linear_spec
from mhe.window import build_window

N_STAGES, SHIFT, DT_S, SIGMA_M = 10, 5, 0.1, 0.3
Q = np.array([0.5, 0.2])
REPEAT = 200


def _record(k=600, seed=1):
    case = linear_case(2)
    t, y = simulate_linear(case, k, DT_S, Q, SIGMA_M, np.random.default_rng(seed))
    return case, t, y


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--opt", default="-O2", help="compiler optimisation of the vehicle builds")
    ap.add_argument("--skip-linear", action="store_true")
    ap.add_argument("--solvers", default="ipopt,sqp")
    args = ap.parse_args()
    out = dict(results={})
    if not args.skip_linear:
        out = linear()
    solvers = args.solvers.split(",")
    out["vehicle"] = vehicle(args.opt, [s for s in solvers if s in ("ipopt", "sqp")])
    if "gn" in solvers:
        out["vehicle"]["gn"] = gauss_newton(args.opt)
    if "gn-aiding" in solvers:
        aided = dict(GN_DRIVE, **GN_AIDING_DRIVE)
        out["vehicle"]["gn-aiding"] = {
            label: gauss_newton(args.opt, aided, aiding)
            for label, aiding in (("without", ()), ("gyro,odometry", ("gyro", "odometry")))}
    os.makedirs("benchmarks/results", exist_ok=True)
    with open("benchmarks/results/export_c.json", "w") as f:
        json.dump(out, f, indent=2)


def linear():
    case, t, y = _record()
    win = build_window(linear_spec(case, N_STAGES, n_report=N_STAGES + 1))
    bundle = linear_bundle(case, t, t[:-1], y, SIGMA_M, Q)
    d = Defaults(bundle.cpar, bundle.theta, bundle.sqrt_q, bundle.huber_k, bundle.x_lb,
                 bundle.x_ub, bundle.c_lb, bundle.c_ub)
    machine = dict(platform=platform.platform(), processor=platform.processor(),
                   cpus=os.cpu_count(), python=platform.python_version())
    print("machine:", machine)
    out = dict(machine=machine, window_stages=N_STAGES, shift=SHIFT, case="linear-gaussian",
               results={})
    for solver in ("sqp", "ipopt"):
        fs = step_functions(win, solver, shift=SHIFT)
        folder = tempfile.mkdtemp(prefix=f"export_c_{solver}_")
        gen = generate(win, fs, d, folder)
        tic = time.perf_counter()
        build(gen, opt="-O2")
        t_build = time.perf_counter() - tic
        cs = CStep(folder)
        args = bundle.window(20, N_STAGES)
        args.update(x_prior=np.zeros(4), prior_sqrt_info=np.eye(4), z0=np.zeros(win.spec.nz),
                    lam_x0=np.zeros(win.spec.nz), lam_g0=np.zeros(win.spec.ng))
        tic = time.perf_counter()
        for _ in range(REPEAT):
            fs.step(**args)
        t_py = (time.perf_counter() - tic) / REPEAT
        tic = time.perf_counter()
        for _ in range(REPEAT):
            cs.window_solve(**args)
        t_c = (time.perf_counter() - tic) / REPEAT
        filt = cs.filter(cs.params(x0=np.zeros(4), p0=np.diag([4.0, 4, 1, 1])))
        tic = time.perf_counter()
        for k in range(0, bundle.n_stages - SHIFT + 1, SHIFT):
            filt.step(bundle.data[:, k:k + SHIFT], bundle.dt[k:k + SHIFT])
        t_run = time.perf_counter() - tic
        rtf = (t[-1] - t[0]) / t_run
        r = dict(python_step_s=t_py, c_step_s=t_c, ratio=t_py / t_c, build_s=t_build,
                 c_filter_real_time_factor=rtf, goal_ratio=3.0, goal_real_time_factor=100.0)
        out["results"][solver] = r
        print(f"{solver}: python step {t_py * 1e3:.3f} ms, C step {t_c * 1e3:.3f} ms, "
              f"ratio {t_py / t_c:.1f}x (goal >= 3x); C sliding window {rtf:.0f}x real time "
              f"(goal >= 100x); build {t_build:.1f} s")
    return out


VEH_N, VEH_SHIFT, VEH_REPEAT, VEH_WINDOWS = 20, 10, 2, (0, 140, 280)
RUN_FROM_S = 8.0                   # the program's drive: a piece of the 20-s drive, in motion,
RUN_S = {"ipopt": 10.0, "sqp": 1.0}  # of this length (s; sqp: about 1 s CPU per window)


def _cut(src, dst, t_from, length):
    os.makedirs(dst)
    shutil.copy(os.path.join(src, "drive.json"), os.path.join(dst, "drive.json"))
    for name in ("accel.csv", "gps.csv"):
        with open(os.path.join(src, name)) as f:
            lines = f.read().splitlines()
        head = [ln for ln in lines if ln.startswith("#") or ln.startswith("t_s")]
        rows = [ln for ln in lines[len(head):]
                if t_from - 1e-9 <= float(ln.split(",")[0]) <= t_from + length + 1e-9]
        with open(os.path.join(dst, name), "w") as f:
            f.write("\n".join(head + rows) + "\n")


def program_run(ex, built, drive_dir, swarm, solver):
    """The C program against the Python sliding window (IPOPT) on one drive: real-time factor
    and the run-time ratio (the program's own solve time, without reading and writing)."""
    from mhe.ekf import stage_model
    from mhe.filter import FilterConfig, SlidingWindow
    from mhe.initialise import initialise
    from mhe.problem import ProblemConfig, vehicle_problem
    from swarmnav.io import read_drive
    tic = time.perf_counter()
    proc = subprocess.run([str(built.program), drive_dir, os.path.join(drive_dir, "c.csv")],
                          capture_output=True, text=True, check=True)
    wall = time.perf_counter() - tic
    m = re.search(r"(\d+) windows .* ([\d.]+) s solving \(([\d.]+) s CPU\), ([\d.]+)x real "
                  r"time \(([\d.]+)x on the CPU time\)", proc.stdout)
    windows, c_wall, c_solve = int(m.group(1)), float(m.group(2)), float(m.group(3))
    rtf_wall, rtf = float(m.group(4)), float(m.group(5))
    drive = read_drive(drive_dir)
    problem = vehicle_problem(drive, swarm, ProblemConfig(compile=False,
                                                          window_stages=VEH_N,
                                                          shift=VEH_SHIFT))
    bundle = problem.bundle(drive)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]))
    py = dict(program_wall_s=wall, program_solve_wall_s=c_wall, program_solve_cpu_s=c_solve,
              windows=windows, real_time_factor_cpu=rtf, real_time_factor_wall=rtf_wall,
              goal_real_time_factor=100.0)
    if solver == "ipopt":
        sw = SlidingWindow(ex.window, FilterConfig(shift=VEH_SHIFT, solver="ipopt"),
                           stage_model(problem))
        cpu = time.process_time()
        est = sw.run(bundle, x0, p0)
        py_cpu = time.process_time() - cpu
        py.update(python_solve_s=py_cpu, python_iterations_mean=est.info["iterations_mean"],
                  run_ratio=py_cpu / c_solve)
    print(f"  program ({solver}): {windows} windows of {VEH_N} stages, shift {VEH_SHIFT}, "
          f"{RUN_S[solver]:.0f} s drive: solving {c_solve:.2f} s CPU ({c_wall:.2f} s wall), "
          f"{rtf:.2f}x "
          f"real time on the CPU time ({rtf_wall:.2f}x wall; goal >= 100x)"
          + (f"; Python sliding window {py['python_solve_s']:.2f} s CPU "
             f"({py['python_iterations_mean']:.1f} iterations per window), C "
             f"{py['run_ratio']:.2f}x faster" if solver == "ipopt" else ""))
    return py


def vehicle(opt="-O2", solvers=("sqp", "ipopt")):
    from mhe.arrival import sqrt_information
    from mhe.export.vehicle import export_vehicle
    from mhe.initialise import initialise
    from mhe.problem import ProblemConfig, vehicle_problem
    from models.sim import SimConfig, simulate
    from swarmnav.io import write_drive
    drive = simulate(SimConfig(scenario="plain", duration_s=20, n_sensors=3, seed=1))
    problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig(compile=False))
    bundle = problem.bundle(drive)
    keep = np.ones(len(drive.gps), bool)
    root = tempfile.mkdtemp(prefix="export_c_drive_")
    write_drive(drive, os.path.join(root, "full"))
    for solver in solvers:
        _cut(os.path.join(root, "full"), os.path.join(root, f"run_{solver}"), RUN_FROM_S,
             RUN_S[solver])
    res = {}
    for solver in solvers:
        folder = tempfile.mkdtemp(prefix=f"export_c_vehicle_{solver}_")
        ex = export_vehicle(problem, bundle, folder, VEH_N, VEH_SHIFT, solver, drive=drive)
        size = os.path.getsize(os.path.join(folder, "mhe_casadi.c"))
        tic = time.perf_counter()
        built = build(ex.generated, opt=opt)
        t_build = time.perf_counter() - tic
        cs = CStep(folder)
        win = ex.window
        t_py = t_c = 0.0
        err = 0.0
        for k0 in VEH_WINDOWS:
            x0, p0 = initialise(problem, drive, float(bundle.t_nodes[k0]), keep)
            args = bundle.window(k0, VEH_N)
            args.update(x_prior=x0, prior_sqrt_info=sqrt_information(p0),
                        z0=win.pack(np.tile(x0, (VEH_N + 1, 1)), np.zeros((VEH_N, win.spec.nw))),
                        lam_x0=np.zeros(win.spec.nz), lam_g0=np.zeros(win.spec.ng))
            for _ in range(VEH_REPEAT):      # CPU time of this process (C runs in it)
                tic = time.process_time()
                ref = ex.functions.step(**args)
                t_py += time.process_time() - tic
                tic = time.process_time()
                o, _ = cs.window_solve(**args)
                t_c += time.process_time() - tic
            err = max(err, float(np.abs(o["x_nodes"] - np.array(ref["x_nodes"])).max()))
        n = VEH_REPEAT * len(VEH_WINDOWS)
        r = dict(window_stages=VEH_N, nz=win.spec.nz, ng=win.spec.ng, casadi_c_bytes=size,
                 build_s=t_build, build_opt=opt, python_step_s=t_py / n, c_step_s=t_c / n,
                 ratio=t_py / t_c, goal_ratio=3.0, max_abs_diff=err, **ex.seconds)
        print(f"vehicle {solver}: N={VEH_N} nz={win.spec.nz}: mhe_casadi.c {size / 1e6:.2f} MB, "
              f"generate {ex.seconds['generate_s']:.1f} s, build {t_build:.1f} s ({opt}); "
              f"python step {t_py / n * 1e3:.1f} ms, C step {t_c / n * 1e3:.1f} ms, ratio "
              f"{t_py / t_c:.2f}x (goal >= 3x); max |C - Python| {err:.1e}")
        r["program"] = program_run(ex, built, os.path.join(root, f"run_{solver}"),
                                   drive.swarm_truth, solver)
        res[solver] = r
    return res


GN_DRIVE = dict(scenario="plain", duration_s=300.0, n_sensors=12, seed=1)
GN_AIDING_DRIVE = dict(gyro="z", gyro_class="consumer", odometry=True)


@functools.lru_cache(maxsize=None)
def _gn_drive(items: tuple):
    """The simulated drive of ``dict(items)`` written to a temporary folder: ``(root, swarm)``
    (one simulation for the runs without and with the aiding channels)."""
    from models.sim import SimConfig, simulate
    from swarmnav.io import write_drive
    root = tempfile.mkdtemp(prefix="export_c_gn_")
    sim = simulate(SimConfig(**dict(items)))
    write_drive(sim, os.path.join(root, "drive"))
    return root, sim.swarm_truth


def gauss_newton(opt="-O2", drive_config=GN_DRIVE, aiding=()):
    """The gn program against the Python Gauss-Newton MHE on a 300-s, 12-sensor, 100-Hz drive
    (CPU times of each; the default window and shift of ProblemConfig), with the aiding
    channels ``aiding``."""
    from _machine import machine
    from mhe.ekf import stage_model
    from mhe.export.vehicle import export_vehicle
    from mhe.filter import FilterConfig, SlidingWindow, SpecOnly
    from mhe.initialise import initialise
    from mhe.problem import ProblemConfig, vehicle_problem
    from swarmnav.io import read_drive
    root, swarm = _gn_drive(tuple(sorted(drive_config.items())))
    drive = read_drive(os.path.join(root, "drive"))      # what the program reads
    cfg = ProblemConfig(compile=False, aiding=tuple(aiding))
    problem = vehicle_problem(drive, swarm, cfg)
    bundle = problem.bundle(drive)
    n, shift = cfg.window_stages, cfg.shift
    folder = os.path.join(root, "export_" + ("_".join(aiding) or "swarm"))
    tic = time.perf_counter()
    ex = export_vehicle(problem, bundle, folder, n, shift, "gn", drive=drive)
    t_gen = time.perf_counter() - tic
    tic = time.perf_counter()
    built = build(ex.generated, opt=opt)
    t_build = time.perf_counter() - tic
    with open(os.path.join(root, "drive", "drive.json")) as f:
        o = json.load(f)["origin"]
    states = os.path.join(folder, "states.csv")
    proc = subprocess.run([str(built.program), os.path.join(root, "drive"),
                           os.path.join(folder, "c.csv"), "--origin",
                           f"{o['lat_deg']!r},{o['lon_deg']!r},{o['alt_m']!r}",
                           "--states", states], capture_output=True, text=True, check=True)
    m = re.search(r"(\d+) windows .* ([\d.]+) s solving \(([\d.]+) s CPU\), ([\d.]+)x real "
                  r"time \(([\d.]+)x on the CPU time\)", proc.stdout)
    c_wall, c_cpu = float(m.group(2)), float(m.group(3))
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]))
    sw = SlidingWindow(SpecOnly(problem.spec(n)), FilterConfig(shift=shift), stage_model(problem))
    cpu = time.process_time()
    est = sw.run(bundle, x0, p0)
    py_cpu = time.process_time() - cpu
    nx = problem.model.nx
    a = np.loadtxt(states, delimiter=",", skiprows=1)
    diff = float(np.max(np.abs(a[:, 1:1 + nx] - est.x) / np.sqrt(est.var)))
    span = float(bundle.t_nodes[-1] - bundle.t_nodes[0])
    r = dict(drive=drive_config, aiding=list(aiding), window_stages=n, shift=shift,
             nodes=int(bundle.t_nodes.size), windows=int(m.group(1)), generate_s=t_gen,
             build_s=t_build, build_opt=opt,
             program_solve_cpu_s=c_cpu, program_solve_wall_s=c_wall,
             real_time_factor_cpu=span / c_cpu, real_time_factor_wall=span / c_wall,
             python_solve_cpu_s=py_cpu, python_real_time_factor_cpu=span / py_cpu,
             run_ratio=py_cpu / c_cpu, max_diff_sigma=diff, goal_real_time_factor=50.0,
             goal_diff_sigma=1e-8, machine=machine(),
             python_failed_windows=int(est.info["failed"]))
    print(f"vehicle gn{' --aiding ' + ','.join(aiding) if aiding else ''}: {span:.0f} s, "
          f"{drive_config['n_sensors']} sensors, window {n}, shift "
          f"{shift}, {r['windows']} windows: program {c_cpu:.2f} s CPU ({c_wall:.2f} s wall), "
          f"{r['real_time_factor_cpu']:.1f}x real time on the CPU time "
          f"({r['real_time_factor_wall']:.1f}x wall; goal >= 50x); Python Gauss-Newton "
          f"{py_cpu:.2f} s CPU ({r['python_real_time_factor_cpu']:.1f}x), C "
          f"{r['run_ratio']:.2f}x faster; max |C - Python| {diff:.1e} sigma (goal <= 1e-8); "
          f"build {t_build:.1f} s")
    print("machine:", r["machine"])
    return r


if __name__ == "__main__":
    main()
