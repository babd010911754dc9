"""A drive directory (../shared/FORMATS.md) <-> :class:`models.records.Drive`.

Files: ``drive.json`` (required), ``accel.csv`` (required), and when present ``gps.csv``,
``reference.csv``, ``truth.csv``, ``swarm_truth.json``, and the aiding sensors' ``gyro.csv``
and ``odometry.csv`` (each with its block in ``drive.json``: a file without its block, or a
block without its file, is an error). Positions become ENU about ``drive.json``'s ``origin``;
without one, the first GPS fix, else the first reference (or truth) row.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from models import names
from models.records import Drive
from swarmnav.errors import InputError
from swarmnav.io.accel import read_accel_csv, write_accel_csv
from swarmnav.io.aiding import (read_gyro_csv, read_odometry_csv, write_gyro_csv,
                                write_odometry_csv)
from swarmnav.io.atomic import atomic_directory
from swarmnav.io.csvtable import read_table
from swarmnav.io.jsonfile import JsonDoc, read_json, write_json
from swarmnav.io.navtrack import read_gps_csv, read_navtrack, write_gps_csv, write_navtrack
from swarmnav.io.swarm_json import read_swarm, write_swarm

DRIVE_JSON = "drive.json"
ACCEL_CSV = "accel.csv"
GPS_CSV = "gps.csv"
REFERENCE_CSV = "reference.csv"
TRUTH_CSV = "truth.csv"
SWARM_TRUTH_JSON = "swarm_truth.json"
GYRO_CSV = "gyro.csv"
ODOMETRY_CSV = "odometry.csv"


def _sensor_ids(doc: JsonDoc, block: dict, where: str) -> list[str]:
    """The ``sensors`` list of an ``accel`` or ``gyro`` block: non-empty, unique, not ``t_s``."""
    sensors = doc.get(block, "sensors", where)
    if (not isinstance(sensors, list) or not sensors
            or not all(isinstance(s, str) and s.strip() for s in sensors)):
        raise doc.error(f"{where}.sensors must be a non-empty list of sensor ids (strings)",
                        "sensors", where)
    dup = sorted({s for s in sensors if sensors.count(s) > 1})
    if dup or names.TIME in sensors:
        what = (f"{', '.join(repr(d) for d in dup)} appear(s) more than once" if dup
                else f"{names.TIME!r} is the time column")
        raise doc.error(f"{where}.sensors must be unique names other than {names.TIME!r}; "
                        f"{what}", "sensors", where)
    return list(sensors)


def read_drive_json(path) -> dict:
    """Validate ``drive.json`` and return its content with defaults filled in.

    Returns
    -------
    dict
        ``origin_deg`` (3-tuple or None), ``epoch_gpst`` (str or None), ``rate_hz`` (float),
        ``sensors`` (list of str), ``noise_density_ms2_rthz``, ``range_ms2`` (float or None),
        ``antenna_m`` ((3,) m, zeros when the file has no ``gps`` object); ``gyro``
        (``rate_hz``, ``sensors``, ``noise_density_rads_rthz``, ``range_rads``) and
        ``odometry`` (``rate_hz``, ``resolution_ms``, ``track_m``): dicts, or None without
        the block.
    """
    return _read_drive_json(path)[0]


def _read_drive_json(path):
    """:func:`read_drive_json`'s dict and the :class:`JsonDoc` to name lines of the file."""
    value, text = read_json(path)
    doc = JsonDoc(path, text)
    top = doc.obj(value, "")
    doc.format(top, names.DRIVE_FORMAT)
    out = {"origin_deg": None}
    if top.get("origin") is not None:
        o = doc.obj(top["origin"], "origin")
        lat, lon, alt = (doc.number(o, k, "origin") for k in ("lat_deg", "lon_deg", "alt_m"))
        if abs(lat) > 90 or abs(lon) > 360:
            raise doc.error(f"origin ({lat}, {lon}) is not a latitude/longitude in degrees",
                            "origin")
        out["origin_deg"] = (lat, lon, alt)
    out["epoch_gpst"] = doc.string(top, "epoch_gpst", "", required=False)
    accel = doc.obj(doc.get(top, "accel", ""), "accel")
    out["rate_hz"] = doc.number(accel, "rate_hz", "accel", positive=True)
    out["sensors"] = _sensor_ids(doc, accel, "accel")
    out["noise_density_ms2_rthz"] = doc.number(accel, "noise_density_ms2_rthz", "accel",
                                               required=False, positive=True)
    out["range_ms2"] = doc.number(accel, "range_ms2", "accel", required=False, positive=True)
    out["bias_walk_ms2_rts"] = doc.number(accel, "bias_walk_ms2_rts", "accel", required=False,
                                          positive=True)
    out["antenna_m"] = np.zeros(3)
    if top.get("gps") is not None:
        gps = doc.obj(top["gps"], "gps")
        out["antenna_m"] = doc.vector(gps, "antenna_m", "gps", 3, required=False,
                                      default=np.zeros(3))
    out["gyro"] = out["odometry"] = None
    if top.get("gyro") is not None:
        doc.enter_key("gyro")
        gyro = doc.obj(top["gyro"], "gyro")
        ids = _sensor_ids(doc, gyro, "gyro")
        both = [i for i in ids if i in out["sensors"]]
        if both:
            raise doc.error(f"gyro.sensors {', '.join(both)} are accelerometers too; every id "
                            f"names one sensor", "sensors", "gyro")
        out["gyro"] = {
            "rate_hz": doc.number(gyro, "rate_hz", "gyro", positive=True), "sensors": ids,
            "noise_density_rads_rthz": doc.number(gyro, "noise_density_rads_rthz", "gyro",
                                                  required=False, positive=True),
            "range_rads": doc.number(gyro, "range_rads", "gyro", required=False,
                                     positive=True)}
    if top.get("odometry") is not None:
        doc.enter_key("odometry")
        odo = doc.obj(top["odometry"], "odometry")
        out["odometry"] = {
            "rate_hz": doc.number(odo, "rate_hz", "odometry", positive=True),
            "resolution_ms": doc.number(odo, "resolution_ms", "odometry", required=False,
                                        positive=True),
            "track_m": doc.number(odo, "track_m", "odometry", required=False, positive=True)}
    doc.start = 0
    return out, doc


