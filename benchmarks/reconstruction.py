"""Reconstruction accuracy benchmark: the seed's Table I protocol beside the posterior
Cramer-Rao bound.

Realisations (seeds ``seed .. seed+runs-1``) of a simulated drive (``--scenario``, ``--sensors``
x ``--accel`` at 100 Hz, RTK GPS at 10 Hz) with one GPS outage; for each estimator the max
planimetric, altimetric, roll, pitch and yaw errors during the outage (the Table I figures),
mean and standard deviation over the realisations, beside the issue's targets and beside the
bound of the same realisations (:mod:`mhe.bound`: the full-horizon NLP's information about the
true trajectory; the expected max error of an efficient estimator from posterior samples). Also:
the ratio estimator / bound of the mean max errors (goal <= 1.5 for the smoother), and the RMS
of the normalised errors (error / reported sigma, goal 0.7-1.5) in the outage and overall.
Estimators:

* ``ekf`` / ``rts``: the EKF on the same model and its RTS smoother (the baseline);
* ``mhe``: the sliding-window MHE (window and shift of ``ProblemConfig``, ``--mhe-solver``),
  re-initialised from GPS where a window lost the track, as ``swarmnav reconstruct`` runs it;
* ``smoother``: the full-horizon NLP (Gauss-Newton, :mod:`mhe.smoother`) from the MHE pass,
  or from the RTS pass where it does not converge from the MHE's (``mhe.reconstruct``).

    python benchmarks/reconstruction.py --runs 10 --duration 600 --outage 150:300 --workers 2
    python benchmarks/reconstruction.py --scenario mountain --runs 4 --workers 2
    python benchmarks/reconstruction.py --runs 50 --resume ...      # run the seeds it lacks
    python benchmarks/reconstruction.py --summarise --out A --with B  # seeds of two runs as one

Writes benchmarks/results/<--out>.json and .md (default ``reconstruction_<scenario>``). Speed
is measured by ``benchmarks/reconstruction_speed.py``. The issue's targets (5-min outage, 50
realisations, smoothed): mean max planimetric <= 0.32 m, altimetric <= 0.033 m, pitch <=
0.0067 deg, roll <= 0.0034 deg.
"""
from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np

from mhe.bound import drive_bound
from mhe.ekf import ekf_rts, stage_model
from mhe.filter import FilterConfig, SlidingWindow
from mhe.initialise import InitialisationConfig, initialise
from mhe.problem import ProblemConfig, vehicle_problem
from models.vehicle import VEHICLE_MODELS
from mhe.reconstruct import (SpecOnly, gps_reinitialiser, outage_mask, smooth_from,
                             window_solver)
from mhe.result import to_trajectory
from models import names
from models.sim import SimConfig, simulate
from swarmnav import metrics
from swarmnav.commands.simulate import parse_outage
from swarmnav.errors import InputError, UsageError
from swarmnav.io import runlog

TARGETS = {"planimetric_m": 0.32, "altimetric_m": 0.033, "pitch_deg": 0.0067,
           "roll_deg": 0.0034}
RESULTS = Path(__file__).parent / "results"
METHODS = ("smoother", "mhe", "mhe_strict", "rts", "ekf")


def method_of(row) -> str:
    """A row's method; ``mhe_strict`` for the MHE run with near-converged windows failed and
    predicted (``FilterConfig.gn_acceptable=None``, the default before 0.25; rows of that time
    carry no ``gn_acceptable``)."""
    if row["method"] == "mhe" and row.get("gn_acceptable") is None:
        return "mhe_strict"
    return row["method"]


def _row(seed, est, drive, outage, wall, duration, extra=None):
    m = metrics.evaluate(to_trajectory(est), drive.truth, [outage])
    o = m["outages"][0]
    return {"seed": seed, "method": est.method, "wall_s": wall,
            "realtime_factor": duration / wall,
            **{q: o[q]["max"] for q in metrics.QUANTITIES},
            "nees_rms": m["overall"]["nees_rms"], "nees_rms_outage": o["nees_rms"],
            "status_not_ok": int(np.sum(est.status != "ok")), **(extra or {})}


