"""``swarmnav import {rtklib,nmea,comma2k19,rosbag,csv}``: real recordings -> FORMATS.md files.

``rtklib`` and ``nmea`` write the ``gps.csv`` of a drive; ``comma2k19``, ``rosbag`` and ``csv``
write a whole drive directory (with a ``nominal_swarm.json`` and a report beside it, in the
same atomic step for ``rosbag`` and ``csv``). The parsing and the frame and clock conversions
are in :mod:`swarmnav.importers`.
"""
from __future__ import annotations

import datetime as dt
import logging
import sys
from pathlib import Path

from swarmnav.errors import UsageError
from swarmnav.importers import gnss_time
from swarmnav.importers.solutions import to_gps_fixes
from swarmnav.io import write_gps_csv, write_json

COMMA_REPORT = "comma2k19_import.json"
ROSBAG_REPORT = "rosbag_import.json"
CSV_REPORT = "csv_import.json"
NOMINAL_SWARM = "nominal_swarm.json"
log = logging.getLogger(__name__)


def _origin(text):
    if text is None:
        return None
    try:
        lat, lon, alt = (float(x) for x in text.split(","))
    except ValueError:
        raise UsageError(f"--origin: expected LAT,LON,ALT in degrees, degrees, metres "
                         f"(ellipsoidal), got {text!r}") from None
    if abs(lat) > 90 or abs(lon) > 360:
        raise UsageError(f"--origin: {lat}, {lon} is not a latitude/longitude in degrees")
    return lat, lon, alt


def _epoch(text):
    if text is None:
        return None
    try:
        return gnss_time.parse_iso_gpst(text)
    except ValueError as err:
        raise UsageError(f"--epoch: {err}") from None


def _check_out(path: Path, overwrite: bool):
    if path.exists() and not overwrite:
        raise UsageError(f"--out {path} exists; pass --overwrite to replace it")
    if path.is_dir():
        raise UsageError(f"--out {path} is a directory; expected a file name like gps.csv")


def _gps_common(p):
    p.add_argument("--out", required=True, metavar="GPS_CSV", help="the gps.csv to write")
    p.add_argument("--epoch", metavar="ISO_GPST",
                   help="GPS time of t = 0, e.g. 2018-08-02T16:15:06.299 (a drive's epoch_gpst); "
                        "default: the first fix, floored to the millisecond")
    p.add_argument("--origin", metavar="LAT,LON,ALT",
                   help="ENU origin (deg, deg, m above the ellipsoid); only the writer's "
                        "round trip uses it, gps.csv stores lat/lon/alt; default the first fix")
    p.add_argument("--geoid-sep", type=float, metavar="M",
                   help="geoid separation N (m) for heights above the geoid: h = H + N")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")


