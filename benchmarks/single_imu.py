"""One IMU as a swarm: 1, 2 and 3 triads against 6 and 12 spread sensors, through 30-s and
120-s GNSS outages, filtered and smoothed, beside GNSS alone and the posterior bound.

Each realisation simulates a drive on the plain road (``--scenario mountain``: the mountain
road, grades of 5-8 %; 60 s of GNSS, the outage, 30 s of GNSS) with
the sensors' turn-on biases, scales and misalignments drawn from their class. The estimator
gets what a user has: the nominal placement (triads: ideal axes; spread sensors: their true
geometry, biases unknown), aligned against the fixes outside the outage
(:mod:`swarmnav.alignment`), then the product's MHE and smoother (:mod:`mhe.reconstruct`).
Compared in the outage (max horizontal error of ``O_B`` against the truth; the GNSS-alone
baselines, which follow the antenna, against the truth's antenna):

* filtered against a constant-velocity extrapolation from the last 2 s of fixes;
* smoothed against the cubic smoothing spline through the fixes around the gap;
* both against the posterior Cramer-Rao bound (:func:`mhe.bound.drive_bound`), and the
  filtered estimate against the floor under any causal estimator (:func:`mhe.bound.causal_bound`)
  and against the Kalman filter linearised about the truth (the same pass: what the filter
  would give with a perfect linearisation);
* the normalised errors (error / reported sigma, RMS over the outage and pooled over the runs,
  horizontal / all six of position and attitude; goal 0.7-1.5);
* what ``reconstruct`` writes (the smoother down its fallback chain) and its rows per status.

    python benchmarks/single_imu.py [--seeds 1 2 3] [--configs triad1 ...] [--outages 30 120]
                                    [--axis-errors] [--vehicle-model auto|kinematic|lateral|road]
                                    [--aiding gyro] [--scenario plain|mountain]
                                    [--level-road auto|off] [--noise jerk_x=0.8]
                                    [--arrival linearised|second-order]
                                    [--recorded DRIVE [--outage-start S]]

``--recorded DRIVE`` rides the simulated sensors and GNSS along a real drive's own track (the
``recorded`` scenario, :mod:`models.sim.recorded`), so that a real recording's failure can be
split into what its motion does and what its sensors and fixes do.
"""
from __future__ import annotations

import argparse
import json
import logging
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np

from _machine import RESULTS, append_row, read_rows, save
from mhe.bound import causal_bound, drive_bound
from mhe.fallback import count_status
from mhe.gps_interpolation import constant_velocity, gnss_spline
from mhe.reconstruct import outage_mask, reconstruct
from mhe.filter import ARRIVALS
from mhe.problem import (VEHICLE_MODEL_CHOICES, NoiseIntensities,
                         ProblemConfig, axis_error_nodes)
from mhe.result import to_trajectory
from models import frames
from models.records import NavTrack, SensorCalibration, Swarm
from models.sim.simulator import SimConfig, simulate
from swarmnav import metrics
from swarmnav.alignment import align
from swarmnav.commands.reconstruct import parse_axis_errors
from swarmnav.errors import InputError
from swarmnav.io import read_drive

TRIAD_SITES = ((1.5, 0.0, 0.8), (0.2, 0.6, 0.5), (2.8, -0.6, 0.9))     # m, body FLU
CONFIGS = {"triad1": 1, "triad2": 2, "triad3": 3, "spread6": 6, "spread12": 12}


def triads(n: int) -> Swarm:
    """``n`` ideal triads (x, y, z axes) at :data:`TRIAD_SITES`."""
    return Swarm([SensorCalibration(f"t{k}{a}", np.array(TRIAD_SITES[k], float), axis)
                  for k in range(n) for a, axis in zip("xyz", np.eye(3))])


def horizontal_max(t_est, p_est, truth, window) -> float:
    """Max horizontal distance (m) between an estimate of ``O_B`` and the truth in a window."""
    a, b = window
    sel = (truth.t >= a) & (truth.t < b)
    pe = np.column_stack([np.interp(truth.t[sel], t_est, p_est[:, i]) for i in range(2)])
    return float(np.max(np.linalg.norm(pe - truth.p_n[sel, :2], axis=1)))


