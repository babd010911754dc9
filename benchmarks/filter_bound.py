"""The filtered estimates against the filtering bound: how far the EKF and the MHE's filtered
estimate sit above what any causal estimator with the same model and data can reach.

Realisations of the Table I protocol (``reconstruction.py``: 420-s drive, 12 x ADXL355, RTK,
the 300-s outage from 60 s), with the driver (the default) or without it (``--no-driver``).
Per realisation: the max planimetric error in the outage of the EKF and of the sliding-window
MHE, their own largest planimetric sigma there and their normalised errors, that of the Kalman
filter linearised about the truth (the EKF with a perfect linearisation: the most a
re-linearising filter such as the MHE can gain over the EKF with this model), and the filtering
bound (:func:`mhe.bound.causal_bound`): its largest planimetric sigma, ``sqrt(2/pi)`` of it (the
marginal floor), and the floor under any causal estimator's mean max error from the outage's
posterior given the data up to its end (Anderson's lemma). An EKF whose sigma is the bound's and
whose normalised errors are near 1 is an efficient causal estimator: no filter with the same
model and data (the MHE's included) beats its errors on average. Where the normalised errors
are well above 1 the model does not explain the drive, and both filters pay for it.

    python benchmarks/filter_bound.py --scenario plain --runs 25 [--no-driver]
    python benchmarks/filter_bound.py --scenario mountain --runs 50 --filters-from table1_mountain

``--filters-from NAME`` takes the EKF's and the MHE's errors of each seed from the rows of
``reconstruction.py --out NAME`` (the same protocol, checked) and computes only the bound.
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
from reconstruction import read_rows as table_rows, run_filters  # noqa: E402
from mhe.bound import causal_bound  # noqa: E402
from mhe.problem import ProblemConfig, vehicle_problem  # noqa: E402
from mhe.result import to_trajectory  # noqa: E402
from models.sim import SimConfig, simulate  # noqa: E402
from swarmnav import metrics  # noqa: E402
from swarmnav.errors import InputError  # noqa: E402

OUTAGE = (60.0, 300.0)
DURATION_S = 420.0


def run_one(seed: int, scenario: str, driver: bool, filters: dict | None = None) -> dict:
    """The filtering bound of one realisation, and the EKF's and MHE's errors (run here, or
    ``filters``: those of a Table I run of the seed, :func:`table_filters`)."""
    sim = SimConfig(scenario=scenario, duration_s=DURATION_S, n_sensors=12, accel="adxl355",
                    gps="rtk", seed=seed, driver=None if driver else False)
    drive = simulate(sim)
    problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig())
    tic = time.perf_counter()
    _, info = causal_bound(problem, drive, [OUTAGE], sim=sim)
    fig = info["outages"][0]["planimetric_m"]
    row = {"scenario": scenario, "driver": driver, "seed": seed,
           "bound_max_sigma_m": fig["max_sigma"], "bound_floor_m": fig["expected_max_lower"],
           "bound_marginal_floor_m": fig["marginal_floor"],
           "bound_s": time.perf_counter() - tic}
    o = metrics.evaluate(to_trajectory(info["filtered"]), drive.truth, [OUTAGE])["outages"][0]
    row["truth_kf_planimetric_m"] = float(o["planimetric_m"]["max"])
    row["truth_kf_nees_e"], row["truth_kf_nees_n"] = (float(o["nees_rms"][c]) for c in "en")
    row.update(run_filters(problem, drive, OUTAGE) if filters is None else filters)
    return row


def table_filters(name: str, scenario: str, driver: bool) -> dict[int, dict]:
    """Per seed, the EKF's and the MHE's outage errors of ``reconstruction.py --out NAME``
    rows, in :func:`reconstruction.run_filters` keys (their own sigma is not in those rows:
    NaN). SystemExit when that run's protocol is not this one."""
    protocol, rows = table_rows(RESULTS / f"{name}.jsonl")
    want = {"scenario": scenario, "duration": DURATION_S,
            "outage": f"{OUTAGE[0]:g}:{OUTAGE[1]:g}", "sensors": 12,
            "accel": "adxl355", "no_driver": not driver, "vehicle_model": "kinematic"}
    diff = {k: (protocol or {}).get(k) for k, v in want.items() if (protocol or {}).get(k) != v}
    if diff:
        raise SystemExit(f"{name}: not this protocol ({diff}, expected {want})")
    out: dict[int, dict] = {}
    for r in rows:
        if r["method"] in ("ekf", "mhe"):
            m, o = r["method"], r["nees_rms_outage"]
            out.setdefault(r["seed"], {}).update({
                f"{m}_planimetric_m": r["planimetric_m"], f"{m}_nees_e": o["e"],
                f"{m}_nees_n": o["n"], f"{m}_max_sigma_m": float("nan")})
    return {s: v for s, v in out.items() if len(v) == 8}


