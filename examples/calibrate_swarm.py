"""Calibrate a simulated swarm against the reference GPS/INS and compare with the truth.

    python examples/calibrate_swarm.py [OUT_DIR]
"""
import sys
from pathlib import Path

import numpy as np

import calibration
from models.sim import SimConfig, simulate
from swarmnav.io import write_swarm

out = Path(sys.argv[1] if len(sys.argv) > 1 else "example_calibration")
drive = simulate(SimConfig(scenario="calibration", duration_s=180.0, n_sensors=6, seed=7))
result = calibration.calibrate(drive, calibration.CalibrationConfig(split=0.5))
if not result.success:
    sys.exit(f"calibration failed: {result.status}: {result.message}")
print(result.summary())
estimate, truth = result.to_swarm(), drive.swarm_truth
print("\nsensor   position error [mm]        1-sigma [mm]            axis error [mrad]")
for est, true in zip(estimate.sensors, truth.sensors):
    error = (est.position_m - true.position_m) * 1e3
    sigma = np.asarray(est.std["position_m"]) * 1e3
    angle = np.arccos(np.clip(est.axis @ true.axis, -1.0, 1.0)) * 1e3
    print(f"{est.id:6s}  {np.array2string(error, precision=1):24s}  "
          f"{np.array2string(sigma, precision=1):22s}  {angle:.2f}")
out.mkdir(parents=True, exist_ok=True)
write_swarm(estimate, out / "swarm.json")
print(f"\nwrote {out / 'swarm.json'}")
