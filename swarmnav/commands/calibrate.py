"""``swarmnav calibrate DRIVE --out swarm.json``: every sensor's position, axis, bias and scale.

Reads the drive (``reference.csv`` and ``accel.csv`` are needed), identifies on the first
``--split`` of the overlap and validates on the rest, and writes ``swarm.json`` (FORMATS.md)
with ``std``, ``crb``, ``validation_rms_ms2`` and ``status``/``reason`` per sensor; a drive's
``gyro.csv`` and ``odometry.csv`` add its gyro axes (axis, bias, scale) and the odometer's
scale and delay, from the same NLP. Bad input is
one line and exit status 2 with nothing written; an IPOPT failure is reported with its status
(exit 1) and never written as a calibration.
"""
from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np

from tqdm import tqdm

import calibration
from calibration import CalibrationConfig, CalibrationInputError
from calibration.constraints import ConstraintError
from calibration.constraints import check as check_constraints
from calibration.motion import REFERENCE_GRADES
from calibration.parameters import axis_error_in_chart
from swarmnav.constraints_file import read_constraints
from swarmnav.errors import InputError, SolverError, UsageError
from swarmnav.io import read_drive, read_swarm, write_swarm
from swarmnav.io.jsonfile import write_json

log = logging.getLogger(__name__)
PART_FILES = {"reference": "reference.csv", "accel": "accel.csv"}


def add_parser(subparsers):
    p = subparsers.add_parser(
        "calibrate", help="calibrate the accelerometer swarm against a reference GPS/INS",
        description="Estimate each accelerometer's position, axis, bias and scale and the "
                    "common time offset from a drive with reference.csv and accel.csv; "
                    "identify on the first part (--split), validate on the rest, and write "
                    "swarm.json with standard deviations, Cramer-Rao bounds and validation "
                    "residuals. Faulty sensors are written 'rejected' with a reason.")
    p.add_argument("drive", metavar="DRIVE", help="the drive directory")
    p.add_argument("--out", metavar="FILE",
                   help="the swarm.json to write (with --compare: the comparison as JSON)")
    p.add_argument("--split", type=float, default=0.5,
                   help="fraction of the overlap used for identification (default 0.5)")
    p.add_argument("--mode", choices=("auto", "known", "joint"), default="auto",
                   help="auto (default): per drive, the known-motion solve and its prediction "
                        "of the joint's Cramer-Rao bound; the joint runs where that bound is "
                        "clearly lower, and the output says which was chosen and why; known: "
                        "the reference is the motion (its errors in the variables); joint: "
                        "refine the motion together with the sensors (better when the "
                        "reference's noise dominates; slower, and on short or gentle drives it "
                        "may not converge, which is reported and nothing is written)")
    p.add_argument("--guess", metavar="FILE",
                   help="a swarm.json with the nominal placement (optional: a coarse "
                        "initialisation needs none)")
    p.add_argument("--against", choices=("reference", "gnss"), default="reference",
                   help="reference (default): the drive's reference GPS/INS; gnss: the GNSS "
                        "fixes alone, for a drive without reference.csv: refines the --guess "
                        "placement's common mounting rotation, each bias and the clock offset "
                        "(not the positions; the mounting roll only weakly; see "
                        "docs/real_recordings.md)")
    p.add_argument("--plot", metavar="DIR", help="draw the calibration figures into DIR")
    p.add_argument("--bias-segment", type=float, default=None, metavar="S",
                   help="piecewise-constant bias segments of S seconds (default: constant)")
    p.add_argument("--bias-walk", type=float, default=None, metavar="Q",
                   help="bias random walk, (m/s^2)/sqrt(s), tying the segments")
    p.add_argument("--no-time-offset", action="store_true",
                   help="do not estimate the accelerometer-to-reference time offset")
    p.add_argument("--max-iter", type=int, default=200, help="IPOPT iteration limit")
    p.add_argument("--reference-grade", choices=tuple(REFERENCE_GRADES), default="tactical",
                   help="the reference GPS/INS's error class, treated as errors in the "
                        "variables (its gyro and accelerometer noise and bias; they widen the "
                        "std and the Cramer-Rao bounds): navigation, tactical (default), "
                        "industrial, or exact (a reference without errors)")
    p.add_argument("--constraints", metavar="FILE",
                   help="a TOML file of what is known of the mounting (fixed parameters, "
                        "boxes, rigid boards, triads, planes, cones, common scale/bias; see "
                        "the README), enforced in the NLP")
    p.add_argument("--compare", nargs="+", metavar="FILE",
                   help="calibrate the drive without constraints and under each constraints "
                        "file and print one table (estimate and sigma per parameter, "
                        "validation residuals); with --plot, a figure of it")
    p.set_defaults(run=run)