def _aiding(path: Path, meta: dict, doc: JsonDoc, gps):
    """The drive's gyro and odometry records (or None), with the cross-file checks."""
    where = path / DRIVE_JSON
    out = {}
    for key, name in (("gyro", GYRO_CSV), ("odometry", ODOMETRY_CSV)):
        have_file, block = (path / name).exists(), meta[key]
        if have_file and block is None:
            need = "rate_hz and sensors" if key == "gyro" else "rate_hz"
            raise InputError(where, f"{name} is present but drive.json has no {key!r} block; "
                             f"add one with at least {need}")
        if block is not None and not have_file:
            raise doc.error(f"drive.json has a {key!r} block but there is no {name}", key)
        out[key] = None
    if meta["gyro"] is not None:
        out["gyro"] = read_gyro_csv(path / GYRO_CSV, meta["gyro"])
    if meta["odometry"] is not None:
        odo = read_odometry_csv(path / ODOMETRY_CSV, meta["odometry"], gps)
        if odo.wheels is not None and odo.track_m is None:
            raise doc.error("odometry.track_m (the rear track width, m) is required: "
                            f"{ODOMETRY_CSV} has wheel speed columns", "odometry")
        out["odometry"] = odo
    return out["gyro"], out["odometry"]


def _first_lla(path: Path):
    table = read_table(path, required=("lat_deg", "lon_deg", "alt_m"), extra="ignore")
    return tuple(float(table[c][0]) for c in ("lat_deg", "lon_deg", "alt_m"))


