"""MHE options against each other on the same realisations: the measurements behind the
sliding window's defaults.

For each seed, one simulated drive of the Table I protocol (``--scenario``, ``--duration``,
12 x ADXL355 at 100 Hz, RTK GPS at 10 Hz, one ``--outage``) and the MHE pass that
``swarmnav reconstruct`` runs (Gauss-Newton windows, re-initialised from GPS where a window lost
the track) once per option set; per run the CPU time, the failed and accepted windows and the
max errors during the outage with the normalised-error RMS there, and the EKF's max errors on
the same drive as the yardstick (``--ekf``). An option set is ``key=value`` pairs joined by
commas: ``window`` (stages), ``shift``, ``gn_acceptable`` (``none`` for None), ``gn_tol``,
``gn_max_iter``, ``inflate``, ``arrival`` (``linearised`` or ``second-order``); ``default`` is
the defaults.

    python benchmarks/mhe_options.py --seeds 8 11 5 --options default gn_acceptable=none
    python benchmarks/mhe_options.py --duration 120 --outage 60:30 --seeds 1 2 3 \\
        --options default window=200,shift=200 arrival=second-order --warm-up --no-ekf

Writes benchmarks/results/<--out>.json.
"""
from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

from mhe.ekf import ekf_rts, stage_model
from mhe.filter import FilterConfig, SlidingWindow
from mhe.initialise import InitialisationConfig, initialise
from mhe.problem import ProblemConfig, vehicle_problem
from mhe.reconstruct import SpecOnly, gps_reinitialiser, outage_mask
from mhe.result import to_trajectory
from models.sim import SimConfig, simulate
from swarmnav import metrics
from swarmnav.commands.simulate import parse_outage
from swarmnav.errors import UsageError

RESULTS = Path(__file__).parent / "results"
FILTER_KEYS = {"shift": int, "gn_acceptable": float, "gn_tol": float, "gn_max_iter": int,
               "inflate": float, "arrival": str}


def parse_options(text: str) -> tuple[int | None, dict]:
    """``"window=200,shift=200"`` -> ``(200, {"shift": 200})``; ``"default"`` -> ``(None, {})``."""
    if text == "default":
        return None, {}
    window, kw = None, {}
    for part in text.split(","):
        key, _, value = part.partition("=")
        if key == "window":
            window = int(value)
        elif key in FILTER_KEYS:
            kw[key] = None if value.lower() == "none" else FILTER_KEYS[key](value)
        else:
            raise ValueError(f"unknown option {key!r} in {text!r}: expected window or one of "
                             f"{sorted(FILTER_KEYS)}")
    FilterConfig(**kw)          # a wrong value (an unknown arrival) fails here, before any run
    return window, kw


def _outage_figures(est, drive, outage) -> dict:
    m = metrics.evaluate(to_trajectory(est), drive.truth, [outage])
    o = m["outages"][0]
    return {**{q: o[q]["max"] for q in metrics.QUANTITIES}, "nees_rms_outage": o["nees_rms"]}


def run_seed(seed, scenario, duration, outage, options, with_ekf, warm_up=False
             ) -> list[dict]:
    """The MHE pass with each option set (and the EKF) on one realisation: rows.
    ``warm_up``: run the first option once untimed (builds, compiles and caches), so that a
    short drive's first timing holds no set-up."""
    config = ProblemConfig()
    drive = simulate(SimConfig(scenario=scenario, duration_s=duration, n_sensors=12,
                               accel="adxl355", gps="rtk", seed=seed))
    problem = vehicle_problem(drive, drive.swarm_truth, config)
    keep = outage_mask(drive.gps.t, [outage])
    bundle = problem.bundle(drive, keep)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]), keep)
    rows = []
    if with_ekf:
        ekf, _ = ekf_rts(problem, bundle, x0, p0)
        rows.append({"seed": seed, "options": "ekf", **_outage_figures(ekf, drive, outage)})
    for i, text in enumerate([options[0]] * warm_up + list(options)):
        window, kw = parse_options(text)
        fc = FilterConfig(**{"shift": config.shift, **kw})
        win = SpecOnly(problem.spec(window or config.window_stages))
        tic = time.process_time()
        est = SlidingWindow(win, fc, stage_model(problem)).run(
            bundle, x0, p0, reinitialise=gps_reinitialiser(problem, drive, bundle, keep,
                                                           InitialisationConfig()))
        cpu = time.process_time() - tic
        if warm_up and i == 0:
            continue
        est.state_names = problem.model.state_names
        rows.append({"seed": seed, "options": text, "cpu_s": cpu,
                     "realtime_factor_cpu": duration / cpu, "window_stages": win.spec.n_stages,
                     "shift": fc.shift, "gn_acceptable": fc.gn_acceptable,
                     "arrival": fc.arrival,
                     "failed": est.info["failed"],
                     "accepted": sum(w.status == "Solved_To_Acceptable_Level"
                                     for w in est.windows),
                     "iterations_mean": est.info["iterations_mean"],
                     **_outage_figures(est, drive, outage)})
    for r in rows:
        print(json.dumps({k: (round(v, 4) if isinstance(v, float) else
                              {a: round(b, 2) for a, b in v.items()} if isinstance(v, dict)
                              else v) for k, v in r.items()}), flush=True)
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[8, 11, 5])
    ap.add_argument("--scenario", default="plain")
    ap.add_argument("--duration", type=float, default=420.0)
    ap.add_argument("--outage", default="60:300", help="START:LEN s")
    ap.add_argument("--options", nargs="+", default=["default", "gn_acceptable=none"])
    ap.add_argument("--no-ekf", action="store_true", help="leave the EKF yardstick out")
    ap.add_argument("--warm-up", action="store_true",
                    help="run the first option once untimed on each drive (short drives)")
    ap.add_argument("--out", default="mhe_options")
    args = ap.parse_args()
    for text in args.options:
        try:
            parse_options(text)
        except ValueError as err:
            ap.error(str(err))
    logging.basicConfig(level=logging.ERROR)
    try:
        start, length = parse_outage(args.outage)
    except UsageError as err:
        ap.error(str(err))
    rows = [r for s in args.seeds for r in run_seed(s, args.scenario, args.duration,
                                                     (start, length), args.options,
                                                     not args.no_ekf, args.warm_up)]
    RESULTS.mkdir(exist_ok=True)
    path = RESULTS / f"{args.out}.json"
    path.write_text(json.dumps({"protocol": vars(args), "rows": rows}, indent=2, default=float))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
