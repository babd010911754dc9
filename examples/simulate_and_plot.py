"""Simulate a short drive on the built-in plain road and draw its figures.

    python examples/simulate_and_plot.py [OUT_DIR]
"""
import sys
from pathlib import Path

import numpy as np

from models.sim import SimConfig, simulate
from swarmnav.io import summarize_drive, write_drive
from swarmnav.plots.drive import plot_drive

out = Path(sys.argv[1] if len(sys.argv) > 1 else "example_drive")
drive = simulate(SimConfig(scenario="plain", duration_s=90.0, n_sensors=12, accel="adxl355",
                           gps="rtk", outages=((30.0, 20.0),), seed=1))
speed = np.linalg.norm(drive.truth.v_n, axis=1)
print(f"{drive.duration_s:.0f} s, {len(drive.sensor_ids)} sensors, {len(drive.gps)} GPS fixes, "
      f"mean speed {speed.mean():.1f} m/s")
out.mkdir(parents=True, exist_ok=True)
write_drive(drive, out / "drive", overwrite=True)
print(summarize_drive(drive))
for path in plot_drive(drive, out / "plots", swarm=drive.swarm_truth):
    print(f"wrote {path}")
