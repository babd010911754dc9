"""Which linearisation makes the gyro-free filter sure of itself through a long outage.

On the drives of the single-IMU study (:func:`single_imu.study_drive`: the nominal swarm
aligned against the fixes kept, the axis-error states on, ``--vehicle-model`` with its
priors, default ``auto``) three filters run through the outage:

* ``mhe``: the product's sliding-window MHE, and the same with ``--arrival second-order``
  (:mod:`mhe.second_order`: the arrival prior carried by the divided-difference filter);
* ``ekf``: the EKF of ``reconstruct --method ekf``;
* the Kalman forward pass (:func:`mhe.kalman.forward_backward`) linearised about the MHE's
  own filtered estimate, with the states of ``--swap`` taken from the truth instead
  (``--swap vx``: the forward speed; a comma list swaps several; ``none``: about the
  estimate alone; ``all``: about the truth, which is the causal bound's filter,
  :func:`mhe.bound.causal_bound`).

For each filter, the max horizontal error in the outage and the RMS normalised errors there
(error over the filter's own sigma): east, north, height, pitch and yaw
(:func:`swarmnav.metrics.evaluate`), and the forward speed ``vx`` against the truth in the
estimator's state vector (:func:`mhe.bound.truth_states`). Prints a table per drive and the
pooled one; writes ``benchmarks/results/filter_linearisation.json``.

    python benchmarks/filter_linearisation.py [--configs triad1 triad2] [--seeds 1 5 8]
                                              [--outage 120] [--swap none --swap vx ...]
                                              [--vehicle-model auto|kinematic|lateral|road]
"""
from __future__ import annotations

import argparse
import logging
from dataclasses import replace

import numpy as np

from _machine import save
from mhe.bound import NO_HUBER, truth_states
from mhe.ekf import stage_model
from mhe.initialise import initialise
from mhe.kalman import forward_backward
from mhe.problem import (VEHICLE_MODEL_CHOICES, ProblemConfig, axis_error_nodes,
                         vehicle_problem)
from mhe.reconstruct import outage_mask, reconstruct
from mhe.result import Estimate, to_trajectory
from single_imu import CONFIGS, study_drive
from swarmnav import metrics
from swarmnav.alignment import align
from swarmnav.commands.reconstruct import parse_axis_errors

SWAPS = ("none", "vx", "wz", "wy", "yaw", "pitch", "all")
COMPONENTS = ("e", "n", "u", "pitch", "yaw", "vx")


def scores(est: Estimate, drive, truth_x: np.ndarray, outage) -> dict:
    """Max horizontal error (m) and RMS normalised errors in the outage of one estimate;
    ``finite``: False where the estimate is not finite there (a filter that diverged)."""
    sel = (est.t >= outage[0]) & (est.t < outage[0] + outage[1])
    if not (np.all(np.isfinite(est.x[sel])) and np.all(np.isfinite(est.var[sel]))):
        return {"finite": False, "max_m": float("nan"), **{k: float("nan") for k in COMPONENTS}}
    m = metrics.evaluate(to_trajectory(est), drive.truth, [outage])["outages"][0]
    out = {"finite": True, "max_m": float(m["planimetric_m"]["max"]),
           **{k: float(m["nees_rms"][k]) for k in COMPONENTS[:-1]}}
    i = list(est.state_names).index("vx")
    z = (est.x[sel, i] - truth_x[sel, i]) / np.sqrt(est.var[sel, i])
    out["vx"] = float(np.sqrt(np.mean(z ** 2)))
    return out