def add_parser(subparsers):
    p = subparsers.add_parser(
        "import", help="convert real recordings (RTKLIB, NMEA, comma2k19, ROS bags, IMU CSV) "
                       "into drive files",
        description="Convert a receiver's solutions into a drive's gps.csv (rtklib, nmea), or a "
                    "comma2k19 segment, a ROS bag or an IMU CSV into a whole drive directory "
                    "(comma2k19, rosbag, csv).")
    sub = p.add_subparsers(dest="format", metavar="FORMAT", required=True)

    r = sub.add_parser(
        "rtklib", help="RTKLIB .pos solutions -> gps.csv",
        description="Read an RTKLIB .pos file (lat/lon/height or ECEF, GPST date or week/TOW, "
                    "with or without velocities) and write gps.csv. sigma_h_m is the per-axis "
                    "horizontal standard deviation sqrt((sdn^2 + sde^2)/2), sigma_v_m = sdu. "
                    "Velocities (vn ve vu) become ve_ms, vn_ms, vu_ms.")
    r.add_argument("file", metavar="FILE.pos")
    _gps_common(r)
    r.add_argument("--quality", metavar="Q[,Q...]",
                   help="keep only these RTKLIB quality flags (1 fix, 2 float, 3 sbas, 4 dgps, "
                        "5 single, 6 ppp), e.g. 1,2; default all")
    r.set_defaults(run=run_rtklib)

    n = sub.add_parser(
        "nmea", help="NMEA 0183 GGA (+RMC) -> gps.csv",
        description="Read the GGA fixes of an NMEA log (checksums verified, bad lines skipped "
                    "and counted), dated by RMC, with altitude + geoid separation as the "
                    "ellipsoidal height and sigmas from HDOP: sigma_h = HDOP*UERE/sqrt(2) per "
                    "axis, sigma_v = 1.5*HDOP*UERE, UERE by fix quality (RTK fixed 0.02, float "
                    "0.3, DGPS/SBAS 0.7, GPS 3 m).")
    n.add_argument("file", metavar="FILE")
    _gps_common(n)
    n.add_argument("--date", metavar="YYYY-MM-DD",
                   help="UTC date of the first fix, for logs without RMC sentences")
    n.set_defaults(run=run_nmea)

    c = sub.add_parser(
        "comma2k19", help="a comma2k19 segment -> a drive directory",
        description="Turn a comma2k19 segment into a drive: accel.csv (the accelerometer "
                    "triad as acc_x, acc_y, acc_z in FLU), gyro.csv (the gyro triad as gyro_x, "
                    "gyro_y, gyro_z in FLU), odometry.csv (the CAN speed and the four wheel "
                    "speeds, units checked against the u-blox speed), gps.csv (u-blox fixes), "
                    "reference.csv (the global poses, camera frame as the body), drive.json, "
                    "plus nominal_swarm.json (the triads' nominal axes, positions a guess, and "
                    f"a nominal odometer) and {COMMA_REPORT} (the clock offsets measured "
                    "against the poses, what was found about the CAN speeds).")
    c.add_argument("segment", metavar="SEGMENT_DIR")
    c.add_argument("--out", required=True, metavar="DRIVE", help="the drive directory to write")
    c.add_argument("--fix-time", choices=("boot", "utc"), default="boot",
                   help="stamp fixes with their boot-time arrival mapped to GPS time (default) "
                        "or with the fix record's UTC epoch")
    c.add_argument("--gps-sigma-h", type=float, default=None, metavar="M",
                   help="per-axis horizontal sigma of every fix (default: measured against "
                        "the segment's poses, the scatter about their mean difference; 1.0 m "
                        "without poses)")
    c.add_argument("--gps-sigma-v", type=float, default=None, metavar="M",
                   help="vertical sigma of every fix (default: measured as the horizontal; "
                        "2.0 m without poses)")
    c.add_argument("--track", type=float, default=None, metavar="M",
                   help="rear track width of the car (m), for the wheel speeds; default: "
                        "estimated from the rear wheels against the gyro's yaw rate (the wheel "
                        "columns are left out when the drive does not determine it)")
    c.add_argument("--overwrite", action="store_true",
                   help="replace an existing drive directory")
    c.set_defaults(run=run_comma2k19)

    b = sub.add_parser(
        "rosbag", help="a ROS 1 or ROS 2 bag (Imu, NavSatFix, Odometry) -> a drive directory",
        description="Turn a ROS 1 (.bag) or ROS 2 (bag directory) recording into a drive: "
                    "sensor_msgs/Imu -> accel.csv (linear_acceleration as acc_x, acc_y, acc_z) "
                    "and gyro.csv (angular_velocity as gyro_x, gyro_y, gyro_z), both in the "
                    "IMU's own axes; sensor_msgs/NavSatFix -> gps.csv (no-fix messages dropped, "
                    "sigmas from position_covariance when its type is known, the altitude above "
                    "the ellipsoid as ROS defines it); nav_msgs/Odometry or "
                    "geometry_msgs/TwistStamped -> odometry.csv (twist.linear.x as the forward "
                    "speed). Each topic is the one given, or else the only one of its type. Times "
                    "are header.stamp (the bag time for a topic whose stamps are zero, with a "
                    "warning); wall-clock ROS time is taken as UTC and gives epoch_gpst; t = 0 "
                    "is the first sample, floored to the millisecond. Also writes "
                    f"{NOMINAL_SWARM} (the IMU's axes and position from --mounting) and "
                    f"{ROSBAG_REPORT}.")
    b.add_argument("bag", metavar="BAG", help="a ROS 1 .bag file or a ROS 2 bag directory")
    b.add_argument("--out", required=True, metavar="DRIVE", help="the drive directory to write")
    b.add_argument("--imu-topic", metavar="TOPIC", help="the sensor_msgs/Imu topic")
    b.add_argument("--gnss-topic", metavar="TOPIC", help="the sensor_msgs/NavSatFix topic")
    b.add_argument("--speed-topic", metavar="TOPIC",
                   help="the nav_msgs/Odometry or geometry_msgs/TwistStamped topic (default: "
                        "the only one, if any)")
    _imu_common(b)
    b.set_defaults(run=run_rosbag)

    v = sub.add_parser(
        "csv", help="a generic IMU CSV + fixes -> a drive directory",
        description="Turn an IMU log in CSV (one row per sample) and its GNSS fixes into a "
                    "drive: accel.csv and gyro.csv in the IMU's own axes, gps.csv, plus "
                    f"{NOMINAL_SWARM} (the IMU's axes and position from --mounting) and "
                    f"{CSV_REPORT}. Example: swarmnav import csv imu.csv --out drive --columns "
                    "t=time,ax=acc_x,ay=acc_y,az=acc_z,gx=gyr_x,gy=gyr_y,gz=gyr_z --time-unit "
                    "ms --time-base unix --accel-unit g --gyro-unit deg/s --rtklib rover.pos "
                    "--mounting imu.yaml. A repeated time is dropped (counted), a time that goes "
                    "back is an error; t = 0 is the first sample, floored to the millisecond.")
    v.add_argument("file", metavar="IMU.csv")
    v.add_argument("--out", required=True, metavar="DRIVE", help="the drive directory to write")
    v.add_argument("--columns", required=True, metavar="KEY=COLUMN,...",
                   help="the column map: t (time, required), ax, ay, az (accelerometer axes, at "
                        "least one), gx, gy, gz (gyro axes, optional), e.g. "
                        "t=time,ax=acc_x,ay=acc_y,az=acc_z")
    v.add_argument("--time-unit", choices=("s", "ms", "us", "ns"), default="s",
                   help="unit of the time columns (IMU and --gps CSV; default s)")
    v.add_argument("--time-base", choices=("relative", "unix", "gpst"), default="relative",
                   help="the clock of the time columns: unix (UTC since 1970), gpst (GPS time "
                        "since 1980-01-06) or relative (any clock the IMU and the --gps CSV "
                        "share; no epoch_gpst); default relative")
    v.add_argument("--accel-unit", choices=("m/s2", "g"), default="m/s2",
                   help="unit of the accelerometer columns (default m/s2)")
    v.add_argument("--gyro-unit", choices=("rad/s", "deg/s"), default="rad/s",
                   help="unit of the gyro columns (default rad/s)")
    src = v.add_mutually_exclusive_group(required=True)
    src.add_argument("--gps", metavar="GPS.csv",
                     help="the fixes as a CSV on the IMU's clock and time unit (columns by "
                          "--gps-columns)")
    src.add_argument("--rtklib", metavar="FILE.pos",
                     help="the fixes from RTKLIB solutions (GPS time: needs --time-base unix "
                          "or gpst)")
    src.add_argument("--nmea", metavar="FILE",
                     help="the fixes from NMEA GGA/RMC (GPS time: needs --time-base unix or "
                          "gpst)")
    v.add_argument("--gps-columns", metavar="KEY=COLUMN,...",
                   help="the --gps CSV's columns: t, lat, lon, alt (deg, deg, m above the "
                        "ellipsoid), optional sigma_h, sigma_v (m); default t=t_s,lat=lat_deg,"
                        "lon=lon_deg,alt=alt_m and sigma_h_m, sigma_v_m where present")
    v.add_argument("--date", metavar="YYYY-MM-DD",
                   help="with --nmea: UTC date of the first fix, for logs without RMC")
    _imu_common(v)
    v.set_defaults(run=run_csv)


