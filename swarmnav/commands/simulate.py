"""``swarmnav simulate``: simulate a drive (accelerometers, GPS, reference, truth) and write it."""
from __future__ import annotations

import logging
import math
from pathlib import Path

from swarmnav.errors import InputError, UsageError

log = logging.getLogger(__name__)


def add_parser(subparsers):
    import argparse

    from models.sim import ACCEL_PRESETS, GPS_PRESETS, GYRO_CLASSES, GYRO_PRESETS
    from models.sim import REFERENCE_PRESETS, SCENARIOS
    p = subparsers.add_parser(
        "simulate", help="simulate a drive and write it as a drive directory",
        description="Simulate a van driving a road (plain, mountain, a calibration track, or a "
                    "recorded track) with a swarm of accelerometers, GPS fixes with outages, "
                    "and a tactical-grade reference GPS/INS, and write the drive directory "
                    "(drive.json, accel.csv, gps.csv, reference.csv, truth.csv, "
                    "swarm_truth.json). Optional aiding sensors: gyro axes (--gyro) and the "
                    "CAN speed (--odometry).")
    p.add_argument("--scenario", default="plain", help=f"one of {', '.join(SCENARIOS)} "
                   "(default plain)")
    p.add_argument("--duration", type=float, default=600.0, metavar="S",
                   help="seconds to simulate (default 600)")
    p.add_argument("--sensors", type=int, default=12, metavar="N",
                   help="number of accelerometers (default 12; ignored with --placement)")
    p.add_argument("--accel", default="adxl355",
                   help=f"accelerometer preset: {', '.join(sorted(ACCEL_PRESETS))} "
                        "(default adxl355)")
    p.add_argument("--accel-file", metavar="SPEC", help="accelerometer spec as JSON or TOML "
                   "(keys of AccelSpec; 'base' names a preset to start from)")
    p.add_argument("--accel-rate", type=float, default=100.0, metavar="HZ",
                   help="accelerometer sample rate (default 100)")
    p.add_argument("--gps", default="rtk",
                   help=f"GPS preset: {', '.join(sorted(GPS_PRESETS))} (default rtk)")
    p.add_argument("--gps-rate", type=float, default=10.0, metavar="HZ",
                   help="GPS fix rate (default 10)")
    p.add_argument("--gps-velocity", action="store_true",
                   help="the fixes carry the antenna's Doppler velocity too (gps.csv's "
                        "ve_ms, vn_ms, vu_ms; white noise of 0.05 m/s per axis)")
    p.add_argument("--outage", action="append", default=[], metavar="START:LEN",
                   help="a GPS outage from START for LEN seconds (repeatable)")
    p.add_argument("--outage-period", type=float, metavar="S",
                   help="repeat every outage with this period")
    p.add_argument("--reference", default="tactical",
                   help=f"reference GPS/INS: {', '.join(sorted(REFERENCE_PRESETS))} or none "
                        "(default tactical)")
    p.add_argument("--seed", type=int, default=1, help="random seed (default 1)")
    p.add_argument("--no-earth-rotation", action="store_true",
                   help="leave out the Earth-rotation terms (the seed's Earth-fixed frame)")
    p.add_argument("--placement", metavar="PLACEMENT",
                   help="where the accelerometers are, instead of --sensors N at random: "
                        "'triad' (one IMU: three orthogonal axes along the body x, y, z at one "
                        "point), 'triads:N' (N such triads at random points), or a swarm.json "
                        "of nominal positions and axes (its accelerometer entries)")
    p.add_argument("--same-sensors", action="store_true",
                   help="with a swarm.json --placement (and --gyro): its positions, axes, "
                        "biases and scales are the true ones (the same sensors as on an "
                        "earlier drive, e.g. its swarm_truth.json); otherwise they are nominal "
                        "and errors are drawn")
    p.add_argument("--driver", action=argparse.BooleanOptionalAction, default=None,
                   help="a driver who wanders in the lane and changes lanes (default: on for "
                        "plain and mountain, off for calibration); --no-driver drives the "
                        "road's reference line exactly, as earlier versions did")
    p.add_argument("--gyro", metavar="AXES",
                   help="gyro axes: letters of the body axes at the IMU point ('z': one "
                        "yaw-rate gyro, 'xyz': a triad, 'xz', ...), a count N (N axes at "
                        "random points and directions), or a swarm.json whose gyro entries "
                        "are the nominal gyros")
    p.add_argument("--gyro-class", metavar="C",
                   help=f"gyro preset: a class ({', '.join(sorted(GYRO_CLASSES))}) or a part "
                        f"({', '.join(sorted(GYRO_PRESETS))}) (default consumer)")
    p.add_argument("--gyro-rate", type=float, metavar="HZ",
                   help="gyro sample rate (default: the accelerometers')")
    p.add_argument("--odometry", action="store_true",
                   help="the vehicle's speed from the CAN bus (50 Hz, 1 %% scale error, 20-60 "
                        "ms latency, 0.01 km/h resolution)")
    p.add_argument("--odometry-wheels", action="store_true",
                   help="also the four wheel speeds (implies --odometry)")
    p.add_argument("--odometry-rate", type=float, metavar="HZ",
                   help="CAN speed rate (default 50)")
    p.add_argument("--recorded", metavar="DRIVE",
                   help="for --scenario recorded: a drive whose reference.csv becomes the road")
    p.add_argument("--out", required=True, metavar="DRIVE", help="the drive directory to write")
    p.add_argument("--overwrite", action="store_true", help="replace an existing drive")
    p.set_defaults(run=run)


