"""Reconstruction benchmark: the seed's Table I protocol, reduced to what runs here in minutes.

Realisations of a simulated plain-road drive (12 x adxl355 at 100 Hz, RTK GPS at 10 Hz, seeds
1..runs) with one GPS outage; for each estimator the max planimetric, altimetric, roll, pitch
and yaw errors during the outage (the Table I figures), mean and standard deviation over the
realisations, the RMS of the normalised errors (error / reported sigma) over the drive and in
the outage, solver statistics and the speed as a ratio to real time (the drive's duration over
the wall time of that estimator, in this process). Estimators:

* ``ekf`` / ``rts``: the EKF on the same model and its RTS smoother (the baseline);
* ``mhe``: the sliding-window MHE (window and shift of ``ProblemConfig``, ``--mhe-solver``);
* ``smoother``: the full-horizon NLP (Gauss-Newton, :mod:`mhe.smoother`) initialised from the
  MHE pass.

``--speed`` adds the timing section: the IPOPT window on a short drive (iterations, real-time
factor), and the smoother's time against the drive length (it must grow linearly).

    python benchmarks/reconstruction.py --runs 5 --duration 300 --outage 120:120 --workers 2
    python benchmarks/reconstruction.py --speed-only

Writes benchmarks/results/reconstruction.json. The issue's targets (5-min outage, 50
realisations, smoothed): mean max planimetric <= 0.32 m, altimetric <= 0.033 m, pitch <=
0.0067 deg, roll <= 0.0034 deg; normalised errors RMS 0.7-1.5; MHE >= 20x real time; smoother
<= 10 s for a 10-minute drive.
"""
from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from mhe.ekf import ekf_rts
from mhe.filter import FilterConfig, SlidingWindow
from mhe.initialise import initialise
from mhe.problem import ProblemConfig, vehicle_problem
from mhe.reconstruct import outage_mask, window_solver
from mhe.ekf import stage_model
from mhe.kalman import forward_backward
from mhe.result import to_trajectory
from mhe.smoother import smooth_full
from models.sim import SimConfig, simulate
from swarmnav import metrics

TARGETS = {"planimetric_m": 0.32, "altimetric_m": 0.033, "pitch_deg": 0.0067,
           "roll_deg": 0.0034}
RESULTS = Path(__file__).parent / "results"


def _setup(seed, duration, outage, sensors, config):
    drive = simulate(SimConfig(scenario="plain", duration_s=duration, n_sensors=sensors,
                               accel="adxl355", gps="rtk", seed=seed))
    problem = vehicle_problem(drive, drive.swarm_truth, config)
    keep = outage_mask(drive.gps.t, [outage])
    bundle = problem.bundle(drive, keep)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]), keep)
    return drive, problem, bundle, x0, p0


def _row(seed, est, drive, outage, wall, duration, extra=None):
    m = metrics.evaluate(to_trajectory(est), drive.truth, [outage])
    o = m["outages"][0]
    return {"seed": seed, "method": est.method, "wall_s": wall,
            "realtime_factor": duration / wall,
            **{q: o[q]["max"] for q in metrics.QUANTITIES},
            "nees_rms": m["overall"]["nees_rms"], "nees_rms_outage": o["nees_rms"],
            "status_not_ok": int(np.sum(est.status != "ok")), **(extra or {})}


def run_one(seed, duration, outage, sensors, mhe_solver):
    """Every estimator on one realisation: a list of rows."""
    logging.basicConfig(level=logging.WARNING)
    config = ProblemConfig()
    drive, problem, bundle, x0, p0 = _setup(seed, duration, outage, sensors, config)
    rows = []
    tic = time.perf_counter()
    ekf, rts = ekf_rts(problem, bundle, x0, p0)
    wall = time.perf_counter() - tic
    for est in (ekf, rts):
        rows.append(_row(seed, est, drive, outage, wall, duration, {"nis_per_row":
                                                                     est.info["nis_per_row"]}))
    win = window_solver(problem)
    tic = time.perf_counter()
    mhe = SlidingWindow(win, FilterConfig(shift=config.shift, solver=mhe_solver),
                        stage_model(problem)).run(bundle, x0, p0)
    wall = time.perf_counter() - tic
    mhe.state_names = problem.model.state_names
    info = mhe.info
    rows.append(_row(seed, mhe, drive, outage, wall, duration,
                     {"windows": info["windows"], "failed": info["failed"],
                      "iterations_mean": info["iterations_mean"],
                      "iterations_max": info["iterations_max"], "solver": mhe_solver}))
    tic = time.perf_counter()
    sm = smooth_full(problem, bundle, x0, p0, mhe)
    wall = time.perf_counter() - tic
    rows.append(_row(seed, sm, drive, outage, wall, duration,
                     {k: sm.info[k] for k in ("iterations", "steps", "state_bound_nodes",
                                              "nonholonomic_bound_nodes")}))
    for r in rows:
        print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()
                          if k not in ("nees_rms", "nees_rms_outage", "steps")}), flush=True)
    return rows


