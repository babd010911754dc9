"""The constraints file of ``swarmnav calibrate --constraints FILE`` (TOML), read into a
:class:`calibration.constraints.ConstraintSet`, with file and line in every error.

Layout (README, "Constrained calibration")::

    name = "boards"                  # optional: the set's label in --compare tables

    [[fix]]                          # known parameters
    name = "CAD a00"                 # optional (default "fix 1", "fix 2", ...)
    sensors = ["a00"]                # a list of ids, or "*" for every sensor
    position_m = [1.20, 0.30, 0.55]  # and/or px_m, py_m, pz_m; axis = [..]; scale; bias_ms2

    [[bounds]]                       # position_min_m, position_max_m (inf: unbounded),
    sensors = "*"                    # bias_ms2 = [lo, hi], scale = [lo, hi]

    [[board]]                        # sensors, offsets_m (n x 3), axes (n x 3)
    [[orthogonal]]                   # sensors (2 or 3)
    [[plane]]                        # sensors, normal
    [[cone]]                         # sensors, direction, half_angle_deg
    [[common]]                       # sensors, scale = true, bias = true
    [[odometer]]                     # scale, delay_s: each a value (fixed) or [low, high]

Gyro axes are named by their ids like accelerometers (a gyro's bias is ``bias_rads``, rad/s,
in ``[[fix]]`` and ``[[bounds]]``; it takes no position); ``"*"`` stands for the
accelerometers. Semantic errors name the line of the table (or key) at fault, found by a text search of the
file, as :mod:`swarmnav.io.jsonfile` does for JSON.
"""
from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from calibration.constraints import (AxisInCone, AxisInPlane, Bounds, Common, ConstraintError,
                                     ConstraintSet, Fix, Odometer, Orthogonal, RigidBoard)
from swarmnav.errors import InputError
from swarmnav.io.text import read_text

KEYS = {
    "fix": (Fix, {"name", "sensors", "position_m", "px_m", "py_m", "pz_m", "axis", "scale",
                  "bias_ms2", "bias_rads"}),
    "bounds": (Bounds, {"name", "sensors", "position_min_m", "position_max_m", "bias_ms2",
                        "bias_rads", "scale"}),
    "board": (RigidBoard, {"name", "sensors", "offsets_m", "axes"}),
    "orthogonal": (Orthogonal, {"name", "sensors"}),
    "plane": (AxisInPlane, {"name", "sensors", "normal"}),
    "cone": (AxisInCone, {"name", "sensors", "direction", "half_angle_deg"}),
    "common": (Common, {"name", "sensors", "scale", "bias"}),
    "odometer": (Odometer, {"name", "scale", "delay_s"}),
}
NO_SENSORS = ("odometer",)       # kinds that name no sensor
REQUIRED = {"board": ("sensors", "offsets_m", "axes"), "plane": ("sensors", "normal"),
            "cone": ("sensors", "direction", "half_angle_deg")}


@dataclass(frozen=True)
class ConstraintsFile:
    """A read constraints file: the set, and the line of each constraint (by name)."""

    path: Path
    constraints: ConstraintSet
    lines: dict = field(default_factory=dict)

    def error(self, err: ConstraintError) -> InputError:
        """The :class:`InputError` of a constraint refused by calibration (file, line, name)."""
        return InputError(self.path, str(err), self.lines.get(err.constraint))


class _Lines:
    """Line numbers of ``[[kind]]`` headers and of keys inside them, by text search."""

    def __init__(self, text: str):
        self.text = text.splitlines()
        self.headers: dict = {}
        for n, line in enumerate(self.text, 1):
            m = re.match(r"\s*\[\[\s*([A-Za-z0-9_-]+)\s*\]\]", line)
            if m:
                self.headers.setdefault(m.group(1), []).append(n)
            elif re.match(r"\s*\[", line):
                self.headers.setdefault(line.strip(), []).append(n)

    def table(self, kind: str, k: int) -> int | None:
        lines = self.headers.get(kind, [])
        return lines[k] if k < len(lines) else None

    def key(self, kind: str, k: int, key: str) -> int | None:
        start = self.table(kind, k)
        if start is None:
            return None
        for n in range(start, len(self.text)):
            if n > start - 1 and re.match(r"\s*\[", self.text[n]):
                break
            if re.match(rf"\s*{re.escape(key)}\s*=", self.text[n]):
                return n + 1
        return start

    def top_key(self, key: str) -> int | None:
        for n, line in enumerate(self.text, 1):
            if re.match(r"\s*\[", line):
                return None
            if re.match(rf"\s*{re.escape(key)}\s*=", line):
                return n
        return None


def _finite_or_none(values):
    return [None if isinstance(v, float) and math.isinf(v) else v for v in values]


