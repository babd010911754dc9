"""Calibration benchmark: accuracy and consistency over seeds, identifiability on a plain road,
speed against the per-sample formulation, and scaling with drive length and sensor count.

    python benchmarks/calibration_accuracy.py [--seeds 5] [--duration 600]

Prints the figures and writes benchmarks/results/calibration.json.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from calibration import CalibrationConfig, calibrate_known_motion
from calibration.motion import ReferenceMotion
from calibration.nlp import build_nlp
from calibration.initial import coarse_parameters
from calibration.parameters import axis_error_in_chart
from calibration.per_sample import solve_per_sample
from calibration.statistics import swarm_statistics
from models.sim import SimConfig, simulate

HERE = Path(__file__).resolve().parent

PARAMS = ["px", "py", "pz", "axis_1", "axis_2", "bias", "scale"]
TARGETS = {"position_m": 5e-3, "axis_rad": 5e-4, "bias_ms2": 5e-4}


def _errors(res, drive):
    err, crb, std = [], [], []
    for s in res.usable():
        t = drive.swarm_truth.by_id(s.id)
        err.append(np.concatenate([t.position_m - s.position, axis_error_in_chart(s.axis, t.axis),
                                   [t.bias_ms2 - s.bias_ms2, t.scale - s.scale]]))
        crb.append(np.concatenate([s.crb["position_m"], s.crb["axis_rad"],
                                   [s.crb["bias_ms2"], s.crb["scale"]]]))
        std.append(np.concatenate([s.std["position_m"], s.std["axis_rad"],
                                   [s.std["bias_ms2"], s.std["scale"]]]))
    return np.array(err), np.array(crb), np.array(std)


def accuracy(accel: str, seeds: int, duration: float, scenario="calibration"):
    errs, crbs, stds, times, offs = [], [], [], [], []
    for seed in range(1, seeds + 1):
        drive = simulate(SimConfig(scenario=scenario, duration_s=duration, n_sensors=12,
                                   accel=accel, seed=seed))
        res = calibrate_known_motion(drive)
        if not res.success:
            print(f"  seed {seed}: {res.status}")
            continue
        e, c, s = _errors(res, drive)
        errs.append(e), crbs.append(c), stds.append(s), times.append(res.solve_time_s)
        offs.append(res.time_offset_s)
    e, c, s = (np.concatenate(x) for x in (errs, crbs, stds))
    rmse = np.sqrt(np.mean(e ** 2, axis=0))
    root_crb = np.sqrt(np.mean(c ** 2, axis=0))
    ne = np.sqrt(np.mean((e / s) ** 2, axis=0))
    out = {"accel": accel, "scenario": scenario, "seeds": seeds, "duration_s": duration,
           "rmse": dict(zip(PARAMS, rmse.tolist())),
           "sqrt_mean_crb": dict(zip(PARAMS, root_crb.tolist())),
           "rmse_over_sqrt_crb": dict(zip(PARAMS, (rmse / root_crb).tolist())),
           "normalised_error_rms": dict(zip(PARAMS, ne.tolist())),
           "mean_solve_s": float(np.mean(times)), "time_offset_s": offs}
    print(f"{accel} on {scenario}, {seeds} seeds x 12 sensors x {duration:.0f} s:")
    for k, p in enumerate(PARAMS):
        print(f"  {p:7s} RMSE {rmse[k]:.3g}  sqrt(mean CRB) {root_crb[k]:.3g}  "
              f"ratio {rmse[k] / root_crb[k]:.2f} (target <= 1.2)  NE rms {ne[k]:.2f} (0.7-1.5)")
    print(f"  targets: position 5 mm -> {1e3 * rmse[:3].max():.2f} mm; axis 0.5 mrad -> "
          f"{1e3 * rmse[3:5].max():.3f} mrad; bias 0.5 mm/s^2 -> {1e3 * rmse[5]:.3f} mm/s^2")
    return out


def plain_identifiability(duration: float):
    drive = simulate(SimConfig(scenario="plain", duration_s=duration, n_sensors=12, seed=1))
    res = calibrate_known_motion(drive)
    flags = [f.line() for f in res.identifiability]
    params = sorted({f.parameter for f in res.identifiability})
    print(f"plain road {duration:.0f} s: {res.status}; {len(flags)} flags on {params}")
    for line in flags[:4]:
        print("  " + line)
    return {"status": res.status, "flagged_parameters": params, "flags": flags}


def speed(duration: float, per_sample_s: float):
    drive = simulate(SimConfig(scenario="calibration", duration_s=duration, n_sensors=12, seed=1))
    t0 = time.perf_counter()
    res = calibrate_known_motion(drive, CalibrationConfig(split=1.0))
    known = time.perf_counter() - t0
    # the same model on a slice, both ways, offset fixed at the estimate
    ref = ReferenceMotion(drive.reference, drive.origin_deg)
    sl = slice(100, 100 + int(per_sample_s * drive.accel_rate_hz))
    mo = ref.at(drive.accel_t[sl], res.time_offset_s)
    x = drive.accel[sl]
    t0 = time.perf_counter()
    st = swarm_statistics(mo, x, np.isfinite(x), np.zeros(len(mo), int), 1, False)
    start = [coarse_parameters(s)[0] for s in st]
    a = build_nlp(12, 1, False).solve(st, start, [2.5e-3] * 12)
    stats_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    b = solve_per_sample(mo, x, start, [2.5e-3] * 12)
    per_sample = time.perf_counter() - t0
    dp = max(float(np.max(np.abs(u.position - v.position))) for u, v in zip(a.params, b.params))
    print(f"speed: known motion, 12 sensors x {duration:.0f} s at 100 Hz (all stages): "
          f"{known:.2f} s (target <= 1 s)")
    print(f"  on a {per_sample_s:.0f} s slice: statistics + NLP {stats_s:.3f} s, per-sample IPOPT "
          f"{per_sample:.2f} s (ratio {per_sample / stats_s:.0f}x; {b.status}); "
          f"max position difference {dp:.2e} m")
    return {"known_motion_total_s": known, "slice_s": per_sample_s, "statistics_slice_s": stats_s,
            "per_sample_slice_s": per_sample, "ratio": per_sample / stats_s,
            "max_position_difference_m": dp}


def scaling(lengths, counts):
    out = {"length": [], "sensors": []}
    for d in lengths:
        drive = simulate(SimConfig(scenario="calibration", duration_s=d, n_sensors=12, seed=2))
        t0 = time.perf_counter()
        calibrate_known_motion(drive)
        out["length"].append({"duration_s": d, "time_s": time.perf_counter() - t0})
    for n in counts:
        drive = simulate(SimConfig(scenario="calibration", duration_s=lengths[-1], n_sensors=n,
                                   seed=2))
        t0 = time.perf_counter()
        calibrate_known_motion(drive)
        out["sensors"].append({"n_sensors": n, "time_s": time.perf_counter() - t0})
    print("scaling with length (12 sensors): " + ", ".join(
        f"{r['duration_s']:.0f} s -> {r['time_s']:.2f} s" for r in out["length"]))
    print(f"scaling with sensors ({lengths[-1]:.0f} s): " + ", ".join(
        f"{r['n_sensors']} -> {r['time_s']:.2f} s" for r in out["sensors"]))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--per-sample-slice", type=float, default=20.0)
    ap.add_argument("--quick", action="store_true", help="skip the adxl345/mpu6050 tables")
    args = ap.parse_args(argv)
    result = {"accuracy": [accuracy("adxl355", args.seeds, args.duration)]}
    if not args.quick:
        for accel in ("adxl345", "mpu6050"):
            result["accuracy"].append(accuracy(accel, max(2, args.seeds // 2), args.duration))
    result["plain"] = plain_identifiability(args.duration)
    result["speed"] = speed(args.duration, args.per_sample_slice)
    result["scaling"] = scaling([args.duration / 4, args.duration / 2, args.duration], [3, 6, 12])
    out = HERE / "results" / "calibration_accuracy.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