def summary(rows) -> dict:
    """Mean and standard deviation over realisations per method (Table I)."""
    out = {}
    for method in sorted({r["method"] for r in rows}):
        sel = [r for r in rows if r["method"] == method]
        entry = {"runs": len(sel)}
        for q in metrics.QUANTITIES + ("realtime_factor", "wall_s"):
            v = np.array([r[q] for r in sel], float)
            entry[q] = {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1
                        else 0.0}
        for key in ("nees_rms", "nees_rms_outage"):
            comps = sel[0][key].keys()
            entry[key] = {c: float(np.sqrt(np.mean([r[key][c] ** 2 for r in sel])))
                          for c in comps}
        out[method] = entry
    return out


def table(summ: dict) -> str:
    head = f"{'method':<10}" + "".join(f"{q:>22}" for q in metrics.QUANTITIES) + \
        f"{'x real time':>14}"
    lines = [head]
    for method, e in summ.items():
        lines.append(f"{method:<10}" + "".join(
            f"{e[q]['mean']:>12.4g} +- {e[q]['std']:<7.3g}" for q in metrics.QUANTITIES)
            + f"{e['realtime_factor']['mean']:>14.3g}")
    lines.append(f"{'target':<10}" + "".join(
        f"{TARGETS.get(q, float('nan')):>22.4g}" for q in metrics.QUANTITIES))
    lines.append("normalised errors RMS (overall | outage):")
    for method, e in summ.items():
        lines.append(f"  {method:<9}" + " ".join(f"{k} {v:.2f}" for k, v in e["nees_rms"].items())
                     + " | " + " ".join(f"{k} {v:.2f}"
                                        for k, v in e["nees_rms_outage"].items()))
    return "\n".join(lines)


def speed(sensors: int) -> dict:
    """The windows' real-time factors while moving (IPOPT and Gauss-Newton) and the smoother's
    growth with the drive length (from the EKF+RTS pass; one process, one BLAS thread)."""
    logging.basicConfig(level=logging.WARNING)
    config = ProblemConfig()
    out = {"smoother_scaling": []}
    # the sliding window while moving: the last 15 s of a 30-s drive (an outage of 5 s in
    # them), from the EKF's estimate and covariance at 15 s
    drive, problem, bundle, x0, p0 = _setup(7, 30.0, (20.0, 5.0), sensors, config)
    k0 = 1500
    model = stage_model(problem)
    m, p = forward_backward(model, bundle, x0, p0, n=k0, smooth=False, cov_at=k0).at
    sub = replace(bundle, t_nodes=bundle.t_nodes[k0:], data=bundle.data[:, k0:],
                  counts=bundle.counts[:, k0:])
    span = float(sub.t_nodes[-1] - sub.t_nodes[0])
    tic = time.perf_counter()
    win = window_solver(problem)
    build = time.perf_counter() - tic
    for solver in ("ipopt", "gauss-newton"):
        tic = time.perf_counter()
        est = SlidingWindow(win, FilterConfig(shift=config.shift, solver=solver),
                            model).run(sub, m, p)
        wall = time.perf_counter() - tic
        key = "ipopt_window" if solver == "ipopt" else "gn_window"
        out[key] = {"realtime_factor": span / wall, "windows": len(est.windows),
                    "failed": est.info["failed"],
                    "iterations_mean": est.info["iterations_mean"],
                    "iterations_max": est.info["iterations_max"],
                    "window_stages": config.window_stages, "shift": config.shift}
        print(solver, json.dumps(out[key]), flush=True)
    out["ipopt_window"]["build_s"] = build
    for duration in (60.0, 150.0, 300.0, 600.0):
        drive, problem, bundle, x0, p0 = _setup(8, duration, (duration / 2, 20.0), sensors,
                                                config)
        tic = time.perf_counter()
        _, rts = ekf_rts(problem, bundle, x0, p0)
        t_rts = time.perf_counter() - tic
        tic = time.perf_counter()
        sm = smooth_full(problem, bundle, x0, p0, rts)
        t_sm = time.perf_counter() - tic
        row = {"duration_s": duration, "ekf_rts_s": t_rts, "smoother_s": t_sm,
               "smoother_iterations": sm.info["iterations"],
               "per_iteration_s": t_sm / max(1, sm.info["iterations"]),
               "s_per_drive_minute": t_sm / (duration / 60.0)}
        out["smoother_scaling"].append(row)
        print("smoother", json.dumps(row), flush=True)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--outage", default="120:120")
    ap.add_argument("--sensors", type=int, default=12)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--mhe-solver", default="gauss-newton")
    ap.add_argument("--speed", action="store_true")
    ap.add_argument("--speed-only", action="store_true")
    ap.add_argument("--out", default="reconstruction.json")
    args = ap.parse_args()
    start, length = (float(v) for v in args.outage.split(":"))
    result = {"protocol": vars(args), "targets": TARGETS}
    if not args.speed_only:
        seeds = range(1, args.runs + 1)
        if args.workers > 1:
            from joblib import Parallel, delayed
            per = Parallel(n_jobs=args.workers)(
                delayed(run_one)(s, args.duration, (start, length), args.sensors,
                                 args.mhe_solver) for s in seeds)
        else:
            per = [run_one(s, args.duration, (start, length), args.sensors, args.mhe_solver)
                   for s in seeds]
        rows = [r for p in per for r in p]
        result["rows"] = rows
        result["summary"] = summary(rows)
        print(table(result["summary"]))
    if args.speed or args.speed_only:
        result["speed"] = speed(args.sensors)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / args.out).write_text(json.dumps(result, indent=2, default=float))


if __name__ == "__main__":
    main()
