"""Design study on the posterior Cramer-Rao bound (:mod:`mhe.bound`): what would reach the
issue's targets through a 5-minute GPS outage?

No estimator is run: each case is one Kalman pass about the simulator's true trajectory
(:func:`mhe.bound.drive_bound`), so dozens of cases cost minutes. The bound is that of an
efficient estimator using the estimator's model with the case's sensors and noise intensities
(the data values do not enter, only the Jacobians at the truth). Cases:

* ``base``: 12 x adxl355 (the Table I protocol);
* sensor class: the per-sample sigma of adxl345 / mpu6050 (their noise densities at 100 Hz);
* count: the first 6 / 12 / 24 / 48 sensors of one 48-sensor simulation (the road and the GPS
  errors do not depend on the count: separate random streams);
* placement spread: the sensor positions scaled about ``O_B`` (wider lever arms);
* model: the process-noise intensities of one group scaled (heave ``jerk_z``; the roll/pitch
  suspension residual ``alpha_x, alpha_y``; the road curvature; the bias walk), all of them,
  and a tight bias prior (the calibration's bias sigma / 10);
* combinations.

    python benchmarks/reconstruction_bound.py [--duration 600 --outage 150:300 --seeds 1]

Writes benchmarks/results/reconstruction_bound.json and a Markdown table
(reconstruction_bound.md) beside it.
"""
from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from mhe.bound import drive_bound
from mhe.problem import NoiseIntensities, ProblemConfig, vehicle_problem
from models.records import Swarm
from models.sim import SimConfig, simulate
from models.sim.sensors import ACCEL_PRESETS

TARGETS = {"planimetric_m": 0.32, "altimetric_m": 0.033, "pitch_deg": 0.0067,
           "roll_deg": 0.0034}
QUANTITIES = ("planimetric_m", "altimetric_m", "roll_deg", "pitch_deg", "yaw_deg")
RESULTS = Path(__file__).parent / "results"
BASE_NOISE = NoiseIntensities()
GROUPS = {"heave": ("jerk_z",), "suspension": ("alpha_x", "alpha_y"), "road": ("road",),
          "bias_walk": ("bias_walk",),
          "all": ("jerk_x", "jerk_y", "jerk_z", "alpha_x", "alpha_y", "alpha_z", "road",
                  "bias_walk")}


def scaled_noise(scales: dict) -> NoiseIntensities:
    """The default intensities with groups scaled, ``{group: factor}``."""
    base = dict(BASE_NOISE.__dict__)
    base["bias_walk"] = 1e-5 if base["bias_walk"] is None else base["bias_walk"]
    for group, f in scales.items():
        for name in GROUPS[group]:
            base[name] = base[name] * f
    return NoiseIntensities(**base)


def cases() -> list[dict]:
    """The studied cases: name and what they change."""
    out = [dict(name="base")]
    out += [dict(name=f"class {c}", accel=c) for c in ("adxl345", "mpu6050")]
    out += [dict(name=f"count {n}", count=n) for n in (6, 24, 48)]
    out += [dict(name=f"spread x{f:g}", spread=f) for f in (2.0, 4.0)]
    for group in ("heave", "suspension", "road", "bias_walk"):
        out += [dict(name=f"{group} x{f:g}", noise={group: f}) for f in (0.3, 0.1)]
    out += [dict(name="bias prior /10", bias_prior=0.1),
            dict(name="all noise x0.1", noise={"all": 0.1}),
            dict(name="all noise x0.01", noise={"all": 0.01}),
            dict(name="heave+susp x0.1", noise={"heave": 0.1, "suspension": 0.1}),
            dict(name="spread x4 + all x0.01", spread=4.0, noise={"all": 0.01}),
            dict(name="spread x4 + all x0.001 + bias /10", spread=4.0, noise={"all": 0.001},
                 bias_prior=0.1),
            dict(name="48 + heave+susp x0.1", count=48, noise={"heave": 0.1,
                                                              "suspension": 0.1}),
            dict(name="48 + spread x2 + heave+susp x0.1", count=48, spread=2.0,
                 noise={"heave": 0.1, "suspension": 0.1}),
            dict(name="48 + spread x2 + all x0.1", count=48, spread=2.0,
                 noise={"all": 0.1}),
            dict(name="48 + spread x4 + all x0.01 + bias /10", count=48, spread=4.0,
                 noise={"all": 0.01}, bias_prior=0.1)]
    return out


