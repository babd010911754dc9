"""``swarmnav reconstruct DRIVE --swarm swarm.json --out trajectory.csv``: GPS + the calibrated
swarm -> a trajectory, through the outages given with ``--outage START:LEN``."""
from __future__ import annotations

import logging
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mhe.fallback import STATUS_OK, count_status
from mhe.filter import ARRIVALS, SOLVERS, FilterConfig
from mhe.problem import (AIDING, AXIS_ERROR_AVERAGE_HZ, VEHICLE_MODEL_CHOICES,
                         ProblemConfig, axis_error_nodes)
from mhe.reconstruct import outage_mask, CHAINS, METHODS, reconstruct
from mhe.road_grade import stationary_sigma
from models.sim.sensors import ACCEL_PRESETS
from swarmnav.commands.simulate import parse_outage
from swarmnav.errors import EXIT_FALLBACK, InputError, UsageError
from swarmnav.alignment import ALIGN_MODES, align
from swarmnav.io import read_drive, read_swarm, write_trajectory

log = logging.getLogger(__name__)
AXIS_ERRORS_AUTO = "auto"
CONSUMER_CLASS = "mpu6050"      # the axis-error prior of a nominal placement: a consumer IMU


def add_parser(subparsers):
    p = subparsers.add_parser(
        "reconstruct", help="reconstruct a trajectory from GPS and a calibrated swarm",
        description="Estimate the trajectory of a drive from its GPS fixes and accelerometer "
                    "swarm (no gyroscope by default; --aiding adds the gyro axes and the CAN "
                    "speed) with the sliding-window MHE, the full-horizon "
                    "smoother (initialised from the MHE) or the EKF+RTS baseline. --outage "
                    "hides the GPS fixes of a window so that any drive can be tested. Where the "
                    "method's estimate did not converge, is not finite or contradicts GNSS "
                    "alone, a row falls back down a chain (smoother -> rts -> mhe; mhe -> ekf; "
                    "ekf: rts -> ekf) to GNSS alone (gps_spline, gps_extrapolated); its status "
                    "column names the estimate it came from, and every row is finite.",
        epilog="exit status: 0 every row written (--out, and --filtered-out if given) comes "
               "from a converged estimate of its method (status ok); 3 some rows fell back "
               "(the files are still written, complete and finite; the summary counts the "
               "rows per status); 2 bad input (nothing written); 1 a solver failure with "
               "nothing to fall back to.")
    p.add_argument("drive", metavar="DRIVE", help="the drive directory (needs gps.csv)")
    p.add_argument("--swarm", required=True, help="swarm.json (calibration); rejected sensors "
                                                  "are left out")
    p.add_argument("--out", required=True, help="trajectory.csv to write")
    p.add_argument("--method", choices=METHODS, default="mhe")
    p.add_argument("--outage", action="append", default=[], metavar="START:LEN",
                   help="hide the fixes in [START, START+LEN) seconds (repeatable)")
    p.add_argument("--filtered-out", help="with --method smoother/ekf: also write the filtered "
                                          "(MHE/EKF) trajectory here")
    p.add_argument("--window", type=int, default=None,
                   help=f"MHE window length in stages (default {ProblemConfig.window_stages}, "
                        "the same seconds on the nodes of --axis-errors)")
    p.add_argument("--shift", type=int, default=None,
                   help=f"stages per MHE solve (default {ProblemConfig.shift}, likewise)")
    p.add_argument("--accel-average", type=float, default=None, metavar="HZ",
                   help="the node rate the accelerometer samples are averaged to, in blocks of "
                        "round(rate / HZ) samples with a node at each block's mean time "
                        f"(default {ProblemConfig.accel_average_hz:g} Hz, "
                        f"{AXIS_ERROR_AVERAGE_HZ:g} Hz with --axis-errors; 0: a node at every "
                        "sample, as before)")
    p.add_argument("--node-rate", type=float, default=ProblemConfig.node_rate_hz,
                   help="a uniform node grid at this rate, Hz, every sample at its own time "
                        "(default: the averaged nodes of --accel-average)")
    p.add_argument("--mhe-solver", choices=SOLVERS, default=FilterConfig.solver,
                   help="how each MHE window's NLP is solved: IPOPT (the exportable step "
                        "Function) or Gauss-Newton with Kalman passes (the same optimum where "
                        "the bounds are inactive, faster); default %(default)s")
    p.add_argument("--arrival", choices=ARRIVALS, default=ProblemConfig.arrival,
                   help="how the MHE carries its arrival prior over the stages a window drops: "
                        "linearised (the Kalman update at the window's solution) or "
                        "second-order (the divided-difference filter from the prior itself: "
                        "consistent through long simulated outages of one IMU, but it "
                        "diverged on a real segment, docs/real_recordings.md); default "
                        "%(default)s")
    add_model_options(p)
    p.add_argument("--align", choices=ALIGN_MODES, default="auto",
                   help="align the swarm against the GNSS fixes it may use (mounting "
                        "rotation, biases, clock offset) before reconstructing: auto (the "
                        "default) when an uncalibrated swarm (no std, a nominal placement) "
                        "disagrees with the fixes, gnss always, none never")
    p.set_defaults(run=run)


