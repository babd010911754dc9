"""Reconstruction speed: the MHE's and the smoother's real-time factors, iteration counts, time
against the window length and against the drive length, and where the time goes.

Simulated plain-road drives (12 x adxl355 at 100 Hz, RTK GPS at 10 Hz, seed 1, one GPS outage
in the middle), the swarm's true calibration, ``ProblemConfig()`` defaults (nodes at 20 Hz
with the accelerometer samples averaged to them, windows of 100 stages shifted by 50). Every figure is from this one run
(one process; the Kalman passes use one BLAS thread), with wall and CPU time side by side: the
CPU time of the process is the steadier figure when other jobs share the machine (the load
averages are recorded).

* ``mhe``: the Gauss-Newton MHE over a whole drive (``--mhe-duration``), standstill start
  included; real-time factor = drive duration / solve time; also with
  ``FilterConfig.gn_acceptable=None`` (``strict``: near-converged windows failed, retried and
  predicted).
* ``ipopt``: the IPOPT window (the Function the C export takes) over the last 15 s of a 30-s
  drive, while moving (``--no-ipopt`` skips it).
* ``window_length``: the Gauss-Newton MHE with windows of 50, 100 and 200 stages (shift half
  the window) on the same drive.
* ``drive_length``: the full-horizon smoother, initialised from the MHE pass, on drives of 60,
  150, 300 and 600 s; a straight-line fit of its time against the drive length (it must grow
  linearly: the residual and the per-minute times show it).
* ``profile``: cProfile (CPU time) of the MHE and of the smoother on a 60-s drive, the top
  functions by own time.

    python benchmarks/reconstruction_speed.py                 # about 5 minutes here
    python benchmarks/reconstruction_speed.py --quick         # shorter drives, a smoke run

Writes benchmarks/results/reconstruction_speed.json. The issue's targets: the MHE at least 20x
real time on one core, the smoother on a 10-minute drive in at most 10 s.
"""
from __future__ import annotations

import argparse
import cProfile
import json
import logging
import os
import pstats
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import save  # noqa: E402

from mhe.ekf import stage_model  # noqa: E402
from mhe.filter import FilterConfig, SlidingWindow, SpecOnly  # noqa: E402
from mhe.initialise import initialise  # noqa: E402
from mhe.kalman import forward_backward  # noqa: E402
from mhe.problem import ProblemConfig, vehicle_problem  # noqa: E402
from mhe.reconstruct import outage_mask, window_solver  # noqa: E402
from mhe.smoother import smooth_full  # noqa: E402
from models.sim import SimConfig, simulate  # noqa: E402

TARGETS = {"mhe_realtime_factor_min": 20.0, "smoother_600s_max_s": 10.0}
SEED = 1
STRICT = None   # FilterConfig.gn_acceptable of the second MHE run: near-converged windows fail


def _setup(duration: float, seed: int = SEED, config: ProblemConfig = ProblemConfig()):
    """A simulated drive set up for reconstruction: (drive, problem, bundle, x0, p0)."""
    drive = simulate(SimConfig(scenario="plain", duration_s=duration, n_sensors=12,
                               accel="adxl355", gps="rtk", seed=seed))
    problem = vehicle_problem(drive, drive.swarm_truth, config)
    outage = (duration / 2, min(60.0, duration / 4))
    keep = outage_mask(drive.gps.t, [outage])
    bundle = problem.bundle(drive, keep)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]), keep)
    return drive, problem, bundle, x0, p0


def _timed(fn):
    """``(result, wall_s, cpu_s)`` of ``fn()``."""
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def _mhe(problem, bundle, x0, p0, n=None, shift=None, solver="gauss-newton", acceptable=...):
    n = problem.config.window_stages if n is None else n
    shift = problem.config.shift if shift is None else shift
    win = window_solver(problem, n) if solver == "ipopt" else SpecOnly(problem.spec(n))
    kw = {} if acceptable is ... else {"gn_acceptable": acceptable}   # ...: the default
    sw = SlidingWindow(win, FilterConfig(shift=shift, solver=solver, **kw), stage_model(problem))
    return sw.run(bundle, x0, p0)


