"""Results of a calibration, shared by every formulation.

A solve never raises for a solver failure: it returns a :class:`CalibrationResult` whose
``success``, ``status`` and ``message`` say what happened, and the caller decides (the CLI
writes no ``swarm.json`` when ``success`` is false).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from models.records import SensorCalibration, Swarm

STATUS_OK = "ok"
STATUS_REJECTED = "rejected"


@dataclass
class SensorEstimate:
    """One sensor's calibration.

    Attributes
    ----------
    id : str
    status : "ok" or "rejected";  reason : str or None (why, when rejected)
    position : (3,) m;  axis : (3,) unit vector;  scale : float
    bias : (K,) m/s^2, segment values;  bias_times : (K + 1,) s, the segments' edges
    std, crb : dict or None, keys of FORMATS.md: ``position_m`` (3,), ``axis_rad`` (2,) (the
        chart's tangent-plane angles at ``axis``), ``bias_ms2``, ``scale``; with a reference
        noise model both count the reference's errors (errors in variables)
    crb_known_motion : dict or None, the same keys: the bound if the reference's motion were
        exact (not written to ``swarm.json``; it shows what the reference's noise costs)
    crb_motion_refined : dict or None, the same keys: the bound with the reference's errors
        shared by the whole swarm (eq. (U3) of :mod:`calibration.uncertainty`; what refining
        the motion, the joint formulation, can reach; not written to ``swarm.json``)
    noise_std_ms2 : float or None, the sensor class's noise (per sample)
    crb_noise_ms2 : float or None, the per-sample noise the bound assumes: the class's, or
        the sensor's own where its residual shows it clearly noisier (eq. (B3))
    noise_density_ms2_rthz : float or None, m/s^2/sqrt(Hz), the sensor's own white-noise
        density measured from its identification residual (eq. (B3), the reference's share
        removed; per-sample standard deviation over ``sqrt(rate)``); None where the residual
        does not measure it to ``noise_density_rel_std`` <= 0.1 (a reference noisier than
        the sensor)
    noise_density_rel_std : float or None, the estimate's relative standard deviation (eq. (B5))
    residual_rms_ms2 : float or None, identification residual RMS
    validation_rms_ms2 : float or None, validation residual RMS
    n_identification, n_validation : int, samples used
    kind : "accel" or "gyro"; a gyro's position is NaN (not in its model), its bias and noise
        figures are in rad/s (the ``*_ms2`` fields), its ``std``/``crb`` keys ``axis_rad``,
        ``bias_rads``, ``scale``
    """

    id: str
    status: str = STATUS_OK
    reason: str | None = None
    position: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    scale: float = float("nan")
    bias: np.ndarray = field(default_factory=lambda: np.full(1, np.nan))
    bias_times: np.ndarray | None = None
    std: dict | None = None
    crb: dict | None = None
    crb_known_motion: dict | None = None
    crb_motion_refined: dict | None = None
    noise_std_ms2: float | None = None
    crb_noise_ms2: float | None = None
    noise_density_ms2_rthz: float | None = None
    noise_density_rel_std: float | None = None
    residual_rms_ms2: float | None = None
    validation_rms_ms2: float | None = None
    n_identification: int = 0
    n_validation: int = 0
    kind: str = "accel"

    @property
    def ok(self) -> bool:
        return self.status == STATUS_OK

    @property
    def bias_ms2(self) -> float:
        """The bias written to ``swarm.json``: the last segment's (the value going forward)."""
        return float(self.bias[-1])

    def to_record(self) -> SensorCalibration:
        """The ``swarm.json`` row (:class:`models.records.SensorCalibration`)."""
        if self.kind == "gyro":
            return SensorCalibration(self.id, np.full(3, np.nan), self.axis.copy(),
                                     self.bias_ms2, self.scale, std=self.std, crb=self.crb,
                                     status=self.status, reason=self.reason, kind="gyro")
        if not self.ok:
            pos = self.position if np.all(np.isfinite(self.position)) else np.zeros(3)
            return SensorCalibration(self.id, pos.copy(), np.asarray(self.axis, float).copy(),
                                     float(np.nan_to_num(self.bias[-1])),
                                     float(np.nan_to_num(self.scale, nan=1.0)),
                                     status=STATUS_REJECTED, reason=self.reason)
        return SensorCalibration(self.id, self.position.copy(), self.axis.copy(), self.bias_ms2,
                                 self.scale, std=self.std, crb=self.crb,
                                 validation_rms_ms2=self.validation_rms_ms2, status=STATUS_OK,
                                 noise_density=self.noise_density_ms2_rthz)


@dataclass
class OdometerEstimate:
    """The odometer's calibration (eq. (O) of :mod:`models.aiding`).

    Attributes
    ----------
    scale : float;  delay_s : float, s
    std, crb : dicts with ``scale`` and ``delay_s`` (both from the residual's noise: a CAN
        speed has no class noise)
    residual_rms_ms, validation_rms_ms : float or None, m/s
    n_identification : int, samples used
    """

    scale: float
    delay_s: float
    std: dict
    crb: dict
    residual_rms_ms: float | None = None
    validation_rms_ms: float | None = None
    n_identification: int = 0

    def to_record(self) -> dict:
        """``swarm.json``'s ``odometry`` object."""
        return {"scale": float(self.scale), "delay_s": float(self.delay_s),
                "std": dict(self.std), "crb": dict(self.crb)}


@dataclass
class IdentifiabilityFlag:
    """A parameter the drive did not excite enough.

    Attributes
    ----------
    sensor : str, sensor id ("" for a common parameter)
    parameter : str, e.g. "pz", "axis_1", "bias", "time_offset"
    crb : float, its Cramer-Rao bound (SI units, rad for axes)
    threshold : float, the bound above which it is flagged
    manoeuvre : str, what would excite it
    """

    sensor: str
    parameter: str
    crb: float
    threshold: float
    manoeuvre: str

    def line(self) -> str:
        who = f"{self.sensor} " if self.sensor else ""
        return (f"{who}{self.parameter}: CRB {self.crb:.3g} > {self.threshold:.3g}; "
                f"excite it with {self.manoeuvre}")


@dataclass
class CalibrationResult:
    """The outcome of a calibration.

    Attributes
    ----------
    success : bool, every solve converged and at least one sensor is usable
    status : str, the solver's return status (or why nothing was solved)
    message : str, one human-readable line
    formulation : str, "known" or "joint"
    sensors : list of SensorEstimate, in the drive's sensor order
    time_offset_s : float, reference time = accelerometer time + offset
    time_offset_std_s, time_offset_crb_s : float or None
    identifiability : list of IdentifiabilityFlag
    identification_span_s, validation_span_s : (2,) s, the two windows
    iterations : int, outer re-linearisations;  solve_time_s : float, total wall time
    stats : dict, solver statistics (IPOPT iterations, per stage times)
    choice : :class:`calibration.auto.Choice` or None, why this formulation (``mode="auto"``)
    odometer : OdometerEstimate or None (a drive with an odometer)

    ``sensors`` lists the accelerometers, then the gyro axes (``kind="gyro"``).
    """

    success: bool
    status: str
    message: str
    formulation: str = "known"
    sensors: list[SensorEstimate] = field(default_factory=list)
    time_offset_s: float = 0.0
    time_offset_std_s: float | None = None
    time_offset_crb_s: float | None = None
    identifiability: list[IdentifiabilityFlag] = field(default_factory=list)
    identification_span_s: tuple[float, float] | None = None
    validation_span_s: tuple[float, float] | None = None
    iterations: int = 0
    solve_time_s: float = 0.0
    stats: dict = field(default_factory=dict)
    choice: object | None = None
    odometer: OdometerEstimate | None = None

    @property
    def ids(self) -> list[str]:
        return [s.id for s in self.sensors]

    def usable(self, kind: str | None = None) -> list[SensorEstimate]:
        """The usable sensors (of one ``kind`` when given)."""
        return [s for s in self.sensors if s.ok and (kind is None or s.kind == kind)]

    def of_kind(self, kind: str) -> list[SensorEstimate]:
        return [s for s in self.sensors if s.kind == kind]

    def rejected(self) -> list[SensorEstimate]:
        return [s for s in self.sensors if not s.ok]

    def by_id(self, sensor_id: str) -> SensorEstimate:
        for s in self.sensors:
            if s.id == sensor_id:
                return s
        raise KeyError(f"no sensor {sensor_id!r} in this result (it has {self.ids})")

    def to_swarm(self) -> Swarm:
        """The calibration as a :class:`models.records.Swarm` (for ``swarm.json``)."""
        return Swarm([s.to_record() for s in self.sensors],
                     None if self.odometer is None else self.odometer.to_record())

    def summary(self) -> str:
        """A few lines: status, offset, sensors, rejections, identifiability flags."""
        lines = [f"calibration ({self.formulation} motion): {self.status}: {self.message}"]
        if self.choice is not None:
            lines.append(f"formulation chosen (auto): {self.choice.reason}")
        lines.append(f"time offset {self.time_offset_s * 1e3:.2f} ms"
                     + (f" +- {self.time_offset_std_s * 1e3:.2f}" if self.time_offset_std_s
                        else ""))
        for s in self.sensors:
            if s.ok and s.kind == "gyro":
                val = (f", validation RMS {s.validation_rms_ms2:.3g} rad/s"
                       if s.validation_rms_ms2 is not None else "")
                lines.append(f"  {s.id} (gyro): axis = {np.array2string(s.axis, precision=4)}, "
                             f"b = {s.bias_ms2:.3e} rad/s, s = {s.scale:.5f}{val}")
            elif s.ok:
                val = (f", validation RMS {s.validation_rms_ms2:.4g} m/s^2"
                       if s.validation_rms_ms2 is not None else "")
                lines.append(f"  {s.id}: p = {np.array2string(s.position, precision=4)} m, "
                             f"axis = {np.array2string(s.axis, precision=4)}, "
                             f"b = {s.bias_ms2:.5f} m/s^2, s = {s.scale:.5f}{val}")
            else:
                lines.append(f"  {s.id}: rejected ({s.reason})")
        if self.odometer is not None:
            o = self.odometer
            lines.append(f"  odometer: scale = {o.scale:.5f} +- {o.std['scale']:.2g}, delay = "
                         f"{o.delay_s * 1e3:.1f} +- {o.std['delay_s'] * 1e3:.2g} ms")
        for f in self.identifiability:
            lines.append(f"  not identified: {f.line()}")
        return "\n".join(lines)
