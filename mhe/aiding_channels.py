"""The aiding channels of a vehicle problem: what each optional sensor contributes (its axes,
sigmas, bounds, slots per stage) and how it is read from a drive: the gyro axes of the swarm,
the CAN speed (the odometer), the rear wheels' yaw rate and the standstills
(:data:`mhe.problem.AIDING`; their measurement models are :mod:`models.aiding`'s).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from models.aiding import odometer_sigma, odometer_times, wheel_yaw_rate_np, wheel_yaw_rate_sigma
from models.records import Drive, OdometrySamples, Swarm
from mhe.noise import HIGH_BAND_HZ, high_band_sigma
from mhe.stages import ChannelSamples, count_slots, sensor_columns
from mhe.standstill import from_can, from_variance, pseudo_times

if TYPE_CHECKING:
    from mhe.problem import ProblemConfig, VehicleProblem

log = logging.getLogger(__name__)

STANDSTILL_RATE_HZ = 10.0       # eq. (Z)'s pseudo-measurements per second of standstill
GYRO_NOISE_DENSITY_UNKNOWN = float(np.radians(0.014))  # rad/s/sqrt(Hz): a consumer MEMS gyro
#                                                        (BMI088 data sheet)
GYRO_BIAS_SIGMA_UNKNOWN_RADS = float(np.radians(1.0) / 3)   # a turn-on bias within +-1 deg/s
ODOMETRY_SCALE_SIGMA = 0.02     # an uncalibrated odometer's scale: tyre wear and pressure
ODOMETRY_DEAD_BAND_MS = 0.3     # wheel-speed sensors read 0 below about this speed
ODOMETRY_ZERO_EDGE_S = 1.0      # a 0 reading this close to a moving one may be the dead band


@dataclass(frozen=True)
class WheelAiding:
    """The rear wheels' yaw rate of a problem (eq. (W), :data:`AIDING`).

    Attributes
    ----------
    track_m : float, m;  sigma : float, rad/s, per sample;  slots : int
    """

    track_m: float
    sigma: float
    slots: int


@dataclass(frozen=True)
class StandstillAiding:
    """The standstills of a problem (eq. (Z), :data:`AIDING`).

    Attributes
    ----------
    intervals : (I, 2) s, start and end;  source : str, ``"can"`` or ``"variance"``
    t : (M,) s, the pseudo-measurements' times;  sigma : (6,) m/s and rad/s;  slots : int
    """

    intervals: np.ndarray
    source: str
    t: np.ndarray
    sigma: np.ndarray
    slots: int


@dataclass(frozen=True)
class GyroAiding:
    """The gyro axes of a problem (:data:`AIDING`), in the order of ``ids``.

    Attributes
    ----------
    ids : tuple of G str, columns of ``gyro.csv``;  axes : (G, 3) unit vectors, body FLU
    scales : (G,);  bias_cal, bias_sigma : (G,) rad/s, the calibration's bias and its sigma
    sigma : (G,) rad/s, per-sample noise;  slots : int, samples per stage at most
    """

    ids: tuple
    axes: np.ndarray
    scales: np.ndarray
    bias_cal: np.ndarray
    bias_sigma: np.ndarray
    sigma: np.ndarray
    slots: int


@dataclass(frozen=True)
class OdometerAiding:
    """The odometer of a problem (:data:`AIDING`).

    Attributes
    ----------
    scale_cal, scale_sigma : float, the scale factor's prior;  delay_s : float, s, the
    calibrated latency (the samples are modelled at ``t - delay``);  sigma : float, m/s,
    per-sample noise with the resolution's quantisation;  slots : int
    """

    scale_cal: float
    scale_sigma: float
    delay_s: float
    sigma: float
    slots: int


def odometer_sigmas(odo: OdometrySamples, sigma: float) -> np.ndarray:
    """Per-sample sigma (N,) m/s of the odometer: ``sigma``, and for a reading of 0 within
    :data:`ODOMETRY_ZERO_EDGE_S` of a non-zero one (the wheel-speed sensors' dead band as the
    vehicle stops or starts) that of a uniform error over :data:`ODOMETRY_DEAD_BAND_MS`. A
    standstill's zeros keep ``sigma``: they pin the speed at 0."""
    t, speed = np.asarray(odo.t, float), np.asarray(odo.speed, float)
    out = np.full(t.size, float(sigma))
    zero = speed == 0
    if zero.any() and not zero.all():
        moving, tz = t[~zero], t[zero]
        j = np.searchsorted(moving, tz)
        near = np.minimum(np.abs(moving[np.minimum(j, moving.size - 1)] - tz),
                          np.abs(tz - moving[np.maximum(j - 1, 0)]))
        edge = np.flatnonzero(zero)[near <= ODOMETRY_ZERO_EDGE_S]
        out[edge] = max(float(sigma), ODOMETRY_DEAD_BAND_MS / np.sqrt(3.0))
    return out


