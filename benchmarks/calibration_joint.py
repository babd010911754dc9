"""Joint (errors-in-variables) calibration against known-motion: accuracy over seeds on the
tactical reference and on one with a noisier gyro, consistency, and the time of both in one run.

    python benchmarks/calibration_joint.py [--seeds 3] [--duration 120] [--sensors 5]
        [--gyro-factor 5] [--speed-duration 600] [--speed-sensors 12]
        [--lengths 120 300 600] [--counts 4 8 12] [--scaling-sensors 6]
        [--scaling-duration 120] [--speed-only] [--estimates FILE.json]

``--speed-only`` runs only the speed part (``--speed-duration`` x ``--speed-sensors``, seed 1);
``--estimates`` writes that run's joint estimates and stds (to compare two versions).
Prints the figures and writes benchmarks/results/calibration_joint.json.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import time


import numpy as np

from _machine import save
from calibration import calibrate_known_motion
from calibration.joint import JointConfig, calibrate_joint
from calibration.parameters import axis_error_in_chart
from models.sim import SimConfig, simulate
from models.sim.reference import ReferenceSpec


def _errors(res, drive, with_crb=False):
    err, std, crb = [], [], []
    for s in res.usable():
        t = drive.swarm_truth.by_id(s.id)
        err.append(np.concatenate([t.position_m - s.position, axis_error_in_chart(s.axis, t.axis),
                                   [t.bias_ms2 - s.bias_ms2, t.scale - s.scale]]))
        std.append(np.concatenate([s.std["position_m"], s.std["axis_rad"],
                                   [s.std["bias_ms2"], s.std["scale"]]]))
        crb.append(np.concatenate([s.crb["position_m"], s.crb["axis_rad"],
                                   [s.crb["bias_ms2"], s.crb["scale"]]]))
    if with_crb:
        return np.array(err), np.array(std), np.array(crb)
    return np.array(err), np.array(std)


def _reference(gyro_factor: float) -> ReferenceSpec:
    base = ReferenceSpec("tactical")
    return dataclasses.replace(base, name=f"gyro x{gyro_factor:g}",
                               gyro_density_rads_rthz=gyro_factor * base.gyro_density_rads_rthz)


def accuracy(gyro_factor: float, seeds: int, duration: float, sensors: int) -> dict:
    spec = _reference(gyro_factor)
    jc = JointConfig(gyro_density_rads_rthz=spec.gyro_density_rads_rthz)
    rows = {"known": ([], [], [], [], []), "joint": ([], [], [], [], [])}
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
                rows[name][4].append(seed)
                continue
            e, s, c = _errors(res, drive, with_crb=True)
            rows[name][0].append(e)
            rows[name][1].append(s)
            rows[name][2].append(wall)
            rows[name][3].append(c)
    out = {"reference": spec.name, "seeds": seeds, "duration_s": duration, "sensors": sensors}
    print(f"\nreference {spec.name}: {seeds} seeds x {duration:g} s x {sensors} sensors")
    print(f"  {'':6s} {'pos RMSE mm (x y z)':>22s} {'axis mrad':>10s} {'bias mm/s2':>11s} "
          f"{'NE RMS':>7s} {'time s':>7s}")
    for name, (errs, stds, walls, crbs, failed) in rows.items():
        if not errs:
            out[name] = {"failed_seeds": failed}
            continue
        e, s, c = np.concatenate(errs), np.concatenate(stds), np.concatenate(crbs)
        rmse = np.sqrt(np.mean(e ** 2, axis=0))
        rmse_over_crb = rmse / np.sqrt(np.mean(c ** 2, axis=0))
        ne = float(np.sqrt(np.mean((e / s) ** 2)))
        out[name] = {"position_rmse_m": rmse[:3].tolist(),
                     "axis_rmse_rad": float(np.sqrt(np.mean(e[:, 3:5] ** 2))),
                     "bias_rmse_ms2": float(rmse[5]), "scale_rmse": float(rmse[6]),
                     "normalised_error_rms": ne,
                     "normalised_error_rms_per_param": np.sqrt(np.mean((e / s) ** 2, 0)).tolist(),
                     "mean_std_position_m": np.mean(s[:, :3], axis=0).tolist(),
                     "rmse_over_rms_crb_per_param": rmse_over_crb.tolist(),
                     "mean_time_s": float(np.mean(walls)), "runs": len(errs),
                     "failed_seeds": failed}
        print(f"  {name:6s} {' '.join(f'{v * 1e3:6.2f}' for v in rmse[:3]):>22s} "
              f"{out[name]['axis_rmse_rad'] * 1e3:10.3f} {rmse[5] * 1e3:11.3f} {ne:7.2f} "
              f"{np.mean(walls):7.2f}")
        print(f"  {'':6s} RMSE / rms CRB (px py pz a1 a2 b s): "
              f"{' '.join(f'{v:.2f}' for v in rmse_over_crb)}"
              + (f"; failed seeds {failed}" if failed else ""))
    return out


def scaling(lengths, counts, sensors: int, duration: float) -> dict:
    """Joint time against the drive length (``sensors`` fixed) and the sensor count
    (``duration`` fixed), known-motion beside it."""
    out = {"vs_length": [], "vs_sensors": []}
    print("\nscaling (joint, known-motion in brackets)")
    for key, cases in (("vs_length", [(d, sensors) for d in lengths]),
                       ("vs_sensors", [(duration, n) for n in counts])):
        for d, n in cases:
            row = speed(d, n, quiet=True)
            out[key].append(row)
            print(f"  {n:3d} sensors x {d:5.0f} s: joint {row['joint_s']:7.2f} s "
                  f"({row['joint_iterations']} iterations, {row['joint_status']}), "
                  f"known {row['known_s']:.2f} s")
    return out


def _estimates(res) -> dict:
    """Estimates and reported stds by sensor, and the time offset (a comparison's input)."""
    out = {"time_offset_s": res.time_offset_s, "time_offset_std_s": res.time_offset_std_s,
           "sensors": {}}
    for s in res.usable():
        out["sensors"][s.id] = {
            "value": np.concatenate([s.position, np.atleast_1d(s.bias), [s.scale]]).tolist(),
            "axis": np.asarray(s.axis).tolist(),
            "std": np.concatenate([s.std["position_m"], np.atleast_1d(s.std["bias_ms2"]),
                                   [s.std["scale"]]]).tolist(),
            "axis_std": np.asarray(s.std["axis_rad"]).tolist()}
    return out


def _solves(rows) -> str:
    return ", ".join(f"({r['build_s']:.2f}, {r['solve_s']:.2f}, {r['iterations']}, "
                     f"{r['offset_step_s']:.3g})" for r in rows or [])


def speed(duration: float, sensors: int, quiet: bool = False) -> dict:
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
           "joint_iterations": st.get("iterations"), "n_variables": st.get("n_variables"),
           "joint_status": joint.status, "offset_steps_s": st.get("offset_steps_s"),
           "joint_solves": st.get("offset_solves"),
           "estimates": _estimates(joint) if joint.success else None}
    if quiet:
        return out
    print(f"\nspeed, {sensors} sensors x {duration:g} s: known {t_known:.2f} s, joint "
          f"{t_joint:.2f} s (ratio {t_joint / t_known:.1f}; target: joint <= 60 s); stages "
          f"{out['joint_stages_s']}, {out['joint_iterations']} iterations, "
          f"{out['n_variables']} variables; per linearisation (build s, solve s, iterations, "
          f"offset step s): {_solves(out['joint_solves'])}")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--sensors", type=int, default=5)
    ap.add_argument("--gyro-factor", type=float, default=5.0)
    ap.add_argument("--speed-duration", type=float, default=600.0)
    ap.add_argument("--speed-sensors", type=int, default=12)
    ap.add_argument("--lengths", type=float, nargs="+", default=[120.0, 300.0, 600.0])
    ap.add_argument("--counts", type=int, nargs="+", default=[4, 8, 12])
    ap.add_argument("--scaling-sensors", type=int, default=6)
    ap.add_argument("--scaling-duration", type=float, default=120.0)
    ap.add_argument("--speed-only", action="store_true",
                    help="only the speed part (--speed-duration x --speed-sensors)")
    ap.add_argument("--estimates", default=None,
                    help="write the speed run's joint estimates and stds to this JSON file")
    args = ap.parse_args(argv)
    if args.speed_only:
        row = speed(args.speed_duration, args.speed_sensors)
        if args.estimates:
            with open(args.estimates, "w") as fh:
                json.dump(row["estimates"], fh, indent=1)
        save("calibration_joint_speed", {"speed": row})
        return
    figures = {"accuracy": [accuracy(1.0, args.seeds, args.duration, args.sensors),
                            accuracy(args.gyro_factor, args.seeds, args.duration, args.sensors)]}
    figures["speed"] = speed(args.speed_duration, args.speed_sensors)
    figures["scaling"] = scaling(args.lengths, args.counts, args.scaling_sensors,
                                 args.scaling_duration)
    save("calibration_joint", figures)


if __name__ == "__main__":
    main()