def run_drive(config: str, seed: int, outage_s: float, swaps: list[str],
              vehicle_model: str = "auto") -> dict:
    """Every filter of the module docstring on one drive: ``{name: scores}``."""
    sim, drive, nominal, outage = study_drive(config, outage_s, seed)
    keep = outage_mask(drive.gps.t, [outage])
    aligned = align(drive, nominal, keep, "auto")
    config_ = axis_error_nodes(ProblemConfig(axis_error_sigma=parse_axis_errors("mpu6050"),
                                             vehicle_model=vehicle_model))
    problem = vehicle_problem(aligned.drive, aligned.swarm, config_, keep)
    names = list(problem.model.state_names)
    unknown = sorted({n for swap in swaps if swap not in ("none", "all")
                      for n in swap.split(",")} - set(names))
    if unknown:             # before any filter runs
        raise SystemExit(f"filter_linearisation.py: --swap: unknown state(s) {unknown}; the "
                         f"estimator's states are {', '.join(names)}")
    rec = reconstruct(aligned.drive, aligned.swarm, "mhe", [outage], config=config_)
    ekf = reconstruct(aligned.drive, aligned.swarm, "ekf", [outage], config=config_).filtered
    bundle = replace(problem.bundle(aligned.drive, keep), huber_k=NO_HUBER)
    x0, p0 = initialise(problem, aligned.drive, float(bundle.t_nodes[0]), keep)
    truth_x, _ = truth_states(problem, drive, bundle.t_nodes, sim=sim)
    model = stage_model(problem)
    second = reconstruct(aligned.drive, aligned.swarm, "mhe", [outage],
                         config=replace(config_, arrival="second-order")).filtered
    out = {"mhe": scores(rec.filtered, drive, truth_x, outage),
           "mhe, second-order arrival": scores(second, drive, truth_x, outage),
           "ekf": scores(ekf, drive, truth_x, outage)}
    for swap in swaps:
        x_lin = truth_x.copy() if swap == "all" else rec.filtered.x.copy()
        for name in ([] if swap in ("none", "all") else swap.split(",")):
            x_lin[:, names.index(name)] = truth_x[:, names.index(name)]
        res = forward_backward(model, bundle, x0, p0, x_lin,
                               np.zeros((bundle.n_stages, model.nw)), smooth=False)
        est = Estimate("ekf", bundle.t_nodes.copy(), res.x_filt, res.var_filt,
                       np.full(bundle.n_stages + 1, "ok", dtype=object), tuple(names))
        out[f"about the estimate, {swap} from the truth" if swap not in ("none", "all") else
            {"none": "about the estimate", "all": "about the truth"}[swap]] = scores(
                est, drive, truth_x, outage)
    return out


def table(results: list[dict]) -> str:
    """Markdown: per drive and pooled (RMS over the drives where the filter stayed finite,
    ``k of n`` where it did not everywhere), a row per filter."""
    head = ("| drive | filter | max m | " + " | ".join(f"NE {c}" for c in COMPONENTS) + " |\n"
            + "|---|---|---|" + "---|" * len(COMPONENTS))
    lines = [head]
    for r in results:
        for name, s in r["filters"].items():
            lines.append(f"| {r['config']} seed {r['seed']} | {name} | {s['max_m']:.0f} | "
                         + " | ".join(f"{s[c]:.2f}" for c in COMPONENTS) + " |")
    for name in results[0]["filters"]:
        rows = [r["filters"][name] for r in results if r["filters"][name]["finite"]]
        if not rows:
            lines.append(f"| pooled | {name} | not finite on any drive |")
            continue
        count = (f"{len(rows)} drives" if len(rows) == len(results) else
                 f"{len(rows)} of {len(results)} drives finite")
        lines.append(f"| pooled, {count} | {name} | "
                     f"{np.mean([s['max_m'] for s in rows]):.0f} | "
                     + " | ".join(f"{np.sqrt(np.mean([s[c] ** 2 for s in rows])):.2f}"
                                  for c in COMPONENTS) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", nargs="+", default=["triad1", "triad2"], choices=list(CONFIGS))
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 5, 8])
    ap.add_argument("--outage", type=float, default=120.0, help="outage length, s")
    ap.add_argument("--vehicle-model", default="auto", choices=VEHICLE_MODEL_CHOICES,
                    help="the estimator's vehicle model, as reconstruct's")
    ap.add_argument("--swap", action="append", default=None, metavar="STATES",
                    help="states the pass takes from the truth, e.g. vx or wz,alz (repeatable; "
                         f"default {' '.join(SWAPS)})")
    args = ap.parse_args()
    logging.basicConfig(level=logging.ERROR)
    swaps = args.swap or list(SWAPS)
    results = []
    for config in args.configs:
        for seed in args.seeds:
            filters = run_drive(config, seed, args.outage, swaps, args.vehicle_model)
            results.append({"config": config, "seed": seed, "filters": filters,
                            "vehicle_model": args.vehicle_model})
            print(f"{config} seed {seed}: " + "; ".join(
                f"{k} {v['max_m']:.0f} m, u {v['u']:.2f}, vx {v['vx']:.2f}"
                for k, v in filters.items()), flush=True)
    text = table(results)
    print(text)
    save("filter_linearisation" + ("" if args.vehicle_model == "auto" else
                                   f"_{args.vehicle_model}"),
         {"outage_s": args.outage, "vehicle_model": args.vehicle_model, "results": results,
          "table": text})


if __name__ == "__main__":
    main()