def parse_outage(text: str) -> tuple[float, float]:
    """``"START:LEN"`` -> ``(start_s, length_s)``, finite, ``LEN > 0``; raises UsageError."""
    try:
        start, length = (float(x) for x in text.split(":"))
    except ValueError:
        raise UsageError(f"--outage expects START:LEN in seconds (e.g. 200:300), got {text!r}") \
            from None
    if not (math.isfinite(start) and math.isfinite(length)) or length <= 0:
        raise UsageError(f"--outage {text!r}: LEN must be a positive number of seconds")
    return start, length


def _accel(args):
    from models.sim import ACCEL_PRESETS, AccelSpec
    if args.accel_file:
        path = Path(args.accel_file)
        try:
            return AccelSpec.from_file(path)
        except OSError as err:
            raise InputError(path, f"cannot read: {err.strerror}") from None
        except (ValueError, TypeError) as err:     # json.JSONDecodeError is a ValueError
            line = getattr(err, "lineno", None)
            raise InputError(path, str(err), line=line) from None
    if args.accel not in ACCEL_PRESETS:
        raise UsageError(f"--accel: unknown preset {args.accel!r}; presets: "
                         f"{', '.join(sorted(ACCEL_PRESETS))}")
    return args.accel


def _recorded(args):
    if args.scenario != "recorded":
        if args.recorded:
            raise UsageError("--recorded is only for --scenario recorded")
        return None
    if not args.recorded:
        raise UsageError("--scenario recorded needs --recorded DRIVE (a drive with a "
                         "reference.csv)")
    from swarmnav.io import read_drive
    drive = read_drive(args.recorded)
    if drive.reference is None:
        raise InputError(Path(args.recorded) / "reference.csv", "the recorded drive has no "
                         "reference.csv to drive along")
    return drive.reference, tuple(drive.origin_deg)


def parse_gyro(text: str):
    """``--gyro AXES``: axis letters (``"z"``, ``"xyz"``), a count (int), or a swarm.json's
    Swarm; raises UsageError (InputError for a bad file)."""
    if text.isdigit():
        if int(text) < 1:
            raise UsageError(f"--gyro: a count of gyros must be >= 1, got {text}")
        return int(text)
    if text and set(text) <= set("xyz"):
        return text
    path = Path(text)
    if not path.is_file():
        raise UsageError(f"--gyro expects axis letters of x, y, z (e.g. z, xyz), a count, or "
                         f"a swarm.json with gyro entries; got {text!r}")
    from swarmnav.io import read_swarm
    swarm = read_swarm(path)
    if not swarm.of_kind("gyro").sensors:
        raise InputError(path, "has no gyro entries (\"kind\": \"gyro\") for --gyro")
    return swarm


def _placement(args):
    from models.sim.placement import is_named
    if not args.placement:
        return None
    if is_named(args.placement) or args.placement.startswith("triads:"):
        if args.same_sensors:
            raise UsageError(f"--same-sensors needs a swarm.json --placement, not "
                             f"{args.placement!r}")
        return args.placement
    from swarmnav.io import read_swarm
    return read_swarm(args.placement)