def _imu_common(p):
    p.add_argument("--mounting", metavar="FILE",
                   help="the IMU's mounting (YAML or JSON): rotation (rpy_deg: [roll, pitch, "
                        "yaw], matrix: 3x3, or quaternion_xyzw) of the IMU frame in body FLU, "
                        "lever_arm_m (the IMU in body FLU from the rear-axle centre), optional "
                        "antenna_m; see docs/formats.md. Default: the IMU's axes are the body's, "
                        "at the rear-axle centre (a guess, with a warning)")
    p.add_argument("--gps-sigma-h", type=float, default=None, metavar="M",
                   help="per-axis horizontal sigma of fixes without one (default 2.0 m)")
    p.add_argument("--gps-sigma-v", type=float, default=None, metavar="M",
                   help="vertical sigma of fixes without one (default 4.0 m)")
    p.add_argument("--geoid-sep", type=float, metavar="M",
                   help="geoid separation N (m) for fixes whose height is above the geoid: "
                        "h = H + N")
    p.add_argument("--overwrite", action="store_true", help="replace an existing drive directory")


def _write_fixes(args, sol, kind):
    out = Path(args.out)
    _check_out(out, args.overwrite)
    gps, origin, epoch_ns = to_gps_fixes(sol, _origin(args.origin), _epoch(args.epoch))
    if gps.t[0] < 0:
        log.warning("%s: %d fix(es) before --epoch have negative t_s (first %.3f s)", args.file,
                    int((gps.t < 0).sum()), gps.t[0])
    write_gps_csv(gps, out, origin)
    sys.stdout.write(
        f"wrote {out}: {len(gps)} {kind} fixes, t_s {gps.t[0]:.3f} .. {gps.t[-1]:.3f}"
        + (", with velocities" if gps.v_n is not None else "") + "\n"
        f"epoch_gpst: {gnss_time.format_iso_gpst(epoch_ns, 3)}"
        f"{'' if args.epoch else ' (the first fix; put it in drive.json)'}\n")
    return 0