def vehicle_frame(track: NavTrack) -> NavTrack:
    """A recorded track's attitude turned by one constant rotation so that the body x axis
    lies along the body's mean velocity (a recording's frame is its device's, the comma2k19
    camera's pitched 3.8 deg against the car's motion), the frame the estimator's nonholonomic
    model and the nominal triads assume."""
    mats = frames.mat_nb_np(*track.euler.T)
    v_b = np.einsum("kji,kj->ki", mats, track.v_n)
    moving = np.linalg.norm(v_b, axis=1) > 3.0
    x = np.mean(v_b[moving] / np.linalg.norm(v_b[moving], axis=1)[:, None], axis=0)
    x /= np.linalg.norm(x)
    y = np.cross([0.0, 0.0, 1.0], x)
    y /= np.linalg.norm(y)
    turn = np.column_stack([x, y, np.cross(x, y)])          # new body axes in the old
    return replace(track, euler=np.column_stack(frames.euler_from_mat_np(mats @ turn)))


def study_drive(config: str, outage_s: float, seed: int, accel: str = "mpu6050",
                gps: str = "rtk", gyro: bool = False, scenario: str = "plain",
                recorded=None, start: float = 60.0):
    """The study's drive of one realisation: ``(SimConfig, Drive, nominal Swarm, outage)``,
    ``start`` s of GNSS, the outage ``(start, outage_s)``, 30 s of GNSS (a recorded track:
    to its end). The nominal swarm is what a user has: triads on their ideal axes; spread
    sensors with their true geometry, biases unknown; with ``gyro`` the gyro axes as the
    datasheet gives them. ``recorded``: ``(NavTrack, origin_deg)`` of a real drive, whose
    motion the simulated sensors then ride (scenario ``recorded``)."""
    n = CONFIGS[config]
    sim = SimConfig(scenario="recorded" if recorded is not None else scenario,
                    recorded=recorded, duration_s=start + outage_s + 30.0, accel=accel,
                    gps=gps, seed=seed, reference=None, gyro="xyz" if gyro else None,
                    gyro_class="consumer",
                    **({"placement": triads(n)} if config.startswith("triad") else
                       {"n_sensors": n}))
    drive = simulate(sim)
    if config.startswith("triad"):
        nominal = triads(n)
    else:       # the true geometry, biases unknown
        nominal = Swarm([replace(s, bias_ms2=0.0, std=None) for s in drive.swarm_truth.sensors
                         if s.kind == "accel"])
    if gyro:        # the gyro axes as the IMU's datasheet gives them: ideal, no bias
        nominal = Swarm(nominal.sensors + [
            replace(s, axis=np.round(s.axis), bias_ms2=0.0, std=None)
            for s in drive.swarm_truth.sensors if s.kind == "gyro"])
    return sim, drive, nominal, (start, outage_s)


