"""What the user knows about the mounting, as constraints of the calibration NLP (plain data).

A :class:`ConstraintSet` is a tuple of constraints, each naming the sensors it applies to
(``ALL`` = every sensor) and carrying a ``name`` that error messages and reports quote (the
reader of a constraints file maps it back to the file and line; calibration knows no files):

=====================  ========================================================================
:class:`Fix`           known parameters: a CAD position (any components), an axis, scale, bias
:class:`Bounds`        a position box (the van body), a bias range, a scale range
:class:`RigidBoard`    sensors soldered to one board: one unknown board pose (position and
                       rotation) plus known offsets and axes on the board
:class:`Orthogonal`    axes mutually orthogonal (a triad)
:class:`AxisInPlane`   the axis lies in the plane of a known normal (a sensor glued to a face)
:class:`AxisInCone`    the axis within ``half_angle_rad`` of a nominal direction
:class:`Common`        one scale and/or one bias shared by sensors of one part number
:class:`Odometer`      the odometer's scale and delay: each a value or a range
=====================  ========================================================================

Gyro axes are sensors too, named by their ids: every constraint but a position (a fix or a box)
applies to them, a gyro's bias in rad/s (``bias_rads``, where an accelerometer's is
``bias_ms2``); on a board a gyro's offset is not used (a gyro has no lever arm), its axis is.
``ALL`` stands for every accelerometer (a range in m/s^2 cannot bound a gyro).

:func:`check` refuses, with a :class:`ConstraintError` naming the constraint, an unknown sensor
id, malformed values and sets that contradict themselves (a fixed position outside its own box,
a fixed axis off its plane, a plane a cone cannot reach, four mutually orthogonal axes ...). What
only the NLP can find out (a triad forced into one plane, say) IPOPT reports as infeasible,
with the constraints that stay violated (:mod:`calibration.constraints_layer`).

Units: SI, radians; positions in body FLU from ``O_B``; axes need not be normalised.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ALL = "*"
GEOMETRY_TOL = 1e-9        # tolerance of the consistency checks (m, cosines)


class ConstraintError(ValueError):
    """A constraint that cannot be used; ``constraint`` is its name."""

    def __init__(self, constraint: str, message: str):
        self.constraint = constraint
        self.message = message
        super().__init__(f"constraint {constraint!r}: {message}")


def _vec(value, name: str, owner: str, n: int = 3, allow_none: bool = False):
    if value is None:
        return None
    if allow_none:
        out = tuple(None if v is None else float(v) for v in value)
    else:
        out = tuple(float(v) for v in np.asarray(value, float).ravel())
    if len(out) != n or not all(v is None or np.isfinite(v) for v in out):
        raise ConstraintError(owner, f"{name} must be {n} finite numbers, got {value!r}")
    return out


def _unit(value, name: str, owner: str):
    v = np.asarray(_vec(value, name, owner), float)
    norm = np.linalg.norm(v)
    if norm < 1e-12:
        raise ConstraintError(owner, f"{name} must be a non-zero vector, got {value!r}")
    return tuple(v / norm)


def _sensors(value, owner: str) -> tuple:
    if isinstance(value, str):
        value = (value,)
    out = tuple(str(v) for v in value)
    if not out:
        raise ConstraintError(owner, "names no sensor")
    if len(set(out)) != len(out):
        raise ConstraintError(owner, "names a sensor twice")
    return out


@dataclass(frozen=True)
class Fix:
    """Known parameters of each named sensor.

    position_m : (3,) m with None for a free component (e.g. ``(None, None, 0.45)``), or None
    axis : (3,) direction or None;  scale : float or None;  bias_ms2 : float or None (every
    segment of a segmented bias);  bias_rads : float or None, a gyro's bias
    """

    name: str
    sensors: tuple
    position_m: tuple | None = None
    axis: tuple | None = None
    scale: float | None = None
    bias_ms2: float | None = None
    bias_rads: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "sensors", _sensors(self.sensors, self.name))
        object.__setattr__(self, "position_m", _vec(self.position_m, "position_m", self.name,
                                                    allow_none=True))
        if self.axis is not None:
            object.__setattr__(self, "axis", _unit(self.axis, "axis", self.name))
        if self.scale is not None and not (np.isfinite(self.scale) and self.scale > 0):
            raise ConstraintError(self.name, f"scale must be positive, got {self.scale!r}")
        for key in ("bias_ms2", "bias_rads"):
            value = getattr(self, key)
            if value is not None and not np.isfinite(value):
                raise ConstraintError(self.name, f"{key} must be finite, got {value!r}")
        if self.bias_ms2 is not None and self.bias_rads is not None:
            raise ConstraintError(self.name, "give bias_ms2 (accelerometers) or bias_rads "
                                  "(gyros), not both")
        if (self.position_m is None or all(v is None for v in self.position_m)) and \
                self.axis is None and self.scale is None and self.bias is None:
            raise ConstraintError(self.name, "fixes nothing (give position_m, axis, scale, "
                                  "bias_ms2 or bias_rads)")

    @property
    def bias(self) -> float | None:
        """The fixed bias, whichever sensor kind's key gave it."""
        return self.bias_ms2 if self.bias_ms2 is not None else self.bias_rads


