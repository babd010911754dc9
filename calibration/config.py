"""What a calibration run is configured with (shared by every formulation)."""
from __future__ import annotations

from dataclasses import dataclass, field

from calibration.constraints import ConstraintSet
from calibration.motion import MotionConfig


@dataclass(frozen=True)
class Thresholds:
    """Cramer-Rao bounds above which a parameter is reported as not identified (SI, rad)."""

    position_m: float = 0.02
    axis_rad: float = 2e-3
    bias_ms2: float = 1e-3
    scale: float = 1e-3
    time_offset_s: float = 2e-3


@dataclass(frozen=True)
class OutlierConfig:
    """Faulty-sensor tests (:mod:`calibration.outliers`).

    Attributes
    ----------
    stuck_run_s : float, s, a run of identical readings at least this long counts as stuck
    stuck_fraction : float, reject when this fraction of samples is in such runs
    min_std_ms2 : float, m/s^2, readings varying less than this are dead
    saturation_fraction : float, reject when this fraction of samples sits at the range limit
    noise_ratio : float, reject when the residual RMS exceeds this multiple of the reference
        level (the class noise or the swarm's median residual, the larger)
    pose_position_m, pose_axis_rad : reject when the estimate is this far from the guess
    """

    stuck_run_s: float = 1.0
    stuck_fraction: float = 0.2
    min_std_ms2: float = 1e-5
    saturation_fraction: float = 1e-3
    noise_ratio: float = 3.0
    pose_position_m: float = 0.15
    pose_axis_rad: float = 0.35


@dataclass(frozen=True)
class CalibrationConfig:
    """A calibration run.

    Attributes
    ----------
    split : float in (0, 1), fraction of the overlap used for identification (the rest
        validates)
    estimate_time_offset : bool, estimate the common accelerometer-to-reference offset
    time_offset_s : float, s, the starting (or fixed) offset
    max_time_offset_s : float, s, bound on the offset
    bias_segment_s : float or None, s, length of piecewise-constant bias segments (None:
        constant bias)
    bias_random_walk : float or None, (m/s^2)/sqrt(s), the bias random-walk density tying the
        segments (required with ``bias_segment_s``)
    noise_std_ms2 : float or None, per-sample noise of the sensors; None: from the drive's
        noise density (``density * sqrt(rate)``), else from the residuals
    min_identification_s : float, s, shorter identification windows are refused
    min_excitation_ms2 : float, m/s^2, the specific force must vary at least this much in two
        directions (braking/accelerating and turning) or the drive is refused as too gentle
    correlated_residuals : bool, widen the reported std for time-correlated residuals (the
        Cramer-Rao bound keeps the white noise model)
    correlation_lag_s : float, s, the longest correlation counted
    max_outer : int, re-linearisations of the time offset
    offset_tolerance_s : float, s, stop when the offset step is below this
    ipopt_max_iter : int;  ipopt_tol : float
    motion : MotionConfig;  outliers : OutlierConfig;  thresholds : Thresholds
    constraints : ConstraintSet or None, what is known of the mounting
        (:mod:`calibration.constraints`), enforced in the common solve
    """

    split: float = 0.5
    estimate_time_offset: bool = True
    time_offset_s: float = 0.0
    max_time_offset_s: float = 0.5
    bias_segment_s: float | None = None
    bias_random_walk: float | None = None
    noise_std_ms2: float | None = None
    min_identification_s: float = 10.0
    min_excitation_ms2: float = 0.05
    correlated_residuals: bool = True
    correlation_lag_s: float = 0.5
    max_outer: int = 6
    offset_tolerance_s: float = 1e-6
    ipopt_max_iter: int = 200
    ipopt_tol: float = 1e-9
    motion: MotionConfig = field(default_factory=MotionConfig)
    outliers: OutlierConfig = field(default_factory=OutlierConfig)
    thresholds: Thresholds = field(default_factory=Thresholds)
    constraints: ConstraintSet | None = None

    def __post_init__(self):
        if not 0.0 < self.split <= 1.0:
            raise ValueError(f"split must be in (0, 1], got {self.split}")
        if self.bias_segment_s is not None:
            if self.bias_segment_s <= 0:
                raise ValueError(f"bias_segment_s must be positive, got {self.bias_segment_s}")
            if self.bias_random_walk is None or self.bias_random_walk <= 0:
                raise ValueError("bias_segment_s needs a positive bias_random_walk "
                                 "((m/s^2)/sqrt(s)) for the random-walk prior")