def run_rtklib(args) -> int:
    from swarmnav.importers.rtklib import read_rtklib_pos
    quality = None
    if args.quality:
        try:
            quality = {int(q) for q in args.quality.split(",")}
        except ValueError:
            raise UsageError(f"--quality: expected comma-separated integers like 1,2, got "
                             f"{args.quality!r}") from None
    sol = read_rtklib_pos(args.file, geoid_sep_m=args.geoid_sep, quality=quality)
    return _write_fixes(args, sol, "RTKLIB")


def _date(text):
    if text is None:
        return None
    try:
        return dt.date.fromisoformat(text)
    except ValueError:
        raise UsageError(f"--date: expected YYYY-MM-DD, got {text!r}") from None


def run_nmea(args) -> int:
    from swarmnav.importers.nmea import read_nmea
    sol = read_nmea(args.file, date=_date(args.date), geoid_sep_m=args.geoid_sep)
    return _write_fixes(args, sol, "GGA")


def run_comma2k19(args) -> int:
    from swarmnav.importers import comma2k19
    from swarmnav.io import write_drive
    from swarmnav.io.swarm_json import swarm_to_json
    for name in ("gps_sigma_h", "gps_sigma_v", "track"):
        value = getattr(args, name)
        if value is not None and not value > 0:
            raise UsageError(f"--{name.replace('_', '-')}: expected a positive number of "
                             f"metres, got {value}")
    out = Path(args.out)
    result = comma2k19.import_segment(
        args.segment, fix_time=args.fix_time,
        sigma_h_m=args.gps_sigma_h, sigma_v_m=args.gps_sigma_v, track_m=args.track)
    write_drive(result.drive, out, overwrite=args.overwrite)
    nominal = swarm_to_json(result.nominal_swarm)
    nominal["note"] = comma2k19.NOMINAL_SWARM_NOTE
    write_json(nominal, out / NOMINAL_SWARM)
    write_json({"source": str(Path(args.segment).resolve()),
                "body_frame": "camera [forward, right, down] turned into FLU; O_B is the camera",
                "epoch_gpst": result.drive.epoch_gpst, **result.report}, out / COMMA_REPORT)
    rep = result.report
    agree = rep[f"fix_{args.fix_time}_agreement"]
    sig = rep["gps_sigma"]
    d = result.drive
    odo = rep["odometry"]
    odo_line = "no CAN speed in the segment\n"
    if d.odometry is not None:
        odo_line = (f"odometry: {len(d.odometry.t)} CAN speeds ({odo['speed_unit']}, "
                    f"{odo['speed_over_ublox']:.4f} x the u-blox speed)")
        odo_line += (f", with wheel speeds (rear track {d.odometry.track_m:.3f} m)\n"
                     if d.odometry.wheels is not None else ", no wheel speeds\n")
    sys.stdout.write(
        f"wrote {out}: {len(d.accel_t)} accelerometer samples ({d.accel_rate_hz:g} Hz, "
        f"{', '.join(d.sensor_ids)}), {len(d.gyro.t)} gyro samples, {len(d.gps)} fixes, "
        f"{len(d.reference)} reference poses; epoch {d.epoch_gpst} GPST\n" + odo_line +
        f"fixes vs poses: horizontal median {agree['horizontal_median_m']:.2f} m, 95 % "
        f"{agree['horizontal_p95_m']:.2f} m (lever arms not removed)\n"
        f"fix sigmas in gps.csv: {sig['sigma_h_m']:.3f} m per horizontal axis "
        f"({sig['source']['sigma_h_m']}), {sig['sigma_v_m']:.3f} m vertical "
        f"({sig['source']['sigma_v_m']})\n"
        f"clock offsets against the poses (positive = late; not corrected): "
        f"fixes {rep[f'fix_{args.fix_time}_lag_s']:+.3f} s, accelerometer "
        f"{rep['accel_lag_s']:+.3f} s, gyro {rep['gyro_lag_s']:+.3f} s; fix UTC epoch minus "
        f"boot stamp {rep['fix_utc_minus_boot_s']['median']:+.3f} s\n"
        f"details: {out / COMMA_REPORT}\n")
    return 0