@dataclass(frozen=True)
class Bounds:
    """Boxes: ``position_min_m``/``position_max_m`` (3,) m (None entries: unbounded),
    ``bias_ms2`` (lo, hi) m/s^2 (a gyro's: ``bias_rads``, rad/s), ``scale`` (lo, hi)."""

    name: str
    sensors: tuple
    position_min_m: tuple | None = None
    position_max_m: tuple | None = None
    bias_ms2: tuple | None = None
    scale: tuple | None = None
    bias_rads: tuple | None = None

    @property
    def bias(self) -> tuple | None:
        """The bias range, whichever sensor kind's key gave it."""
        return self.bias_ms2 if self.bias_ms2 is not None else self.bias_rads

    def __post_init__(self):
        object.__setattr__(self, "sensors", _sensors(self.sensors, self.name))
        for key in ("position_min_m", "position_max_m"):
            object.__setattr__(self, key, _vec(getattr(self, key), key, self.name,
                                               allow_none=True))
        if self.bias_ms2 is not None and self.bias_rads is not None:
            raise ConstraintError(self.name, "give bias_ms2 (accelerometers) or bias_rads "
                                  "(gyros), not both")
        for key in ("bias_ms2", "bias_rads", "scale"):
            value = getattr(self, key)
            if value is not None:
                lo, hi = _vec(value, key, self.name, 2)
                if lo > hi:
                    raise ConstraintError(self.name, f"{key} range is empty ({lo} > {hi})")
                object.__setattr__(self, key, (lo, hi))
        lo, hi = self.position_min_m, self.position_max_m
        if lo is not None and hi is not None:
            for k in range(3):
                if lo[k] is not None and hi[k] is not None and lo[k] > hi[k]:
                    raise ConstraintError(self.name, f"position box is empty along "
                                          f"{'xyz'[k]} ({lo[k]} > {hi[k]} m)")
        if self.scale is not None and self.scale[0] <= 0:
            raise ConstraintError(self.name, "scale range must be positive")
        if lo is None and hi is None and self.bias is None and self.scale is None:
            raise ConstraintError(self.name, "bounds nothing")

    def bounds_position(self) -> bool:
        return self.position_min_m is not None or self.position_max_m is not None

    def position_box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) (3,) m with +-inf for unbounded components."""
        lo = np.full(3, -np.inf) if self.position_min_m is None else np.array(
            [-np.inf if v is None else v for v in self.position_min_m])
        hi = np.full(3, np.inf) if self.position_max_m is None else np.array(
            [np.inf if v is None else v for v in self.position_max_m])
        return lo, hi


@dataclass(frozen=True)
class RigidBoard:
    """Sensors on one rigid board: ``p_i = p_B + R_B o_i``, ``beta_i = R_B a_i`` with the board
    pose ``(p_B, R_B)`` unknown and ``offsets_m`` (n, 3) m, ``axes`` (n, 3) known in the board's
    frame (sensor order)."""

    name: str
    sensors: tuple
    offsets_m: tuple
    axes: tuple

    def __post_init__(self):
        object.__setattr__(self, "sensors", _sensors(self.sensors, self.name))
        n = len(self.sensors)
        if len(self.offsets_m) != n or len(self.axes) != n:
            raise ConstraintError(self.name, f"needs one offset and one axis per sensor ({n}), "
                                  f"got {len(self.offsets_m)} offsets and {len(self.axes)} axes")
        object.__setattr__(self, "offsets_m", tuple(_vec(o, "offset", self.name)
                                                    for o in self.offsets_m))
        object.__setattr__(self, "axes", tuple(_unit(a, "axis", self.name) for a in self.axes))


@dataclass(frozen=True)
class Orthogonal:
    """Mutually orthogonal axes (two or three sensors: a triad)."""

    name: str
    sensors: tuple

    def __post_init__(self):
        object.__setattr__(self, "sensors", _sensors(self.sensors, self.name))
        if len(self.sensors) < 2:
            raise ConstraintError(self.name, "needs at least two sensors")
        if len(self.sensors) > 3:
            raise ConstraintError(self.name, f"{len(self.sensors)} axes cannot be mutually "
                                  "orthogonal in 3-D (at most 3)")


@dataclass(frozen=True)
class AxisInPlane:
    """Each named sensor's axis is orthogonal to ``normal`` (3,)."""

    name: str
    sensors: tuple
    normal: tuple

    def __post_init__(self):
        object.__setattr__(self, "sensors", _sensors(self.sensors, self.name))
        object.__setattr__(self, "normal", _unit(self.normal, "normal", self.name))


