"""Faulty-sensor detection.

Two kinds of test, each giving a reason string (None: the sensor passes):

* on the raw readings, before any fit (:func:`screen_readings`): dead (no finite samples, or
  readings that do not vary), stuck (long runs of one value), saturating (readings at the
  range limit);
* on the per-sensor fit (:func:`residual_reason`, :func:`pose_reason`): far noisier than the
  reference level, or mounted far from the nominal pose of a guess.

A rejected sensor is left out of the common solve (the time offset), so the others calibrate as
if it were absent.
"""
from __future__ import annotations

import numpy as np

from calibration.config import OutlierConfig
from calibration.parameters import angle_between

SATURATION_MARGIN = 1e-3     # readings within this fraction of the range count as clipped


def _run_lengths(x: np.ndarray) -> np.ndarray:
    """Length of the run of equal consecutive values each sample belongs to (N,)."""
    n = len(x)
    if n == 0:
        return np.zeros(0, int)
    change = np.concatenate([[True], x[1:] != x[:-1]])
    starts = np.flatnonzero(change)
    lengths = np.diff(np.append(starts, n))
    return np.repeat(lengths, lengths)


def clipped_mask(x, range_ms2: float | None) -> np.ndarray:
    """Samples at the range limit (N,) bool. Without a known range, the extreme value counts
    when it repeats (a plateau at the top or bottom is what clipping looks like)."""
    x = np.asarray(x, float)
    fin = np.isfinite(x)
    if not fin.any():
        return np.zeros(len(x), bool)
    if range_ms2 is not None:
        return fin & (np.abs(x) >= (1 - SATURATION_MARGIN) * range_ms2)
    hi, lo = np.nanmax(x), np.nanmin(x)
    out = np.zeros(len(x), bool)
    for v in (hi, lo):
        at = fin & (x == v)
        if np.count_nonzero(at) >= 3:
            out |= at
    return out


def screen_readings(x, rate_hz: float, range_ms2: float | None,
                    config: OutlierConfig = OutlierConfig()) -> str | None:
    """Raw-reading tests of one sensor (N,) m/s^2: the reason it is faulty, or None."""
    x = np.asarray(x, float)
    fin = np.isfinite(x)
    if np.count_nonzero(fin) < 0.5 * len(x):
        return f"dead: only {np.count_nonzero(fin)} of {len(x)} readings are finite"
    xf = x[fin]
    if np.std(xf) < config.min_std_ms2:
        return (f"dead: readings vary by {np.std(xf):.2g} m/s^2 (std), less than "
                f"{config.min_std_ms2:g}")
    runs = _run_lengths(xf)
    stuck = np.count_nonzero(runs >= max(2, int(config.stuck_run_s * rate_hz))) / len(xf)
    if stuck > config.stuck_fraction:
        return (f"stuck: {100 * stuck:.0f}% of the readings sit in runs of one value lasting "
                f"over {config.stuck_run_s:g} s")
    clipped = np.count_nonzero(clipped_mask(xf, range_ms2)) / len(xf)
    if clipped > config.saturation_fraction:
        lim = f"+-{range_ms2:g} m/s^2" if range_ms2 is not None else "its extreme value"
        return f"saturates: {100 * clipped:.2f}% of the readings are clipped at {lim}"
    return None


def residual_reason(residual_rms: float, reference_level: float,
                    config: OutlierConfig = OutlierConfig()) -> str | None:
    """Far noisier than the reference level (m/s^2): the reason, or None."""
    if not np.isfinite(residual_rms):
        return "no finite residual"
    if residual_rms > config.noise_ratio * reference_level:
        return (f"noisy: residual RMS {residual_rms:.3g} m/s^2 is "
                f"{residual_rms / reference_level:.1f} x the expected {reference_level:.3g}")
    return None


def pose_reason(position, axis, guess_position, guess_axis,
                config: OutlierConfig = OutlierConfig()) -> str | None:
    """Mounted far from the guess's nominal pose: the reason, or None."""
    dp = float(np.linalg.norm(np.asarray(position) - np.asarray(guess_position)))
    da = angle_between(axis, guess_axis)
    if dp > config.pose_position_m or da > config.pose_axis_rad:
        return (f"far from its nominal pose: {dp:.3f} m and {np.degrees(da):.1f} deg from the "
                f"guess (limits {config.pose_position_m:g} m, "
                f"{np.degrees(config.pose_axis_rad):.0f} deg)")
    return None


def reference_level(residuals, class_noise: float | None) -> float:
    """The level a sensor's residual is compared with: the larger of the class noise and the
    median residual RMS of the swarm (robust to a few faulty sensors)."""
    med = float(np.median(np.asarray(residuals, float))) if len(residuals) else 0.0
    return max(med, class_noise or 0.0) or 1e-12