def gyro_aiding(drive: Drive, swarm: Swarm, config: ProblemConfig, t_grid: np.ndarray
                ) -> GyroAiding:
    """The gyro channel of a drive: the swarm's usable gyro entries, read from the drive's
    ``gyro.csv`` columns of the same ids; ValueError naming what is missing."""
    if drive.gyro is None:
        raise ValueError("gyro aiding needs the drive's gyro.csv; this drive has none")
    gyros = swarm.of_kind("gyro").usable().sensors
    if not gyros:
        raise ValueError("gyro aiding needs gyro entries (kind \"gyro\") in the swarm; it has "
                         "none that are usable")
    missing = [s.id for s in gyros if s.id not in drive.gyro.sensor_ids]
    if missing:
        raise ValueError(f"swarm gyros {missing} are not columns of the drive's gyro.csv (it "
                         f"has {list(drive.gyro.sensor_ids)})")
    rate_hz = float(drive.gyro.rate_hz)
    cols = [drive.gyro.sensor_ids.index(s.id) for s in gyros]
    if config.gyro_sigma_rads is not None:
        sigma = np.full(len(gyros), float(config.gyro_sigma_rads))
    else:
        density = np.array([s.noise_density or drive.gyro.noise_density_rads_rthz
                            or GYRO_NOISE_DENSITY_UNKNOWN for s in gyros], float)
        sigma = density * np.sqrt(rate_hz)
        f_hi = rate_hz / 2
        if f_hi > HIGH_BAND_HZ:         # what the samples show: vibration, quantisation
            shown = high_band_sigma(np.asarray(drive.gyro.rate, float)[:, cols], rate_hz)
            sigma = np.maximum(sigma, shown * np.sqrt(f_hi / (f_hi - HIGH_BAND_HZ)))
    bias_sigma = []
    for s in gyros:
        std = s.std or {}
        v = std.get("bias_rads", std.get("bias_ms2"))
        bias_sigma.append(float(v) if v is not None else GYRO_BIAS_SIGMA_UNKNOWN_RADS)
    g = Swarm(gyros)
    return GyroAiding(tuple(g.ids), g.axes(), g.scales(), g.biases(), np.array(bias_sigma),
                      sigma, count_slots(t_grid, drive.gyro.t))


def odometer_aiding(drive: Drive, swarm: Swarm, config: ProblemConfig, t_grid: np.ndarray
                    ) -> OdometerAiding:
    """The odometer channel of a drive: the CAN speed of its ``odometry.csv`` with the
    swarm's odometer calibration (scale and delay; an uncalibrated scale is 1 +-
    :data:`ODOMETRY_SCALE_SIGMA`, the delay 0); ValueError without the file."""
    if drive.odometry is None:
        raise ValueError("odometry aiding needs the drive's odometry.csv; this drive has none")
    cal = swarm.odometry or {}
    std = cal.get("std") or {}
    delay = float(cal.get("delay_s", 0.0))
    scale_sigma = std.get("scale")
    return OdometerAiding(float(cal.get("scale", 1.0)),
                          float(scale_sigma) if scale_sigma else ODOMETRY_SCALE_SIGMA, delay,
                          odometer_sigma(config.odometry_sigma_ms,
                                         drive.odometry.resolution_ms),
                          count_slots(t_grid, odometer_times(drive.odometry.t, delay)))


def wheel_samples(odo: OdometrySamples, delay_s: float, wheels: WheelAiding
                  ) -> ChannelSamples:
    """Eq. (W)'s samples: ``(v_rr - v_rl) / B`` at the odometer's delayed times, without weight
    where a rear wheel reads less than :data:`ODOMETRY_DEAD_BAND_MS` (its sensor's dead band
    makes the difference meaningless; a standstill has its own channel)."""
    rear = np.asarray(odo.wheels, float)[:, :2]
    sw = np.where(np.all(np.abs(rear) >= ODOMETRY_DEAD_BAND_MS, axis=1), 1.0 / wheels.sigma, 0.0)
    return ChannelSamples(odometer_times(odo.t, delay_s),
                          wheel_yaw_rate_np(odo.wheels) / wheels.track_m, sw)


def wheel_aiding(drive: Drive, config: ProblemConfig, t_grid: np.ndarray) -> WheelAiding:
    """The rear wheels' channel of a drive: ``odometry.csv``'s wheel columns and drive.json's
    ``odometry.track_m``; ValueError without them."""
    odo = drive.odometry
    if odo is None or odo.wheels is None:
        raise ValueError("wheels aiding needs the wheel speed columns of the drive's "
                         "odometry.csv; this drive has none")
    if not (odo.track_m and odo.track_m > 0):
        raise ValueError("wheels aiding needs drive.json's odometry.track_m (the rear track "
                         "width, m)")
    track = float(odo.track_m)
    return WheelAiding(track, wheel_yaw_rate_sigma(config.wheel_sigma_ms, odo.resolution_ms,
                                                   track),
                       count_slots(t_grid, odo.t))


def standstill_aiding(drive: Drive, problem: VehicleProblem, t_grid: np.ndarray
                      ) -> StandstillAiding:
    """The standstills of a drive (:mod:`mhe.standstill`): from its CAN speed where it has one,
    else from the swarm's variance against each sensor's per-sample sigma
    (:meth:`VehicleProblem.accel_sigma`)."""
    cfg = problem.config
    if drive.odometry is not None:
        odo = drive.odometry
        intervals, source = from_can(odo.t, odo.speed, odo.resolution_ms, cfg.standstill), "can"
    else:
        intervals = from_variance(drive.accel_t, sensor_columns(drive, problem.sensor_ids),
                                  problem.accel_sigma(drive), drive.accel_rate_hz,
                                  cfg.standstill)
        source = "variance"
    t = pseudo_times(intervals, STANDSTILL_RATE_HZ)
    sigma = np.repeat([cfg.standstill_sigma_ms, cfg.standstill_sigma_rads], 3)
    log.info("standstill (%s): %d interval(s), %.1f s", source, len(intervals),
             float(np.sum(np.diff(intervals, axis=1))) if len(intervals) else 0.0)
    return StandstillAiding(intervals, source, t, sigma, count_slots(t_grid, t))