def run_one(seed, scenario, duration, outage, sensors, accel, mhe_solver, samples,
            baseline=True, vehicle_model="kinematic", driver=True):
    """Every estimator and the bound on one realisation: a list of rows, the smoother's last.
    ``baseline=False`` leaves the EKF+RTS rows out (its pass is then made only if the smoother
    needs it as a second start); ``vehicle_model`` is the estimator's
    (:attr:`ProblemConfig.vehicle_model`), ``driver=False`` drives the road's reference line."""
    logging.basicConfig(level=logging.WARNING)
    config = ProblemConfig(vehicle_model=vehicle_model)
    sim = SimConfig(scenario=scenario, duration_s=duration, n_sensors=sensors, accel=accel,
                    gps="rtk", seed=seed, driver=None if driver else False)
    drive = simulate(sim)
    problem = vehicle_problem(drive, drive.swarm_truth, config)
    keep = outage_mask(drive.gps.t, [outage])
    bundle = problem.bundle(drive, keep)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]), keep)
    rows = []
    tic = time.perf_counter()
    _, binfo = drive_bound(problem, drive, [outage], sim=sim, n_samples=samples, seed=seed)
    fig = binfo["outages"][0]
    rows.append({"seed": seed, "method": "bound", "wall_s": time.perf_counter() - tic,
                 **{q: fig[q]["expected_max"] for q in metrics.QUANTITIES},
                 "max_sigma": {q: fig[q]["max_sigma"] for q in metrics.QUANTITIES},
                 "std_max": {q: fig[q]["std_max"] for q in metrics.QUANTITIES}})
    passes = {}

    def rts():
        if "rts" not in passes:
            tic = time.perf_counter()
            passes["ekf"], passes["rts"] = ekf_rts(problem, bundle, x0, p0)
            passes["wall"] = time.perf_counter() - tic
        return passes["rts"]

    if baseline:
        rts()
        for est in (passes["ekf"], passes["rts"]):
            rows.append(_row(seed, est, drive, outage, passes["wall"], duration,
                             {"nis_per_row": est.info["nis_per_row"]}))
    # the product's paths (mhe.reconstruct): the MHE re-initialised from GPS where a window
    # lost the track, the smoother from the RTS pass where it does not converge from the MHE's
    mhe, wall, fc = run_mhe(problem, drive, bundle, keep, x0, p0, mhe_solver)
    info = mhe.info
    rows.append(_row(seed, mhe, drive, outage, wall, duration,
                     {"windows": info["windows"], "failed": info["failed"],
                      "reinitialised": sum(r.recovered == "re-initialised"
                                           for r in mhe.windows),
                      "iterations_mean": info["iterations_mean"],
                      "iterations_max": info["iterations_max"], "solver": mhe_solver,
                      "gn_acceptable": fc.gn_acceptable}))
    tic = time.perf_counter()
    sm = smooth_from(problem, bundle, x0, p0, [("mhe", lambda: mhe), ("ekf+rts", rts)])
    wall = time.perf_counter() - tic
    rows.append(_row(seed, sm, drive, outage, wall, duration,
                     {k: sm.info[k] for k in ("iterations", "steps", "state_bound_nodes",
                                              "nonholonomic_bound_nodes", "start")}))
    return rows


def run_mhe(problem, drive, bundle, keep, x0, p0, mhe_solver: str = "gauss-newton"):
    """The product's sliding-window MHE (re-initialised from GPS where a window lost the
    track): ``(estimate, wall s, FilterConfig)``."""
    config = problem.config
    win = (window_solver(problem) if mhe_solver == "ipopt"
           else SpecOnly(problem.spec(config.window_stages)))
    tic = time.perf_counter()
    fc = FilterConfig(shift=config.shift, solver=mhe_solver)
    mhe = SlidingWindow(win, fc, stage_model(problem)).run(
        bundle, x0, p0, reinitialise=gps_reinitialiser(problem, drive, bundle, keep,
                                                       InitialisationConfig()))
    mhe.state_names = problem.model.state_names
    return mhe, time.perf_counter() - tic, fc