def run_one(config: str, outage_s: float, seed: int, accel: str, gps: str, samples: int,
            axis_errors: bool = False, vehicle_model: str = "auto",
            gyro: bool = False, scenario: str = "plain", level_road: str = "auto",
            noise: dict | None = None, arrival: str = ProblemConfig.arrival,
            recorded=None, start: float = 60.0) -> dict:
    """One realisation: every figure of the study as a dict. ``axis_errors``: the estimator
    carries each sensor's scale error and misalignment as states, with the class's sigmas
    (:attr:`mhe.problem.ProblemConfig.axis_error_sigma`); ``vehicle_model``: the estimator's
    (:data:`models.vehicle.VEHICLE_MODELS`); ``gyro``: the IMU's own consumer gyro triad on
    its nominal axes, ``--aiding gyro``; ``scenario``: the simulator's road; ``level_road``:
    ``auto`` (the level-road bank and grade where the lever arms are weak, as ``reconstruct``)
    or ``off`` (the road's random walks everywhere); ``noise``: ``NoiseIntensities`` fields
    that differ from the defaults (``{"jerk_x": 0.8}``); ``arrival``: the MHE's arrival update
    (:attr:`mhe.problem.ProblemConfig.arrival`; rows without it ran the linearised one);
    ``recorded``, ``start``: a real drive's track and the outage's start
    (:func:`study_drive`)."""
    noise = dict(noise or {})
    sim, drive, nominal, outage = study_drive(config, outage_s, seed, accel, gps, gyro,
                                              scenario, recorded, start)
    start = outage[0]
    truth = drive.truth
    keep = outage_mask(drive.gps.t, [outage])
    tic = time.perf_counter()
    aligned = align(drive, nominal, keep, "auto")
    pc = axis_error_nodes(ProblemConfig(                 # as reconstruct --axis-errors
        axis_error_sigma=parse_axis_errors(accel) if axis_errors else None,
        vehicle_model=vehicle_model, aiding=("gyro",) if gyro else (),
        noise=NoiseIntensities(**noise), arrival=arrival,
        **({"level_road_bank_hz": 0.0, "level_road_grade_hz": 0.0} if level_road == "off"
           else {})))
    rec = reconstruct(aligned.drive, aligned.swarm, "smoother", [outage], config=pc)
    wall = time.perf_counter() - tic
    row = {"config": config, "outage_s": outage_s, "seed": seed, "accel": accel, "gps": gps,
           "axis_errors": axis_errors, "vehicle_model": rec.problem.config.vehicle_model,
           "vehicle_model_asked": vehicle_model, "level_road_asked": level_road,
           "level_road_hz": [rec.problem.config.parameters.bank_reversion_hz,
                             rec.problem.config.parameters.grade_reversion_hz],
           "gyro": gyro, "scenario": scenario, "noise": noise,
           "arrival": rec.problem.config.arrival,
           "alignment": aligned.decision, "wall_s": wall}
    window = (start, start + outage_s)
    antenna = np.asarray(drive.antenna_b, float)
    fixes = drive.gps.slice(keep)
    tq = truth.t[(truth.t >= window[0]) & (truth.t < window[1])]
    # GNSS-alone baselines predict the antenna: compare them with the truth's antenna
    ant_truth = truth.p_n + np.einsum("nij,j->ni", np.array(
        [frames.mat_nb_np(*e) for e in truth.euler]), antenna)
    t_ant = replace(truth, p_n=ant_truth)
    row["cv_max_m"] = horizontal_max(tq, constant_velocity(fixes, tq).p, t_ant, window)
    row["spline_max_m"] = horizontal_max(tq, gnss_spline(fixes, tq).p, t_ant, window)
    for name, est in (("filtered", rec.filtered), ("smoothed", rec.smoothed)):
        m = metrics.evaluate(to_trajectory(est), truth, [outage])["outages"][0]
        row[f"{name}_max_m"] = float(m["planimetric_m"]["max"])
        row[f"{name}_nees_outage"] = m["nees_rms"]
        row[f"{name}_status"] = est.info.get("status", "ok")
        row[f"{name}_rows"] = {**count_status(est.status),      # the MHE's per window
                               "non_finite": int(np.sum(~np.all(np.isfinite(est.x), axis=1)))}
    m = metrics.evaluate(rec.output, truth, [outage])["outages"][0]    # what reconstruct writes
    row["output_max_m"] = float(m["planimetric_m"]["max"])
    row["output_rows"] = {str(k): int(v) for k, v in
                          zip(*np.unique(rec.output.status, return_counts=True))}
    problem = rec.problem
    tic = time.perf_counter()
    _, binfo = drive_bound(problem, drive, [outage], sim=sim, n_samples=samples, seed=seed)
    row["bound_max_m"] = float(binfo["outages"][0]["planimetric_m"]["expected_max"])
    _, cinfo = causal_bound(problem, drive, [outage], sim=sim, n_samples=samples, seed=seed)
    row["filter_floor_m"] = float(cinfo["outages"][0]["planimetric_m"]["expected_max_lower"])
    m = metrics.evaluate(to_trajectory(cinfo["filtered"]), truth, [outage])["outages"][0]
    row["truth_kf_max_m"] = float(m["planimetric_m"]["max"])      # linearised about the truth
    row["truth_kf_nees_outage"] = m["nees_rms"]
    row["bound_s"] = time.perf_counter() - tic
    return row


def _model(row: dict) -> str:
    """The estimator's vehicle model, ``+gyro`` with the aiding gyros, ``, level road``
    with the level-road grade, and the noise intensities changed (``, jerk_x 0.8``)."""
    level = ", level road" if any(row.get("level_road_hz", (0.0, 0.0))) else ""
    noise = "".join(f", {k} {v:g}" for k, v in sorted(row.get("noise", {}).items()))
    arrival = (", 2nd-order arrival" if row.get("arrival", "linearised") == "second-order"
               else "")
    return (row.get("vehicle_model", "kinematic") + ("+gyro" if row.get("gyro") else "")
            + level + noise + arrival)


