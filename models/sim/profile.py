"""The driver: a speed profile along a road within comfort limits.

Steps (all limits from :class:`DrivingLimits` and the road's per-sample limits):

1. The curve limit ``v_lim(s) = min(speed_limit(s), sqrt(a_lat_max(s) / |kappa(s)|))``, planned
   at ``margin`` times the lateral limit and *eroded* (a running minimum over the distance the
   smoothing of step 4 can shift the profile), so that the smoothed profile stays inside it.
2. Backward pass (braking): ``v_b(s)^2 = min_{s' >= s} (v_lim(s')^2 + 2 (D(s') - D(s)))`` with
   ``D`` the integral of the braking limit (a vectorised running minimum).
3. Forward pass (acceleration) from standstill: the same with the acceleration limit, then time
   follows from ``dt = ds / v``.
4. The speed in time is smoothed by two box filters of ``(a_max + d_comfort) / jerk_max`` and half of
   it, so the acceleration is continuous and piecewise linear (C1 speed, bounded jerk), then the
   arclength is its integral.

The vehicle starts from standstill, holds still for ``start_still_s`` (an alignment period, as a
real survey starts) and then drives off.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter1d, uniform_filter1d

from models.sim.roads import Road


@dataclass(frozen=True)
class DrivingLimits:
    """Comfort limits of the driver.

    Attributes
    ----------
    accel_max_ms2 : float, m/s^2, longitudinal acceleration
    decel_comfort_ms2 : float, m/s^2, the usual braking (the road may allow harder braking
        where it asks for it, see ``Road.decel_limit``)
    jerk_max_ms3 : float, m/s^3, longitudinal jerk between comfort acceleration and braking
        (sets the smoothing; harder braking has proportionally more jerk)
    lateral_margin : float, the lateral limit is planned at this fraction of the road's
    start_still_s : float, s, standstill before driving off
    """

    accel_max_ms2: float = 1.2
    decel_comfort_ms2: float = 2.0
    jerk_max_ms3: float = 2.0
    lateral_margin: float = 0.9
    start_still_s: float = 5.0


@dataclass(frozen=True)
class SpeedProfile:
    """Arclength and speed on a uniform time grid.

    Attributes
    ----------
    t : (K,) s;  s : (K,) m;  v : (K,) m/s;  a : (K,) m/s^2 (time derivative of v)
    """

    t: np.ndarray
    s: np.ndarray
    v: np.ndarray
    a: np.ndarray


def _running_min_ahead(x):
    """``min_{j >= i} x_j`` for each i."""
    return np.minimum.accumulate(x[::-1])[::-1]


def speed_profile(road: Road, t_end: float, dt: float, limits: DrivingLimits = DrivingLimits(),
                  t_start: float = 0.0) -> SpeedProfile:
    """Drive ``road`` from standstill at ``t = 0`` on the time grid ``[t_start, t_end]``.

    Parameters
    ----------
    road : Road
    t_end : float, s, last time needed
    dt : float, s, grid step
    limits : DrivingLimits
    t_start : float, s, first time needed (<= 0; the vehicle is still before 0)

    Raises
    ------
    ValueError
        If the road is too short for ``t_end``.
    """
    s = road.s
    ds = s[1] - s[0]
    smooth_w = (limits.accel_max_ms2 + limits.decel_comfort_ms2) / limits.jerk_max_ms3
    smooth_w2 = smooth_w / 2
    v_top = float(np.max(road.speed_limit))
    # 1. curve limit, eroded by the distance the smoothing can shift it
    kappa = np.maximum(np.abs(road.curvature), 1e-9)
    v_lim = np.minimum(road.speed_limit,
                       np.sqrt(limits.lateral_margin * road.lateral_limit / kappa))
    radius = v_top * (smooth_w + smooth_w2) / 2 + 5.0
    v_lim = minimum_filter1d(v_lim, size=2 * int(radius / ds) + 1, mode="nearest")
    v_lim[-1] = 0.0                                # stop at the end of the road
    # 2. braking: v^2 + 2 D is a running minimum ahead
    big_d = np.concatenate([[0.0], np.cumsum(road.decel_limit[:-1] * ds)])
    v2 = _running_min_ahead(v_lim ** 2 + 2 * big_d) - 2 * big_d
    # 3. acceleration from standstill: v^2 - 2 A is a running minimum behind
    big_a = limits.accel_max_ms2 * s
    v2 = np.minimum(v2, np.minimum.accumulate(np.concatenate([[0.0], v2[1:] - 2 * big_a[1:]]))
                    + 2 * big_a)
    v = np.sqrt(np.maximum(v2, 0.0))
    # time along s (midpoint speeds; v > 0 after the first node)
    t_of_s = np.concatenate([[0.0], np.cumsum(2 * ds / np.maximum(v[1:] + v[:-1], 1e-9))])
    t_drive_end = t_of_s[-1]
    # 4. speed on the time grid, smoothed; still before start_still_s
    t = t_start + dt * np.arange(int(np.ceil((t_end - t_start) / dt)) + 1)
    pad = smooth_w + smooth_w2 + 1.0
    t_ext = t_start - pad + dt * np.arange(int(np.ceil((t_end - t_start + 2 * pad) / dt)) + 1)
    # the (centred) smoothing spreads the start by half its total width: delay by that much
    tau = t_ext - limits.start_still_s - (smooth_w + smooth_w2) / 2
    v_t = np.where(tau > 0, np.interp(tau, t_of_s, v, right=0.0), 0.0)
    for width in (smooth_w, smooth_w2):
        v_t = uniform_filter1d(v_t, size=max(int(round(width / dt)), 1), mode="nearest")
    s_t = np.concatenate([[0.0], np.cumsum(0.5 * (v_t[1:] + v_t[:-1]) * dt)])
    a_t = np.gradient(v_t, dt)
    keep = slice(int(round(pad / dt)), int(round(pad / dt)) + len(t))
    out = SpeedProfile(t=t, s=s_t[keep], v=v_t[keep], a=a_t[keep])
    if out.s[-1] > road.length_m or np.max(tau) > t_drive_end:
        raise ValueError(f"the road ({road.length_m:.0f} m) is too short for {t_end:.0f} s")
    return out