def _mhe_row(est, duration, wall, cpu):
    info = est.info
    return {"duration_s": duration, "wall_s": wall, "cpu_s": cpu,
            "realtime_factor_wall": duration / wall, "realtime_factor_cpu": duration / cpu,
            "windows": info["windows"], "failed": info["failed"],
            "acceptable": sum(w.status == "Solved_To_Acceptable_Level" for w in est.windows),
            "iterations_mean": info["iterations_mean"], "iterations_max": info["iterations_max"],
            "window_stages": info["window_stages"], "shift": info["shift"],
            "ms_per_window_iteration": 1e3 * cpu / max(1, sum(w.iterations
                                                                for w in est.windows))}


def mhe_speed(duration: float) -> dict:
    """The Gauss-Newton MHE over a whole drive."""
    _, problem, bundle, x0, p0 = _setup(duration)
    _mhe(problem, bundle, x0, p0)                       # warm-up: builds, compiles, caches
    est, wall, cpu = _timed(lambda: _mhe(problem, bundle, x0, p0))
    row = _mhe_row(est, float(bundle.t_nodes[-1] - bundle.t_nodes[0]), wall, cpu)
    print("mhe", json.dumps(row), flush=True)
    # near-converged windows failed and predicted instead (gn_acceptable=None, an option)
    est, wall, cpu = _timed(lambda: _mhe(problem, bundle, x0, p0, acceptable=STRICT))
    row["strict"] = _mhe_row(est, row["duration_s"], wall, cpu)
    row["strict"]["gn_acceptable"] = STRICT
    print("mhe strict", json.dumps(row["strict"]), flush=True)
    return row


def ipopt_speed() -> dict:
    """The IPOPT window over the last 15 s of a 30-s drive (moving), from the EKF's estimate."""
    _, problem, bundle, x0, p0 = _setup(30.0)
    k0 = 1500
    m, p = forward_backward(stage_model(problem), bundle, x0, p0, n=k0, smooth=False,
                            cov_at=k0).at
    sub = replace(bundle, t_nodes=bundle.t_nodes[k0:], data=bundle.data[:, k0:],
                  counts=bundle.counts[:, k0:])
    _, build_wall, _ = _timed(lambda: window_solver(problem))
    est, wall, cpu = _timed(lambda: _mhe(problem, sub, m, p, solver="ipopt"))
    row = _mhe_row(est, float(sub.t_nodes[-1] - sub.t_nodes[0]), wall, cpu)
    row["build_s"] = build_wall
    print("ipopt", json.dumps(row), flush=True)
    return row