def _config(args) -> CalibrationConfig:
    if not 0.0 < args.split <= 1.0:
        raise UsageError(f"--split must be in (0, 1], got {args.split}")
    if args.max_iter < 1:
        raise UsageError(f"--max-iter must be at least 1, got {args.max_iter}")
    if args.bias_segment is not None and (args.bias_walk is None or args.bias_walk <= 0
                                          or args.bias_segment <= 0):
        raise UsageError("--bias-segment S needs a positive S and a positive --bias-walk Q")
    base = CalibrationConfig()
    motion = dataclasses.replace(base.motion,
                                 reference_noise=REFERENCE_GRADES[args.reference_grade])
    return CalibrationConfig(split=args.split, estimate_time_offset=not args.no_time_offset,
                             bias_segment_s=args.bias_segment, bias_random_walk=args.bias_walk,
                             ipopt_max_iter=args.max_iter, motion=motion)


def _calibrate(drive, drive_dir, config, guess, mode, cfile=None):
    """One calibration with the progress bar; bad input and refused constraints raise
    :class:`InputError` (a constraint's file and line), an IPOPT infeasibility too (with the
    constraints it leaves violated), another solver failure :class:`SolverError`."""
    with tqdm(total=100, desc="calibrate", unit="%", leave=False,
              disable=not log.isEnabledFor(logging.INFO)) as bar:
        def progress(fraction, message):
            bar.set_postfix_str(message)
            bar.update(max(0, int(100 * fraction) - bar.n))
        try:
            result = calibration.calibrate(drive, config, guess, mode, progress)
        except CalibrationInputError as err:
            raise InputError(drive_dir / PART_FILES.get(err.part, ""), str(err)) from None
        except ConstraintError as err:
            if cfile is None:
                raise
            raise cfile.error(err) from None
    if not result.success:
        violated = result.stats.get("violated_constraints") or []
        if cfile is not None and violated:
            first = violated[0]
            raise InputError(cfile.path, f"constraint {first!r}: {result.message}",
                             cfile.lines.get(first))
        raise SolverError(result.message, result.status)
    return result