@dataclass(frozen=True)
class AxisInCone:
    """Each named sensor's axis within ``half_angle_rad`` of ``direction`` (3,)."""

    name: str
    sensors: tuple
    direction: tuple
    half_angle_rad: float

    def __post_init__(self):
        object.__setattr__(self, "sensors", _sensors(self.sensors, self.name))
        object.__setattr__(self, "direction", _unit(self.direction, "direction", self.name))
        if not 0.0 < float(self.half_angle_rad) < np.pi:
            raise ConstraintError(self.name, f"half angle must be in (0, 180) deg, got "
                                  f"{np.degrees(self.half_angle_rad):g} deg")


@dataclass(frozen=True)
class Common:
    """Sensors of one part number: one shared ``scale`` and/or one shared ``bias``."""

    name: str
    sensors: tuple
    scale: bool = False
    bias: bool = False

    def __post_init__(self):
        object.__setattr__(self, "sensors", _sensors(self.sensors, self.name))
        if not (self.scale or self.bias):
            raise ConstraintError(self.name, "shares nothing (set scale and/or bias)")


def _range(value, key: str, owner: str, positive: bool = False):
    """A value (fixed: ``(v, v)``) or a ``(lo, hi)`` range, checked."""
    values = np.atleast_1d(np.asarray(value, float)).ravel()
    if len(values) == 1:
        values = np.repeat(values, 2)
    if len(values) != 2 or not np.all(np.isfinite(values)):
        raise ConstraintError(owner, f"{key} must be a number or [low, high], got {value!r}")
    lo, hi = float(values[0]), float(values[1])
    if lo > hi:
        raise ConstraintError(owner, f"{key} range is empty ({lo} > {hi})")
    if positive and lo <= 0:
        raise ConstraintError(owner, f"{key} must be positive, got {value!r}")
    return lo, hi


@dataclass(frozen=True)
class Odometer:
    """The odometer's scale and delay (s): each None, a value (fixed) or a ``(lo, hi)`` range;
    stored as ranges (a fixed value: ``lo == hi``). It names no sensor."""

    name: str
    scale: tuple | None = None
    delay_s: tuple | None = None
    sensors: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "sensors", ())
        if self.scale is None and self.delay_s is None:
            raise ConstraintError(self.name, "constrains nothing (give scale and/or delay_s)")
        if self.scale is not None:
            object.__setattr__(self, "scale", _range(self.scale, "scale", self.name, True))
        if self.delay_s is not None:
            object.__setattr__(self, "delay_s", _range(self.delay_s, "delay_s", self.name))


KINDS = {Fix: "fix", Bounds: "bounds", RigidBoard: "board", Orthogonal: "orthogonal",
         AxisInPlane: "plane", AxisInCone: "cone", Common: "common", Odometer: "odometer"}