def run_filters(problem, drive, outage) -> dict:
    """The EKF's and the MHE's max planimetric error in an outage, their normalised errors and
    their own largest planimetric sigma there (``ekf_planimetric_m``, ``ekf_nees_e``, ...
    ``mhe_max_sigma_m``)."""
    keep = outage_mask(drive.gps.t, [outage])
    bundle = problem.bundle(drive, keep)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]), keep)
    ekf, _ = ekf_rts(problem, bundle, x0, p0)
    mhe, _, _ = run_mhe(problem, drive, bundle, keep, x0, p0)
    out = {}
    for name, est in (("ekf", ekf), ("mhe", mhe)):
        o = metrics.evaluate(to_trajectory(est), drive.truth, [outage])["outages"][0]
        out[f"{name}_planimetric_m"] = float(o["planimetric_m"]["max"])
        out[f"{name}_nees_e"], out[f"{name}_nees_n"] = (float(o["nees_rms"][c]) for c in "en")
        sel = (est.t >= outage[0]) & (est.t <= outage[0] + outage[1])
        i, j = names.index(est.state_names, "e", "n")
        out[f"{name}_max_sigma_m"] = float(np.sqrt(est.var[sel, i] + est.var[sel, j]).max())
    return out


def show(rows) -> None:
    """Print a realisation's rows, one short JSON line each."""
    for r in rows:
        print(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()
                          if k not in ("nees_rms", "nees_rms_outage", "steps", "max_sigma",
                                       "std_max")}), flush=True)


PROTOCOL_KEYS = ("scenario", "duration", "outage", "sensors", "accel", "mhe_solver", "samples",
                 "no_baseline", "vehicle_model", "no_driver")


def read_rows(path: Path) -> tuple[dict | None, list[dict]]:
    """The protocol and the rows of the realisations a run wrote whole to ``path`` (a seed's
    rows are appended together, the smoother's last)."""
    lines = runlog.read(path)
    whole = {r["seed"] for r in lines.rows if r["method"] == "smoother"}
    return lines.protocol, [r for r in lines.rows if r["seed"] in whole]


def _stat(v) -> dict:
    v = np.asarray(v, float)
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if v.size > 1 else 0.0,
            "median": float(np.median(v))}


def failed(row) -> bool:
    """A smoother that did not converge (every node flagged), or any estimate whose errors
    are not finite numbers (a diverged pass), is a failure: listed, never scored."""
    if row["method"] == "smoother" and row.get("status_not_ok", 0) > 0:
        return True
    values = [row.get(q) for q in metrics.QUANTITIES]
    return any(v is None or not np.isfinite(v) for v in values)


def summary(rows) -> dict:
    """Per method: mean and standard deviation over realisations of the max errors (Table I),
    their ratio to the bound (of the means, and per realisation), the normalised-error RMS."""
    out = {}
    bound = {r["seed"]: r for r in rows if r["method"] == "bound"}
    for method in ("bound",) + METHODS:
        sel = [r for r in rows if method_of(r) == method and not failed(r)]
        entry = {"runs": len(sel),
                 "failed_seeds": [r["seed"] for r in rows if method_of(r) == method
                                  and failed(r)]}
        if not sel:
            if entry["failed_seeds"]:
                out[method] = entry          # every run failed: listed, nothing scored
            continue
        for q in metrics.QUANTITIES + ("wall_s",):
            entry[q] = _stat([r[q] for r in sel])
        if method != "bound" and bound:
            entry["ratio_to_bound"] = {
                q: entry[q]["mean"] / out["bound"][q]["mean"] for q in metrics.QUANTITIES}
            entry["ratio_per_run"] = {q: _stat([r[q] / bound[r["seed"]][q] for r in sel
                                                if r["seed"] in bound])
                                      for q in metrics.QUANTITIES}
        if method == "bound":
            entry["max_sigma"] = {q: _stat([r["max_sigma"][q] for r in sel])
                                  for q in metrics.QUANTITIES}
        else:
            for key in ("nees_rms", "nees_rms_outage"):
                comps = sel[0][key].keys()
                entry[key] = {c: float(np.sqrt(np.mean([r[key][c] ** 2 for r in sel])))
                              for c in comps}
        out[method] = entry
    return out


