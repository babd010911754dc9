"""Reading and writing a 10-minute drive (100 Hz, 12 sensors), as ratios to a plain NumPy
baseline (``numpy.savetxt``/``numpy.loadtxt`` of the same accelerometer table) in the same run.

    python benchmarks/io.py [--duration 600]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from _machine import machine, save
from models.sim import SimConfig, simulate
from swarmnav.io import read_drive, write_drive


def timed(fun):
    start = time.perf_counter()
    out = fun()
    return time.perf_counter() - start, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=600.0)
    args = parser.parse_args()
    drive = simulate(SimConfig(scenario="plain", duration_s=args.duration, outages=((200.0, 100.0),)))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "drive"
        t_write, _ = timed(lambda: write_drive(drive, folder))
        t_read, back = timed(lambda: read_drive(folder))
        table = np.column_stack([drive.accel_t, drive.accel])
        t_np_write, _ = timed(lambda: np.savetxt(Path(tmp) / "a.csv", table, fmt="%.10g", delimiter=","))
        t_np_read, _ = timed(lambda: np.loadtxt(Path(tmp) / "a.csv", delimiter=","))
    figures = {"duration_s": args.duration, "accel_rows": len(drive.accel_t),
               "write_drive_s": t_write, "read_drive_s": t_read,
               "numpy_accel_write_s": t_np_write, "numpy_accel_read_s": t_np_read,
               "write_ratio_to_numpy_accel": t_write / t_np_write,
               "read_ratio_to_numpy_accel": t_read / t_np_read,
               "roundtrip_max_accel_error_ms2": float(np.max(np.abs(back.accel - drive.accel)))}
    print(f"machine: {machine()}")
    for k, v in figures.items():
        print(f"{k:32s} {v:.4g}")
    save("io", figures)


if __name__ == "__main__":
    main()
