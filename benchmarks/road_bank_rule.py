"""The road model's bank rule against the simulator's roads, and what the smoother makes of it.

The road vehicle model (:mod:`models.vehicle`, ``vehicle_model="road"``) ties the road's bank to
its curvature by the linear design rule ``roll = -K kappa`` within a tolerance (the tie's
stationary deviation ``sqrt(q / (4 w_k^3))``). Built roads cap the superelevation at ``e_max``
(:mod:`models.sim.roads`: ``e = clip(e_max R_min kappa, +-e_max)``), so where a curve is tighter
than ``R_min`` (the mountain road's hairpins) the linear rule is wrong. For each realisation this
script takes the true road states (:func:`mhe.bound.truth_states`) and reports:

* the design gain ``K = e_max R_min`` and the gain a least-squares fit of the bank on the
  curvature gives;
* the residual of the linear rule and of the capped rule ``-atan(clip(K kappa, +-e_max))``
  (RMS and max, mrad) beside the tie's tolerance, and the fraction of the drive where the cap
  binds;
* the largest curvature slope (on a clothoid leaving a straight, the slope's jump) beside the
  road model's random walk of the slope (``NoiseIntensities.curvature`` per square-root metre);
* with ``--smooth``: the road model's smoother (Table I protocol, 5-min outage) and its
  estimates of the bank gain and of the lateral offset ``d`` against the truth (errors and
  normalised errors): what a wrong rule does to the states that carry it.

    python benchmarks/road_bank_rule.py --scenario mountain --no-driver --seeds 1 2 3 --smooth

Writes benchmarks/results/<--out>.json (default ``road_bank_rule_<scenario>``).
"""
from __future__ import annotations

import argparse
import logging

import numpy as np

from _machine import save
from mhe.bound import truth_states
from mhe.ekf import ekf_rts
from mhe.initialise import initialise
from mhe.problem import NoiseIntensities, ProblemConfig, vehicle_problem
from mhe.reconstruct import outage_mask
from mhe.road_grade import stationary_sigma
from mhe.smoother import smooth_full
from models import names
from models.sim import SimConfig, roads, simulate
from models.vehicle import BANK_TIE_HZ

DESIGNS = {"plain": roads.PLAIN_DESIGN, "mountain": roads.MOUNTAIN_DESIGN}
OUTAGE = (60.0, 300.0)      # s, the Table I protocol's outage of a 420-s drive
DURATION_S = 420.0


def tie_tolerance_rad() -> float:
    """The tie's stationary deviation ``sqrt(q / (4 w_k^3))`` at the default road noise, rad."""
    return stationary_sigma(NoiseIntensities().road, BANK_TIE_HZ)


def rule_figures(kappa: np.ndarray, kappa_s: np.ndarray, roll: np.ndarray, gain: float,
                 e_max: float) -> dict:
    """How well ``roll`` (rad) follows the linear and the capped rule of ``kappa`` (1/m), and
    the largest curvature slope ``kappa_s`` (1/m^2: on a clothoid from a straight, its jump)."""
    fit = float(-np.sum(roll * kappa) / np.sum(kappa * kappa))
    linear = roll + gain * kappa
    capped = roll + np.arctan(np.clip(gain * kappa, -e_max, e_max))
    return {"design_gain_m": gain, "fitted_gain_m": fit,
            "linear_rms_mrad": 1e3 * float(np.sqrt(np.mean(linear ** 2))),
            "linear_max_mrad": 1e3 * float(np.abs(linear).max()),
            "capped_rms_mrad": 1e3 * float(np.sqrt(np.mean(capped ** 2))),
            "capped_max_mrad": 1e3 * float(np.abs(capped).max()),
            "capped_fraction": float(np.mean(np.abs(gain * kappa) > e_max)),
            "min_radius_m": float(1.0 / np.abs(kappa).max()),
            "max_curvature_slope_per_m2": float(np.abs(kappa_s).max())}