def markdown(summ: dict, protocol: dict) -> str:
    """Table I beside the targets and the bound, the ratios and the normalised errors."""
    qs = metrics.QUANTITIES
    lines = [f"# Table I: {protocol['scenario']} road, {protocol['runs']} runs, "
             f"{protocol['sensors']} x {protocol['accel']}, RTK GPS, "
             f"{protocol['duration']:g}-s drive, outage {protocol['outage']}", "",
             "Mean +- standard deviation over realisations of the maximum error during the "
             "outage. `bound`: the posterior Cramer-Rao bound of the same realisations (expected "
             "max error of an efficient estimator). Ratio: estimator mean / bound mean.", "",
             "| output | " + " | ".join(qs) + " |", "|---|" + "---|" * len(qs)]
    scored = {m: e for m, e in summ.items() if e["runs"]}
    for method, e in scored.items():
        lines.append(f"| {method} ({e['runs']}) | " + " | ".join(
            f"{e[q]['mean']:.4g} +- {e[q]['std']:.2g}" for q in qs) + " |")
    lines.append("| target | " + " | ".join(f"{TARGETS[q]:.4g}" if q in TARGETS else "-"
                                            for q in qs) + " |")
    if "bound" in summ:
        lines.append("| bound max sigma | " + " | ".join(
            f"{summ['bound']['max_sigma'][q]['mean']:.4g}" for q in qs) + " |")
    for method, e in summ.items():
        if e["failed_seeds"]:
            lines.append(f"\n{method}: not converged (left out) on seeds {e['failed_seeds']}")
    lines += ["", "Median over realisations (a run that diverged moves the mean, not this):",
              "", "| output | " + " | ".join(qs) + " |", "|---|" + "---|" * len(qs)]
    for method, e in scored.items():
        lines.append(f"| {method} | " + " | ".join(f"{e[q]['median']:.4g}" for q in qs) + " |")
    lines += ["", "Ratio to the bound (goal <= 1.5):", "",
              "| output | " + " | ".join(qs) + " |", "|---|" + "---|" * len(qs)]
    for method, e in scored.items():
        if "ratio_to_bound" in e:
            lines.append(f"| {method} | " + " | ".join(f"{e['ratio_to_bound'][q]:.2f}"
                                                      for q in qs) + " |")
    lines += ["", "Normalised errors RMS, outage | overall (goal 0.7-1.5):", ""]
    for method, e in scored.items():
        if "nees_rms" in e:
            lines.append(f"- {method}: " + " ".join(f"{k} {v:.2f}" for k, v in
                                                    e["nees_rms_outage"].items())
                         + " | " + " ".join(f"{k} {v:.2f}" for k, v in e["nees_rms"].items()))
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1, help="first realisation's seed")
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--outage", default="150:300", help="START:LEN s")
    ap.add_argument("--scenario", default="plain")
    ap.add_argument("--sensors", type=int, default=12)
    ap.add_argument("--accel", default="adxl355", help="sensor class (simulator preset)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--mhe-solver", default="gauss-newton")
    ap.add_argument("--samples", type=int, default=200, help="posterior samples of the bound")
    ap.add_argument("--no-baseline", action="store_true",
                    help="leave the EKF+RTS baseline out (sensor class and count studies)")
    ap.add_argument("--vehicle-model", choices=VEHICLE_MODELS, default="kinematic",
                    help="the estimator's vehicle model (ProblemConfig.vehicle_model)")
    ap.add_argument("--no-driver", action="store_true",
                    help="drive the road's reference line (SimConfig(driver=False))")
    ap.add_argument("--out", default=None)
    ap.add_argument("--summarise", action="store_true",
                    help="only summarise the rows a (running or stopped) run has written")
    ap.add_argument("--resume", action="store_true",
                    help="keep the rows <out>.jsonl holds and run only the seeds it lacks")
    ap.add_argument("--with", dest="merge", nargs="+", default=[], metavar="OUT",
                    help="with --summarise: also the rows of these runs' --out (the same "
                         "protocol, other seeds), summarised as one")
    args = ap.parse_args()
    try:
        run(ap, args)
    except InputError as err:
        ap.error(str(err))


