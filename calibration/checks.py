"""Input checks that refuse a drive no formulation can calibrate."""
from __future__ import annotations

import numpy as np

from models.records import Drive


class CalibrationInputError(ValueError):
    """A drive that cannot be calibrated; ``part`` names the drive file at fault
    (``"reference"``, ``"accel"``)."""

    def __init__(self, part: str, message: str):
        self.part = part
        super().__init__(message)


def check_drive(drive: Drive) -> None:
    """Refuse a drive without a reference or accelerometer samples."""
    if drive.reference is None:
        raise CalibrationInputError("reference", "the drive has no reference (reference.csv): "
                                    "known-motion calibration needs the GPS/INS solution")
    if drive.accel is None or len(drive.accel_t) < 2 or np.shape(drive.accel)[1] == 0:
        raise CalibrationInputError("accel", "the drive has no accelerometer samples")


def overlap_mask(accel_t, t_start: float, t_end: float, margin_s: float) -> np.ndarray:
    """Samples whose reference time (within ``margin_s`` of any offset) lies in the reference."""
    t = np.asarray(accel_t, float)
    return (t >= t_start + margin_s) & (t <= t_end - margin_s)


def check_overlap(mask: np.ndarray, accel_t, t_start: float, t_end: float) -> None:
    if np.count_nonzero(mask) < 2:
        raise CalibrationInputError(
            "reference", f"the reference ({t_start:.3f}-{t_end:.3f} s) does not overlap the "
            f"accelerometer samples ({accel_t[0]:.3f}-{accel_t[-1]:.3f} s)")


def check_duration(t_ident, minimum_s: float) -> None:
    span = float(t_ident[-1] - t_ident[0]) if len(t_ident) > 1 else 0.0
    if span < minimum_s:
        raise CalibrationInputError(
            "accel", f"too short to identify anything: the identification window is "
            f"{span:.1f} s, at least {minimum_s:.0f} s is needed")


def check_excitation(f_o: np.ndarray, minimum_ms2: float) -> None:
    """Refuse a drive whose specific force hardly varies in two directions: without braking,
    accelerating or turning, axis, bias and scale cannot be told apart."""
    lam = np.linalg.eigvalsh(np.cov(np.asarray(f_o, float).T))
    spread = np.sqrt(np.clip(lam, 0, None))
    if spread[-2] < minimum_ms2:
        raise CalibrationInputError(
            "reference", f"drive too gentle to identify anything: the specific force varies by "
            f"only {spread[-1]:.3g} and {spread[-2]:.3g} m/s^2 (std) in its two main directions, "
            f"at least {minimum_ms2:g} m/s^2 is needed in two (brake, accelerate and turn)")
