"""Road geometry from design rules: alignment, vertical profile, superelevation, roughness.

A road is described along its arclength ``s`` (m) by a piecewise-linear *curvature* (straights,
clothoid transitions whose curvature is linear in ``s``, circular arcs), a piecewise-linear
*grade* (constant grades joined by parabolic vertical curves, whose grade is linear in ``s``), a
superelevation proportional to curvature (so it runs linearly through the clothoids) up to
``e_max``, and ISO 8608 roughness on the two wheel tracks. The corners of the piecewise-linear
curvature and grade (where a clothoid meets an arc, say), and of the superelevation where it
reaches ``e_max``, are rounded over :data:`ROUNDING_M` (two passes of a moving average), as a
built road is: so curvature, grade and superelevation have continuous slopes, and the yaw and
pitch accelerations of a vehicle driving along them, on the centre line or off it, are
continuous. :class:`Road` samples all of it on a fine grid and interpolates.

Design rules (:class:`RoadDesign`)::

    R_min = v_d^2 / (g (e_max + f))          minimum radius for the design speed
    L_s   = v_c^3 / (C R)                    clothoid length from a lateral-jerk limit C (m/s^3)
    L_v   = |g_2 - g_1| v_d^2 / a_v          vertical-curve length (radius v_d^2 / a_v)
    e(s)  = clip(e_max R_min kappa(s), +-e_max)

Signs (FLU body, ENU frame, see :mod:`models`): curvature is positive for a left curve; a
positive grade climbs. The road's bank seen by the vehicle is a *roll* of ``-atan(e)``: in a left
curve the outer (right) edge is raised, and positive roll lifts the left side. An uphill grade
lifts the nose, which is a *negative* pitch ``-atan(grade)``.

Roughness (ISO 8608:2016): displacement PSD ``Gd(n) = Gd(n0) (n / n0)^-2`` with ``n0 = 0.1``
cycle/m and ``Gd(n0)`` 16e-6 (A), 64e-6 (B), 256e-6 (C) m^3. The two wheel tracks share the long
wavelengths: the left/right coherence is modelled as ``exp(-n B / 0.5)`` (``B`` the track width,
m), so the tracks decorrelate at wavelengths shorter than about the track. Wavelengths below
``1 / n_max`` (0.5 m) are absorbed by the tyres' envelopment and are left out.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.ndimage import uniform_filter1d

G = 9.81                                   # m/s^2, for the design rules only
ISO8608_N0 = 0.1                           # cycle/m
ISO8608_GD0 = {"A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6}   # m^3, class means
ROAD_GRID_M = 0.1                          # m, the sampling step of a road
ROUNDING_M = 2.0                           # m, corners of the curvature and grade are rounded


@dataclass(frozen=True)
class RoadDesign:
    """Design rules of a road class.

    Attributes
    ----------
    design_speed_ms : float, m/s
    e_max : float, maximum superelevation (rise per width)
    side_friction : float, design side-friction factor ``f``
    lateral_jerk_ms3 : float, m/s^3, the clothoid-sizing limit ``C``
    grade_max : float, maximum grade (rise per length)
    vertical_accel_ms2 : float, m/s^2, vertical-curve comfort limit ``a_v``
    roughness_class : str, ISO 8608 class "A".."D"
    straight_m : (float, float), m, range of straight lengths
    radius_m : (float, float), m, range of circular radii (the lower bound is raised to R_min)
    deflection_deg : (float, float), deg, range of a curve's total turning angle
    tangent_m : (float, float), m, range of lengths between vertical PVIs
    """

    design_speed_ms: float
    e_max: float = 0.07
    side_friction: float = 0.12
    lateral_jerk_ms3: float = 0.5
    grade_max: float = 0.01
    vertical_accel_ms2: float = 0.3
    roughness_class: str = "A"
    straight_m: tuple[float, float] = (150.0, 700.0)
    radius_m: tuple[float, float] = (250.0, 1500.0)
    deflection_deg: tuple[float, float] = (10.0, 70.0)
    tangent_m: tuple[float, float] = (300.0, 900.0)

    @property
    def min_radius_m(self) -> float:
        """``R_min = v_d^2 / (g (e_max + f))``, m."""
        return self.design_speed_ms ** 2 / (G * (self.e_max + self.side_friction))

    def clothoid_length_m(self, radius_m: float, speed_ms: float) -> float:
        """Transition length ``v^3 / (C R)`` (m), at least ``R / 9`` (clothoid parameter ``A >=
        R / 3``) and 10 m."""
        return max(speed_ms ** 3 / (self.lateral_jerk_ms3 * radius_m), radius_m / 9.0, 10.0)

    def vertical_curve_m(self, grade_change: float) -> float:
        """Parabolic vertical-curve length ``|dg| v_d^2 / a_v`` (m), at least 20 m."""
        return max(abs(grade_change) * self.design_speed_ms ** 2 / self.vertical_accel_ms2, 20.0)


PLAIN_DESIGN = RoadDesign(design_speed_ms=20.0)
MOUNTAIN_DESIGN = RoadDesign(design_speed_ms=12.0, side_friction=0.16, lateral_jerk_ms3=0.6,
                             grade_max=0.08, roughness_class="B",
                             straight_m=(20.0, 150.0), radius_m=(40.0, 250.0),
                             deflection_deg=(20.0, 120.0), tangent_m=(150.0, 500.0))


# --- piecewise-linear profiles ---------------------------------------------------------------
def knots_to_profile(knots_s, knots_v, s):
    """A piecewise-linear profile through ``(knots_s, knots_v)`` sampled at ``s`` (constant
    beyond the ends)."""
    return np.interp(s, knots_s, knots_v)


def horizontal_knots(design: RoadDesign, length_m: float, rng: np.random.Generator):
    """Curvature knots ``(s, kappa)`` (m, 1/m) of a random alignment of straights, clothoids and
    arcs sized by ``design``, at least ``length_m`` long."""
    r_lo = max(design.radius_m[0], design.min_radius_m)
    r_hi = max(design.radius_m[1], r_lo)
    s, ks, kv = 0.0, [0.0], [0.0]
    while s < length_m:
        s += rng.uniform(*design.straight_m)
        ks.append(s), kv.append(0.0)
        radius = np.exp(rng.uniform(np.log(r_lo), np.log(r_hi)))
        sign = rng.choice((-1.0, 1.0))
        v_c = min(design.design_speed_ms, np.sqrt(2.0 * radius))   # comfort speed in the curve
        l_s = design.clothoid_length_m(radius, v_c)
        total = np.radians(rng.uniform(*design.deflection_deg))
        # deflection = 2 * (L_s / (2 R)) + L_arc / R; keep an arc of at least a few metres
        l_arc = max(total * radius - l_s, 5.0)
        for ds, k in ((l_s, sign / radius), (l_arc, sign / radius), (l_s, 0.0)):
            s += ds
            ks.append(s), kv.append(k)
    s += 200.0
    ks.append(s), kv.append(0.0)
    return np.array(ks), np.array(kv)


def vertical_knots(design: RoadDesign, length_m: float, rng: np.random.Generator,
                   climb: bool = False):
    """Grade knots ``(s, grade)`` of tangents joined by parabolic vertical curves.

    Grades are drawn within ``+-grade_max``; with ``climb`` a mountain road alternates long
    climbs and descents of 40-100 % of ``grade_max``.
    """
    gm = design.grade_max
    s, grade, ks, kv = 0.0, 0.0, [0.0], [0.0]
    up = rng.choice((-1.0, 1.0))
    while s < length_m:
        tangent = rng.uniform(*design.tangent_m)
        if climb:
            new = up * rng.uniform(0.4, 1.0) * gm
            up = -up if rng.uniform() < 0.4 else up
        else:
            new = rng.uniform(-gm, gm)
        lv = design.vertical_curve_m(new - grade)
        tangent = max(tangent, lv + 20.0)
        s += tangent
        ks += [s - lv / 2, s + lv / 2]
        kv += [grade, new]
        grade = new
    return np.array(ks), np.array(kv)


# --- roughness -------------------------------------------------------------------------------
def iso8608_tracks(n_samples: int, ds: float, road_class: str, track_m: float,
                   rng: np.random.Generator, n_min: float = 0.01, n_max: float = 2.0):
    """Left and right wheel-track elevations (m), shape (2, n_samples), ISO 8608 class
    ``road_class`` with the left/right coherence of the module docstring, zero mean.

    Random-phase synthesis on the FFT grid: each spectral line carries variance ``Gd(n) dn``.
    """
    if road_class not in ISO8608_GD0:
        raise ValueError(f"roughness class must be one of {sorted(ISO8608_GD0)}, "
                         f"got {road_class!r}")
    n_fft = int(2 ** np.ceil(np.log2(max(n_samples, 2))))
    n = np.fft.rfftfreq(n_fft, ds)
    dn = 1.0 / (n_fft * ds)
    band = (n >= n_min) & (n <= n_max)
    gd = np.zeros_like(n)
    gd[band] = ISO8608_GD0[road_class] * (n[band] / ISO8608_N0) ** -2
    coh = np.exp(-n * track_m / 0.5)
    # common part c and difference d: left = c + d/2, right = c - d/2
    parts = []
    for var in (gd * (1 + coh) / 2, 2 * gd * (1 - coh)):
        # x(s) = sum_k A_k cos(2 pi n_k s + phi_k), A_k^2 / 2 = Gd(n_k) dn; irfft divides by
        # n_fft and the complex normal (a + ib) / sqrt(2) has unit mean square
        amp = np.sqrt(2.0 * var * dn)
        spec = amp * (rng.normal(size=n.size) + 1j * rng.normal(size=n.size)) / np.sqrt(2)
        parts.append(np.fft.irfft(spec, n_fft)[:n_samples] * n_fft / 2)
    c, d = parts
    return np.stack([c + d / 2, c - d / 2])


def bump_profile(s, start_m, length_m: float, height_m: float):
    """Speed bumps ``h sin^2(pi (s - s0) / L)`` on ``[s0, s0 + L]`` for each start, m."""
    out = np.zeros_like(s)
    for s0 in np.atleast_1d(start_m):
        inside = (s >= s0) & (s <= s0 + length_m)
        out[inside] += height_m * np.sin(np.pi * (s[inside] - s0) / length_m) ** 2
    return out


# --- the road --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Road:
    """A road sampled on a fine arclength grid.

    Attributes
    ----------
    s : (M,) m, arclength grid (step :data:`ROAD_GRID_M`)
    p_n : (M, 3) m, ENU position of the reference line (road surface)
    heading : (M,) rad, direction of travel, 0 East, CCW
    curvature : (M,) 1/m, positive to the left
    grade : (M,) rise per length
    superelevation : (M,) rise of the right edge over the left per width (positive in a left
        curve)
    tracks : (2, M) m, left and right wheel-track roughness (plus bumps)
    speed_limit : (M,) m/s, the driver's target speed
    lateral_limit : (M,) m/s^2, comfort limit on lateral acceleration
    decel_limit : (M,) m/s^2, braking limit (positive)
    """

    s: np.ndarray
    p_n: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    grade: np.ndarray
    superelevation: np.ndarray
    tracks: np.ndarray
    speed_limit: np.ndarray
    lateral_limit: np.ndarray
    decel_limit: np.ndarray

    @property
    def length_m(self) -> float:
        return float(self.s[-1])

    @property
    def bank_roll(self) -> np.ndarray:
        """(M,) rad, the road's roll seen by the vehicle, ``-atan(e)`` (negative in a left
        curve)."""
        return -np.arctan(self.superelevation)

    @property
    def grade_pitch(self) -> np.ndarray:
        """(M,) rad, the road's pitch seen by the vehicle, ``-atan(grade)`` (negative
        uphill)."""
        return -np.arctan(self.grade)

    def interpolator(self, names):
        """A C2 cubic spline in ``s`` of the named per-sample attributes (stacked last)."""
        cols = [np.asarray(getattr(self, n)) for n in names]
        cols = [c[:, None] if c.ndim == 1 else (c.T if c.shape[0] != len(self.s) else c)
                for c in cols]
        return CubicSpline(self.s, np.hstack(cols), axis=0)


def build_road(curv_knots, grade_knots, *, start_heading: float, design: RoadDesign,
               track_m: float, rng: np.random.Generator, length_m: float | None = None,
               speed_limit=None, lateral_limit: float = 2.0, decel_limit=2.0,
               bumps=None, start_u: float = 0.0) -> Road:
    """Sample a road from its curvature and grade knots.

    Parameters
    ----------
    curv_knots, grade_knots : ((K,), (K,)) arrays, knots ``(s, value)`` of the piecewise-linear
        curvature (1/m) and grade
    start_heading : float, rad
    design : RoadDesign, for superelevation and roughness
    track_m : float, m, wheel track width
    rng : numpy Generator, for roughness
    length_m : float, m, optional; default the last curvature knot
    speed_limit : float or callable(s) -> (M,) m/s; default the design speed
    lateral_limit : float, m/s^2
    decel_limit : float or callable(s) -> (M,) m/s^2
    bumps : callable(s) -> (M,) m, optional extra elevation on both tracks (speed bumps)
    start_u : float, m, height of the road surface at ``s = 0``
    """
    length = float(curv_knots[0][-1] if length_m is None else length_m)
    s = np.arange(0.0, length + ROAD_GRID_M / 2, ROAD_GRID_M)
    width = max(int(round(ROUNDING_M / ROAD_GRID_M)), 1)
    kappa, grade = knots_to_profile(*curv_knots, s), knots_to_profile(*grade_knots, s)
    for _ in range(2):
        kappa = uniform_filter1d(kappa, width, mode="nearest")
        grade = uniform_filter1d(grade, width, mode="nearest")
    ds = np.diff(s)
    # heading = integral of curvature (trapezoid rule; kappa is smooth on the grid's scale)
    heading = start_heading + np.concatenate([[0.0], np.cumsum(0.5 * (kappa[1:] + kappa[:-1]) * ds)])
    # horizontal position: midpoint rule on the heading (local error ~ ds^3 kappa^2 / 24)
    mid = 0.5 * (heading[1:] + heading[:-1])
    e = np.concatenate([[0.0], np.cumsum(np.cos(mid) * ds)])
    n = np.concatenate([[0.0], np.cumsum(np.sin(mid) * ds)])
    # elevation: grade is rise per horizontal length; s is along the road (cos(grade) ~ 1)
    u = start_u + np.concatenate([[0.0], np.cumsum(0.5 * (grade[1:] + grade[:-1]) * ds)])
    sup = np.clip(design.e_max * design.min_radius_m * kappa, -design.e_max, design.e_max)
    # where e reaches e_max, the same rounding: off the centre line (d) a corner in e is a step
    # in the surface's grade, e' d
    for _ in range(2):
        sup = uniform_filter1d(sup, width, mode="nearest")
    tracks = iso8608_tracks(len(s), ROAD_GRID_M, design.roughness_class, track_m, rng)
    if bumps is not None:
        tracks = tracks + bumps(s)[None, :]

    def field(value, default):
        value = default if value is None else value
        return np.asarray(value(s), float) if callable(value) else np.full_like(s, float(value))

    return Road(s=s, p_n=np.stack([e, n, u], axis=1), heading=heading, curvature=kappa,
                grade=grade, superelevation=sup, tracks=tracks,
                speed_limit=field(speed_limit, design.design_speed_ms),
                lateral_limit=field(lateral_limit, 2.0), decel_limit=field(decel_limit, 2.0))