def add_model_options(p) -> None:
    """The options that choose the problem's model and channels (``--nonholonomic``,
    ``--vehicle-model``, ``--aiding``, ``--gnss-velocity``), shared with ``export-c``; read
    back with :func:`model_options`."""
    p.add_argument("--nonholonomic", choices=("soft", "hard"), default="soft")
    p.add_argument("--vehicle-model", choices=VEHICLE_MODEL_CHOICES,
                   default=ProblemConfig.vehicle_model,
                   help="the yaw line of the vehicle model: auto (lateral without --aiding "
                        "for a swarm whose lever arms see the angular acceleration weakly: one "
                        "IMU, two triads, consumer sensors spread over the van; else "
                        "kinematic), kinematic (a random walk on the yaw "
                        "acceleration), lateral (a random walk on the lateral acceleration, the "
                        "yaw rate following it at the speed) or road (the road's heading and "
                        "curvature in the arclength, the driver's lateral offset from it, the "
                        "bank tied to the curvature); default %(default)s")
    p.add_argument("--aiding", default="", metavar="SENSORS",
                   help="optional aiding sensors, comma-separated: gyro (the swarm's gyro "
                        "entries against the drive's gyro.csv: a bias state per axis) and "
                        "odometry (the CAN speed of odometry.csv: a scale-factor state, the "
                        "swarm's odometer delay, measured against the fixes' speed where the "
                        "swarm is aligned to GNSS), wheels (with odometry: the rear wheels' yaw "
                        "rate from odometry.csv's wheel columns and drive.json's track_m) and "
                        "standstill (zero velocity and rate where the vehicle stands: from a "
                        "zero CAN speed, else from the accelerometers' variance); default "
                        "none, the accelerometer swarm alone")
    p.add_argument("--gnss-velocity", action="store_true",
                   help="use the fixes' velocities too, where gps.csv has the ve_ms, vn_ms, "
                        "vu_ms columns (sigma 0.05 m/s per axis)")
    p.add_argument("--axis-errors", default=AXIS_ERRORS_AUTO, metavar="CLASS|SCALE,DEG|auto|none",
                   help="estimate each accelerometer's scale error and misalignment, for a "
                        "swarm known only by its nominal scales and axes (one consumer IMU): "
                        f"the prior sigmas of a sensor class ({', '.join(ACCEL_PRESETS)}) or "
                        "a scale sigma (fraction) and a misalignment sigma (deg), e.g. 0.01,1; "
                        f"auto (the default): the {CONSUMER_CLASS} class's for a nominal "
                        "placement (an importer's nominal_swarm.json) without --aiding, none "
                        "for a calibrated swarm or with aiding sensors; none: the swarm's "
                        "scales and axes are exact")