def _sigmas(args):
    from swarmnav.importers.imu import DEFAULT_SIGMA_H_M, DEFAULT_SIGMA_V_M
    for name in ("gps_sigma_h", "gps_sigma_v"):
        value = getattr(args, name)
        if value is not None and not value > 0:
            raise UsageError(f"--{name.replace('_', '-')}: expected a positive number of "
                             f"metres, got {value}")
    return (args.gps_sigma_h or DEFAULT_SIGMA_H_M, args.gps_sigma_v or DEFAULT_SIGMA_V_M)


def _mounting(args):
    from swarmnav.importers.mounting import read_mounting
    return read_mounting(args.mounting) if args.mounting else None


def _column_map(text: str, keys, flag: str) -> dict:
    """``KEY=COLUMN,...`` -> dict, each key one of ``keys`` at most once."""
    out = {}
    for item in text.split(","):
        key, sep, column = (x.strip() for x in item.partition("="))
        if not sep or not key or not column:
            raise UsageError(f"{flag}: expected KEY=COLUMN pairs separated by commas, got "
                             f"{item!r}")
        if key not in keys:
            raise UsageError(f"{flag}: unknown key {key!r}; expected {', '.join(keys)}")
        if key in out:
            raise UsageError(f"{flag}: {key} is given twice")
        out[key] = column
    return out


