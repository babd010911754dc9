"""In-memory records of drives, calibrations and trajectories.

These are what the simulator produces, what ``swarmnav``'s readers return and its writers take,
and what ``calibration`` and ``mhe`` consume: plain arrays in SI units and radians, positions in
the drive's ENU frame (origin ``Drive.origin_deg``). They know nothing about files; the mapping
to the columns of ../shared/FORMATS.md is done in ``swarmnav.io``.

Shapes: ``N`` samples, ``S`` sensors.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


@dataclass
class NavTrack:
    """A navigation solution at ``O_B``: the reference GPS/INS, or the exact truth.

    Attributes
    ----------
    t : (N,) float, s from the drive's epoch, strictly increasing
    p_n : (N, 3) float, m, ENU position of ``O_B``
    euler : (N, 3) float, rad, ``(yaw, pitch, roll)`` ZYX
    v_n : (N, 3) float, m/s, velocity in ENU axes
    omega_b : (N, 3) float, rad/s, body angular rate (relative to ENU), body FLU axes
    f_b : (N, 3) float, m/s^2, specific force of ``O_B``, body FLU axes
    """

    t: np.ndarray
    p_n: np.ndarray
    euler: np.ndarray
    v_n: np.ndarray
    omega_b: np.ndarray
    f_b: np.ndarray

    def __len__(self) -> int:
        return len(self.t)

    def slice(self, mask) -> "NavTrack":
        """The rows selected by a boolean mask or index array."""
        return NavTrack(*(getattr(self, k)[mask] for k in
                          ("t", "p_n", "euler", "v_n", "omega_b", "f_b")))


@dataclass
class GpsFixes:
    """GPS antenna fixes.

    Attributes
    ----------
    t : (N,) float, s
    p_n : (N, 3) float, m, ENU position of the antenna
    sigma_h, sigma_v : (N,) float, m, horizontal and vertical standard deviations
    v_n : (N, 3) float or None, m/s, velocity where the source gave one
    """

    t: np.ndarray
    p_n: np.ndarray
    sigma_h: np.ndarray
    sigma_v: np.ndarray
    v_n: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.t)

    def slice(self, mask) -> "GpsFixes":
        """The fixes selected by a boolean mask or index array."""
        return GpsFixes(self.t[mask], self.p_n[mask], self.sigma_h[mask], self.sigma_v[mask],
                        None if self.v_n is None else self.v_n[mask])


@dataclass
class SensorCalibration:
    """One accelerometer's parameters (a row of ``swarm.json``).

    ``std`` and ``crb`` are dicts with the keys of FORMATS.md (``position_m`` (3,), ``axis_rad``
    (2,), ``bias_ms2``, ``scale``) or None when unknown (a truth file, a nominal placement).
    """

    id: str
    position_m: np.ndarray          # (3,) m, body FLU from O_B (NaN: a gyro's, unknown)
    axis: np.ndarray                # (3,) unit vector, body FLU
    bias_ms2: float = 0.0
    scale: float = 1.0
    std: dict | None = None
    crb: dict | None = None
    validation_rms_ms2: float | None = None
    status: str = "ok"              # "ok" or "rejected"
    reason: str | None = None       # why, when rejected
    kind: str = "accel"             # "accel" or "gyro" (bias then in rad/s)
    noise_density: float | None = None  # own white-noise density: m/s^2/sqrt(Hz), or
    #                                     rad/s/sqrt(Hz) for a gyro; None: the drive's class


@dataclass
class Swarm:
    """A set of calibrated (or true, or nominal) sensors: accelerometers, and gyros where
    present (``kind``).

    ``odometry`` is the odometer's calibration or None: ``{"scale": float, "delay_s": float}``
    and optionally ``"std"`` and ``"crb"``, dicts of the same keys.
    """

    sensors: list[SensorCalibration]
    odometry: dict | None = None
    time_offset_s: float | None = None      # GNSS time = accelerometer time + offset
    nominal: bool = False                   # a guessed placement (an importer's), not measured

    @property
    def ids(self) -> list[str]:
        return [s.id for s in self.sensors]

    def positions(self) -> np.ndarray:
        """(S, 3) m."""
        return np.array([s.position_m for s in self.sensors], float).reshape(-1, 3)

    def axes(self) -> np.ndarray:
        """(S, 3) unit vectors."""
        return np.array([s.axis for s in self.sensors], float).reshape(-1, 3)

    def biases(self) -> np.ndarray:
        """(S,) m/s^2."""
        return np.array([s.bias_ms2 for s in self.sensors], float)

    def scales(self) -> np.ndarray:
        """(S,)."""
        return np.array([s.scale for s in self.sensors], float)

    def usable(self) -> "Swarm":
        """The sensors whose status is ``ok``."""
        return replace(self, sensors=[s for s in self.sensors if s.status == "ok"])

    def of_kind(self, kind: str) -> "Swarm":
        """The sensors of one kind (``"accel"`` or ``"gyro"``), in order."""
        return replace(self, sensors=[s for s in self.sensors if s.kind == kind])

    def by_id(self, sensor_id: str) -> SensorCalibration:
        for s in self.sensors:
            if s.id == sensor_id:
                return s
        raise KeyError(f"no sensor {sensor_id!r} in this swarm (it has {self.ids})")


@dataclass
class GyroSamples:
    """The optional gyro axes of a drive (``gyro.csv``).

    Attributes
    ----------
    t : (N,) float, s;  rate : (N, G) float, rad/s, the rate about each axis (right-handed)
    sensor_ids : list of G str;  rate_hz : float, nominal sample rate
    noise_density_rads_rthz, range_rads : float or None, the class's white-noise density
        (rad/s/sqrt(Hz)) and full-scale range (rad/s)
    """

    t: np.ndarray
    rate: np.ndarray
    sensor_ids: list[str]
    rate_hz: float
    noise_density_rads_rthz: float | None = None
    range_rads: float | None = None


@dataclass
class OdometrySamples:
    """The optional vehicle speed of a drive (``odometry.csv``, from the CAN bus).

    Attributes
    ----------
    t : (N,) float, s;  speed : (N,) float, m/s, forward speed of ``O_B``
    wheels : (N, 4) float or None, m/s, wheel speeds (rl, rr, fl, fr)
    rate_hz : float;  resolution_ms : float or None, m/s;  track_m : float or None, m
    """

    t: np.ndarray
    speed: np.ndarray
    rate_hz: float
    wheels: np.ndarray | None = None
    resolution_ms: float | None = None
    track_m: float | None = None


@dataclass
class Drive:
    """One drive: accelerometer samples, GPS fixes, and reference/truth where present.

    Attributes
    ----------
    origin_deg : (lat_deg, lon_deg, alt_m) of the ENU origin
    sensor_ids : list of S str, the columns of ``accel`` in order
    accel_t : (N,) float, s
    accel : (N, S) float, m/s^2, specific force along each sensor's axis
    accel_rate_hz : float, nominal sample rate
    antenna_b : (3,) float, m, GPS antenna in body FLU from ``O_B``
    epoch_gpst : str or None, ISO time of ``t = 0``
    noise_density_ms2_rthz, range_ms2 : float or None, the accelerometers' class; a white-noise
        density ``d`` (m/s^2/sqrt(Hz)) means a per-sample standard deviation ``d * sqrt(rate_hz)``
        (the discrete equivalent of continuous white noise over one sample interval)
    bias_walk_ms2_rts : float or None, m/s^2/sqrt(s), the class's bias instability as a random
        walk (a datasheet figure; the estimator's own default where absent)
    gps, reference, truth : optional records
    swarm_truth : Swarm or None (simulated drives)
    gyro : GyroSamples or None;  odometry : OdometrySamples or None (optional aiding)
    """

    origin_deg: tuple[float, float, float]
    sensor_ids: list[str]
    accel_t: np.ndarray
    accel: np.ndarray
    accel_rate_hz: float
    antenna_b: np.ndarray = field(default_factory=lambda: np.zeros(3))
    epoch_gpst: str | None = None
    noise_density_ms2_rthz: float | None = None
    range_ms2: float | None = None
    gps: GpsFixes | None = None
    bias_walk_ms2_rts: float | None = None
    reference: NavTrack | None = None
    truth: NavTrack | None = None
    swarm_truth: Swarm | None = None
    gyro: GyroSamples | None = None
    odometry: OdometrySamples | None = None

    @property
    def duration_s(self) -> float:
        return float(self.accel_t[-1] - self.accel_t[0]) if len(self.accel_t) else 0.0


@dataclass
class Trajectory:
    """A reconstruction (the rows of ``trajectory.csv``), positions in the drive's ENU frame.

    Attributes
    ----------
    t : (N,) s;  p_n : (N, 3) m;  euler : (N, 3) rad (yaw, pitch, roll);  speed : (N,) m/s
    omega_b : (N, 3) rad/s;  sigma_p : (N, 3) m (e, n, u);  sigma_euler : (N, 3) rad
    gps_used : (N,) bool;  status : (N,) str ("ok" or what went wrong)
    """

    t: np.ndarray
    p_n: np.ndarray
    euler: np.ndarray
    speed: np.ndarray
    omega_b: np.ndarray
    sigma_p: np.ndarray
    sigma_euler: np.ndarray
    gps_used: np.ndarray
    status: np.ndarray