def model_options(args, nominal: bool = False) -> dict:
    """The :class:`ProblemConfig` fields of :func:`add_model_options`' options for a swarm
    that is (``nominal``) or is not a nominal placement (UsageError for an unknown aiding
    sensor or axis-error class; ``--axis-errors auto``: :func:`parse_axis_errors`)."""
    aiding = parse_aiding(args.aiding)
    return dict(nonholonomic=args.nonholonomic, vehicle_model=args.vehicle_model,
                aiding=aiding, gnss_velocity=args.gnss_velocity,
                axis_error_sigma=parse_axis_errors(args.axis_errors, nominal, bool(aiding)))


def swarm_is_nominal(swarm_path) -> bool:
    """Whether swarm.json at ``swarm_path`` is a nominal placement (``"nominal": true``);
    InputError for a broken file."""
    return read_swarm(swarm_path).nominal


def default_config(nominal: bool) -> ProblemConfig:
    """The problem ``reconstruct`` sets up without options, for a swarm that is or is not a
    nominal placement (``--axis-errors auto``, on the axis-error states' nodes)."""
    return node_grid_config(
        ProblemConfig(axis_error_sigma=parse_axis_errors(AXIS_ERRORS_AUTO, nominal)),
        None, None, True)


def node_grid_config(config: ProblemConfig, window: int | None, shift: int | None,
                     average_default: bool) -> ProblemConfig:
    """``config`` with the window and shift asked for (None: the defaults), on the axis-error
    states' nodes (:func:`mhe.problem.axis_error_nodes`, the default windows as long in
    seconds) where those states are on and no averaging rate was asked for."""
    if average_default:
        config = axis_error_nodes(config)
    changes = {k: v for k, v in (("window_stages", window), ("shift", shift)) if v is not None}
    try:
        return replace(config, **changes)
    except ValueError:
        raise UsageError(f"--window {changes.get('window_stages', config.window_stages)} "
                         f"--shift {changes.get('shift', config.shift)}: need "
                         "1 <= shift <= window") from None


def parse_axis_errors(text: str | None, nominal: bool = False, aided: bool = False
                      ) -> tuple[float, float] | None:
    """``--axis-errors mpu6050`` or ``0.01,1`` -> ``(scale sigma, misalignment sigma rad)``;
    ``auto``: :data:`CONSUMER_CLASS`'s for a ``nominal`` placement without aiding sensors,
    else None (with them the gyro and the CAN speed carry the heading and the speed, and the
    states cost the aided filter more than they give: docs/real_recordings.md); None for None
    or ``none``; UsageError for anything else."""
    if text is None or text == "none":
        return None
    if text == AXIS_ERRORS_AUTO:
        return parse_axis_errors(CONSUMER_CLASS) if nominal and not aided else None
    if text in ACCEL_PRESETS:
        spec = ACCEL_PRESETS[text]
        return spec.scale_sigma, spec.misalignment_sigma_rad
    try:
        scale, deg = (float(v) for v in text.split(","))
    except ValueError:
        raise UsageError(f"--axis-errors {text}: expected a sensor class "
                         f"({', '.join(ACCEL_PRESETS)}) or SCALE,DEG such as 0.01,1") from None
    if not (scale > 0 and deg > 0):
        raise UsageError(f"--axis-errors {text}: both sigmas must be positive")
    return scale, float(np.radians(deg))


GAP_S = 1.0     # s without a fix that the summary counts as a GPS gap


def parse_aiding(text: str) -> tuple[str, ...]:
    """``--aiding gyro,odometry`` -> ``("gyro", "odometry")``; UsageError for an unknown name."""
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in AIDING]
    if unknown:
        raise UsageError(f"--aiding {text}: unknown sensor(s) {', '.join(unknown)}; expected "
                         f"a comma-separated subset of {', '.join(AIDING)}")
    if "wheels" in names and "odometry" not in names:
        raise UsageError(f"--aiding {text}: wheels needs odometry too (the wheels share the "
                         f"odometer's scale and delay)")
    return names


