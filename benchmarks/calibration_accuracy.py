"""Known-motion calibration benchmark: accuracy and consistency over seeds (adxl355, adxl345,
mpu6050 on the ``calibration`` scenario, 12 sensors, tactical reference), what each step of the
errors-in-variables treatment buys, identifiability on a plain road, speed against the
per-sample IPOPT formulation, and how time grows with drive length and sensor count.

    python benchmarks/calibration_accuracy.py [--seeds 20] [--duration 600] [--quick]

Prints the tables and writes benchmarks/results/calibration_accuracy.json. Times are wall
clock on this machine and only compared as ratios within one run.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from calibration import CalibrationConfig, calibrate_known_motion
from calibration.motion import MotionConfig, ReferenceMotion
from calibration.nlp import build_nlp
from calibration.parameters import SensorParameters, axis_error_in_chart
from calibration.per_sample import solve_per_sample
from calibration.statistics import swarm_statistics
from models.sim import SimConfig, simulate

HERE = Path(__file__).resolve().parent

PARAMS = ["px", "py", "pz", "axis_1", "axis_2", "bias", "scale"]
TARGET_RATIO = 1.2                       # RMSE / sqrt(mean CRB)
TARGET_NE = (0.7, 1.5)                   # RMS of the normalised errors
TARGETS = {"position_m": 5e-3, "axis_rad": 5e-4, "bias_ms2": 5e-4}
TARGET_SPEED_S = 1.0                     # 12 sensors x 10 min at 100 Hz
VARIANTS = {   # what each step buys (the former formulation first)
    "savgol, motion exact (former)": MotionConfig(derivative="savgol", reference_noise=None),
    "central8, motion exact": MotionConfig(reference_noise=None),
    "central8, weighted, no attenuation correction":
        MotionConfig(attenuation_correction=False),
    "central8, weighted, corrected (default)": MotionConfig(),
}


def _vectors(d: dict) -> np.ndarray:
    return np.concatenate([d["position_m"], d["axis_rad"], [d["bias_ms2"], d["scale"]]])


def _errors(res, drive):
    """Per usable sensor: error, CRB, std, motion-known CRB (S, 7) each."""
    err, crb, std, known = [], [], [], []
    for s in res.usable():
        t = drive.swarm_truth.by_id(s.id)
        err.append(np.concatenate([t.position_m - s.position, axis_error_in_chart(s.axis, t.axis),
                                   [t.bias_ms2 - s.bias_ms2, t.scale - s.scale]]))
        crb.append(_vectors(s.crb))
        std.append(_vectors(s.std))
        known.append(_vectors(s.crb_known_motion or s.crb))
    return tuple(np.array(x) for x in (err, crb, std, known))


def _table(errs, crbs, stds, knowns):
    e, c, s, k = (np.concatenate(x) for x in (errs, crbs, stds, knowns))
    rmse = np.sqrt(np.mean(e ** 2, axis=0))
    root_crb = np.sqrt(np.mean(c ** 2, axis=0))
    root_known = np.sqrt(np.mean(k ** 2, axis=0))
    ne = np.sqrt(np.mean((e / s) ** 2, axis=0))
    worst = np.max(np.abs(e), axis=0)
    return rmse, root_crb, root_known, ne, worst


def _summary(rmse, root_crb, root_known, ne, worst, n_sensors_total):
    return {"rmse": dict(zip(PARAMS, rmse.tolist())),
            "sqrt_mean_crb": dict(zip(PARAMS, root_crb.tolist())),
            "sqrt_mean_crb_known_motion": dict(zip(PARAMS, root_known.tolist())),
            "rmse_over_sqrt_crb": dict(zip(PARAMS, (rmse / root_crb).tolist())),
            "rmse_over_sqrt_crb_known_motion": dict(zip(PARAMS, (rmse / root_known).tolist())),
            "normalised_error_rms": dict(zip(PARAMS, ne.tolist())),
            "worst_abs_error": dict(zip(PARAMS, worst.tolist())),
            "sensor_estimates": int(n_sensors_total),
            "targets": {"rmse_position_m": {"target": TARGETS["position_m"],
                                            "value": float(rmse[:3].max())},
                        "rmse_axis_rad": {"target": TARGETS["axis_rad"],
                                          "value": float(rmse[3:5].max())},
                        "rmse_bias_ms2": {"target": TARGETS["bias_ms2"], "value": float(rmse[5])},
                        "worst_position_m": float(worst[:3].max()),
                        "worst_axis_rad": float(worst[3:5].max()),
                        "worst_bias_ms2": float(worst[5])}}


def _print_table(title, rmse, root_crb, root_known, ne, worst):
    print(title)
    print(f"  {'param':7s} {'RMSE':>9s} {'sqrtCRB':>9s} {'ratio':>6s} {'NE rms':>7s} "
          f"{'worst':>9s} {'sqrtCRB(motion exact)':>22s}")
    for k, p in enumerate(PARAMS):
        print(f"  {p:7s} {rmse[k]:9.3g} {root_crb[k]:9.3g} {rmse[k] / root_crb[k]:6.2f} "
              f"{ne[k]:7.2f} {worst[k]:9.3g} {root_known[k]:22.3g}")
    print(f"  targets: ratio <= {TARGET_RATIO}, NE rms in {TARGET_NE}; RMSE position "
          f"{1e3 * rmse[:3].max():.2f} mm (5), axis {1e3 * rmse[3:5].max():.3f} mrad (0.5), "
          f"bias {1e3 * rmse[5]:.3f} mm/s^2 (0.5); worst position {1e3 * worst[:3].max():.2f} mm, "
          f"axis {1e3 * worst[3:5].max():.3f} mrad, bias {1e3 * worst[5]:.3f} mm/s^2")


def accuracy(accel: str, seeds: list[int], duration: float, variants: dict | None = None,
             scenario: str = "calibration"):
    """The table for one sensor class (and, with ``variants``, one per motion variant on the
    same drives)."""
    variants = variants or {"default": MotionConfig()}
    acc = {name: ([], [], [], [], [], []) for name in variants}
    for seed in seeds:
        drive = simulate(SimConfig(scenario=scenario, duration_s=duration, n_sensors=12,
                                   accel=accel, seed=seed))
        for name, motion in variants.items():
            res = calibrate_known_motion(drive, CalibrationConfig(motion=motion))
            if not res.success:
                print(f"  {accel} seed {seed} {name}: {res.status}")
                continue
            e, c, s, k = _errors(res, drive)
            for lst, v in zip(acc[name], (e, c, s, k, res.solve_time_s, res.time_offset_s)):
                lst.append(v)
    out = {}
    for name, (errs, crbs, stds, knowns, times, offs) in acc.items():
        if not errs:
            out[name] = {"status": "no successful run"}
            continue
        tab = _table(errs, crbs, stds, knowns)
        _print_table(f"{accel} on {scenario}, {len(errs)} seeds x 12 sensors x {duration:.0f} s"
                     f" [{name}]:", *tab)
        out[name] = {"accel": accel, "scenario": scenario, "seeds": len(errs),
                     "duration_s": duration, **_summary(*tab, sum(len(e) for e in errs)),
                     "mean_solve_s": float(np.mean(times)), "time_offset_s": offs}
    return out


def plain_identifiability(duration: float):
    drive = simulate(SimConfig(scenario="plain", duration_s=duration, n_sensors=12, seed=1))
    res = calibrate_known_motion(drive)
    flags = [f.line() for f in res.identifiability]
    params = sorted({f.parameter for f in res.identifiability})
    counts = {p: sum(f.parameter == p for f in res.identifiability) for p in params}
    print(f"plain road {duration:.0f} s, 12 x adxl355: {res.status}; {len(flags)} flags: "
          f"{counts}")
    for line in flags[:4]:
        print("  " + line)
    out = {"status": res.status, "flag_counts": counts, "flags": flags}
    if drive.swarm_truth is not None and res.success:
        e, c, s, k = _errors(res, drive)
        tab = _table([e], [c], [s], [k])
        _print_table("  plain road table (1 seed):", *tab)
        out["table"] = _summary(*tab, len(e))
    return out


def _timed(fn, *args, **kw):
    t0 = time.perf_counter()
    out = fn(*args, **kw)
    return out, time.perf_counter() - t0


def speed(duration: float, slice_s: float, slice_start_s: float = 120.0):
    """Known motion on 12 x ``duration`` at 100 Hz (first call, with the solvers' build, and
    warm), the former formulation in the same run, and statistics + NLP against the per-sample
    IPOPT formulation on a ``slice_s`` slice from ``slice_start_s`` (past the standstill start;
    offset fixed, constant bias, both ways)."""
    drive = simulate(SimConfig(scenario="calibration", duration_s=duration, n_sensors=12, seed=1))
    cfg = CalibrationConfig(split=1.0)
    _, cold = _timed(calibrate_known_motion, drive, cfg)
    res, warm = _timed(calibrate_known_motion, drive, cfg)
    former = dataclasses.replace(cfg, motion=VARIANTS["savgol, motion exact (former)"])
    calibrate_known_motion(drive, former)
    _, former_s = _timed(calibrate_known_motion, drive, former)
    ref = ReferenceMotion(drive.reference, drive.origin_deg, MotionConfig(derivative="savgol"))
    k0 = int(slice_start_s * drive.accel_rate_hz)
    sl = slice(k0, k0 + int(slice_s * drive.accel_rate_hz))
    mo = ref.at(drive.accel_t[sl], res.time_offset_s)
    x = drive.accel[sl]
    sig = [float(drive.noise_density_ms2_rthz * np.sqrt(drive.accel_rate_hz))] * 12
    # both start from the full drive's estimate (a coarse start on a short slice is too far
    # for either to converge in IPOPT's iteration limit)
    start = [SensorParameters(s.position, s.axis, s.scale, s.bias[-1:]) for s in res.sensors]
    build_nlp(12, 1, False)
    t0 = time.perf_counter()
    st = swarm_statistics(mo, x, np.isfinite(x), np.zeros(len(mo), int), 1, False)
    a = build_nlp(12, 1, False).solve(st, start, sig)
    stats_s = time.perf_counter() - t0
    b, per_sample = _timed(solve_per_sample, mo, x, start, sig)
    dp = max(float(np.max(np.abs(u.position - v.position))) for u, v in zip(a.params, b.params))
    stages = {k: v for k, v in res.stats.items() if k.endswith("_s")}
    print(f"speed: known motion, 12 sensors x {duration:.0f} s at 100 Hz, all stages: "
          f"{warm:.2f} s warm (target <= {TARGET_SPEED_S} s), {cold:.2f} s first call (builds "
          f"the IPOPT solvers); former formulation {former_s:.2f} s; stages {stages}")
    print(f"  on a {slice_s:.0f} s slice (savgol motion, offset fixed, same start): statistics + "
          f"NLP {stats_s:.3f} s ({a.status}, {a.iterations} it), per-sample IPOPT {per_sample:.2f}"
          f" s ({b.status}, {b.iterations} it), ratio {per_sample / stats_s:.0f}x; "
          f"max position difference {dp:.2e} m")
    return {"known_motion_warm_s": warm, "known_motion_first_call_s": cold,
            "former_formulation_warm_s": former_s, "stages": stages,
            "slice_s": slice_s, "statistics_slice_s": stats_s, "per_sample_slice_s": per_sample,
            "per_sample_over_statistics": per_sample / stats_s,
            "per_sample_status": b.status, "per_sample_iterations": b.iterations,
            "statistics_status": a.status, "statistics_iterations": a.iterations, "max_position_difference_m": dp,
            "target_s": TARGET_SPEED_S}


def scaling(lengths, counts, repeats: int = 2):
    """Warm wall time (the least of ``repeats``) against drive length and sensor count."""
    out = {"length": [], "sensors": []}

    def best(drive):
        calibrate_known_motion(drive)                  # builds the solvers of this size
        return min(_timed(calibrate_known_motion, drive)[1] for _ in range(repeats))

    for d in lengths:
        drive = simulate(SimConfig(scenario="calibration", duration_s=d, n_sensors=12, seed=2))
        out["length"].append({"duration_s": d, "time_s": best(drive)})
    for n in counts:
        drive = simulate(SimConfig(scenario="calibration", duration_s=lengths[-1], n_sensors=n,
                                   seed=2))
        out["sensors"].append({"n_sensors": n, "time_s": best(drive)})
    print("scaling with length (12 sensors): " + ", ".join(
        f"{r['duration_s']:.0f} s -> {r['time_s']:.2f} s" for r in out["length"]))
    print(f"scaling with sensors ({lengths[-1]:.0f} s): " + ", ".join(
        f"{r['n_sensors']} -> {r['time_s']:.2f} s" for r in out["sensors"]))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20, help="seeds for the adxl355 table")
    ap.add_argument("--other-seeds", type=int, default=20, help="seeds for adxl345, mpu6050")
    ap.add_argument("--ablation-seeds", type=int, default=4)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--per-sample-slice", type=float, default=20.0)
    ap.add_argument("--slice-start", type=float, default=120.0, help="s, per-sample slice start")
    ap.add_argument("--quick", action="store_true", help="adxl355 table and speed only")
    ap.add_argument("--timing-only", action="store_true", help="speed and scaling only "
                    "(writes calibration_accuracy_timing.json)")
    args = ap.parse_args(argv)
    result = {"machine_note": "wall clock; compare only within this run"}
    t0 = time.perf_counter()
    result["speed"] = speed(args.duration, args.per_sample_slice, args.slice_start)
    if args.timing_only:
        result["scaling"] = scaling([args.duration / 4, args.duration / 2, args.duration],
                                    [3, 6, 12])
        out = HERE / "results" / "calibration_accuracy_timing.json"
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(result, indent=2, default=float))
        print(f"wrote {out}")
        return
    result["accuracy"] = {"adxl355": accuracy("adxl355", list(range(1, args.seeds + 1)),
                                              args.duration)["default"]}
    if not args.quick:
        result["ablation_adxl355"] = accuracy("adxl355", list(range(1, args.ablation_seeds + 1)),
                                              args.duration, VARIANTS)
        for accel in ("adxl345", "mpu6050"):
            result["accuracy"][accel] = accuracy(accel, list(range(1, args.other_seeds + 1)),
                                                 args.duration)["default"]
        result["plain"] = plain_identifiability(args.duration)
        result["scaling"] = scaling([args.duration / 4, args.duration / 2, args.duration],
                                    [3, 6, 12])
    result["benchmark_wall_s"] = time.perf_counter() - t0
    out = HERE / "results" / "calibration_accuracy.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2, default=float))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