def _swarm(row: dict) -> str:
    """The swarm's name, with the road where it is not the plain one."""
    road = row.get("scenario", "plain")
    return row["config"] + ("" if road == "plain" else f" ({road})")


def summarise(rows: list[dict]) -> str:
    """The study as a Markdown table: means over seeds."""
    lines = ["| swarm | axis errors | vehicle model (aiding) | outage s | runs | filtered m | "
             "filter floor m | KF at truth m | CV m | smoothed m | spline m | bound m | "
             "smoothed / bound | NEES filtered | NEES KF at truth | NEES smoothed | "
             "filtered < CV (floor, KF at truth < CV) | smoothed < spline |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    keys = sorted({(r["config"], _swarm(r), r["outage_s"], r.get("axis_errors", False),
                    _model(r)) for r in rows},
                  key=lambda k: (list(CONFIGS).index(k[0]), k[1], k[2], k[3], k[4]))
    for _, cfg, out, axis, model in keys:
        sel = [r for r in rows if _swarm(r) == cfg and r["outage_s"] == out
               and r.get("axis_errors", False) == axis and _model(r) == model]
        mean = {k: float(np.mean([r[k] for r in sel])) for k in
                ("filtered_max_m", "cv_max_m", "smoothed_max_m", "spline_max_m", "bound_max_m")}

        floors = [r["filter_floor_m"] for r in sel if "filter_floor_m" in r]
        floor = f"{np.mean(floors):.3g}" if len(floors) == len(sel) else "-"
        kfs = [r["truth_kf_max_m"] for r in sel if "truth_kf_max_m" in r]
        kf = f"{np.mean(kfs):.3g}" if len(kfs) == len(sel) else "-"

        below_cv = sum(r["filtered_max_m"] < r["cv_max_m"] for r in sel)
        floor_cv = (str(sum(r["filter_floor_m"] < r["cv_max_m"] for r in sel))
                    if len(floors) == len(sel) else "-")
        kf_cv = (str(sum(r["truth_kf_max_m"] < r["cv_max_m"] for r in sel))
                 if len(kfs) == len(sel) else "-")
        below_spline = sum(r["smoothed_max_m"] < r["spline_max_m"] for r in sel)

        def nees(key):
            """Pooled over the runs: horizontal (e, n) / all six components."""
            if not all(key in r for r in sel):
                return "-"
            h = np.sqrt(np.mean([r[key][c] ** 2 for r in sel for c in ("e", "n")]))
            a = np.sqrt(np.mean([x ** 2 for r in sel for x in r[key].values()]))
            return f"{h:.2f} / {a:.2f}"
        lines.append(
            f"| {cfg} | {'states' if axis else 'nominal'} | {model} | {out:g} | {len(sel)} | "
            f"{mean['filtered_max_m']:.3g} | {floor} | {kf} | "
            f"{mean['cv_max_m']:.3g} | {mean['smoothed_max_m']:.3g} | "
            f"{mean['spline_max_m']:.3g} | {mean['bound_max_m']:.3g} | "
            f"{mean['smoothed_max_m'] / mean['bound_max_m']:.2f} | "
            f"{nees('filtered_nees_outage')} | {nees('truth_kf_nees_outage')} | "
            f"{nees('smoothed_nees_outage')} | {below_cv} of {len(sel)} ({floor_cv}, {kf_cv}) | "
            f"{below_spline} of {len(sel)} |")
    return "\n".join(lines)


def add_estimator_options(ap: argparse.ArgumentParser) -> None:
    """``--noise NAME=VALUE`` (repeatable, :func:`parse_noise`) and ``--arrival``, the
    estimator's options this study and ``real_drives.py`` share."""
    ap.add_argument("--noise", action="append", default=[], metavar="NAME=VALUE",
                    type=parse_noise, help="a NoiseIntensities field for the estimator "
                    "(repeatable), e.g. jerk_x=0.8")
    ap.add_argument("--arrival", choices=ARRIVALS, default=ProblemConfig.arrival,
                    help="the MHE's arrival update (reconstruct --arrival); default %(default)s")