def check_aiding(aiding, drive, drive_path: Path, swarm, swarm_path) -> None:
    """InputError naming the file when an aiding sensor asked for has no data."""
    if "gyro" in aiding:
        if drive.gyro is None:
            raise InputError(drive_path / "gyro.csv", "missing; --aiding gyro needs the "
                                                      "drive's gyro axes")
        gyros = swarm.of_kind("gyro").usable().sensors
        if not gyros:
            raise InputError(swarm_path, "no usable gyro entries (kind \"gyro\"); --aiding "
                                         "gyro needs them")
        missing = [s.id for s in gyros if s.id not in drive.gyro.sensor_ids]
        if missing:
            raise InputError(swarm_path, f"gyros {missing} are not columns of the drive's "
                                         f"gyro.csv (it has {', '.join(drive.gyro.sensor_ids)})")
    if "odometry" in aiding and drive.odometry is None:
        raise InputError(drive_path / "odometry.csv", "missing; --aiding odometry needs the "
                                                      "drive's CAN speed")
    if "wheels" in aiding and drive.odometry.wheels is None:
        raise InputError(drive_path / "odometry.csv", "no wheel speed columns (wheel_rl_ms, "
                                                      "wheel_rr_ms, wheel_fl_ms, wheel_fr_ms); "
                                                      "--aiding wheels needs them")


def gps_gaps(t_fix: np.ndarray, t0: float, t1: float) -> list[tuple[float, float]]:
    """``(start, length)`` s of every stretch of at least :data:`GAP_S` without a used fix,
    the drive's ends ``t0, t1`` included (given outages and gaps of the file alike)."""
    edges = np.concatenate([[t0], np.sort(np.asarray(t_fix, float)), [t1]])
    d = np.diff(edges)
    return [(float(edges[i]), float(d[i])) for i in np.flatnonzero(d >= GAP_S)]


def read_inputs(drive_path, swarm_path, config: ProblemConfig, purpose: str):
    """Read a drive and a swarm.json and check that ``config`` can use them (GPS fixes, the
    swarm's sensors among the drive's columns, a usable sensor, the aiding sensors' and the
    fixes' velocities' data): ``(drive, swarm)``, or :class:`InputError` naming the file;
    ``purpose`` ends the messages ("reconstruction", "the export")."""
    drive_path = Path(drive_path)
    drive = read_drive(drive_path, tracks=False)        # neither uses reference.csv, truth.csv
    if drive.gps is None or len(drive.gps) == 0:
        raise InputError(drive_path / "gps.csv", f"missing or empty; {purpose} needs GPS fixes")
    swarm = read_swarm(swarm_path)
    missing = [s.id for s in swarm.of_kind("accel").sensors if s.id not in drive.sensor_ids]
    if missing:
        raise InputError(swarm_path, f"sensors {missing} are not columns of the drive's "
                                     f"accel.csv (it has {', '.join(drive.sensor_ids)})")
    if not swarm.usable().sensors:
        raise InputError(swarm_path, f"every sensor is rejected; {purpose} has none to use")
    check_aiding(config.aiding, drive, drive_path, swarm, swarm_path)
    if config.gnss_velocity and drive.gps.v_n is None:
        raise InputError(drive_path / "gps.csv", "has no ve_ms, vn_ms, vu_ms columns; "
                                                 "--gnss-velocity needs the fixes' velocities")
    return drive, swarm


