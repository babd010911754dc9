"""``swarmnav export-c --swarm swarm.json --drive DRIVE --out DIR``: the MHE step of the vehicle
window as C sources (the generated window solve, the Kalman pass for the arrival prior and the
variances, a thin create/step/destroy API), the program ``mhe_run`` (a drive's CSVs ->
``trajectory.csv``), a Makefile, a CMakeLists.txt and a README, optionally built with
``--build``.

The drive sizes the window: how many samples of each channel one stage holds comes from its
sampling, and its origin, antenna lever arm and GPS sigmas give the parameters baked into
``mhe_default_params`` (all replaceable from C before ``mhe_create``). The model and channel
options are ``reconstruct``'s (``--aiding``, ``--vehicle-model``, ``--gnss-velocity``,
``--nonholonomic``): the exported window is built from the same problem, and ``mhe_run`` then
reads the aiding channels' ``gyro.csv`` and ``odometry.csv`` too."""
from __future__ import annotations

import logging
from pathlib import Path

from mhe.export.functions import SOLVERS
from mhe.export.gauss_newton import GN
from mhe.export.vehicle import export_vehicle
from mhe.problem import ProblemConfig, vehicle_problem
from swarmnav.commands.reconstruct import (add_model_options, aiding_note, model_options,
                                           node_grid_config, read_inputs, swarm_is_nominal)
from swarmnav.errors import InputError, UsageError

log = logging.getLogger(__name__)

DEFAULT_WINDOW, DEFAULT_SHIFT = 20, 10    # stages: 1-s windows at 20-Hz nodes


def add_parser(subparsers):
    p = subparsers.add_parser(
        "export-c", help="export the MHE step as C code (Gauss-Newton, sqpmethod+qrqp or "
                         "IPOPT)",
        description="Write the C sources of the sliding-window MHE step for a calibrated swarm: "
                    "the window NLP solved by sqpmethod+qrqp (self-contained C99, libm only) "
                    "or IPOPT (links the CasADi wheel's libipopt), or the Gauss-Newton "
                    "window with the C Kalman/RTS passes (gn; links a BLAS), a header with the "
                    "create/step/destroy API, the program mhe_run (DRIVE_DIR trajectory.csv "
                    "[--origin LAT,LON,ALT]), a Makefile, a CMakeLists.txt and a README. "
                    "--drive sizes the window (samples per stage) and gives the baked-in "
                    "rig constants (sensors, noise, antenna, origin); --aiding, "
                    "--vehicle-model, --gnss-velocity and --nonholonomic choose the problem "
                    "as in `swarmnav reconstruct`, and mhe_run then also reads the drive's "
                    "gyro.csv and odometry.csv; build with `make -C DIR`.")
    p.add_argument("--swarm", required=True, help="swarm.json (calibration); rejected sensors "
                                                  "are left out")
    p.add_argument("--drive", required=True, metavar="DRIVE",
                   help="a drive directory of the same rig (accel.csv, gps.csv, and the "
                        "aiding sensors' files): its sampling sizes the stages")
    p.add_argument("--out", required=True, help="folder to write (created)")
    p.add_argument("--solver", choices=(*SOLVERS, GN), default="sqp",
                   help="solver of the window: the NLP by sqpmethod+qrqp or IPOPT, or gn, "
                        "the Gauss-Newton window of `reconstruct --method mhe` (its C "
                        "Kalman/RTS passes, linked with the CasADi wheel's OpenBLAS) "
                        "(default %(default)s)")
    p.add_argument("--window", type=int, default=None,
                   help=f"window length in stages (default {DEFAULT_WINDOW}, the same "
                        "seconds on the nodes of --axis-errors)")
    p.add_argument("--shift", type=int, default=None,
                   help=f"stages per step; must divide --window (default {DEFAULT_SHIFT}, "
                        "likewise)")
    add_model_options(p)
    p.add_argument("--build", action="store_true", help="also run make in the folder")
    p.set_defaults(run=run)


def run(args) -> int:
    config = node_grid_config(
        ProblemConfig(window_stages=DEFAULT_WINDOW, shift=DEFAULT_SHIFT, compile=False,
                      **model_options(args, swarm_is_nominal(args.swarm))),
        args.window, args.shift, True)
    window, shift = config.window_stages, config.shift
    if window % shift:
        raise UsageError(f"--window {window} --shift {shift}: need 1 <= shift <= window and "
                         "window a multiple of shift")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {args.out}: exists and is not a folder")
    drive_path = Path(args.drive)
    drive, swarm = read_inputs(drive_path, args.swarm, config, "the export")
    if "standstill" in config.aiding and drive.odometry is None:
        raise InputError(drive_path / "odometry.csv", "missing; the exported program detects "
                                                      "standstills (--aiding standstill) from "
                                                      "the CAN speed only")
    try:
        problem = vehicle_problem(drive, swarm, config)
        bundle = problem.bundle(drive)
        ex = export_vehicle(problem, bundle, out, window, shift, args.solver,
                            drive=drive)
    except ValueError as err:
        raise InputError(drive_path, str(err)) from None
    size = (out / "mhe_casadi.c").stat().st_size
    lines = [f"exported the {window}-stage window (shift {shift}, "
             f"{len(problem.sensor_ids)} sensors{aiding_note(problem)}, {problem.config.vehicle_model} "
             f"vehicle model, solver {args.solver}) -> {out}",
             f"  mhe_casadi.c: {size / 1e6:.1f} MB; hash {ex.generated.digest[:16]}"]
    if args.build:
        from mhe.export.build import build
        try:
            built = build(ex.generated)
        except RuntimeError as err:
            raise UsageError(f"build failed: {err}") from None
        lines.append(f"  built {built.library} and {built.program}"
                     + ("" if built.rebuilt else " (up to date)"))
    else:
        lines.append(f"  build: make -C {out}; run: {out / 'mhe_run'} DRIVE trajectory.csv")
    print("\n".join(lines))
    return 0