def _median_text(v: np.ndarray) -> str:
    """The median of the finite entries, or ``n/a`` (the own sigma of filters from a table)."""
    v = v[np.isfinite(v)]
    return f"{np.median(v):.2f}" if v.size else "n/a"


def _mean_text(v: np.ndarray) -> str:
    v = v[np.isfinite(v)]
    return f"{v.mean():.1f}" if v.size else "n/a"


def summarise(rows: list[dict]) -> str:
    lines = ["| road | driver | runs | EKF m | MHE m | median MHE/EKF | bound sigma m | "
             "EKF sigma / bound sigma | floor m | marginal floor m | EKF / floor | MHE / floor | "
             "KF at truth m | median KF at truth / EKF | NEES e/n EKF | NEES e/n MHE |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key in sorted({(r["scenario"], r["driver"]) for r in rows}):
        sel = [r for r in rows if (r["scenario"], r["driver"]) == key
               and np.isfinite(r["ekf_planimetric_m"]) and np.isfinite(r["mhe_planimetric_m"])]
        if not sel:
            continue
        ekf = np.array([r["ekf_planimetric_m"] for r in sel])
        mhe = np.array([r["mhe_planimetric_m"] for r in sel])
        floor = np.array([r["bound_floor_m"] for r in sel])
        marginal = np.array([r.get("bound_marginal_floor_m", np.sqrt(2 / np.pi)
                                   * r["bound_max_sigma_m"]) for r in sel])
        sig = np.array([r["bound_max_sigma_m"] for r in sel])
        own = np.array([r["ekf_max_sigma_m"] for r in sel])
        oracle = np.array([r.get("truth_kf_planimetric_m", np.nan) for r in sel])

        def nees(m):
            return "/".join(f"{np.sqrt(np.mean([r[f'{m}_nees_{c}'] ** 2 for r in sel])):.2f}"
                            for c in "en")
        lines.append(f"| {key[0]} | {'on' if key[1] else 'off'} | {len(sel)} | "
                     f"{ekf.mean():.1f} | {mhe.mean():.1f} | {np.median(mhe / ekf):.3f} | "
                     f"{sig.mean():.1f} | {_median_text(own / sig)} | {floor.mean():.1f} | "
                     f"{marginal.mean():.1f} | {ekf.mean() / floor.mean():.2f} | "
                     f"{mhe.mean() / floor.mean():.2f} | {_mean_text(oracle)} | "
                     f"{_median_text(oracle / ekf)} | {nees('ekf')} | {nees('mhe')} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="plain", choices=("plain", "mountain"))
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-driver", action="store_true")
    ap.add_argument("--out", default="filter_bound")
    ap.add_argument("--filters-from", metavar="NAME",
                    help="the EKF's and MHE's errors from reconstruction.py's NAME rows")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{args.out}.jsonl"
    driver = not args.no_driver
    have = {(r["scenario"], r["driver"], r["seed"]) for r in read_rows(path)}
    try:
        table = (table_filters(args.filters_from, args.scenario, driver)
                 if args.filters_from else None)
    except InputError as err:
        ap.error(str(err))
    for seed in range(args.seed, args.seed + args.runs):
        if (args.scenario, driver, seed) in have:
            continue
        if table is not None and seed not in table:
            print(f"seed {seed}: not in {args.filters_from}", flush=True)
            continue
        row = run_one(seed, args.scenario, driver, None if table is None else table[seed])
        print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v)
                          for k, v in row.items()}), flush=True)
        append_row(path, row)
    rows = read_rows(path)
    table = summarise(rows)
    print(table)
    save(args.out, {"rows": rows, "table": table})


if __name__ == "__main__":
    main()