def parse_noise(text: str) -> tuple[str, float]:
    """``"jerk_x=0.8"`` -> ``("jerk_x", 0.8)``, a field of ``NoiseIntensities``."""
    name, sep, value = text.partition("=")
    known = [f.name for f in fields(NoiseIntensities)]
    if not sep or name not in known:
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE with NAME one of "
                                         f"{', '.join(known)}, got {text!r}")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: expected a number, got {value!r}") from None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    ap.add_argument("--outages", nargs="+", type=float, default=[30.0, 120.0])
    ap.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 3])
    ap.add_argument("--accel", default="mpu6050", help="accelerometer class (a consumer IMU)")
    ap.add_argument("--gps", default="rtk")
    ap.add_argument("--samples", type=int, default=100, help="posterior samples of the bound")
    ap.add_argument("--axis-errors", action="store_true",
                    help="each sensor's scale error and misalignment as estimator states")
    ap.add_argument("--vehicle-model", default="auto", choices=VEHICLE_MODEL_CHOICES,
                    help="the estimator's yaw line, as reconstruct's (auto: lateral for weak "
                         "lever arms without --aiding, else kinematic)")
    ap.add_argument("--aiding", choices=["none", "gyro"], default="none",
                    help="gyro: a consumer gyro triad with the IMU (the aiding channels)")
    ap.add_argument("--scenario", choices=["plain", "mountain"], default="plain",
                    help="the simulator's road")
    ap.add_argument("--recorded", metavar="DRIVE", default=None,
                    help="simulate the sensors along a real drive's track (its reference.csv: "
                         "its speed, turns, grades and suspension motion) instead of a road")
    ap.add_argument("--outage-start", type=float, default=None, metavar="S",
                    help="the outage's start (default 60 s; 20 s on a recorded track)")
    ap.add_argument("--level-road", choices=["auto", "off"], default="auto",
                    help="the level-road bank and grade where the lever arms are weak (auto, "
                         "as reconstruct), or the road's random walks everywhere (off)")
    add_estimator_options(ap)
    ap.add_argument("--rows", default=str(RESULTS / "single_imu_rows.jsonl"),
                    help="JSON lines of finished realisations (appended; rerun to resume)")
    ap.add_argument("--summarise", action="store_true", help="only summarise the rows file")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    RESULTS.mkdir(exist_ok=True)
    rows_path = RESULTS / args.rows if "/" not in args.rows else args.rows
    done = read_rows(rows_path)
    recorded, scenario = None, args.scenario
    start = args.outage_start if args.outage_start is not None else (
        20.0 if args.recorded else 60.0)
    if args.recorded:
        try:
            real = read_drive(args.recorded)
        except InputError as err:
            ap.error(f"--recorded: {err}")
        if real.reference is None:
            ap.error(f"--recorded {args.recorded}: the drive has no reference.csv (its track)")
        span = float(real.reference.t[-1] - real.reference.t[0])
        if not 0 < start < start + max(args.outages) < span:
            ap.error(f"--recorded {args.recorded}: outages of {max(args.outages):g} s from "
                     f"{start:g} s do not fit in its {span:.1f}-s track")
        recorded = (vehicle_frame(real.reference), real.origin_deg)
        scenario = f"recorded {Path(args.recorded).name}"
    if start != 60.0:
        scenario += f", outage at {start:g} s"
    if not args.summarise:
        gyro = args.aiding == "gyro"
        noise = dict(args.noise)
        have = {(r["config"], r["outage_s"], r["seed"], r["accel"], r["gps"],
                 r.get("axis_errors", False),
                 r.get("vehicle_model_asked", r.get("vehicle_model", "kinematic")),
                 r.get("gyro", False), r.get("scenario", "plain"),
                 r.get("level_road_asked", "auto"),
                 tuple(sorted(r.get("noise", {}).items())),
                 r.get("arrival", "linearised")) for r in done}
        for out in args.outages:
            for cfg in args.configs:
                for seed in args.seeds:
                    if (cfg, out, seed, args.accel, args.gps, args.axis_errors,
                            args.vehicle_model, gyro, scenario, args.level_road,
                            tuple(sorted(noise.items())), args.arrival) in have:
                        continue
                    row = run_one(cfg, out, seed, args.accel, args.gps, args.samples,
                                  args.axis_errors, args.vehicle_model, gyro, args.scenario,
                                  args.level_road, noise, args.arrival, recorded, start)
                    row["scenario"] = scenario
                    print(json.dumps({k: (round(v, 3) if isinstance(v, float) else v)
                                      for k, v in row.items() if "nees" not in k}), flush=True)
                    append_row(rows_path, row)
                    done.append(row)
    table = summarise(done)
    print(table)
    save("single_imu", {"rows": done, "table": table})


if __name__ == "__main__":
    main()