@dataclass(frozen=True)
class ConstraintSet:
    """A named collection of constraints (``name``: what the comparison table calls it)."""

    constraints: tuple = ()
    name: str = "constrained"

    def __post_init__(self):
        object.__setattr__(self, "constraints", tuple(self.constraints))
        names = [c.name for c in self.constraints]
        for n in names:
            if names.count(n) > 1:
                raise ConstraintError(n, "two constraints have this name")

    def __bool__(self) -> bool:
        return bool(self.constraints)

    def by_name(self, name: str):
        for c in self.constraints:
            if c.name == name:
                return c
        raise KeyError(name)

    def odometer(self) -> "Odometer | None":
        """The odometer's constraint, or None."""
        return next((c for c in self.constraints if isinstance(c, Odometer)), None)

    def resolved(self, sensor_ids, every=None) -> "ConstraintSet":
        """The set with ``ALL`` expanded (to ``every``, default ``sensor_ids``: the
        accelerometers) and constraints restricted to ``sensor_ids`` (the usable sensors: a
        rejected sensor leaves its board and triad); constraints left with too few sensors to
        mean anything are dropped, the odometer's kept."""
        ids = list(sensor_ids)
        every = ids if every is None else list(every)
        out = []
        for c in self.constraints:
            if isinstance(c, Odometer):
                out.append(c)
                continue
            sens = tuple(every) if c.sensors == (ALL,) else c.sensors
            keep = [k for k, s in enumerate(sens) if s in ids]
            if not keep:
                continue
            kw = dict(c.__dict__)
            kw["sensors"] = tuple(sens[k] for k in keep)
            if isinstance(c, RigidBoard):
                kw["offsets_m"] = tuple(c.offsets_m[k] for k in keep)
                kw["axes"] = tuple(c.axes[k] for k in keep)
            if isinstance(c, (Orthogonal, Common)) and len(keep) < 2:
                continue
            out.append(type(c)(**kw))
        return ConstraintSet(tuple(out), self.name)


def _fixed(cs: ConstraintSet, sensor: str):
    """Merged fixes of one sensor: dict key -> (value, constraint name)."""
    out: dict = {}
    for c in cs.constraints:
        if not isinstance(c, Fix) or sensor not in c.sensors:
            continue
        items = []
        if c.position_m is not None:
            items += [(f"p{'xyz'[k]}", v) for k, v in enumerate(c.position_m) if v is not None]
        if c.axis is not None:
            items.append(("axis", c.axis))
        if c.scale is not None:
            items.append(("scale", c.scale))
        if c.bias is not None:
            items.append(("bias", c.bias))
        for key, v in items:
            if key in out and not np.allclose(out[key][0], v, atol=GEOMETRY_TOL):
                raise ConstraintError(c.name, f"fixes {sensor} {key} to {v}, but "
                                      f"{out[key][1]!r} fixes it to {out[key][0]}")
            out[key] = (v, c.name)
    return out


def _check_kinds(c, gyros: set) -> None:
    """Refuse an accelerometer's key on a gyro and the other way round."""
    named = [s for s in c.sensors if s != ALL]
    on_gyro = [s for s in named if s in gyros]
    on_accel = [s for s in named if s not in gyros] or (list(c.sensors) if ALL in c.sensors
                                                         else [])
    if on_gyro and isinstance(c, (Fix, Bounds)):
        if c.bias_ms2 is not None:
            raise ConstraintError(c.name, f"gyro {on_gyro[0]}'s bias is in rad/s: give "
                                  "bias_rads, not bias_ms2")
        has_position = (c.bounds_position() if isinstance(c, Bounds) else
                        c.position_m is not None and any(v is not None for v in c.position_m))
        if has_position:
            raise ConstraintError(c.name, f"gyro {on_gyro[0]} has no position in its model (a "
                                  "rigid body turns at one rate everywhere)")
    if on_accel and isinstance(c, (Fix, Bounds)) and c.bias_rads is not None:
        raise ConstraintError(c.name, f"bias_rads is a gyro's; {on_accel[0]} is an "
                              "accelerometer (bias_ms2)")