def run(args) -> int:
    if args.out is None and not args.compare:
        raise UsageError("--out FILE is needed (or --compare FILE ...)")
    if args.compare and args.constraints:
        raise UsageError("give the constraints files to --compare, not --constraints")
    if args.against == "gnss":
        return _against_gnss(args)
    config = _config(args)
    drive_dir = Path(args.drive)
    cfiles = [read_constraints(f) for f in (args.compare or [])]
    cfile = read_constraints(args.constraints) if args.constraints else None
    drive = read_drive(drive_dir)
    if drive.reference is None:
        raise InputError(drive_dir / PART_FILES["reference"],
                         "missing: calibration needs the reference GPS/INS solution")
    guess = read_swarm(args.guess).of_kind("accel") if args.guess else None
    if guess is not None:
        unknown = [i for i in guess.ids if i not in drive.sensor_ids]
        if unknown:
            raise InputError(args.guess, f"sensor(s) {', '.join(unknown)} are not in the drive "
                             f"(it has {', '.join(drive.sensor_ids)})")
    for cf in cfiles + ([cfile] if cfile else []):
        if args.mode != "known" and not getattr(calibration.FORMULATIONS.get(args.mode),
                                                "supports_constraints", False):
            raise UsageError(f"--mode {args.mode} does not take constraints yet; use "
                             "--mode known")
        try:
            check_constraints(cf.constraints, drive.sensor_ids,
                              drive.gyro.sensor_ids if drive.gyro is not None else (),
                              drive.odometry is not None)
        except ConstraintError as err:
            raise cf.error(err) from None
    if args.compare:
        return _compare(args, drive, drive_dir, config, guess, cfiles)
    if cfile is not None:
        config = dataclasses.replace(config, constraints=cfile.constraints)
    result = _calibrate(drive, drive_dir, config, guess, args.mode, cfile)
    out = Path(args.out)
    write_swarm(result.to_swarm(), out, calibration=_provenance(result, args.mode))
    log.info("%s", result.summary())
    log.info("wrote %s", out)
    if args.plot:
        from swarmnav.plots.calibration import plot_calibration
        for path in plot_calibration(drive, result, args.plot, config):
            log.info("wrote %s", path)
    return 0


def _against_gnss(args) -> int:
    """``--against gnss``: the guess aligned to the drive's fixes (calibration.gnss_alignment)."""
    from calibration.gnss_alignment import align_to_gnss
    if args.guess is None:
        raise UsageError("--against gnss needs --guess FILE, the nominal placement to refine")
    if args.compare or args.constraints:
        raise UsageError("--against gnss takes no constraints")
    drive_dir = Path(args.drive)
    drive = read_drive(drive_dir)
    if drive.gps is None or len(drive.gps) < 10:
        raise InputError(drive_dir / "gps.csv", "missing or fewer than 10 fixes: aligning "
                                                "against GNSS needs them")
    guess = read_swarm(args.guess)
    unknown = [i for i in guess.of_kind("accel").ids if i not in drive.sensor_ids]
    if unknown:
        raise InputError(args.guess, f"sensor(s) {', '.join(unknown)} are not in the drive "
                         f"(it has {', '.join(drive.sensor_ids)})")
    result = align_to_gnss(drive, guess)
    if not result.success:
        raise SolverError(result.message, "gnss_alignment")
    swarm, odometer = result.swarm, {}
    if drive.odometry is not None:      # the CAN speed's own delay (calibration.odometer_clock)
        from calibration.odometer_clock import with_odometer_delay
        swarm, clock = with_odometer_delay(swarm, drive.odometry, drive.gps,
                                           result.time_offset_s)
        print(clock.summary())
        if clock.success:
            odometer = {"odometer_delay_std_s": float(np.hypot(result.time_offset_std_s,
                                                               clock.offset_std_s))}
    r, pch, y = np.degrees(result.angles_rad)
    write_swarm(swarm, Path(args.out), calibration={
        "mode": "gnss", "formulation": "gnss_alignment",
        "reason": "--against gnss: mounting, biases and clock offset from the fixes alone",
        "mounting_deg": [float(r), float(pch), float(y)],
        "mounting_std_deg": [float(v) for v in np.degrees(result.angles_std_rad)],
        "time_offset_std_s": float(result.time_offset_std_s), **odometer})
    print(result.summary())
    log.info("wrote %s", args.out)
    return 0


def _provenance(result, mode: str) -> dict:
    """The ``calibration`` object of ``swarm.json``: the mode asked for, the formulation run
    and, with ``auto``, why (docs/formats.md)."""
    if result.choice is not None:
        return result.choice.to_dict()
    return {"mode": mode, "formulation": result.formulation,
            "reason": f"--mode {mode} on the command line"}


