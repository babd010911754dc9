"""Driving along a recorded track: a real drive's navigation solution becomes the motion.

The recorded positions and Euler angles (e.g. the ``reference.csv`` of an imported real drive)
are smoothed by cubic smoothing splines in time (scipy's ``make_smoothing_spline``, yaw
unwrapped first), shifted so that the
track starts at ``t = 0``, and sampled on the truth grid; :class:`~models.sim.motion.TruthMotion`
then interpolates that grid with quintic splines like any other scenario. The real drive's
speed, turns, suspension motion and road are kept as they were; nothing is added.

The smoothing weight ``lam`` of ``sum (y - f)^2 + lam int f''^2 dt`` is set from a cut-off
frequency: for samples ``h`` apart the spline acts as the low-pass ``1 / (1 + lam (2 pi f)^4 /
h)``, so ``lam = h / (2 pi f_c)^4`` passes what is slower than ``f_c`` and damps the
recording's noise above it. The default of 1 Hz was measured on the comma2k19 segment of
../shared/data: there the simulated specific force and body rate agree best with the
recording's own (rms 0.05, 0.03, 0.02 m/s^2 in x, y, z and 0.06, 0.04, 0.01 deg/s, against 0.09,
0.09, 0.05 m/s^2 at 2 Hz and 0.11, 0.08, 0.07 m/s^2 at 0.5 Hz), the positions within 1 mm. (Choosing ``lam`` by cross-validation costs seconds per
channel and gains nothing on a navigation solution.)
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import make_smoothing_spline

from models.records import NavTrack

MIN_SAMPLES = 10
STILL_STEP_M = 1e-4     # m per grid step below which road_of takes the track as standing


def recorded_grid(track: NavTrack, dt: float, duration_s: float | None = None,
                  margin_s: float = 1.0, cutoff_hz: float = 1.0):
    """The dense grid of a recorded track.

    Parameters
    ----------
    track : NavTrack, positions (m, ENU of the drive's origin) and Euler angles (rad)
    dt : float, s, grid step
    duration_s : float, optional, s; cut the track to this long
    margin_s : float, s, the grid extends this far beyond ``[0, duration]`` (the splines are
        extrapolated at most that much)
    cutoff_hz : float, Hz, the smoothing's cut-off frequency

    Returns
    -------
    t : (K,) s, from ``-margin_s`` (``t = 0`` is the track's first sample);  p_n : (K, 3) m;
    euler : (K, 3) rad (yaw unwrapped);  duration : float, s, the duration used
    """
    t = np.asarray(track.t, float)
    if len(t) < MIN_SAMPLES:
        raise ValueError(f"a recorded track needs at least {MIN_SAMPLES} samples, got {len(t)}")
    if np.any(np.diff(t) <= 0):
        raise ValueError("the recorded track's times must be strictly increasing")
    if not (np.all(np.isfinite(track.p_n)) and np.all(np.isfinite(track.euler))):
        raise ValueError("the recorded track has NaN or infinite positions or angles")
    t = t - t[0]
    span = float(t[-1])
    duration = span if duration_s is None else min(float(duration_s), span)
    euler = np.asarray(track.euler, float).copy()
    euler[:, 0] = np.unwrap(euler[:, 0])
    values = np.hstack([np.asarray(track.p_n, float), euler])
    grid = -margin_s + dt * np.arange(int(np.ceil((duration + 2 * margin_s) / dt)) + 1)
    out = np.empty((len(grid), 6))
    lam = float(np.median(np.diff(t))) / (2 * np.pi * cutoff_hz) ** 4
    for j in range(6):
        # the cubic pieces at the ends continue smoothly over the short margins
        out[:, j] = make_smoothing_spline(t, values[:, j], lam=lam)(grid)
    return grid, out[:, :3], out[:, 3:], duration


def road_of(p_n: np.ndarray, euler: np.ndarray) -> dict:
    """The road under a recorded track, as the road scenarios' ``info`` states it: ``grade``
    (K,) from the track's own climb, ``dU / dH``, and ``superelevation`` (K,) ``-tan(roll)``
    (a recording cannot tell the road's bank from the body's roll on its suspension, so all
    of the roll is taken as the road's). ``p_n`` (K, 3) m on a uniform grid, ``euler`` (K, 3)
    rad (yaw, pitch, roll)."""
    d = np.gradient(p_n, axis=0)
    horizontal = np.hypot(d[:, 0], d[:, 1])
    moving = horizontal > STILL_STEP_M                  # standing: a level road
    grade = np.divide(d[:, 2], horizontal, out=np.zeros(len(d)), where=moving)
    return {"grade": grade, "superelevation": -np.tan(euler[:, 2])}