def _write_imu_drive(args, result, report_name: str, what: str) -> int:
    from swarmnav.io import write_drive
    from swarmnav.io.swarm_json import swarm_to_json
    out = Path(args.out)
    if not args.mounting:
        log.warning("no --mounting: the IMU's axes are taken as the body's FLU axes, at the "
                    "rear-axle centre")
    nominal = swarm_to_json(result.nominal_swarm)
    nominal["note"] = result.note
    write_drive(result.drive, out, overwrite=args.overwrite,
                extra_json={NOMINAL_SWARM: nominal, report_name: result.report})
    d = result.drive
    parts = [f"{len(d.accel_t)} IMU samples ({d.accel_rate_hz:g} Hz, {', '.join(d.sensor_ids)}"
             + (f", {', '.join(d.gyro.sensor_ids)}" if d.gyro is not None else "") + ")",
             f"{len(d.gps)} fixes"]
    if d.odometry is not None:
        parts.append(f"{len(d.odometry.t)} speeds")
    epoch = f"epoch {d.epoch_gpst} GPST" if d.epoch_gpst else "no epoch_gpst (relative clock)"
    sys.stdout.write(f"wrote {out} from {what}: {', '.join(parts)}; {epoch}\n"
                     f"details: {out / report_name}\n")
    return 0


def run_rosbag(args) -> int:
    from swarmnav.importers.rosbag import import_bag
    sigma_h, sigma_v = _sigmas(args)
    mounting = _mounting(args)
    result = import_bag(args.bag, imu_topic=args.imu_topic, gnss_topic=args.gnss_topic,
                        speed_topic=args.speed_topic, mounting=mounting, sigma_h_m=sigma_h,
                        sigma_v_m=sigma_v, geoid_sep_m=args.geoid_sep)
    topics = ", ".join(f"{k} {v}" for k, v in result.report["topics"].items())
    return _write_imu_drive(args, result, ROSBAG_REPORT, f"{args.bag} ({topics})")


def run_csv(args) -> int:
    from swarmnav.importers.imu_csv import (GPS_KEYS, IMU_KEYS, import_imu_csv,
                                            read_gps_columns)
    sigma_h, sigma_v = _sigmas(args)
    columns = _column_map(args.columns, IMU_KEYS, "--columns")
    if "t" not in columns or not any(k in columns for k in ("ax", "ay", "az")):
        raise UsageError("--columns: needs t and at least one of ax, ay, az")
    if args.gps_columns and not args.gps:
        raise UsageError("--gps-columns goes with --gps")
    if args.date and not args.nmea:
        raise UsageError("--date goes with --nmea")
    absolute = args.time_base != "relative"
    if (args.rtklib or args.nmea) and not absolute:
        raise UsageError(f"{'--rtklib' if args.rtklib else '--nmea'} gives the fixes in GPS "
                         f"time: the IMU's --time-base must be unix or gpst, not relative")
    mounting = _mounting(args)
    if args.gps:
        gps_columns = None
        if args.gps_columns:
            gps_columns = _column_map(args.gps_columns, GPS_KEYS, "--gps-columns")
            missing = [k for k in ("t", "lat", "lon", "alt") if k not in gps_columns]
            if missing:
                raise UsageError(f"--gps-columns: needs {', '.join(missing)}")
        fixes = read_gps_columns(args.gps, gps_columns, args.time_unit, args.time_base,
                                 sigma_h, sigma_v)
        if args.geoid_sep is not None:
            fixes.alt_m = fixes.alt_m + args.geoid_sep
    elif args.rtklib:
        from swarmnav.importers.rtklib import read_rtklib_pos
        fixes = read_rtklib_pos(args.rtklib, geoid_sep_m=args.geoid_sep)
    else:
        from swarmnav.importers.nmea import read_nmea
        fixes = read_nmea(args.nmea, date=_date(args.date), geoid_sep_m=args.geoid_sep)
    result = import_imu_csv(args.file, columns, fixes, args.time_unit, args.time_base,
                            args.accel_unit, args.gyro_unit, mounting)
    return _write_imu_drive(args, result, CSV_REPORT, args.file)