def reconstruct_drive(drive_path, swarm_path, out, method: str = "mhe", outages=(),
                      config: ProblemConfig = ProblemConfig(),
                      filter_config: FilterConfig | None = None, filtered_out=None,
                      progress=None, align_mode: str = "auto", report=None):
    """Read a drive and a swarm.json, check them, align the swarm against GNSS
    (:func:`swarmnav.alignment.align`, ``align_mode``), reconstruct, write ``out``
    (trajectory.csv, down the fallback chain) and ``filtered_out``: what ``swarmnav
    reconstruct`` and ``swarmnav batch`` do for one drive. ``report``: callable(str) for the
    alignment's lines, or None.

    Returns ``(drive, rec, aligned)``: the Drive, the
    :class:`mhe.reconstruct.Reconstruction` and the :class:`swarmnav.alignment.Aligned`.
    Raises :class:`InputError` / :class:`UsageError` for input it cannot use.
    """
    drive_path = Path(drive_path)
    drive, swarm = read_inputs(drive_path, swarm_path, config, "reconstruction")
    t0, t1 = float(drive.accel_t[0]), float(drive.accel_t[-1])
    for start, length in outages:
        if start < t0 or start + length > t1:
            raise UsageError(f"--outage {start:g}:{length:g}: not inside the drive "
                             f"({t0:.1f} .. {t1:.1f} s)")
    try:
        aligned = align(drive, swarm, outage_mask(drive.gps.t, outages), align_mode,
                        odometer="odometry" in config.aiding)
        if report is not None:
            report(aligned.decision)
            if aligned.result is not None and aligned.result.success:
                report(aligned.result.summary())
            if aligned.clock is not None:
                report(aligned.clock.summary())
                if aligned.clock.success:
                    report(f"  odometer delay behind the sensors' clock: "
                           f"{aligned.swarm.odometry['delay_s'] * 1e3:+.0f} ms")
        rec = reconstruct(aligned.drive, aligned.swarm, method, outages, config,
                          filter_config=filter_config, progress=progress,
                          filtered=method != "smoother" or bool(filtered_out))
    except ValueError as err:
        raise InputError(drive_path, str(err)) from None
    write_trajectory(rec.output, out, drive.origin_deg)
    if filtered_out and rec.smoothed is not None:
        write_trajectory(rec.filtered_output, filtered_out, drive.origin_deg)
    return drive, rec, aligned


def run(args) -> int:
    outages = [parse_outage(o) for o in args.outage]
    model = model_options(args, swarm_is_nominal(args.swarm))
    drive_path = Path(args.drive)
    if args.node_rate is not None and not args.node_rate > 0:
        raise UsageError(f"--node-rate {args.node_rate:g}: must be positive")
    if args.accel_average is not None and args.accel_average < 0:
        raise UsageError(f"--accel-average {args.accel_average:g}: must be positive, or 0 for a "
                         "node at every sample")
    average = (ProblemConfig.accel_average_hz if args.accel_average is None
               else args.accel_average or None)
    config = node_grid_config(
        ProblemConfig(node_rate_hz=args.node_rate, accel_average_hz=average,
                      arrival=args.arrival, **model),
        args.window, args.shift, args.accel_average is None)
    filter_config = FilterConfig(shift=config.shift, solver=args.mhe_solver)
    bars = {}

    def progress(phase, done, total):
        bar = bars.get(phase)
        if bar is None:
            unit = "iteration" if phase == "smoother" else "stage"
            bar = bars[phase] = tqdm(total=total, desc=phase, unit=unit, leave=False)
        bar.update(done - bar.n)

    try:
        drive, rec, aligned = reconstruct_drive(
            drive_path, args.swarm, args.out, args.method, outages, config, filter_config,
            args.filtered_out, progress, args.align, report=print)
    finally:
        for bar in bars.values():
            bar.close()
    t0, t1 = float(drive.accel_t[0]), float(drive.accel_t[-1])
    written = [("output", rec.output, args.out)]
    if args.filtered_out and rec.smoothed is not None:
        written.append(("filtered_output", rec.filtered_output, args.filtered_out))
    best = rec.output
    info = rec.filtered.info if rec.filtered is not None else {}
    gaps = gps_gaps(drive.gps.t[rec.gps_keep], t0, t1)
    longest = f", longest {max(g[1] for g in gaps):.1f} s" if gaps else ""
    lines = [f"reconstructed {best.t[-1] - best.t[0]:.1f} s of {drive_path} with {args.method} "
             f"({len(rec.problem.sensor_ids)} sensors{aiding_note(rec.problem)}, "
             f"{int(rec.gps_keep.sum())} GPS fixes, "
             f"{len(outages)} outage(s) given, {len(gaps)} GPS gap(s) of at least "
             f"{GAP_S:g} s{longest}) -> {args.out}"]
    lines.append(vehicle_note(rec.problem.config, args.vehicle_model))
    if "windows" in info:
        lines.append(f"  MHE: {info['windows']} windows, {info['failed']} failed and recovered, "
                     f"{info['iterations_mean']:.1f} iterations per window, "
                     f"{info['duration_s'] / max(info['solve_s'], 1e-9):.2f}x real time")
    for key, val in rec.timing.items():
        lines.append(f"  {key}: {val:.2f}")
    fell = []
    notes = {}
    if rec.smoothed is not None and args.method == "smoother":
        notes["smoother"] = rec.smoothed.info.get("status", "")
    if "windows" in info:
        notes["mhe"] = f"{info['failed']} of {info['windows']} windows failed"
    for key, traj, path in written:
        counts = count_status(traj.status)
        chain = CHAINS[args.method][0 if key == "output" else 1]
        lines.append(f"  rows per status in {path} ({' -> '.join(chain)} -> GNSS): "
                     + ", ".join(f"{s} {n}" for s, n in counts.items())
                     + f" (of {len(traj.t)})")
        lines += [f"    {why}" for why in fallback_reasons(rec.fallback[key], chain, notes)]
        bad = len(traj.t) - counts.get(STATUS_OK, 0)
        if bad:
            fell.append(f"{path}: {bad} of {len(traj.t)} rows fell back")
    print("\n".join(lines))
    if fell:
        print(f"swarmnav reconstruct: {'; '.join(fell)} (see the status column); exit "
              f"status {EXIT_FALLBACK}", file=sys.stderr)
        return EXIT_FALLBACK
    return 0


