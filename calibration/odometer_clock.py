"""The CAN speed's clock against GNSS alone, and so the odometer's delay.

A speed sample stamped ``t`` on the sensors' clock is the vehicle's speed at GNSS time ``t +
dt - tau`` (eq. (O) of :mod:`calibration.aiding`: ``dt`` the common clock offset, ``tau`` the
odometer's own delay). The fixes' smoothing splines give the horizontal speed ``|v_g|``, and::

    |v_g|(t + d) = k v_odo(t) + noise,      d = dt - tau                               (C)

is fitted in ``d`` (a grid, then a parabola through the best three) and the scale ``k``
(closed form at each ``d``). ``d`` is seen where the speed changes (``d(|v_g|)/dt``, the
sensitivity), so a drive that accelerates and brakes fixes it far better than the
accelerometers' specific force against the fixes' (:mod:`calibration.gnss_alignment`) fixes
``dt`` (docs/real_recordings.md). Its sigma counts the residuals' correlation (the splines'
and the speed's noise are not white): the samples are worth ``T / (2 T_int)`` independent
ones, ``T_int`` the residuals' integral time scale.

With the accelerometers' own offset ``dt``, the odometer's delay is ``tau = dt - d``
(:func:`with_odometer_delay`): what the CAN speed's distance needs is its own timing against
the fixes, whatever the accelerometers' is, and a CAN bus has a latency of its own.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from calibration.gnss_alignment import dense_stretches, smoothing_spline
from models.records import GpsFixes, OdometrySamples, Swarm


@dataclass(frozen=True)
class OdometerClockConfig:
    """Parameters of :func:`odometer_clock` (SI units).

    Parameters
    ----------
    max_offset_s : float, s, the offsets searched, ``+-`` this
    step_s : float, s, the grid's step
    min_speed_ms : float, m/s, slower samples are left out (the course, and so ``|v_g|``'s
        noise, is worst there)
    max_fix_gap_s : float, s, only where consecutive fixes are at most this far apart
    edge_s : float, s, left out at each end of such a stretch (the splines' end effects)
    min_samples : int, fewer usable samples fail
    max_samples : int, at most this many, evenly taken (an hour of a 100-Hz CAN speed is
        60 times the work of a minute, for a speed that changes over seconds)
    """

    max_offset_s: float = 0.5
    step_s: float = 0.002
    min_speed_ms: float = 3.0
    max_fix_gap_s: float = 0.5
    edge_s: float = 2.0
    min_samples: int = 200
    max_samples: int = 5000


@dataclass(frozen=True)
class OdometerClock:
    """What :func:`odometer_clock` found.

    Attributes
    ----------
    offset_s, offset_std_s : float, s, ``d = dt - tau`` of (C) and its sigma
    scale : float, ``k`` of (C), the odometer's scale against the fixes
    residual_rms_ms : float, m/s;  n_samples : int, speed samples fitted
    success : bool;  message : str, why not where it failed
    """

    offset_s: float
    offset_std_s: float
    scale: float
    residual_rms_ms: float
    n_samples: int
    success: bool
    message: str

    def summary(self) -> str:
        """One line."""
        if not self.success:
            return f"the CAN speed's clock against the fixes: not found ({self.message})"
        return (f"the CAN speed's clock against the fixes: {self.offset_s * 1e3:+.0f} +- "
                f"{self.offset_std_s * 1e3:.0f} ms (scale {self.scale:.4f}, residual "
                f"{self.residual_rms_ms:.2f} m/s, {self.n_samples} samples)")


def _dense(t_fix: np.ndarray, t: np.ndarray, cfg: OdometerClockConfig) -> np.ndarray:
    """(N,) bool: ``t`` within a stretch of dense fixes, ``edge_s`` plus the search range from
    its ends (so every offset searched sees the same samples)."""
    margin = cfg.edge_s + cfg.max_offset_s
    inside = np.zeros(t.size, bool)
    for idx in dense_stretches(t, t_fix, cfg.max_fix_gap_s):
        tt = t[idx]
        inside[idx] = (tt >= tt[0] + margin) & (tt <= tt[-1] - margin)
    return inside


def _integral_time(r: np.ndarray, dt: float) -> float:
    """The integral time scale (s) of a residual series on a uniform step ``dt``: the sum of
    its autocorrelation up to its first zero crossing, at least ``dt / 2`` (white)."""
    r = r - r.mean()
    n = r.size
    spec = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(spec * np.conj(spec))[:n]
    acf = acf / acf[0]
    cross = np.flatnonzero(acf <= 0)
    last = cross[0] if cross.size else n
    return max(dt * (acf[:last].sum() - 0.5), dt / 2)


def odometer_clock(odometry: OdometrySamples, fixes: GpsFixes,
                   config: OdometerClockConfig = OdometerClockConfig()) -> OdometerClock:
    """Fit (C) to the fixes given (those the reconstruction may use).

    Parameters
    ----------
    odometry : OdometrySamples, the CAN speed (N,) m/s on the sensors' clock
    fixes : GpsFixes, at least a few seconds of dense fixes
    config : OdometerClockConfig

    Returns
    -------
    OdometerClock (``success`` False, with the reason, where too few samples or the best
    offset is at the end of the range searched)
    """
    cfg = config
    t_fix = np.asarray(fixes.t, float)

    def fail(message, n=0):
        return OdometerClock(0.0, np.inf, 1.0, np.nan, n, False, message)

    if t_fix.size < 10:
        return fail("fewer than 10 fixes")
    t_odo = np.asarray(odometry.t, float)
    v_odo = np.asarray(odometry.speed, float)
    use = _dense(t_fix, t_odo, cfg) & np.isfinite(v_odo) & (v_odo >= cfg.min_speed_ms)
    if use.sum() < cfg.min_samples:
        return fail(f"only {int(use.sum())} moving speed samples within dense fixes",
                    int(use.sum()))
    w = 1.0 / np.asarray(fixes.sigma_h, float) ** 2
    splines = [smoothing_spline(t_fix, fixes.p_n[:, k], w / w.mean()) for k in range(2)]
    every = int(np.ceil(use.sum() / cfg.max_samples))
    t, v = t_odo[use][::every], v_odo[use][::every]

    def speed(tt):
        return np.hypot(*(s.derivative(1)(tt) for s in splines))

    def cost(d):
        vg = speed(t + d)
        k = float(v @ vg / (v @ v))
        return float(np.mean((vg - k * v) ** 2)), k

    grid = np.arange(-cfg.max_offset_s, cfg.max_offset_s + cfg.step_s / 2, cfg.step_s)
    costs = np.array([cost(d)[0] for d in grid])
    j = int(np.argmin(costs))
    if j == 0 or j == grid.size - 1:
        return fail(f"the best offset lies at the end of the range searched, "
                    f"{grid[j] * 1e3:+.0f} ms", int(t.size))
    c_m, c_0, c_p = costs[j - 1:j + 2]                # (C) near its minimum: a parabola
    curv = c_m - 2 * c_0 + c_p
    d = grid[j] + (0.5 * cfg.step_s * (c_m - c_p) / curv if curv > 0 else 0.0)
    _, k = cost(d)
    vg = speed(t + d)
    r = vg - k * v
    sig2 = float(np.mean(r ** 2))
    accel = (speed(t + d + 1e-3) - speed(t + d - 1e-3)) / 2e-3       # d|v_g|/dt, the sensitivity
    step = float(np.median(np.diff(t)))
    n_eff = min(t.size, t.size * step / (2 * _integral_time(r, step)))
    std = np.sqrt(sig2 / (float(np.mean(accel ** 2)) * n_eff))
    return OdometerClock(float(d), float(std), k, float(np.sqrt(sig2)), int(t.size), True, "")


def with_odometer_delay(swarm: Swarm, odometry: OdometrySamples, fixes: GpsFixes,
                        time_offset_s: float) -> tuple[Swarm, OdometerClock]:
    """``(swarm, clock)``: the CAN speed's clock against ``fixes`` (:func:`odometer_clock`), and
    ``swarm`` with its odometer's delay ``tau = dt - d`` behind the sensors' clock offset
    ``dt`` (``time_offset_s``, s) where the clock was found, else as it is."""
    clock = odometer_clock(odometry, fixes)
    if not clock.success:
        return swarm, clock
    calibration = dict(swarm.odometry or {"scale": 1.0})
    calibration["delay_s"] = float(time_offset_s - clock.offset_s)
    return replace(swarm, odometry=calibration), clock
