"""The Table I protocol for every sensor set: the swarm alone and with the aiding sensors.

Realisations (seeds ``seed .. seed+runs-1``) of a simulated 420-s drive (``--scenario``, the
driver on, RTK at 10 Hz) with a 5-minute GPS outage from 60 s, each reconstructed with the
full-horizon smoother (``mhe.reconstruct.reconstruct(..., "smoother", filtered=False)``, the
drive's true swarm) and its posterior Cramer-Rao bound (:func:`mhe.bound.drive_bound`, the
same problem: the bound of that sensor set). Sensor sets (``--sets``):

* ``swarm``: 12 x ADXL355 at random places;  ``swarm+can``: with the CAN speed
  (``ProblemConfig(aiding=("odometry",))``);  ``swarm+z``: with one consumer (BMI088) z gyro;
  ``swarm+can+z``: both (the seed's headline set);
* ``imu``: one consumer IMU, 3 accelerometer (MPU6050 class) and 3 gyro axes at one point, no
  swarm;  ``imu+can``: with the CAN speed.

Per set: the mean (and std) of the max planimetric and altimetric errors in the outage, the
bound's expected max, the ratio of the two, the RMS of the normalised errors (error / reported
sigma) in the outage, the rows that converged. The issue's headline: ``swarm+can+z`` on the
plain road, mean max planimetric <= 0.64 m and altimetric <= 0.065 m, within 1.5x of the bound,
normalised errors 0.7-1.5.

    python benchmarks/aiding_table.py --runs 10 --scenario plain
    python benchmarks/aiding_table.py --runs 50 --sets swarm+can+z     # the headline set
    python benchmarks/aiding_table.py --runs 10 --no-driver            # the reference line

Each realisation is appended to ``benchmarks/results/<--out>.jsonl`` as it ends (a rerun does
only what is missing); the summary goes to ``<--out>.json`` and ``.md``.
"""
from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import append_row, read_rows, save, RESULTS  # noqa: E402

from mhe.bound import drive_bound  # noqa: E402
from mhe.problem import ProblemConfig  # noqa: E402
from mhe.reconstruct import reconstruct  # noqa: E402
from mhe.result import to_trajectory  # noqa: E402
from models.sim import SimConfig, simulate  # noqa: E402
from swarmnav import metrics  # noqa: E402

DURATION_S, OUTAGE = 420.0, (60.0, 300.0)
SETS = {"swarm": ({}, ()),
        "swarm+can": ({"odometry": True}, ("odometry",)),
        "swarm+z": ({"gyro": "z"}, ("gyro",)),
        "swarm+can+z": ({"gyro": "z", "odometry": True}, ("gyro", "odometry")),
        "imu": ({"placement": "triad", "accel": "mpu6050", "gyro": "xyz"}, ("gyro",)),
        "imu+can": ({"placement": "triad", "accel": "mpu6050", "gyro": "xyz",
                     "odometry": True}, ("gyro", "odometry"))}
TARGETS = {"planimetric_m": 0.64, "altimetric_m": 0.065, "ratio_to_bound": 1.5,
           "nees_rms": (0.7, 1.5)}


def run_one(name: str, scenario: str, seed: int, driver: bool = True) -> dict:
    """One realisation of one sensor set: the smoother's outage errors beside the bound."""
    sim_kw, aiding = SETS[name]
    sim = SimConfig(scenario=scenario, duration_s=DURATION_S, gps="rtk", seed=seed,
                    gyro_class="consumer", driver=driver, **sim_kw)
    drive = simulate(sim)
    config = ProblemConfig(aiding=aiding)
    row = {"set": name, "scenario": scenario if driver else f"{scenario}/no-driver",
           "seed": seed}
    tic = time.perf_counter()
    rec = reconstruct(drive, drive.swarm_truth, "smoother", [OUTAGE], config, filtered=False)
    row["wall_s"] = time.perf_counter() - tic
    sm = rec.smoothed
    m = metrics.evaluate(to_trajectory(sm), drive.truth, [OUTAGE])["outages"][0]
    row.update(status=sm.info["status"], start=sm.info.get("start"),
               planimetric_m=m["planimetric_m"]["max"], altimetric_m=m["altimetric_m"]["max"],
               yaw_deg=m["yaw_deg"]["max"], nees_rms=m["nees_rms"])
    tic = time.perf_counter()
    _, info = drive_bound(rec.problem, drive, [OUTAGE], sim=sim, seed=seed)
    b = info["outages"][0]
    row.update(bound_planimetric_m=b["planimetric_m"]["expected_max"],
               bound_altimetric_m=b["altimetric_m"]["expected_max"],
               bound_s=time.perf_counter() - tic)
    return row