def vehicle_note(config, asked: str) -> str:
    """The summary's line on the vehicle model the reconstruction took (``auto`` resolved) and
    the level-road priors a swarm with weak lever arms gets."""
    par = config.parameters
    note = f"  vehicle model: {config.vehicle_model}" + (" (auto)" if asked == "auto" else "")
    if par.bank_reversion_hz or par.grade_reversion_hz:
        note += (f"; level road: bank {par.bank_reversion_hz:g} Hz, grade "
                 f"{par.grade_reversion_hz:g} Hz")
        if par.grade_reversion_hz:
            sigma = stationary_sigma(config.noise.grade_intensity, par.grade_reversion_hz)
            note += f" within {1e3 * sigma:.1f} mrad"
        note += " (weak lever arms)"
    if config.arrival == "second-order":
        note += "; second-order arrival"
    return note


def aiding_note(problem) -> str:
    """``", aided by 1 gyro axis and the CAN speed"`` (empty without aiding)."""
    parts = []
    if problem.gyro is not None:
        n = len(problem.gyro.ids)
        parts.append(f"{n} gyro ax{'is' if n == 1 else 'es'}")
    if problem.odometer is not None:
        parts.append("the CAN speed")
    if problem.wheels is not None:
        parts.append("the rear wheels' yaw rate")
    st = problem.standstill
    if st is not None:
        total = float(np.sum(np.diff(st.intervals, axis=1))) if len(st.intervals) else 0.0
        parts.append(f"{len(st.intervals)} standstill(s) of {total:.1f} s in all (from the "
                     f"{'CAN speed' if st.source == 'can' else 'accelerometer variance'})")
    return f", aided by {' and '.join(parts)}" if parts else ""


def fallback_reasons(info: dict, chain, notes: dict) -> list[str]:
    """One line per stage that left rows to the next, and why (:func:`mhe.fallback.compose`'s
    counts; ``notes``: a stage's own account, e.g. the smoother's status)."""
    out = []
    for name in chain:
        row = info.get(name)
        if row is None:
            continue
        if "error" in row:
            out.append(f"{name}: failed ({row['error']})")
            continue
        why = [f"{label} at {row[k]} rows" for k, label in (
            ("not_converged", "not converged"), ("non_finite", "not finite"),
            ("inconsistent", "inconsistent with GNSS alone"),
            ("whole_gap", "not usable through the whole of a GNSS gap")) if row[k]]
        if why:
            note = f" ({notes[name]})" if notes.get(name) else ""
            out.append(f"{name}: {', '.join(why)}{note}")
    return out