def _aiding(args) -> dict:
    """The SimConfig fields of --driver, --gyro* and --odometry*."""
    from models.sim import OdometrySpec
    if args.driver and args.scenario == "recorded":
        raise UsageError("--driver needs a built road (plain, mountain, calibration); a "
                         "recorded track is driven as it was")
    out = {"driver": args.driver}
    if args.gyro is None:
        for flag, value in (("--gyro-class", args.gyro_class), ("--gyro-rate", args.gyro_rate)):
            if value is not None:
                raise UsageError(f"{flag} needs --gyro AXES")
    else:
        out.update(gyro=parse_gyro(args.gyro), gyro_class=args.gyro_class or "consumer",
                   gyro_rate_hz=args.gyro_rate)
    if args.odometry or args.odometry_wheels or args.odometry_rate is not None:
        if args.odometry_rate is not None and not args.odometry_rate > 0:
            raise UsageError(f"--odometry-rate must be > 0 Hz, got {args.odometry_rate:g}")
        out["odometry"] = OdometrySpec(
            rate_hz=50.0 if args.odometry_rate is None else float(args.odometry_rate),
            wheels=bool(args.odometry_wheels))
    return out


def config_from_args(args):
    """The :class:`models.sim.SimConfig` of the parsed arguments; UsageError on bad ones."""
    from models.sim import GPS_PRESETS, REFERENCE_PRESETS, SCENARIOS, SimConfig
    if args.scenario not in SCENARIOS:
        raise UsageError(f"--scenario: unknown scenario {args.scenario!r}; scenarios: "
                         f"{', '.join(SCENARIOS)}")
    if args.gps not in GPS_PRESETS:
        raise UsageError(f"--gps: unknown preset {args.gps!r}; presets: "
                         f"{', '.join(sorted(GPS_PRESETS))}")
    reference = None if args.reference == "none" else args.reference
    if reference is not None and reference not in REFERENCE_PRESETS:
        raise UsageError(f"--reference: unknown preset {args.reference!r}; presets: "
                         f"{', '.join(sorted(REFERENCE_PRESETS))}, none")
    if not args.duration > 0:
        raise UsageError(f"--duration must be > 0 s, got {args.duration:g}")
    if args.sensors < 1 and not args.placement:
        raise UsageError(f"--sensors must be >= 1, got {args.sensors}")
    outages = tuple(parse_outage(o) for o in args.outage)
    if args.outage_period is not None and not outages:
        raise UsageError("--outage-period needs at least one --outage START:LEN")
    placement = _placement(args)
    aiding = _aiding(args)
    recorded = _recorded(args)
    accel = _accel(args)
    try:
        return SimConfig(scenario=args.scenario, duration_s=float(args.duration),
                         n_sensors=int(args.sensors), accel=accel, gps=args.gps,
                         outages=outages, outage_period_s=args.outage_period, seed=args.seed,
                         accel_rate_hz=float(args.accel_rate), gps_rate_hz=float(args.gps_rate),
                         reference=reference, earth_rotation=not args.no_earth_rotation,
                         placement=placement, same_sensors=args.same_sensors,
                         recorded=recorded, gps_velocity=args.gps_velocity, **aiding)
    except ValueError as err:
        raise UsageError(str(err)) from None


def run(args) -> int:
    from tqdm import tqdm

    from models.sim import simulate
    from swarmnav.io import write_drive
    cfg = config_from_args(args)
    with tqdm(total=100, desc="simulate", unit="%", leave=False,
              bar_format="{desc}: {percentage:3.0f}% {bar} {postfix}") as bar:
        def progress(fraction, message):
            bar.n = int(round(100 * fraction))
            bar.set_postfix_str(message)
            bar.refresh()
        try:
            drive = simulate(cfg, progress=progress)
        except ValueError as err:
            raise UsageError(str(err)) from None
    path = write_drive(drive, args.out, overwrite=args.overwrite)
    gps = 0 if drive.gps is None else len(drive.gps)
    log.info("wrote %s: %.1f s, %d accelerometers at %g Hz, %d GPS fixes%s%s", path,
             drive.duration_s + 1.0 / drive.accel_rate_hz, len(drive.sensor_ids),
             drive.accel_rate_hz, gps,
             "" if drive.gyro is None else f", {len(drive.gyro.sensor_ids)} gyros at "
                                           f"{drive.gyro.rate_hz:g} Hz",
             "" if drive.odometry is None else f", CAN speed at {drive.odometry.rate_hz:g} Hz")
    return 0