def smoothed_figures(problem, drive, bundle, keep, x_true) -> dict:
    """The road model's smoother from the EKF+RTS pass: its bank gain and offset against the
    truth."""
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]), keep)
    _, rts = ekf_rts(problem, bundle, x0, p0)
    est = smooth_full(problem, bundle, x0, p0, rts, max_iter=30)
    sn = problem.model.state_names
    g, d = sn.index("bank_gain"), sn.index("d")
    sigma = np.sqrt(est.var)
    err_d = est.x[:, d] - x_true[:, d]
    return {"status": est.info["status"], "iterations": est.info["iterations"],
            "bank_gain_m": float(est.x[0, g]), "bank_gain_sigma_m": float(sigma[0, g]),
            "bank_gain_z": float((est.x[0, g] - x_true[0, g]) / sigma[0, g]),
            "offset_max_error_m": float(np.abs(err_d).max()),
            "offset_rms_z": float(np.sqrt(np.mean((err_d / sigma[:, d]) ** 2)))}


def run_seed(seed: int, scenario: str, driver: bool, smooth: bool) -> dict:
    sim = SimConfig(scenario=scenario, duration_s=DURATION_S, n_sensors=12, accel="adxl355",
                    gps="rtk", seed=seed, driver=None if driver else False)
    drive = simulate(sim)
    problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig(vehicle_model="road"))
    keep = outage_mask(drive.gps.t, [OUTAGE])
    bundle = problem.bundle(drive, keep)
    x_true, _ = truth_states(problem, drive, bundle.t_nodes, sim=sim)
    kappa, kappa_s, roll, gain = (x_true[:, problem.model.index(n)[0]]
                                  for n in ("kappa", "dkappa", "road_roll", "bank_gain"))
    row = {"seed": seed, **rule_figures(kappa, kappa_s, roll, float(gain[0]),
                                        DESIGNS[scenario].e_max)}
    if smooth:
        row["smoother"] = smoothed_figures(problem, drive, bundle, keep, x_true)
    return row


def show(rows: list[dict], tolerance: float) -> None:
    print(f"the tie's tolerance: {1e3 * tolerance:.1f} mrad; the curvature slope's random walk "
          f"{NoiseIntensities().curvature:.2g} 1/m^2 per sqrt(m)")
    print("seed | K design m | K fitted m | linear rule rms / max mrad | capped rms / max mrad "
          "| capped % | min radius m | max kappa_s 1/m^2 | smoother: K m (z) | max |d err| m (rms z)")
    for r in rows:
        sm = r.get("smoother")
        tail = (f"{sm['bank_gain_m']:.2f} ({sm['bank_gain_z']:+.1f}) | "
                f"{sm['offset_max_error_m']:.1f} ({sm['offset_rms_z']:.1f}) {sm['status']}"
                if sm else "- | -")
        print(f"{r['seed']} | {r['design_gain_m']:.2f} | {r['fitted_gain_m']:.2f} | "
              f"{r['linear_rms_mrad']:.1f} / {r['linear_max_mrad']:.0f} | "
              f"{r['capped_rms_mrad']:.2f} / {r['capped_max_mrad']:.1f} | "
              f"{100 * r['capped_fraction']:.1f} | {r['min_radius_m']:.0f} | "
              f"{r['max_curvature_slope_per_m2']:.2g} | {tail}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", choices=sorted(DESIGNS), default="mountain")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--no-driver", action="store_true",
                    help="drive the road's reference line (SimConfig(driver=False))")
    ap.add_argument("--smooth", action="store_true",
                    help="also run the road model's smoother (some 20 s a seed)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    rows = []
    for seed in args.seeds:
        rows.append(run_seed(seed, args.scenario, not args.no_driver, args.smooth))
        print(f"seed {seed} done", flush=True)
    tolerance = tie_tolerance_rad()
    show(rows, tolerance)
    save(args.out or f"road_bank_rule_{args.scenario}",
         {"protocol": {"scenario": args.scenario, "driver": not args.no_driver,
                       "duration_s": DURATION_S, "outage": list(OUTAGE),
                       "state": names.ROAD_MODEL_STATE},
          "tie_tolerance_rad": tolerance, "rows": rows})


if __name__ == "__main__":
    main()