def window_length(duration: float, lengths=(50, 100, 200)) -> list:
    """The Gauss-Newton MHE's time against the window length (shift half the window)."""
    _, problem, bundle, x0, p0 = _setup(duration)
    rows = []
    for n in lengths:
        _mhe(problem, bundle, x0, p0, n, n // 2)         # warm-up (the mapped linearisation)
        est, wall, cpu = _timed(lambda: _mhe(problem, bundle, x0, p0, n, n // 2))
        row = _mhe_row(est, float(bundle.t_nodes[-1] - bundle.t_nodes[0]), wall, cpu)
        rows.append(row)
        print("window", json.dumps(row), flush=True)
    return rows


def drive_length(durations) -> dict:
    """The smoother's time against the drive length (initialised from the MHE pass)."""
    rows = []
    for duration in durations:
        _, problem, bundle, x0, p0 = _setup(duration)
        mhe, mhe_wall, mhe_cpu = _timed(lambda: _mhe(problem, bundle, x0, p0))
        sm, wall, cpu = _timed(lambda: smooth_full(problem, bundle, x0, p0, mhe))
        its = sm.info["iterations"]
        row = {"duration_s": duration, "stages": bundle.n_stages, "smoother_wall_s": wall,
               "smoother_cpu_s": cpu, "iterations": its, "steps": sm.info["steps"],
               "converged": bool(sm.success), "s_per_drive_minute": wall / (duration / 60),
               "us_per_stage_iteration": 1e6 * cpu / (bundle.n_stages * max(1, its)),
               "mhe_wall_s": mhe_wall, "mhe_cpu_s": mhe_cpu,
               "mhe_plus_smoother_wall_s": mhe_wall + wall}
        rows.append(row)
        print("smoother", json.dumps({k: v for k, v in row.items() if k != "steps"}),
              flush=True)
    d = np.array([r["duration_s"] for r in rows])
    linear = {}
    for clock in ("cpu", "wall"):       # CPU time: the steadier figure on a shared machine
        t = np.array([r[f"smoother_{clock}_s"] for r in rows])
        slope, intercept = np.polyfit(d, t, 1)
        fit = slope * d + intercept
        linear[clock] = {"slope_s_per_drive_s": float(slope), "intercept_s": float(intercept),
                         "max_relative_residual": float(np.max(np.abs(t - fit) / t)),
                         "per_minute_ratio_longest_to_shortest": float(
                             (t[-1] / d[-1]) / (t[0] / d[0]))}
    print("linear fit", json.dumps(linear), flush=True)
    return {"rows": rows, "linear_fit": linear}


def _top(prof: cProfile.Profile, n: int = 12) -> list:
    st = pstats.Stats(prof)
    total = sum(v[2] for v in st.stats.values())
    rows = sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:n]
    return [{"function": f"{Path(f).name}:{line}({name})", "calls": int(v[1]),
             "own_s": float(v[2]), "cumulative_s": float(v[3]),
             "own_share": float(v[2] / total)} for (f, line, name), v in rows]


def profile(duration: float) -> dict:
    """cProfile (CPU time) of the MHE and of the smoother on one drive."""
    _, problem, bundle, x0, p0 = _setup(duration)
    _mhe(problem, bundle, x0, p0)                       # warm-up
    out = {}
    prof = cProfile.Profile(time.process_time)
    mhe = prof.runcall(_mhe, problem, bundle, x0, p0)
    out["mhe"] = _top(prof)
    prof = cProfile.Profile(time.process_time)
    prof.runcall(smooth_full, problem, bundle, x0, p0, mhe)
    out["smoother"] = _top(prof)
    for key, rows in out.items():
        print(f"profile {key} (own CPU s, share):")
        for r in rows[:8]:
            print(f"  {r['own_s']:7.3f} {100 * r['own_share']:5.1f}%  {r['calls']:7d}  "
                  f"{r['function']}")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mhe-duration", type=float, default=120.0)
    ap.add_argument("--durations", default="60,150,300,600",
                    help="drive lengths (s) of the smoother's scaling")
    ap.add_argument("--no-ipopt", action="store_true")
    ap.add_argument("--quick", action="store_true", help="short drives (a smoke run)")
    ap.add_argument("--out", default="reconstruction_speed")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    durations = [float(v) for v in args.durations.split(",")]
    mhe_duration = args.mhe_duration
    if args.quick:
        durations, mhe_duration = [20.0, 40.0, 60.0], 30.0
    load = {"start": os.getloadavg()}
    result = {"protocol": {"seed": SEED, "scenario": "plain", "sensors": 12, "accel": "adxl355",
                           "gps": "rtk", "mhe_duration_s": mhe_duration,
                           "durations_s": durations},
              "targets": TARGETS}
    result["mhe"] = mhe_speed(mhe_duration)
    if not args.no_ipopt:
        result["ipopt"] = ipopt_speed()
    result["window_length"] = window_length(min(60.0, mhe_duration))
    result["drive_length"] = drive_length(durations)
    result["profile"] = profile(min(60.0, mhe_duration))
    load["end"] = os.getloadavg()
    result["load_average"] = load
    longest = result["drive_length"]["rows"][-1]
    result["summary"] = {
        "mhe_realtime_factor_wall": result["mhe"]["realtime_factor_wall"],
        "mhe_realtime_factor_cpu": result["mhe"]["realtime_factor_cpu"],
        "mhe_iterations_mean": result["mhe"]["iterations_mean"],
        "smoother_longest_drive_s": longest["duration_s"],
        "smoother_longest_wall_s": longest["smoother_wall_s"],
        "smoother_longest_cpu_s": longest["smoother_cpu_s"],
        "smoother_iterations": longest["iterations"],
        "mhe_target_met": result["mhe"]["realtime_factor_wall"]
        >= TARGETS["mhe_realtime_factor_min"],
        "smoother_target_met": (longest["duration_s"] >= 600
                                and longest["smoother_wall_s"]
                                <= TARGETS["smoother_600s_max_s"])}
    print("summary", json.dumps(result["summary"]), "load average", load, flush=True)
    save(args.out, result)


if __name__ == "__main__":
    main()
