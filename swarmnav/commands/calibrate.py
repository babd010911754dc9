"""``swarmnav calibrate DRIVE --out swarm.json``: every sensor's position, axis, bias and scale.

Reads the drive (``reference.csv`` and ``accel.csv`` are needed), identifies on the first
``--split`` of the overlap and validates on the rest, and writes ``swarm.json`` (FORMATS.md)
with ``std``, ``crb``, ``validation_rms_ms2`` and ``status``/``reason`` per sensor. Bad input is
one line and exit status 2 with nothing written; an IPOPT failure is reported with its status
(exit 1) and never written as a calibration.
"""
from __future__ import annotations

import logging
from pathlib import Path

from tqdm import tqdm

import calibration
from calibration import CalibrationConfig, CalibrationInputError
from swarmnav.errors import InputError, SolverError, UsageError
from swarmnav.io import read_drive, read_swarm, write_swarm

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
    p.add_argument("--out", required=True, metavar="FILE", help="the swarm.json to write")
    p.add_argument("--split", type=float, default=0.5,
                   help="fraction of the overlap used for identification (default 0.5)")
    p.add_argument("--mode", choices=("known", "joint"), default="known",
                   help="known: the reference is the motion (default); joint: refine the "
                        "trajectory too (errors in variables; not available yet)")
    p.add_argument("--guess", metavar="FILE",
                   help="a swarm.json with the nominal placement (optional: a coarse "
                        "initialisation needs none)")
    p.add_argument("--plot", metavar="DIR", help="draw the calibration figures into DIR")
    p.add_argument("--bias-segment", type=float, default=None, metavar="S",
                   help="piecewise-constant bias segments of S seconds (default: constant)")
    p.add_argument("--bias-walk", type=float, default=None, metavar="Q",
                   help="bias random walk, (m/s^2)/sqrt(s), tying the segments")
    p.add_argument("--no-time-offset", action="store_true",
                   help="do not estimate the accelerometer-to-reference time offset")
    p.add_argument("--max-iter", type=int, default=200, help="IPOPT iteration limit")
    p.set_defaults(run=run)


def _config(args) -> CalibrationConfig:
    if not 0.0 < args.split <= 1.0:
        raise UsageError(f"--split must be in (0, 1], got {args.split}")
    if args.max_iter < 1:
        raise UsageError(f"--max-iter must be at least 1, got {args.max_iter}")
    if args.bias_segment is not None and (args.bias_walk is None or args.bias_walk <= 0
                                          or args.bias_segment <= 0):
        raise UsageError("--bias-segment S needs a positive S and a positive --bias-walk Q")
    return CalibrationConfig(split=args.split, estimate_time_offset=not args.no_time_offset,
                             bias_segment_s=args.bias_segment, bias_random_walk=args.bias_walk,
                             ipopt_max_iter=args.max_iter)


def run(args) -> int:
    if args.mode == "joint" and "joint" not in calibration.FORMULATIONS:
        raise UsageError("--mode joint is not available yet; use --mode known")
    config = _config(args)
    drive_dir = Path(args.drive)
    out = Path(args.out)
    drive = read_drive(drive_dir)
    if drive.reference is None:
        raise InputError(drive_dir / PART_FILES["reference"],
                         "missing: calibration needs the reference GPS/INS solution")
    guess = read_swarm(args.guess) if args.guess else None
    if guess is not None:
        unknown = [i for i in guess.ids if i not in drive.sensor_ids]
        if unknown:
            raise InputError(args.guess, f"sensor(s) {', '.join(unknown)} are not in the drive "
                             f"(it has {', '.join(drive.sensor_ids)})")
    with tqdm(total=100, desc="calibrate", unit="%", leave=False,
              disable=not log.isEnabledFor(logging.INFO)) as bar:
        def progress(fraction, message):
            bar.set_postfix_str(message)
            bar.update(max(0, int(100 * fraction) - bar.n))
        try:
            result = calibration.calibrate(drive, config, guess, args.mode, progress)
        except CalibrationInputError as err:
            raise InputError(drive_dir / PART_FILES.get(err.part, ""), str(err)) from None
    if not result.success:
        raise SolverError(result.message, result.status)
    write_swarm(result.to_swarm(), out)
    log.info("%s", result.summary())
    log.info("wrote %s", out)
    if args.plot:
        from swarmnav.plots.calibration import plot_calibration
        for path in plot_calibration(drive, result, args.plot, config):
            log.info("wrote %s", path)
    return 0
