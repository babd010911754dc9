"""What the axis-error states learn where there is nothing to learn: two triads of a consumer
IMU whose scales and axes are exact, through the Kalman filter linearised about the truth.

The simulator draws no scale error and no misalignment here (``scale_sigma`` and
``misalignment_sigma_rad`` 0; the rest of the class's errors as usual), so every scale and
tilt the estimator's axis-error states (:attr:`mhe.problem.ProblemConfig.axis_error_sigma`)
end up with is a bias of the model, not of a filter's linearisation: the pass is
:func:`mhe.bound.causal_bound`'s, the Kalman filter about the true trajectory, through 180 s
of GNSS. Printed per node rate (``accel_average_hz``) and per axis (forward, lateral,
vertical): the mean estimated scale error, its mean normalised error, and the RMS of the
normalised errors of every axis-error state (1 for a model that fits).

    python benchmarks/axis_error_bias.py [--seeds 1 2 3] [--rates 5 10 20 50]

Writes benchmarks/results/axis_error_bias.json.
"""
from __future__ import annotations

import argparse
import logging
from dataclasses import replace

import numpy as np

from _machine import save
from mhe.bound import axis_error_truth, causal_bound
from mhe.problem import ProblemConfig, vehicle_problem
from models import names
from models.records import Swarm
from models.sim.sensors import ACCEL_PRESETS
from models.sim.simulator import SimConfig, simulate
from single_imu import triads
from swarmnav.commands.reconstruct import parse_axis_errors

AXES = ("forward", "lateral", "vertical")     # a triad's sensors in order: x, y, z


def run_one(seed: int, rate_hz: float, accel: str, duration_s: float) -> dict:
    """One drive: the filter's axis-error estimates at its end, against the truth (zero)."""
    spec = replace(ACCEL_PRESETS[accel], scale_sigma=0.0, misalignment_sigma_rad=0.0)
    sim = SimConfig(scenario="plain", duration_s=duration_s, accel=spec, gps="rtk",
                    seed=seed, reference=None, placement=triads(2))
    drive = simulate(sim)
    swarm = Swarm([replace(s, std=None) for s in drive.swarm_truth.sensors])
    stages = int(round(5.0 * rate_hz))                      # 5-s windows, as the default
    config = ProblemConfig(axis_error_sigma=parse_axis_errors(accel), accel_average_hz=rate_hz,
                           window_stages=stages, shift=max(1, stages // 2))
    problem = vehicle_problem(drive, swarm, config)
    _, info = causal_bound(problem, drive, [], sim=sim, n_samples=0)
    est = info["filtered"]
    n = len(problem.sensor_ids)
    idx = [list(est.state_names).index(k) for k in names.axis_error_names(n)]
    x, sigma = est.x[-1, idx], np.sqrt(est.var[-1, idx])
    z = (x - axis_error_truth(problem, drive)) / sigma
    return {"seed": seed, "rate_hz": rate_hz, "scale": x[:n].tolist(),
            "scale_sigma": sigma[:n].tolist(), "z": z.tolist()}


def summarise(rows: list[dict]) -> str:
    """Per node rate: per axis the mean scale error and z, and the RMS z of all states."""
    lines = ["| node rate Hz | drives | " + " | ".join(f"{a} scale (z)" for a in AXES)
             + " | RMS z, all axis-error states |", "|---" * 6 + "|"]
    for rate in sorted({r["rate_hz"] for r in rows}):
        sel = [r for r in rows if r["rate_hz"] == rate]
        scale = np.array([r["scale"] for r in sel])                 # (drives, S)
        z = np.array([r["z"] for r in sel])
        n = scale.shape[1]
        cells = [f"{scale[:, i::3].mean():+.4f} ({z[:, :n][:, i::3].mean():+.1f})"
                 for i in range(3)]
        lines.append(f"| {rate:g} | {len(sel)} | " + " | ".join(cells)
                     + f" | {np.sqrt(np.mean(z ** 2)):.2f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--rates", nargs="+", type=float, default=[5.0, 10.0, 20.0, 50.0],
                    help="node rates (accelerometer averaging), Hz")
    ap.add_argument("--accel", default="mpu6050", choices=sorted(ACCEL_PRESETS))
    ap.add_argument("--duration", type=float, default=180.0, help="s of GNSS")
    args = ap.parse_args()
    if any(not r > 0 for r in args.rates) or not args.duration > 0:
        ap.error("--rates and --duration must be positive")
    logging.basicConfig(level=logging.WARNING)
    rows = []
    for rate in args.rates:
        for seed in args.seeds:
            rows.append(run_one(seed, rate, args.accel, args.duration))
            z = np.array(rows[-1]["z"])
            print(f"rate {rate:g} Hz seed {seed}: RMS z {np.sqrt(np.mean(z ** 2)):.2f}", flush=True)
    table = summarise(rows)
    print(table)
    save("axis_error_bias", {"rows": rows, "table": table, "accel": args.accel,
                             "duration_s": args.duration})


if __name__ == "__main__":
    main()