def run(ap, args):
    try:
        start, length = parse_outage(args.outage)
    except UsageError as err:
        ap.error(str(err))
    out = args.out or f"reconstruction_{args.scenario}"
    seeds = range(args.seed, args.seed + args.runs)
    RESULTS.mkdir(exist_ok=True)
    partial = RESULTS / f"{out}.jsonl"
    if args.summarise:
        rows, protocol = [], None
        for name in [out] + args.merge:
            path = RESULTS / f"{name}.jsonl"
            if not path.exists():
                ap.error(f"{path}: no rows to summarise (run without --summarise first, or "
                         "give its --out)")
            theirs, more = read_rows(path)
            if theirs is not None and protocol is not None and theirs != protocol:
                ap.error(f"{path}: another protocol than the first file's ("
                         + ", ".join(runlog.protocol_difference(theirs, protocol)) + ")")
            if theirs is not None:
                protocol = theirs
                vars(args).update(theirs)
            twice = sorted({r["seed"] for r in more} & {r["seed"] for r in rows})
            if twice:
                ap.error(f"{path}: seeds {twice} are already in an earlier file: the runs "
                         "merged must be of other seeds")
            rows += more
        args.runs = len({r["seed"] for r in rows})
        result = {"protocol": vars(args), "targets": TARGETS, "rows": rows,
                  "summary": summary(rows)}
        table = markdown(result["summary"], vars(args))
        print(table)
        (RESULTS / f"{out}.json").write_text(json.dumps(result, indent=2, default=float))
        (RESULTS / f"{out}.md").write_text(table)
        return
    protocol = {k: vars(args)[k] for k in PROTOCOL_KEYS}
    with (runlog.RunLog.resume(partial, protocol) if args.resume and partial.exists()
          else runlog.RunLog.create(partial, protocol)) as rows_log:
        done = {r["seed"] for r in rows_log.rows if r["method"] == "smoother"}
        if args.resume:
            seeds = [s for s in seeds if s not in done]
            print(f"resuming {partial}: {len(done)} realisations there, {len(seeds)} to run",
                  flush=True)
        jobs = {s: (s, args.scenario, args.duration, (start, length), args.sensors,
                    args.accel, args.mhe_solver, args.samples, not args.no_baseline,
                    args.vehicle_model, not args.no_driver)
                for s in seeds}
        if args.workers > 1:
            from swarmnav.cluster import connect, run_logged
            with connect(workers=args.workers) as client:
                lost = run_logged(client, run_one, jobs, rows_log, "reconstruction", "run",
                                  on_row=lambda seed, rows: show(rows))
            for seed, message in lost.items():
                print(f"seed {seed} not finished ({message}); --resume runs it", flush=True)
        else:
            for job in jobs.values():
                rows = run_one(*job)
                rows_log.append(rows)
                show(rows)
    _, rows = read_rows(partial)
    args.runs = len({r["seed"] for r in rows})
    result = {"protocol": vars(args), "targets": TARGETS, "rows": rows,
              "summary": summary(rows)}
    table = markdown(result["summary"], vars(args))
    print(table)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{out}.json").write_text(json.dumps(result, indent=2, default=float))
    (RESULTS / f"{out}.md").write_text(table)


if __name__ == "__main__":
    main()
