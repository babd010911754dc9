"""The filtered estimates against the filtering bound: how far the EKF and the MHE's filtered
estimate sit above what any causal estimator with the same model and data can reach.

Realisations of the Table I protocol (``reconstruction.py``: 420-s drive, 12 x ADXL355, RTK,
the 300-s outage from 60 s), with the driver (the default) or without it (``--no-driver``).
Per realisation: the max planimetric error in the outage of the EKF and of the sliding-window
MHE, their own largest planimetric sigma there and their normalised errors, and the filtering
bound (:func:`mhe.bound.causal_bound`): its largest planimetric sigma and ``sqrt(2/pi)`` of it,
a floor under any causal estimator's mean max error. An EKF whose sigma is the bound's and
whose normalised errors are near 1 is an efficient causal estimator: no filter with the same
model and data (the MHE's included) beats its errors on average. Where the normalised errors
are well above 1 the model does not explain the drive, and both filters pay for it.

    python benchmarks/filter_bound.py --scenario plain --runs 25 [--no-driver]
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from _machine import RESULTS, append_row, read_rows, save  # noqa: E402
from reconstruction import run_filters  # noqa: E402
from mhe.bound import causal_bound  # noqa: E402
from mhe.problem import ProblemConfig, vehicle_problem  # noqa: E402
from models.sim import SimConfig, simulate  # noqa: E402

OUTAGE = (60.0, 300.0)
DURATION_S = 420.0


def run_one(seed: int, scenario: str, driver: bool) -> dict:
    """The filtering bound of one realisation, and the EKF's and MHE's errors."""
    sim = SimConfig(scenario=scenario, duration_s=DURATION_S, n_sensors=12, accel="adxl355",
                    gps="rtk", seed=seed, driver=None if driver else False)
    drive = simulate(sim)
    problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig())
    tic = time.perf_counter()
    _, info = causal_bound(problem, drive, [OUTAGE], sim=sim)
    fig = info["outages"][0]["planimetric_m"]
    row = {"scenario": scenario, "driver": driver, "seed": seed,
           "bound_max_sigma_m": fig["max_sigma"], "bound_floor_m": fig["expected_max_lower"],
           "bound_s": time.perf_counter() - tic}
    row.update(run_filters(problem, drive, OUTAGE))
    return row


def summarise(rows: list[dict]) -> str:
    lines = ["| road | driver | runs | EKF m | MHE m | median MHE/EKF | bound sigma m | "
             "EKF sigma / bound sigma | floor m | EKF / floor | NEES e/n EKF | NEES e/n MHE |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key in sorted({(r["scenario"], r["driver"]) for r in rows}):
        sel = [r for r in rows if (r["scenario"], r["driver"]) == key
               and np.isfinite(r["ekf_planimetric_m"]) and np.isfinite(r["mhe_planimetric_m"])]
        if not sel:
            continue
        ekf = np.array([r["ekf_planimetric_m"] for r in sel])
        mhe = np.array([r["mhe_planimetric_m"] for r in sel])
        floor = np.array([r["bound_floor_m"] for r in sel])
        sig = np.array([r["bound_max_sigma_m"] for r in sel])
        own = np.array([r["ekf_max_sigma_m"] for r in sel])

        def nees(m):
            return "/".join(f"{np.sqrt(np.mean([r[f'{m}_nees_{c}'] ** 2 for r in sel])):.2f}"
                            for c in "en")
        lines.append(f"| {key[0]} | {'on' if key[1] else 'off'} | {len(sel)} | "
                     f"{ekf.mean():.1f} | {mhe.mean():.1f} | {np.median(mhe / ekf):.3f} | "
                     f"{sig.mean():.1f} | {np.median(own / sig):.2f} | {floor.mean():.1f} | "
                     f"{ekf.mean() / floor.mean():.2f} | {nees('ekf')} | {nees('mhe')} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="plain", choices=("plain", "mountain"))
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-driver", action="store_true")
    ap.add_argument("--out", default="filter_bound")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{args.out}.jsonl"
    driver = not args.no_driver
    have = {(r["scenario"], r["driver"], r["seed"]) for r in read_rows(path)}
    for seed in range(args.seed, args.seed + args.runs):
        if (args.scenario, driver, seed) in have:
            continue
        row = run_one(seed, args.scenario, driver)
        print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v)
                          for k, v in row.items()}), flush=True)
        append_row(path, row)
    rows = read_rows(path)
    table = summarise(rows)
    print(table)
    save(args.out, {"rows": rows, "table": table})


if __name__ == "__main__":
    main()
