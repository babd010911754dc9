"""The front door's alignment step: a swarm that disagrees with the drive's GNSS (a nominal
placement, mounted a few degrees off, with unknown turn-on biases and clock offset) is
re-aligned against the fixes the reconstruction may use before it runs.

A swarm's own ``time_offset_s`` (written by ``calibrate --against gnss``) moves the
accelerometer times onto GNSS time. ``--align auto`` (the default) aligns a nominal placement
(``"nominal": true``, as the importers write it), and another uncalibrated swarm (no ``std``
in its ``swarm.json``) when the GNSS rejects it
(:func:`calibration.gnss_alignment.agreement_p_value` below :data:`REJECT_P`); ``gnss``
always aligns; ``none`` never. The swarm's gyro axes share the accelerometers' mounting (one
IMU chip or board): they are turned by the same rotation, and the gyro and odometer times are
moved by the same clock offset; with ``odometer`` the CAN speed gets its own delay behind that
clock as well.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from models.records import Drive, Swarm

if TYPE_CHECKING:       # the calibration package is imported where an alignment runs
    from calibration.gnss_alignment import AlignmentResult
    from calibration.odometer_clock import OdometerClock

ALIGN_MODES = ("auto", "gnss", "none")
REJECT_P = 1e-3
CHECK_S = 120.0     # s of fixes the agreement of an uncalibrated swarm is tested on (the fit
#                     costs ~10 ms a second of 10-Hz fixes, mostly its spline's cross-validation)


@dataclass
class Aligned:
    """The drive (accelerometer times moved onto GNSS time) and swarm to reconstruct with.

    ``result`` is None where no alignment ran; ``decision`` says what was done and why;
    ``clock`` is the CAN speed's clock where it set the odometer's delay (``odometer=True``).
    """

    drive: Drive
    swarm: Swarm
    result: AlignmentResult | None
    decision: str
    clock: OdometerClock | None = None


def calibrated(swarm: Swarm) -> bool:
    """Whether every usable accelerometer carries a calibration ``std``."""
    return all(s.std for s in swarm.of_kind("accel").usable().sensors)


def shifted(drive: Drive, dt: float) -> Drive:
    """The drive with its accelerometer, gyro and odometer times moved by ``dt`` s (onto GNSS
    time: the swarm's clock offset)."""
    return replace(drive, accel_t=np.asarray(drive.accel_t, float) + dt,
                   gyro=None if drive.gyro is None else replace(drive.gyro, t=drive.gyro.t + dt),
                   odometry=None if drive.odometry is None else replace(
                       drive.odometry, t=drive.odometry.t + dt))


def align(drive: Drive, swarm: Swarm, gps_keep: np.ndarray, mode: str = "auto",
          odometer: bool = False) -> Aligned:
    """Align ``swarm`` to the fixes ``gps_keep`` (M,) bool of ``drive`` as ``mode`` says;
    ``odometer``: where the drive has a CAN speed, also the odometer's delay behind the
    accelerometers' clock, from the CAN speed against the fixes' speed
    (:mod:`calibration.odometer_clock`), since the accelerometers' own offset is loose by tens
    of ms and the CAN speed's distance turns a wrong delay into metres along the track."""
    if mode not in ALIGN_MODES:
        raise ValueError(f"align mode must be one of {ALIGN_MODES}, got {mode!r}")
    if mode == "none" or (mode == "auto" and calibrated(swarm)):
        why = "off" if mode == "none" else "the swarm is calibrated"
        if swarm.time_offset_s:         # a calibration's clock offset (swarm.json)
            drive = shifted(drive, swarm.time_offset_s)
            why += f"; its clock offset {swarm.time_offset_s * 1e3:+.0f} ms applied"
        return Aligned(drive, swarm, None, f"not aligned to GNSS ({why})")
    from calibration.gnss_alignment import agreement_p_value, align_to_gnss
    check = mode == "auto" and not swarm.nominal
    t = np.asarray(drive.gps.t, float)
    early = np.asarray(gps_keep, bool) & (t < t[0] + CHECK_S)
    tested = check and early.sum() < np.sum(gps_keep)
    # an uncalibrated swarm is tested on the first CHECK_S of fixes, aligned on all of them
    result = align_to_gnss(drive, swarm, early if tested else gps_keep)
    if not result.success:
        return Aligned(drive, swarm, result, f"not aligned to GNSS: {result.message}")
    p = agreement_p_value(swarm, result)
    if check and p >= REJECT_P:
        return Aligned(drive, swarm, result,
                       f"not aligned to GNSS: the swarm agrees with it (p = {p:.2g}"
                       + (f", on its first {CHECK_S:.0f} s of fixes)" if tested else ")"))
    if tested:
        result = align_to_gnss(drive, swarm, gps_keep)
        if not result.success:
            return Aligned(drive, swarm, result, f"not aligned to GNSS: {result.message}")
    why = ("asked" if mode == "gnss" else "a nominal placement" if swarm.nominal
           else f"the swarm disagrees with GNSS, p = {p:.2g}")
    out, clock = result.swarm, None
    if odometer and drive.odometry is not None:
        from calibration.odometer_clock import with_odometer_delay
        out, clock = with_odometer_delay(out, drive.odometry,
                                         drive.gps.slice(np.asarray(gps_keep, bool)),
                                         result.time_offset_s)
    return Aligned(shifted(drive, result.time_offset_s), out, result,
                   f"aligned to GNSS ({why})", clock)
