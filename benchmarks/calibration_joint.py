"""Joint (errors-in-variables) calibration against known-motion: accuracy over seeds on the
tactical reference and on one with a noisier gyro, consistency, and the time of both in one run.

    python benchmarks/calibration_joint.py [--seeds 3] [--duration 120] [--sensors 5]
        [--gyro-factor 5] [--speed-duration 600] [--speed-sensors 12]

Prints the figures and writes benchmarks/results/calibration_joint.json.
"""
from __future__ import annotations

import argparse
import dataclasses
import time


import numpy as np

from _machine import save
from calibration import calibrate_known_motion
from calibration.joint import JointConfig, calibrate_joint
from calibration.parameters import axis_error_in_chart
from models.sim import SimConfig, simulate
from models.sim.reference import ReferenceSpec


def _errors(res, drive):
    err, std = [], []
    for s in res.usable():
        t = drive.swarm_truth.by_id(s.id)
        err.append(np.concatenate([t.position_m - s.position, axis_error_in_chart(s.axis, t.axis),
                                   [t.bias_ms2 - s.bias_ms2, t.scale - s.scale]]))
        std.append(np.concatenate([s.std["position_m"], s.std["axis_rad"],
                                   [s.std["bias_ms2"], s.std["scale"]]]))
    return np.array(err), np.array(std)


def _reference(gyro_factor: float) -> ReferenceSpec:
    base = ReferenceSpec("tactical")
    return dataclasses.replace(base, name=f"gyro x{gyro_factor:g}",
                               gyro_density_rads_rthz=gyro_factor * base.gyro_density_rads_rthz)


def accuracy(gyro_factor: float, seeds: int, duration: float, sensors: int) -> dict:
    spec = _reference(gyro_factor)
    jc = JointConfig(gyro_density_rads_rthz=spec.gyro_density_rads_rthz)
    rows = {"known": ([], [], []), "joint": ([], [], [])}
    for seed in range(1, seeds + 1):
        drive = simulate(SimConfig(scenario="calibration", duration_s=duration,
                                   n_sensors=sensors, seed=seed, reference=spec))
        for name, solve in (("known", lambda d: calibrate_known_motion(d)),
                            ("joint", lambda d: calibrate_joint(d, joint=jc))):
            tic = time.perf_counter()
            res = solve(drive)
            wall = time.perf_counter() - tic
            if not res.success:
                print(f"  {name} seed {seed}: failed ({res.message})")
                continue
            e, s = _errors(res, drive)
            rows[name][0].append(e)
            rows[name][1].append(s)
            rows[name][2].append(wall)
    out = {"reference": spec.name, "seeds": seeds, "duration_s": duration, "sensors": sensors}
    print(f"\nreference {spec.name}: {seeds} seeds x {duration:g} s x {sensors} sensors")
    print(f"  {'':6s} {'pos RMSE mm (x y z)':>22s} {'axis mrad':>10s} {'bias mm/s2':>11s} "
          f"{'NE RMS':>7s} {'time s':>7s}")
    for name, (errs, stds, walls) in rows.items():
        if not errs:
            out[name] = None
            continue
        e, s = np.concatenate(errs), np.concatenate(stds)
        rmse = np.sqrt(np.mean(e ** 2, axis=0))
        ne = float(np.sqrt(np.mean((e / s) ** 2)))
        out[name] = {"position_rmse_m": rmse[:3].tolist(),
                     "axis_rmse_rad": float(np.sqrt(np.mean(e[:, 3:5] ** 2))),
                     "bias_rmse_ms2": float(rmse[5]), "scale_rmse": float(rmse[6]),
                     "normalised_error_rms": ne,
                     "normalised_error_rms_per_param": np.sqrt(np.mean((e / s) ** 2, 0)).tolist(),
                     "mean_std_position_m": np.mean(s[:, :3], axis=0).tolist(),
                     "mean_time_s": float(np.mean(walls)), "runs": len(errs)}
        print(f"  {name:6s} {' '.join(f'{v * 1e3:6.2f}' for v in rmse[:3]):>22s} "
              f"{out[name]['axis_rmse_rad'] * 1e3:10.3f} {rmse[5] * 1e3:11.3f} {ne:7.2f} "
              f"{np.mean(walls):7.2f}")
    return out


def speed(duration: float, sensors: int) -> dict:
    drive = simulate(SimConfig(scenario="calibration", duration_s=duration, n_sensors=sensors,
                               seed=1))
    tic = time.perf_counter()
    known = calibrate_known_motion(drive)
    t_known = time.perf_counter() - tic
    tic = time.perf_counter()
    joint = calibrate_joint(drive)
    t_joint = time.perf_counter() - tic
    st = joint.stats
    out = {"duration_s": duration, "sensors": sensors, "known_s": t_known, "joint_s": t_joint,
           "ratio_joint_over_known": t_joint / t_known, "joint_success": joint.success,
           "known_success": known.success,
           "joint_stages_s": {k: st.get(k) for k in ("known_motion_s", "build_s", "solve_s",
                                                      "uncertainty_s")},
           "joint_iterations": st.get("iterations"), "n_variables": st.get("n_variables")}
    print(f"\nspeed, {sensors} sensors x {duration:g} s: known {t_known:.2f} s, joint "
          f"{t_joint:.2f} s (ratio {t_joint / t_known:.1f}; target: joint <= 60 s); stages "
          f"{out['joint_stages_s']}, {out['joint_iterations']} iterations, "
          f"{out['n_variables']} variables")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--sensors", type=int, default=5)
    ap.add_argument("--gyro-factor", type=float, default=5.0)
    ap.add_argument("--speed-duration", type=float, default=600.0)
    ap.add_argument("--speed-sensors", type=int, default=12)
    args = ap.parse_args(argv)
    figures = {"accuracy": [accuracy(1.0, args.seeds, args.duration, args.sensors),
                            accuracy(args.gyro_factor, args.seeds, args.duration, args.sensors)]}
    figures["speed"] = speed(args.speed_duration, args.speed_sensors)
    save("calibration_joint", figures)


if __name__ == "__main__":
    main()