def _build(kind: str, table: dict, name: str):
    cls, _ = KEYS[kind]
    kw = {k: v for k, v in table.items() if k != "name"}
    if kind == "fix":
        pos = list(kw.pop("position_m", [None, None, None]))
        for k, axis in enumerate("xyz"):
            if f"p{axis}_m" in kw:
                pos[k] = kw.pop(f"p{axis}_m")
        kw["position_m"] = None if all(v is None for v in pos) else tuple(pos)
    elif kind == "bounds":
        for key in ("position_min_m", "position_max_m"):
            if key in kw:
                kw[key] = tuple(_finite_or_none(kw[key]))
    elif kind == "cone":
        kw["half_angle_rad"] = math.radians(float(kw.pop("half_angle_deg")))
    elif kind == "board":
        kw["offsets_m"] = tuple(tuple(o) for o in kw["offsets_m"])
        kw["axes"] = tuple(tuple(a) for a in kw["axes"])
    return cls(name=name, **kw)


def _number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_types(kind: str, table: dict) -> str | None:
    """The first key whose TOML type is wrong, with what was expected (or None)."""
    if kind == "odometer":
        for key, value in table.items():
            if key in ("scale", "delay_s") and not (_number(value) or (
                    isinstance(value, list) and len(value) == 2 and all(map(_number, value)))):
                return key, "must be a number (fixed) or [low, high]"
            if key == "name" and not isinstance(value, str):
                return key, "must be a string"
        return None
    sens = table.get("sensors")
    if sens is not None and not (isinstance(sens, str) or (isinstance(sens, list) and all(
            isinstance(s, str) for s in sens))):
        return "sensors", "must be a list of sensor ids or \"*\""
    for key, value in table.items():
        if key in ("name",) and not isinstance(value, str):
            return key, "must be a string"
        if key in ("scale", "bias") and kind == "common" and not isinstance(value, bool):
            return key, "must be true or false"
        if key in ("position_m", "axis", "normal", "direction", "position_min_m",
                   "position_max_m") and not (isinstance(value, list) and len(value) == 3 and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            return key, "must be a list of 3 numbers"
        if key in ("px_m", "py_m", "pz_m", "half_angle_deg", "bias_ms2", "bias_rads",
                   "scale") and \
                kind in ("fix", "cone") and (isinstance(value, bool)
                                            or not isinstance(value, (int, float))):
            return key, "must be a number"
        if key in ("bias_ms2", "bias_rads", "scale") and kind == "bounds" and not (
                isinstance(value, list) and len(value) == 2 and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
            return key, "must be [low, high]"
        if key in ("offsets_m", "axes") and not (isinstance(value, list) and all(
                isinstance(r, list) and len(r) == 3 and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) for v in r)
                for r in value)):
            return key, "must be a list of [x, y, z] rows, one per sensor"
    return None


def read_constraints(path) -> ConstraintsFile:
    """Read a constraints file (TOML).

    Raises
    ------
    InputError
        Malformed TOML (tomllib's line), an unknown table or key, a wrong type, or a
        constraint that contradicts itself; the message names the file, the line and the
        constraint.
    """
    path = Path(path)
    text = read_text(path, "a constraints file (TOML)")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        msg = str(err)
        m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
        line = int(m.group(1)) if m else None
        what = re.sub(r" \(at line.*\)", "", msg)
        raise InputError(path, f"not valid TOML: {what}", line) from None
    where = _Lines(text)
    set_name = data.pop("name", path.stem)
    if not isinstance(set_name, str):
        raise InputError(path, "'name' must be a string", where.top_key("name"))
    out, lines = [], {}
    for kind, tables in data.items():
        if kind not in KEYS:
            line = (where.table(kind, 0) or where.top_key(kind))
            raise InputError(path, f"unknown constraint kind {kind!r} (expected "
                             f"{', '.join(f'[[{k}]]' for k in KEYS)})", line)
        if not isinstance(tables, list):
            raise InputError(path, f"{kind!r} must be an array of tables: write [[{kind}]]",
                             where.top_key(kind) or where.table(f"[{kind}]", 0))
        for k, table in enumerate(tables):
            line = where.table(kind, k)
            name = table.get("name", f"{kind} {k + 1}")
            unknown = sorted(set(table) - KEYS[kind][1])
            if unknown:
                raise InputError(path, f"constraint {name!r}: unknown key {unknown[0]!r} in "
                                 f"[[{kind}]] (expected {', '.join(sorted(KEYS[kind][1]))})",
                                 where.key(kind, k, unknown[0]))
            needed = () if kind in NO_SENSORS else ("sensors",)
            for key in needed + REQUIRED.get(kind, ()):
                if key not in table:
                    raise InputError(path, f"constraint {name!r}: [[{kind}]] needs {key!r}",
                                     line)
            bad = _check_types(kind, table)
            if bad:
                raise InputError(path, f"constraint {name!r}: {bad[0]!r} {bad[1]}",
                                 where.key(kind, k, bad[0]))
            if name in lines:
                raise InputError(path, f"constraint {name!r}: a constraint of this name is on "
                                 f"line {lines[name]}", line)
            try:
                out.append(_build(kind, table, name))
            except ConstraintError as err:
                raise InputError(path, str(err), line) from None
            lines[name] = line
    if not out:
        raise InputError(path, "no constraints in the file (expected tables such as "
                         "[[fix]], [[bounds]], [[board]])")
    return ConstraintsFile(path, ConstraintSet(tuple(out), set_name), lines)
