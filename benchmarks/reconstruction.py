"""Reduced reconstruction benchmark: simulated plain drives with one outage; max errors during
the outage, normalised errors, time. Writes benchmarks/results/reconstruction.json.

    python benchmarks/reconstruction.py --runs 5 --duration 120 --outage 40:30 --methods ekf mhe
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from mhe.problem import ProblemConfig
from mhe.reconstruct import reconstruct
from mhe.result import to_trajectory
from models.sim import SimConfig, simulate
from swarmnav import metrics


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--outage", default="20:20")
    ap.add_argument("--sensors", type=int, default=12)
    ap.add_argument("--methods", nargs="+", default=["ekf", "mhe"])
    args = ap.parse_args()
    start, length = (float(v) for v in args.outage.split(":"))
    rows = []
    for seed in range(1, args.runs + 1):
        drive = simulate(SimConfig(scenario="plain", duration_s=args.duration,
                                   n_sensors=args.sensors, accel="adxl355", gps="rtk",
                                   outages=(), seed=seed))
        for method in args.methods:
            tic = time.perf_counter()
            rec = reconstruct(drive, drive.swarm_truth, method, [(start, length)], ProblemConfig())
            wall = time.perf_counter() - tic
            for est in (rec.filtered, rec.smoothed):
                if est is None:
                    continue
                m = metrics.evaluate(to_trajectory(est), drive.truth, [(start, length)])
                o = m["outages"][0]
                row = {"seed": seed, "method": est.method, "wall_s": wall,
                       "realtime_factor": args.duration / wall,
                       **{q: o[q]["max"] for q in metrics.QUANTITIES},
                       "nees_rms": m["overall"]["nees_rms"], "info": est.info}
                rows.append(row)
                print(json.dumps({k: v for k, v in row.items() if k != "info"}))
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "reconstruction.json").write_text(json.dumps(rows, indent=2, default=float))


if __name__ == "__main__":
    main()
