"""Constrained calibration benchmark: what each kind of constraint buys (sigma with and without,
beside the constrained Cramer-Rao bound) on the simulator's calibration drive, p_z on a plain
road with and without rigid boards, and the cost of the constraints (time ratios in one run).

The swarm: ``--boards`` boards, each a triad (three orthogonal sensors, 3 cm apart) at a random
tilt, all of one part number (common scale), simulated with ``same_sensors`` so that the
constraints are true. Prints tables and writes JSON to ``benchmarks/results/``.

    python benchmarks/calibration_constraints.py [--duration 300] [--plain-duration 600]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from calibration import CalibrationConfig, calibrate
from calibration.constraints import (AxisInCone, AxisInPlane, Bounds, Common, ConstraintSet,
                                     Fix, Orthogonal, RigidBoard)
from calibration.constraints_layer import cayley
from models.records import SensorCalibration, Swarm
from models.sim import SimConfig, simulate

HERE = Path(__file__).resolve().parent

OUT = HERE / "results" / "calibration_constraints.json"
OFFSETS = np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [0.0, 0.03, 0.0]])
GROUPS = {"position": ("position_m", slice(0, 3)), "pz": ("position_m", slice(2, 3)),
          "axis": ("axis_rad", slice(0, 2)), "bias": ("bias_ms2", None),
          "scale": ("scale", None)}


def board_swarm(n_boards: int, seed: int):
    rng = np.random.default_rng(seed)
    sensors, boards = [], []
    scale = 1.0 + rng.normal(0, 0.005)
    for b in range(n_boards):
        rot = cayley(rng.normal(scale=0.4, size=3))
        pos = np.array([rng.uniform(0.3, 3.0), rng.uniform(-0.7, 0.7), rng.uniform(0.4, 1.6)])
        ids = []
        for k in range(3):
            sid = f"b{b}s{k}"
            ids.append(sid)
            sensors.append(SensorCalibration(sid, pos + rot @ OFFSETS[k], rot[:, k],
                                             float(rng.normal(0, 0.03)), scale))
        boards.append(RigidBoard(f"board {b}", tuple(ids), tuple(map(tuple, OFFSETS)),
                                 tuple(map(tuple, np.eye(3)))))
    return Swarm(sensors), boards


def constraint_sets(swarm: Swarm, boards):
    s = swarm.sensors
    ids = tuple(swarm.ids)
    first = [b.sensors[0] for b in boards]
    return {
        "fix (CAD position, one per board)": ConstraintSet(tuple(
            Fix(f"cad {sid}", (sid,), position_m=tuple(swarm.by_id(sid).position_m))
            for sid in first)),
        "bounds (2 cm box, 5 mg bias)": ConstraintSet(tuple(
            Bounds(f"box {x.id}", (x.id,), tuple(x.position_m - 0.02),
                   tuple(x.position_m + 0.02), (x.bias_ms2 - 0.05, x.bias_ms2 + 0.05))
            for x in s)),
        "boards (rigid)": ConstraintSet(tuple(boards)),
        "triads (orthogonal)": ConstraintSet(tuple(Orthogonal(f"triad {k}", b.sensors)
                                                   for k, b in enumerate(boards))),
        "plane (true face)": ConstraintSet(tuple(
            AxisInPlane(f"face {x.id}", (x.id,), tuple(np.cross(x.axis, [0.3, 0.5, 0.8])))
            for x in s)),
        "cone (5 deg)": ConstraintSet(tuple(AxisInCone(f"cone {x.id}", (x.id,), tuple(x.axis),
                                                       np.radians(5.0)) for x in s)),
        "common scale (one part number)": ConstraintSet((Common("lot", ids, scale=True),)),
    }


def _sig(est, kind, group):
    key, sl = GROUPS[group]
    d = getattr(est, kind)
    return np.atleast_1d(np.asarray(d[key], float))[sl if sl is not None else slice(None)]


def gains(free, res, constrained):
    """Median over the sensors a set constrains (``constrained``: ids) of sigma_with /
    sigma_without per group, and the same for the CRB (a set that fixes one sensor per board
    leaves the others' sigmas as they were: a median over all would hide what it buys)."""
    out = {}
    for group in GROUPS:
        r_std, r_crb = [], []
        for e in res.usable():
            if e.id not in constrained:
                continue
            f = free.by_id(e.id)
            r_std.append(_sig(e, "std", group) / _sig(f, "std", group))
            r_crb.append(_sig(e, "crb", group) / _sig(f, "crb", group))
        out[group] = {"std_ratio": float(np.median(np.concatenate(r_std))),
                      "crb_ratio": float(np.median(np.concatenate(r_crb)))}
    return out


def run_calibration_drive(duration, n_boards, seed):
    swarm, boards = board_swarm(n_boards, seed)
    drive = simulate(SimConfig(scenario="calibration", duration_s=duration, placement=swarm,
                               same_sensors=True, seed=seed))
    calibrate(drive)                       # warm-up: CasADi builds, caches
    tic = time.perf_counter()
    free = calibrate(drive)
    t_free = time.perf_counter() - tic
    rows = {}
    print(f"\ncalibration drive {duration:.0f} s, {len(swarm.ids)} sensors on {n_boards} boards"
          f" (unconstrained: {t_free:.2f} s)")
    print(f"{'constraint':<34}" + "".join(f"{g:>16}" for g in GROUPS) + f"{'time x':>8}")
    print(f"{'':<34}" + "".join(f"{'std/CRB ratio':>16}" for _ in GROUPS))
    print("(sigma with / without the set: median over the sensors it constrains)")
    for name, cs in constraint_sets(swarm, boards).items():
        calibrate(drive, CalibrationConfig(constraints=cs))         # warm-up (solver build)
        tic = time.perf_counter()
        res = calibrate(drive, CalibrationConfig(constraints=cs))
        wall = time.perf_counter() - tic
        if not res.success:
            print(f"{name:<34} failed: {res.message}")
            rows[name] = {"success": False, "message": res.message}
            continue
        g = gains(free, res, {sid for c in cs.constraints for sid in c.sensors})
        err = [np.linalg.norm(e.position - drive.swarm_truth.by_id(e.id).position_m)
               for e in res.usable()]
        rows[name] = {"success": True, "gains": g, "time_s": wall,
                      "time_ratio": wall / t_free, "position_error_rms_m":
                      float(np.sqrt(np.mean(np.square(err))))}
        print(f"{name:<34}" + "".join(f"{g[k]['std_ratio']:>8.3f}/{g[k]['crb_ratio']:<7.3f}"
                                      for k in GROUPS) + f"{wall / t_free:>8.2f}")
    return {"duration_s": duration, "n_boards": n_boards, "unconstrained_time_s": t_free,
            "sets": rows}


def run_plain(duration, n_boards, seed, threshold=0.02):
    swarm, boards = board_swarm(n_boards, seed)
    drive = simulate(SimConfig(scenario="plain", duration_s=duration, placement=swarm,
                               same_sensors=True, seed=seed))
    out = {}
    for label, cfg in (("free", CalibrationConfig()),
                       ("boards", CalibrationConfig(constraints=ConstraintSet(tuple(boards))))):
        tic = time.perf_counter()
        res = calibrate(drive, cfg)
        wall = time.perf_counter() - tic
        val = [e.validation_rms_ms2 for e in res.usable()]
        print(f"  validation RMS median {np.median(val) * 1e3:.2f} mm/s^2")
        pz = np.array([e.crb["position_m"][2] for e in res.usable()])
        err = np.array([e.position[2] - drive.swarm_truth.by_id(e.id).position_m[2]
                        for e in res.usable()])
        flags = [f for f in res.identifiability if f.parameter == "pz"]
        out[label] = {"success": res.success, "pz_crb_m": pz.tolist(),
                      "pz_error_m": err.tolist(), "pz_flags": len(flags), "time_s": wall}
        print(f"plain road {duration:.0f} s, {label:>6}: p_z CRB median {np.median(pz) * 1e3:.1f}"
              f" mm, max {pz.max() * 1e3:.1f} mm; |error| max {np.abs(err).max() * 1e3:.1f} mm;"
              f" {len(flags)} of {len(pz)} sensors flagged (> {threshold * 1e3:.0f} mm); "
              f"{wall:.2f} s")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--plain-duration", type=float, default=600.0)
    ap.add_argument("--boards", type=int, default=4)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    result = {"calibration": run_calibration_drive(args.duration, args.boards, args.seed),
              "plain": run_plain(args.plain_duration, args.boards, args.seed)}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=1))
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
