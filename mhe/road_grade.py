"""The road's grade as the fixes see it: the spread of the level-road grade prior, from the drive.

A swarm with weak lever arms holds the road's grade to a level road (``road_pitch'' = w -
w_g^2 road_pitch - 2 w_g road_pitch'``, :mod:`models.vehicle`), whose stationary variance is
``q / (4 w_g^3)``. Through an outage nothing else bounds the pitch, and the pitch's error
enters the speed through ``g theta`` and the height through ``v theta``, so the prior's spread
decides both the filter's drift and whether its sigmas cover it. Roads differ by an order of
magnitude (a plain road's grade RMS 5 mrad, a mountain road's or a highway's 30-60 mrad), so the
spread is taken from the drive's own fixes: the climb angle of their smoothing spline's velocity,
``atan2(v_u, |v_h|)`` (eq. (G)), RMS over the fixes in motion, times :data:`GRADE_MARGIN`, at
least :data:`GRADE_FLOOR_RAD`. The fixes' noise only adds to the RMS, so noisy fixes give a looser
prior, never a tighter one. The problem caps it at the road noise's own spread
(:func:`mhe.problem.vehicle_problem`): a drive's flat roads tighten the prior, a steep road keeps
the default, at which the Gauss-Newton iteration still converges.
"""
from __future__ import annotations

import numpy as np

from mhe.gps_interpolation import gnss_spline
from models.records import GpsFixes

GRADE_MARGIN = 2.0          # the outage's road may climb more than the fixes' stretches did
GRADE_FLOOR_RAD = 0.005     # 0.5 %: no built road is flatter than that over minutes
MIN_SPEED_MS = 5.0          # m/s, below it a climb angle from GNSS velocities is noise
MIN_FIXES = 20              # fixes in motion needed for an RMS


def grade_rms(fixes: GpsFixes) -> float | None:
    """RMS climb angle of the fixes' smoothing spline in motion, rad (eq. (G)); None with fewer
    than :data:`MIN_FIXES` fixes above :data:`MIN_SPEED_MS`."""
    if fixes is None or len(fixes) < 2:
        return None
    v = gnss_spline(fixes, fixes.t).v
    speed = np.linalg.norm(v[:, :2], axis=1)
    moving = speed > MIN_SPEED_MS
    if moving.sum() < MIN_FIXES:
        return None
    climb = np.arctan2(v[moving, 2], speed[moving])                     # eq. (G)
    return float(np.sqrt(np.mean(climb ** 2)))


def grade_sigma(fixes: GpsFixes) -> float | None:
    """The level-road prior's stationary sigma of the grade, rad: ``max(floor, margin RMS)``;
    None where the fixes do not give an RMS."""
    rms = grade_rms(fixes)
    return None if rms is None else max(GRADE_FLOOR_RAD, GRADE_MARGIN * rms)


def grade_noise(sigma_rad: float, reversion_hz: float) -> float:
    """``sqrt(q)`` (rad/s^2/sqrt(Hz)) of the critically damped grade at ``reversion_hz`` whose
    stationary sigma is ``sigma_rad``: ``q / (4 w^3) = sigma^2``, ``w = 2 pi f``."""
    w = 2.0 * np.pi * float(reversion_hz)
    return float(2.0 * sigma_rad * w ** 1.5)


def stationary_sigma(noise_rthz: float, reversion_hz: float) -> float:
    """The inverse of :func:`grade_noise`: the stationary sigma ``sqrt(q / (4 w^3))`` (rad) of
    a road angle critically damped at ``reversion_hz`` and driven by ``noise_rthz``
    (rad/s^2/sqrt(Hz))."""
    w = 2.0 * np.pi * float(reversion_hz)
    return float(noise_rthz) / (2.0 * w ** 1.5)