def check(cs: ConstraintSet, sensor_ids, gyro_ids=(), odometer: bool = False) -> None:
    """Refuse unknown sensors and self-contradicting sets (raises :class:`ConstraintError`).

    ``sensor_ids``: the accelerometers (what ``ALL`` stands for); ``gyro_ids``: the gyro axes;
    ``odometer``: whether the drive has an odometer."""
    accel = list(sensor_ids)
    gyros = list(gyro_ids)
    ids = accel + gyros
    odometers = [c for c in cs.constraints if isinstance(c, Odometer)]
    if odometers and not odometer:
        raise ConstraintError(odometers[0].name, "the drive has no odometer (odometry.csv)")
    if len(odometers) > 1:
        raise ConstraintError(odometers[1].name, f"a second odometer constraint (the first "
                              f"is {odometers[0].name!r})")
    for c in cs.constraints:
        unknown = [s for s in c.sensors if s != ALL and s not in ids]
        if unknown:
            raise ConstraintError(c.name, f"unknown sensor id(s) {', '.join(unknown)} (the "
                                  f"drive has {', '.join(ids)})")
        if ALL in c.sensors and len(c.sensors) > 1:
            raise ConstraintError(c.name, f"{ALL!r} must stand alone")
        if isinstance(c, RigidBoard) and c.sensors == (ALL,):
            raise ConstraintError(c.name, "a board must list its sensors")
        _check_kinds(c, set(gyros))
    full = cs.resolved(ids, accel)
    boards: dict = {}
    for c in full.constraints:
        if isinstance(c, RigidBoard):
            for s in c.sensors:
                if s in boards:
                    raise ConstraintError(c.name, f"sensor {s} is already on board "
                                          f"{boards[s]!r}")
                boards[s] = c.name
    for s in ids:
        fixed = _fixed(full, s)
        for c in full.constraints:
            if s not in c.sensors:
                continue
            if isinstance(c, Bounds):
                lo, hi = c.position_box()
                for k in range(3):
                    key = f"p{'xyz'[k]}"
                    if key in fixed and not lo[k] - GEOMETRY_TOL <= fixed[key][0] <= hi[k] + \
                            GEOMETRY_TOL:
                        raise ConstraintError(fixed[key][1], f"fixes {s} {key} = "
                                              f"{fixed[key][0]} m, outside the box "
                                              f"[{lo[k]}, {hi[k]}] of {c.name!r}")
                for key, rng in (("bias", c.bias), ("scale", c.scale)):
                    if rng is not None and key in fixed and not \
                            rng[0] - GEOMETRY_TOL <= fixed[key][0] <= rng[1] + GEOMETRY_TOL:
                        raise ConstraintError(fixed[key][1], f"fixes {s} {key} = "
                                              f"{fixed[key][0]}, outside the range {rng} of "
                                              f"{c.name!r}")
            if "axis" in fixed:
                a = np.asarray(fixed["axis"][0])
                if isinstance(c, AxisInPlane) and abs(a @ c.normal) > 1e-6:
                    raise ConstraintError(fixed["axis"][1], f"fixes {s}'s axis off the plane "
                                          f"of {c.name!r} (normal {c.normal})")
                if isinstance(c, AxisInCone) and a @ c.direction < np.cos(c.half_angle_rad) \
                        - 1e-9:
                    raise ConstraintError(fixed["axis"][1], f"fixes {s}'s axis outside the "
                                          f"cone of {c.name!r}")
        planes = [c for c in full.constraints if isinstance(c, AxisInPlane) and s in c.sensors]
        cones = [c for c in full.constraints if isinstance(c, AxisInCone) and s in c.sensors]
        for cone in cones:
            for plane in planes:
                # the smallest angle between the cone's axis and the plane
                elev = np.arcsin(min(1.0, abs(np.dot(cone.direction, plane.normal))))
                if elev > cone.half_angle_rad + 1e-9:
                    raise ConstraintError(cone.name, f"{s}'s cone ({np.degrees(cone.half_angle_rad):g}"
                                          f" deg) cannot reach the plane of {plane.name!r} "
                                          f"({np.degrees(elev):.3g} deg away)")
        for c in full.constraints:
            if isinstance(c, Common) and s in c.sensors:
                for key, on in (("scale", c.scale), ("bias", c.bias)):
                    if not on:
                        continue
                    vals = {_fixed(full, o).get(key, (None,))[0] for o in c.sensors} - {None}
                    if len(vals) > 1:
                        raise ConstraintError(c.name, f"shares {key} among sensors fixed to "
                                              f"different values {sorted(vals)}")
    for c in full.constraints:
        if isinstance(c, Orthogonal):
            on = {boards.get(s) for s in c.sensors}
            if len(on) == 1 and None not in on:
                board = full.by_name(on.pop())
                ax = [np.asarray(board.axes[board.sensors.index(s)]) for s in c.sensors]
                for a in range(len(ax)):
                    for b in range(a + 1, len(ax)):
                        if abs(ax[a] @ ax[b]) > 1e-6:
                            raise ConstraintError(c.name, f"{c.sensors[a]} and {c.sensors[b]}"
                                                  f" have non-orthogonal axes on board "
                                                  f"{board.name!r}")