def read_drive(path, tracks: bool = True) -> Drive:
    """Read a drive directory.

    Parameters
    ----------
    path : str or Path
        The directory (a path to its ``drive.json`` is accepted too).
    tracks : bool, also ``reference.csv`` and ``truth.csv`` (False: left unread and None, for
        a reconstruction, which uses neither; ``check`` still reads them)

    Returns
    -------
    Drive

    Raises
    ------
    InputError
        For any file that breaks FORMATS.md, naming the file, line and column.
    """
    path = Path(path)
    if path.is_file() and path.name == DRIVE_JSON:
        path = path.parent
    if not path.is_dir():
        raise InputError(path, "no such drive directory" if not path.exists()
                         else "is not a directory; expected a drive directory")
    meta, doc = _read_drive_json(path / DRIVE_JSON)
    if not (path / ACCEL_CSV).exists():
        raise InputError(path / ACCEL_CSV, "missing: a drive needs accel.csv")
    accel_t, accel = read_accel_csv(path / ACCEL_CSV, meta["sensors"])
    origin = meta["origin_deg"]
    if origin is None:
        for name in (GPS_CSV, REFERENCE_CSV, TRUTH_CSV):
            if (path / name).exists():
                origin = _first_lla(path / name)
                break
        else:
            raise InputError(path / DRIVE_JSON, "no 'origin' and no gps.csv or reference.csv "
                             "to take it from; add an origin")
    gps = read_gps_csv(path / GPS_CSV, origin) if (path / GPS_CSV).exists() else None
    reference = (read_navtrack(path / REFERENCE_CSV, origin)
                 if tracks and (path / REFERENCE_CSV).exists() else None)
    truth = (read_navtrack(path / TRUTH_CSV, origin)
             if tracks and (path / TRUTH_CSV).exists() else None)
    swarm_truth = None
    if (path / SWARM_TRUTH_JSON).exists():
        swarm_truth = read_swarm(path / SWARM_TRUTH_JSON)
        missing = [s for s in meta["sensors"] if s not in swarm_truth.ids]
        if missing:
            raise InputError(path / SWARM_TRUTH_JSON, f"no entry for sensor(s) "
                             f"{', '.join(missing)} of drive.json")
    gyro, odometry = _aiding(path, meta, doc, gps)
    return Drive(origin_deg=tuple(float(x) for x in origin), sensor_ids=meta["sensors"],
                 accel_t=accel_t, accel=accel, accel_rate_hz=meta["rate_hz"],
                 antenna_b=meta["antenna_m"], epoch_gpst=meta["epoch_gpst"],
                 noise_density_ms2_rthz=meta["noise_density_ms2_rthz"],
                 range_ms2=meta["range_ms2"], bias_walk_ms2_rts=meta["bias_walk_ms2_rts"],
                 gps=gps, reference=reference, truth=truth,
                 swarm_truth=swarm_truth, gyro=gyro, odometry=odometry)


def drive_json(drive: Drive) -> dict:
    """The ``drive.json`` document of a record (optional keys only when set)."""
    lat, lon, alt = (float(x) for x in drive.origin_deg)
    accel = {"rate_hz": float(drive.accel_rate_hz), "sensors": list(drive.sensor_ids)}
    if drive.noise_density_ms2_rthz is not None:
        accel["noise_density_ms2_rthz"] = float(drive.noise_density_ms2_rthz)
    if drive.range_ms2 is not None:
        accel["range_ms2"] = float(drive.range_ms2)
    if drive.bias_walk_ms2_rts is not None:
        accel["bias_walk_ms2_rts"] = float(drive.bias_walk_ms2_rts)
    doc = {"format": names.DRIVE_FORMAT,
           "origin": {"lat_deg": lat, "lon_deg": lon, "alt_m": alt}}
    if drive.epoch_gpst is not None:
        doc["epoch_gpst"] = drive.epoch_gpst
    doc["accel"] = accel
    doc["gps"] = {"antenna_m": np.asarray(drive.antenna_b, float).reshape(3)}
    if drive.gyro is not None:
        g = drive.gyro
        doc["gyro"] = {"rate_hz": float(g.rate_hz), "sensors": list(g.sensor_ids)}
        for key in ("noise_density_rads_rthz", "range_rads"):
            if getattr(g, key) is not None:
                doc["gyro"][key] = float(getattr(g, key))
    if drive.odometry is not None:
        o = drive.odometry
        doc["odometry"] = {"rate_hz": float(o.rate_hz)}
        for key in ("resolution_ms", "track_m"):
            if getattr(o, key) is not None:
                doc["odometry"][key] = float(getattr(o, key))
    return doc


