"""Driving along a recorded track: a real drive's navigation solution becomes the motion.

The recorded positions and Euler angles (e.g. the ``reference.csv`` of an imported real drive)
are smoothed by cubic smoothing splines in time (scipy's ``make_smoothing_spline``, the
smoothing chosen by generalised cross-validation, yaw unwrapped first), shifted so that the
track starts at ``t = 0``, and sampled on the truth grid; :class:`~models.sim.motion.TruthMotion`
then interpolates that grid with quintic splines like any other scenario. The real drive's
speed, turns, suspension motion and road are kept as they were; nothing is added.
"""
from __future__ import annotations

import numpy as np
from scipy.interpolate import make_smoothing_spline

from models.records import NavTrack

MIN_SAMPLES = 10


def recorded_grid(track: NavTrack, dt: float, duration_s: float | None = None,
                  margin_s: float = 1.0):
    """The dense grid of a recorded track.

    Parameters
    ----------
    track : NavTrack, positions (m, ENU of the drive's origin) and Euler angles (rad)
    dt : float, s, grid step
    duration_s : float, optional, s; cut the track to this long
    margin_s : float, s, the grid extends this far beyond ``[0, duration]`` (the splines are
        extrapolated at most that much)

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
    for j in range(6):
        # the cubic pieces at the ends continue smoothly over the short margins
        out[:, j] = make_smoothing_spline(t, values[:, j])(grid)
    return grid, out[:, :3], out[:, 3:], duration