def problem_for(case: dict, drive, max_sensors: int):
    """The vehicle problem of a case on the 48-sensor drive."""
    n = case.get("count", 12)
    sensors = drive.swarm_truth.sensors[:min(n, max_sensors)]
    spread = case.get("spread", 1.0)
    swarm = Swarm([replace(s, position_m=np.asarray(s.position_m) * spread) for s in sensors])
    accel = case.get("accel", "adxl355")
    sigma = ACCEL_PRESETS[accel].noise_density_ms2_rthz * np.sqrt(drive.accel_rate_hz)
    config = ProblemConfig(noise=scaled_noise(case.get("noise", {})), accel_sigma_ms2=sigma)
    problem = vehicle_problem(drive, swarm, config)
    if "bias_prior" in case:
        problem = replace(problem, bias_sigma=problem.bias_sigma * case["bias_prior"])
    return problem


def run_case(case, drive, sim, outage, n_samples, step):
    tic = time.perf_counter()
    problem = problem_for(case, drive, len(drive.swarm_truth.sensors))
    _, info = drive_bound(problem, drive, [outage], sim=sim, n_samples=n_samples, step=step)
    fig = info["outages"][0]
    return {"case": case["name"], "spec": case, "figures": fig, "source": info["source"],
            "wall_s": time.perf_counter() - tic}


def line(row) -> str:
    f = row["figures"]
    cells = " | ".join(f"{f[q]['expected_max']:.4g} ({f[q]['max_sigma']:.3g})"
                       for q in QUANTITIES)
    return f"| {row['case']} | {row.get('seed', '')} | {cells} |"


def markdown(rows, args) -> str:
    head = ("| case | seed | " + " | ".join(QUANTITIES) + " |\n|---|---|"
            + "---|" * len(QUANTITIES))
    tgt = "| target | | " + " | ".join(f"{TARGETS.get(q, float('nan')):.4g}"
                                       for q in QUANTITIES) + " |"
    return (f"# Posterior Cramer-Rao bound, {args.scenario} road, {args.duration:g}-s drive, "
            f"outage {args.outage}\n\nExpected max error during the outage of an efficient "
            f"estimator ({args.samples} posterior samples), in brackets the largest marginal "
            f"sigma there.\n\n" + "\n".join([head, tgt] + [line(r) for r in rows]) + "\n")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--outage", default="150:300")
    ap.add_argument("--scenario", default="plain")
    ap.add_argument("--seeds", default="1")
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--step", type=int, default=50, help="nodes between anchors")
    ap.add_argument("--only", default=None, help="comma-separated case names")
    ap.add_argument("--findings", default=None, help="append a line per case to this file")
    ap.add_argument("--out", default="reconstruction_bound")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    start, length = (float(v) for v in args.outage.split(":"))
    todo = cases()
    if args.only:
        want = [w.strip() for w in args.only.split(",")]
        todo = [c for c in todo if c["name"] in want]
    rows = []
    RESULTS.mkdir(exist_ok=True)
    for seed in (int(s) for s in args.seeds.split(",")):
        sim = SimConfig(scenario=args.scenario, duration_s=args.duration,
                        n_sensors=max(48, max(c.get("count", 12) for c in todo)), seed=seed)
        drive = simulate(sim)
        for case in todo:
            row = {"seed": seed, **run_case(case, drive, sim, (start, length), args.samples,
                                             args.step)}
            rows.append(row)
            print(line(row), f"{row['wall_s']:.0f} s", flush=True)
            if args.findings:
                with open(args.findings, "a") as fh:
                    fh.write(line(row) + "\n")
            result = {"protocol": vars(args), "targets": TARGETS, "rows": rows}
            (RESULTS / f"{args.out}.json").write_text(json.dumps(result, indent=2,
                                                                 default=float))
    (RESULTS / f"{args.out}.md").write_text(markdown(rows, args))
    print(markdown(rows, args))


if __name__ == "__main__":
    main()