def write_drive(drive: Drive, path, overwrite: bool = False, extra_json: dict | None = None
                ) -> Path:
    """Write a drive directory: every part the record has, in FORMATS.md's columns.

    A part with no rows (a GPS record without fixes) is left out, as FORMATS.md has no empty
    files. The files are written into a temporary sibling directory renamed to ``path`` at the end, so
    a failure leaves no half-written drive. An existing ``path`` is refused
    (:class:`swarmnav.io.atomic.OutputExistsError`) unless it is empty, or ``overwrite=True``
    and it holds a ``drive.json`` (then it is replaced as a whole; a directory of other files is
    never deleted).

    Parameters
    ----------
    drive : Drive
    path : str or Path
        The drive directory to create.
    overwrite : bool
        Replace an existing drive directory.
    extra_json : dict of str -> object, optional
        More JSON files to write into the directory in the same atomic step (file name ->
        JSON-ready object), e.g. an importer's report. The names must not be FORMATS.md files.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    extra_json = dict(extra_json or {})
    reserved = {DRIVE_JSON, ACCEL_CSV, GPS_CSV, REFERENCE_CSV, TRUTH_CSV, SWARM_TRUTH_JSON,
                GYRO_CSV, ODOMETRY_CSV}
    for name in extra_json:
        if name in reserved or Path(name).name != name or not name:
            raise ValueError(f"extra_json: {name!r} must be a plain file name other than the "
                             f"drive's own files")
    if len(drive.accel_t) == 0:
        raise ValueError("cannot write a drive without accelerometer samples")
    if len(drive.sensor_ids) != np.shape(drive.accel)[1]:
        raise ValueError(f"drive.accel has {np.shape(drive.accel)[1]} columns, sensor_ids "
                         f"{len(drive.sensor_ids)}")
    if drive.gyro is not None and set(drive.gyro.sensor_ids) & set(drive.sensor_ids):
        raise ValueError("gyro and accelerometer ids must differ")
    if (drive.odometry is not None and drive.odometry.wheels is not None
            and drive.odometry.track_m is None):
        raise ValueError("odometry with wheel speeds needs track_m")
    with atomic_directory(path, overwrite=overwrite, marker=DRIVE_JSON) as tmp:
        write_json(drive_json(drive), tmp / DRIVE_JSON)
        write_accel_csv(tmp / ACCEL_CSV, drive.accel_t, drive.accel, drive.sensor_ids)
        if drive.gps is not None and len(drive.gps):      # no fixes at all: no gps.csv
            write_gps_csv(drive.gps, tmp / GPS_CSV, drive.origin_deg)
        if drive.reference is not None and len(drive.reference):
            write_navtrack(drive.reference, tmp / REFERENCE_CSV, drive.origin_deg)
        if drive.truth is not None and len(drive.truth):
            write_navtrack(drive.truth, tmp / TRUTH_CSV, drive.origin_deg)
        if drive.swarm_truth is not None:
            write_swarm(drive.swarm_truth, tmp / SWARM_TRUTH_JSON)
        if drive.gyro is not None:
            write_gyro_csv(tmp / GYRO_CSV, drive.gyro)
        if drive.odometry is not None:
            write_odometry_csv(tmp / ODOMETRY_CSV, drive.odometry)
        for name, obj in extra_json.items():
            write_json(obj, tmp / name)
    return path