def _compare(args, drive, drive_dir, config, guess, cfiles) -> int:
    names, results = ["none"], []
    results.append(_calibrate(drive, drive_dir, config, guess, args.mode))
    for cf in cfiles:
        name = cf.constraints.name
        while name in names:
            name += "'"
        names.append(name)
        results.append(_calibrate(drive, drive_dir,
                                  dataclasses.replace(config, constraints=cf.constraints),
                                  guess, args.mode, cf))
    table = comparison(results, names)
    print(format_comparison(table, names))
    if args.out:
        write_json({"sets": names, "files": [None] + [str(c.path) for c in cfiles],
                    "rows": table}, args.out)
        log.info("wrote %s", args.out)
    if args.plot:
        from swarmnav.plots.calibration import comparison_figure
        from swarmnav.plots.style import save
        Path(args.plot).mkdir(parents=True, exist_ok=True)
        path = Path(args.plot) / "calibration_compare.png"
        save(comparison_figure(table, names), path)
        log.info("wrote %s", path)
    return 0


PARAMETERS = [("px", "position_m", 0, 1e3, "mm"), ("py", "position_m", 1, 1e3, "mm"),
              ("pz", "position_m", 2, 1e3, "mm"), ("axis_1", "axis_rad", 0, 1e3, "mrad"),
              ("axis_2", "axis_rad", 1, 1e3, "mrad"), ("bias", "bias_ms2", None, 1e3, "mm/s^2"),
              ("scale-1", "scale", None, 1e6, "ppm")]


def comparison(results, names) -> list[dict]:
    """One row per sensor and parameter: estimate, std and CRB under each set (SI; axis
    estimates as the axis vector's components are not comparable across charts, so the axis
    rows give the angle (rad) of each set's axis from the first set's), then one row per
    sensor of validation residual RMS (m/s^2). Rejected sensors give None."""
    rows = []
    base = results[0]
    for sid in [s.id for s in base.of_kind("accel")]:
        for label, key, comp, _, unit in PARAMETERS:
            row = {"sensor": sid, "parameter": label, "unit": unit, "estimate": [], "std": [],
                   "crb": []}
            for res in results:
                est = res.by_id(sid)
                if not est.ok:
                    row["estimate"].append(None), row["std"].append(None), row["crb"].append(None)
                    continue
                if key == "position_m":
                    value = float(est.position[comp])
                elif key == "axis_rad":
                    ref = base.by_id(sid).axis
                    value = float(axis_error_in_chart(ref, est.axis)[comp])
                elif key == "bias_ms2":
                    value = est.bias_ms2
                else:
                    value = float(est.scale) - 1.0
                pick = (lambda d: float(np.asarray(d[key])[comp]) if comp is not None
                        else float(d[key]))
                row["estimate"].append(value)
                row["std"].append(pick(est.std))
                row["crb"].append(pick(est.crb))
            rows.append(row)
        rows.append({"sensor": sid, "parameter": "validation_rms", "unit": "mm/s^2",
                     "estimate": [r.by_id(sid).validation_rms_ms2 if r.by_id(sid).ok else None
                                  for r in results], "std": None, "crb": None})
    return rows


def format_comparison(rows, names) -> str:
    """The comparison as a text table (mm, mrad, mm/s^2, ppm: estimate +- sigma per set)."""
    mult = {p[0]: p[3] for p in PARAMETERS}
    mult["validation_rms"] = 1e3
    head = f"{'sensor':<8} {'parameter':<15}" + "".join(f" {n:>24}" for n in names)
    lines = [head, "-" * len(head)]
    for row in rows:
        k = mult[row["parameter"]]
        cells = []
        for j, value in enumerate(row["estimate"]):
            if value is None:
                cells.append(f" {'rejected':>24}")
            elif row["std"] is None:
                cells.append(f" {value * k:>24.4f}")
            else:
                cells.append(f" {value * k:>12.4f} +- {row['std'][j] * k:<8.4f}")
        lines.append(f"{row['sensor']:<8} {row['parameter'] + ' [' + row['unit'] + ']':<15}"
                     + "".join(cells))
    return "\n".join(lines)
