"""Benchmark: simulate 10 minutes at 100 Hz with 12 sensors (issue 2: at most 5 s).

Prints the wall time of each stage and the ratio to real time (simulated seconds per wall
second), and the truth's self-consistency after 10 minutes (integrated velocity against
position); writes ``benchmarks/results/simulate.json``.

    python benchmarks/simulate.py [--repeat 3] [--scenario plain]
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from _machine import machine, save
from scipy.integrate import cumulative_simpson

from models.sim import SimConfig, simulate, simulate_motion


def one_run(cfg: SimConfig) -> dict:
    stamps = []
    t0 = time.perf_counter()
    drive = simulate(cfg, progress=lambda f, m: stamps.append((time.perf_counter() - t0, m)))
    wall = time.perf_counter() - t0
    stages = {}
    for (ta, name), (tb, _) in zip(stamps[:-1], stamps[1:]):
        stages[name] = round(tb - ta, 4)
    return {"wall_s": wall, "stages_s": stages, "samples": int(drive.accel.size)}


def consistency(cfg: SimConfig) -> dict:
    motion = simulate_motion(cfg)
    t = np.arange(0.0, cfg.duration_s + 1e-9, 0.01)
    ev = motion.evaluate(t, specific_force=False)
    p_int = ev["p_n"][0] + cumulative_simpson(ev["v_n"], x=t, axis=0, initial=0.0)
    err = np.linalg.norm(p_int - ev["p_n"], axis=1)
    return {"integrated_velocity_max_error_m": float(err.max()),
            "distance_m": float(np.sum(np.linalg.norm(np.diff(ev["p_n"], axis=0), axis=1)))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario", default="plain")
    ap.add_argument("--duration", type=float, default=600.0)
    args = ap.parse_args()
    cfg = SimConfig(scenario=args.scenario, duration_s=args.duration, n_sensors=12,
                    accel="adxl355", gps="rtk", outages=((200.0, 100.0),), seed=1)
    simulate(SimConfig(scenario=args.scenario, duration_s=10.0))      # warm-up (CasADi build)
    runs = [one_run(cfg) for _ in range(args.repeat)]
    walls = sorted(r["wall_s"] for r in runs)
    best = min(runs, key=lambda r: r["wall_s"])
    cons = consistency(cfg)
    result = {
        "benchmark": "simulate",
        "scenario": args.scenario, "duration_s": args.duration, "sensors": 12,
        "accel_rate_hz": cfg.accel_rate_hz,
        "wall_s_best": walls[0], "wall_s_median": walls[len(walls) // 2],
        "realtime_ratio_best": args.duration / walls[0],
        "stages_s_best": best["stages_s"], "limit_s": 5.0,
        "within_limit": walls[0] <= 5.0,
        **cons,
    }
    mach = machine()
    print(f"simulate {args.scenario}: {args.duration:.0f} s, 12 sensors at "
          f"{cfg.accel_rate_hz:g} Hz on {mach['platform']} "
          f"({mach['cpu_count']} CPUs)")
    print(f"  wall time best {walls[0]:.2f} s, median {result['wall_s_median']:.2f} s "
          f"(limit 5 s); {result['realtime_ratio_best']:.0f}x real time")
    for name, sec in best["stages_s"].items():
        print(f"    {name:28s} {sec:6.2f} s")
    print(f"  truth consistency: integrated velocity vs position after {args.duration:.0f} s "
          f"({cons['distance_m'] / 1000:.1f} km): {cons['integrated_velocity_max_error_m']:.2e} m")
    save("simulate", result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