def summary(rows: list[dict]) -> dict:
    out = {}
    for name in SETS:
        for scen in sorted({r["scenario"] for r in rows}):
            sel = [r for r in rows if r["set"] == name and r["scenario"] == scen]
            if not sel:
                continue
            ok = [r for r in sel if r["status"] == "ok"]
            pl = np.array([r["planimetric_m"] for r in ok])
            al = np.array([r["altimetric_m"] for r in ok])
            bp = np.array([r["bound_planimetric_m"] for r in ok])
            ba = np.array([r["bound_altimetric_m"] for r in ok])
            nees = np.array([[r["nees_rms"].get(k, np.nan) for k in ("e", "n", "u")]
                             for r in ok])
            out[f"{scen} {name}"] = {
                "runs": len(sel), "converged": len(ok),
                "planimetric_m": [float(pl.mean()), float(pl.std())] if ok else None,
                "altimetric_m": [float(al.mean()), float(al.std())] if ok else None,
                "bound_planimetric_m": float(bp.mean()) if ok else None,
                "bound_altimetric_m": float(ba.mean()) if ok else None,
                "ratio_planimetric": float(pl.mean() / bp.mean()) if ok else None,
                "nees_rms_enu": (np.sqrt(np.nanmean(nees ** 2, axis=0)).tolist()
                                 if ok else None)}
    return out


def markdown(summ: dict) -> str:
    lines = ["| road, set | runs (converged) | planimetric m | bound m | ratio | altimetric m "
             "| bound m | NEES e/n/u |", "|---|---|---|---|---|---|---|---|"]
    for key, s in summ.items():
        if s["planimetric_m"] is None:
            lines.append(f"| {key} | {s['runs']} (0) | | | | | | |")
            continue
        lines.append(
            f"| {key} | {s['runs']} ({s['converged']}) | {s['planimetric_m'][0]:.3g} +- "
            f"{s['planimetric_m'][1]:.2g} | {s['bound_planimetric_m']:.3g} | "
            f"{s['ratio_planimetric']:.2f} | {s['altimetric_m'][0]:.3g} | "
            f"{s['bound_altimetric_m']:.3g} | "
            + "/".join(f"{v:.2f}" for v in s["nees_rms_enu"]) + " |")
    return "\n".join(lines)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--scenario", default="plain")
    ap.add_argument("--no-driver", action="store_true",
                    help="the road's reference line, no driver (rows as SCENARIO/no-driver)")
    ap.add_argument("--sets", default=",".join(SETS), help=f"comma-separated, of {list(SETS)}")
    ap.add_argument("--out", default="aiding_table")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    names = args.sets.split(",")
    unknown = [n for n in names if n not in SETS]
    if unknown:
        ap.error(f"unknown sets {unknown}; choose from {list(SETS)}")
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{args.out}.jsonl"
    done = {(r["set"], r["scenario"], r["seed"]) for r in read_rows(path)}
    label = f"{args.scenario}/no-driver" if args.no_driver else args.scenario
    for seed in range(args.seed, args.seed + args.runs):
        for name in names:
            if (name, label, seed) in done:
                continue
            try:
                row = run_one(name, args.scenario, seed, driver=not args.no_driver)
            except Exception as err:                     # recorded, never scored
                row = {"set": name, "scenario": label, "seed": seed,
                       "status": f"failed: {type(err).__name__}: {err}"}
            append_row(path, row)
            print(f"{label} {name:12s} seed {seed:3d}: {row.get('status')}, "
                  f"planimetric {row.get('planimetric_m', float('nan')):.3f} m, bound "
                  f"{row.get('bound_planimetric_m', float('nan')):.3f} m", flush=True)
    summ = summary([r for r in read_rows(path) if "planimetric_m" in r or "status" in r])
    print(markdown(summ))
    save(args.out, {"protocol": {"duration_s": DURATION_S, "outage": OUTAGE, "sets": SETS},
                    "targets": TARGETS, "summary": summ})
    (RESULTS / f"{args.out}.md").write_text(markdown(summ) + "\n")


if __name__ == "__main__":
    main()
