"""Speed as a user meets it: ``swarmnav reconstruct`` end to end (a fresh process: reading the
files, the swarm's GNSS check, the start, the solve, the fallback chain, writing), its wall and
CPU time and its peak memory, against the same command with a node at every accelerometer
sample (``--accel-average 0``, the grid before the averaged nodes) in the same run.

* ``smoother``: ``--method smoother`` on a 600-s drive (12 x ADXL355 at 100 Hz, RTK at 10 Hz,
  a 60-s GPS gap in the middle), with the simulator's true swarm (uncalibrated: it is checked
  against GNSS on its first 120 s of fixes) and with a calibrated one (``std`` present: no
  check); target 10 s wall.
* ``mhe``: ``--method mhe`` on a 300-s drive; target 30x real time.
* ``growth``: the smoother on drives of 300, 900, 1800 and 3600 s: wall, CPU and peak memory
  (``ru_maxrss`` of the process); target linear growth and at most 4 GB for an hour.
* ``montecarlo``: one realisation of Table I (420-s plain drive, 5-minute outage, smoother
  and MHE, the bound), in this process on one BLAS thread; target 30 s.

    python benchmarks/speed_targets.py                  # about 10 minutes here
    python benchmarks/speed_targets.py --quick          # shorter drives, a smoke run

Writes benchmarks/results/speed_targets.json. Machines are noisy: the ratios to the
``--accel-average 0`` runs of the same process are the figures to compare between machines.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import save  # noqa: E402

TARGETS = {"smoother_600s_wall_s": 10.0, "mhe_realtime_factor": 30.0,
           "hour_peak_rss_gb": 4.0, "montecarlo_realisation_s": 30.0}


def swarmnav(*args) -> dict:
    """Run ``python -m swarmnav ARGS`` in a fresh process: wall s, CPU s (user + system of
    the process), peak resident memory (GB), exit status, its last stdout lines."""
    tic = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "swarmnav", *map(str, args)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    out = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - tic
    return {"wall_s": wall, "cpu_s": usage.ru_utime + usage.ru_stime,
            "peak_rss_gb": usage.ru_maxrss / 1e6, "exit": os.waitstatus_to_exitcode(status),
            "summary": [ln for ln in out.splitlines() if ln.startswith("  ")][-8:]}


def simulate(folder: Path, duration: float, gap: tuple[float, float] | None, seed: int = 1):
    """A simulated drive (the CLI), and a copy of its true swarm marked calibrated."""
    args = ["simulate", "--duration", duration, "--seed", seed, "--out", folder, "--overwrite"]
    if gap:
        args += ["--outage", f"{gap[0]:g}:{gap[1]:g}"]
    res = swarmnav(*args)
    if res["exit"] != 0:
        raise RuntimeError(f"simulate {duration} s failed")
    swarm = json.loads((folder / "swarm_truth.json").read_text())
    for s in swarm["sensors"]:
        s.setdefault("std", {"bias_ms2": 1e-3})
    (folder / "swarm_calibrated.json").write_text(json.dumps(swarm))
    return folder


def reconstruct(folder: Path, method: str, swarm: str = "swarm_truth.json", *extra) -> dict:
    res = swarmnav("reconstruct", folder, "--swarm", folder / swarm, "--method", method,
                   "--out", folder / f"{method}.csv", *extra)
    print(f"  {method:8s} {swarm:22s} {' '.join(map(str, extra)):20s} wall {res['wall_s']:6.1f} "
          f"s  cpu {res['cpu_s']:6.1f} s  peak {res['peak_rss_gb']:.2f} GB  exit {res['exit']}",
          flush=True)
    return res


def smoother(tmp: Path, duration: float) -> dict:
    d = simulate(tmp / "smoother", duration, (duration / 2, min(60.0, duration / 4)))
    rows = {"truth": reconstruct(d, "smoother"),
            "calibrated": reconstruct(d, "smoother", "swarm_calibrated.json"),
            "calibrated_every_sample": reconstruct(d, "smoother", "swarm_calibrated.json",
                                                   "--accel-average", 0)}
    rows["speedup_cpu"] = (rows["calibrated_every_sample"]["cpu_s"]
                           / rows["calibrated"]["cpu_s"])
    return {"duration_s": duration, **rows}


def mhe(tmp: Path, duration: float) -> dict:
    d = simulate(tmp / "mhe", duration, (duration / 2, min(30.0, duration / 4)))
    rows = {"averaged": reconstruct(d, "mhe", "swarm_calibrated.json"),
            "every_sample": reconstruct(d, "mhe", "swarm_calibrated.json",
                                        "--accel-average", 0)}
    for r in rows.values():
        r["realtime_factor_wall"] = duration / r["wall_s"]
        r["realtime_factor_cpu"] = duration / r["cpu_s"]
    return {"duration_s": duration, **rows}


def growth(tmp: Path, durations) -> dict:
    rows = []
    for dur in durations:
        d = simulate(tmp / f"growth_{dur:g}", dur, (dur / 2, min(60.0, dur / 4)))
        r = reconstruct(d, "smoother", "swarm_calibrated.json")
        rows.append({"duration_s": dur, **r})
        (d / "accel.csv").unlink()                       # the disk, not the figures
    import numpy as np
    t = np.array([r["duration_s"] for r in rows])
    cpu = np.array([r["cpu_s"] for r in rows])
    slope, icpt = np.polyfit(t, cpu, 1)
    return {"rows": rows, "cpu_fit_s_per_min": 60 * slope, "cpu_fit_intercept_s": icpt,
            "cpu_fit_residual_s": (cpu - (slope * t + icpt)).tolist()}


def montecarlo() -> dict:
    from threadpoolctl import threadpool_limits
    from swarmnav.montecarlo import MonteCarloConfig, run_realisation
    cfg = MonteCarloConfig(scenario="plain", runs=1, duration_s=420.0, outage_s=300.0,
                           bound=True)
    with threadpool_limits(1):
        tic, cpu0 = time.perf_counter(), time.process_time()
        row = run_realisation(cfg, 0)
        wall, cpu = time.perf_counter() - tic, time.process_time() - cpu0
    out = {"wall_s": wall, "cpu_s": cpu, "status": row["status"],
           "variants": {k: {"status": v["status"],
                            "planimetric_max_m": v.get("outage", {}).get("planimetric_m",
                                                                          {}).get("max"),
                            "timing": v.get("timing")} for k, v in row["variants"].items()}}
    print(f"  montecarlo realisation: wall {wall:.1f} s, cpu {cpu:.1f} s", flush=True)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short drives (a smoke run)")
    ap.add_argument("--growth", default="300,900,1800,3600", help="drive lengths, s")
    ap.add_argument("--out", default="speed_targets")
    ap.add_argument("--parts", default="smoother,mhe,growth,montecarlo",
                    help="comma-separated, of smoother, mhe, growth, montecarlo")
    args = ap.parse_args()
    parts = args.parts.split(",")
    unknown = set(parts) - {"smoother", "mhe", "growth", "montecarlo"}
    if unknown:
        ap.error(f"unknown --parts {sorted(unknown)}")
    load = os.getloadavg()
    figs = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if "smoother" in parts:
            print("smoother, 600-s drive:", flush=True)
            figs["smoother"] = smoother(tmp, 120.0 if args.quick else 600.0)
        if "mhe" in parts:
            print("mhe, 300-s drive:", flush=True)
            figs["mhe"] = mhe(tmp, 60.0 if args.quick else 300.0)
        if "growth" in parts:
            print("growth:", flush=True)
            figs["growth"] = growth(tmp, [60.0, 120.0] if args.quick
                                    else [float(v) for v in args.growth.split(",")])
        if "montecarlo" in parts:
            print("Monte Carlo:", flush=True)
            figs["montecarlo"] = montecarlo()
    figs["targets"] = TARGETS
    figs["load_average_before_after"] = [load, os.getloadavg()]
    save(args.out, figs)


if __name__ == "__main__":
    main()
