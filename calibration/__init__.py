"""Calibration of the accelerometer swarm: each sensor's position, axis, bias and scale, the
common time offset, their uncertainty, validation and faulty-sensor rejection.

Formulations
------------
``known`` (:mod:`calibration.known_motion`)
    The reference GPS/INS gives the motion; eq. (7) ``xi = s beta.(f_O + M p) + b`` is then
    linear in ``(u, U, b) = (s beta, s beta p^T, b)``, so the horizon reduces to per-sensor
    sufficient statistics (:mod:`calibration.statistics`) and the NLP (:mod:`calibration.nlp`)
    is tiny whatever the sample count.
``joint`` (:mod:`calibration.joint`)
    The motion refined together with the sensors (errors in variables, one full-horizon
    problem); slower, better where the reference's noise dominates the known-motion bound.
``auto`` (:mod:`calibration.auto`)
    Per drive, the known-motion solve and its prediction of the joint's bound (eq. (U3)); the
    joint runs where that bound is clearly lower.

All three share these pieces:

=============================  ================================================================
:mod:`calibration.parameters`  the sensor parametrisation: gnomonic axis chart, parameter vector
:mod:`calibration.config`      :class:`CalibrationConfig` (split, offset, bias model, thresholds)
:mod:`calibration.result`      :class:`CalibrationResult`, :class:`SensorEstimate` (to ``Swarm``)
:mod:`calibration.uncertainty` Gauss-Newton information -> std, Cramer-Rao bound, identifiability
:mod:`calibration.outliers`    faulty-sensor tests (readings, residuals, pose)
:mod:`calibration.checks`      the input checks (:class:`CalibrationInputError`)
:mod:`calibration.motion`      motion terms at each sample's time from a reference track
:mod:`calibration.initial`     a coarse start that needs no guess
:mod:`calibration.per_sample`  the per-sample NLP (the reference the statistics are checked
                               against, and the benchmark's baseline)
=============================  ================================================================

Against GNSS alone (a drive without a reference): :mod:`calibration.gnss_alignment` fits the
mounting, biases and clock offset, and :mod:`calibration.odometer_clock` the clock offset from
the CAN speed.

Conventions are those of :mod:`models`. Time offset: a sample stamped ``t`` on the
accelerometer clock is at reference time ``t + time_offset_s``.
"""
from calibration.checks import CalibrationInputError
from calibration.config import CalibrationConfig, OutlierConfig, Thresholds
from calibration.auto import calibrate_auto
from calibration.joint import calibrate_joint
from calibration.known_motion import DataHistory, calibrate_known_motion, estimates_vs_data
from calibration.motion import MotionConfig, ReferenceMotion
from calibration.result import CalibrationResult, IdentifiabilityFlag, SensorEstimate

FORMULATIONS = {"known": calibrate_known_motion, "joint": calibrate_joint, "auto": calibrate_auto}


def calibrate(drive, config: CalibrationConfig = CalibrationConfig(), guess=None,
              mode: str = "known", progress=None) -> CalibrationResult:
    """Calibrate a drive with the formulation named by ``mode`` (see ``FORMULATIONS``; the
    command line's default is ``"auto"``)."""
    guess = None if guess is None else guess.of_kind("accel")
    try:
        solve = FORMULATIONS[mode]
    except KeyError:
        raise ValueError(f"unknown calibration mode {mode!r}; available: "
                         f"{', '.join(FORMULATIONS)}") from None
    return solve(drive, config, guess, progress)


__all__ = ["CalibrationConfig", "CalibrationInputError", "CalibrationResult", "DataHistory",
           "FORMULATIONS", "IdentifiabilityFlag", "MotionConfig", "OutlierConfig",
           "ReferenceMotion", "SensorEstimate", "Thresholds", "calibrate",
           "calibrate_auto", "calibrate_joint", "calibrate_known_motion", "estimates_vs_data"]
