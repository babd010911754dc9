"""The vehicle's window problem: channels, scaling, noise intensities, bounds, and the bundling of
a drive's measurements into stages.

Two channels (:mod:`mhe.window`): the swarm (eq. (7) through ``VehicleModel.accel``, every
sample at its own time stamp, one row per sensor, a NaN reading is a missing one) and GPS
(``VehicleModel.gps``, the antenna's position with its lever arm, sigmas from ``gps.csv``,
Huber loss). More are optional (:attr:`ProblemConfig.aiding`, default none): the gyro axes
(:mod:`models.aiding`'s eq. (G), one bias state per axis, a random walk bounded like the
accelerometers' biases), the odometer (eq. (O), its scale factor a state, its delay a fixed
shift of the samples' times), with it the rear wheels' yaw rate (eq. (W)), and the standstills
(eq. (Z), pseudo-measurements over the intervals of :mod:`mhe.standstill`); each of their
samples is modelled at its own time to first order in the state's own derivatives (``omega + tau alpha``, ``v_bx + tau a_bx``,
:attr:`mhe.window.Channel.own_offset`), so that their rows do not depend on the held process
noise and the Kalman passes keep their fast path. The node constraint is the nonholonomic one:
``v_by = v_eq`` (hard: the rear axle's slip equilibrium; the vertical heave mode stays,
:mod:`models.vehicle`), or ``|v_by - v_eq|, |v_bz - v_zeq| <= nonholonomic_bound_ms`` (soft,
the model's own lateral mode does the rest). Bias states are bounded by ``|b - b_cal| <= k
sqrt(sigma_cal^2 + q_b T)`` (calibration uncertainty plus the random walk over the record) and
their random walk is the process-noise cost.

The estimator's model (:func:`estimator_model`) is :mod:`models.vehicle`'s with two additions
measured to matter on the simulator's drives: Gauss-Markov GPS error states (the correlated
part of the fixes' errors, :class:`GpsErrorModel`; without them the smoothed positions were
overconfident by 5-9x next to GPS), and the side-slip equilibrium of the soft lateral mode
(:data:`ESTIMATOR_PARAMETERS`). Nodes are at 20 Hz by default, each carrying the mean of its
block of accelerometer samples (:attr:`ProblemConfig.accel_average_hz`); the
process-noise intensities are measured on the simulator's truth (:class:`NoiseIntensities`).
"""
from __future__ import annotations

import functools
import logging
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from models import names
from models.aiding import odometer_times, state_aiding_functions
from models.records import Drive, Swarm
from models.swarm import axis_tangents
from models.vehicle import (VEHICLE_MODELS, VehicleConfig, VehicleParameters, VehicleModel,
                            vehicle_model)
from mhe.aiding_channels import (GyroAiding, OdometerAiding, StandstillAiding, WheelAiding,
                                 gyro_aiding, odometer_aiding, odometer_sigmas,
                                 standstill_aiding, wheel_aiding, wheel_samples)
from mhe.filter import ARRIVALS
from mhe.gnss_velocity import VELOCITY_SIGMA_MS, velocity_channel, velocity_samples
from mhe.noise import excess_noise_sigma
from mhe.road_grade import grade_noise, grade_sigma
from mhe.stages import Bundle, ChannelSamples, block_means, count_slots, place, sensor_columns
from mhe.standstill import StandstillConfig
from mhe.window import Channel, WindowSpec

log = logging.getLogger(__name__)

BIAS_SIGMA_UNKNOWN_MS2 = 2e-3   # a calibration without std: a MEMS turn-on bias class figure


@dataclass(frozen=True)
class NoiseIntensities:
    """Square roots of the process-noise intensities (white-noise densities ``sqrt(q)``).

    Measured on the simulator's truth (``benchmarks/noise_intensities.py``): the truth states
    sampled at 100 Hz, the discrete process residual of each noise input reconstructed from
    them (jerk ``d a_b/dt``, angular jerk ``d alpha/dt`` minus the suspension law, the soft
    mode's residual ``a_b' + 2 z w a_b + w^2 v_b``, the road's ``d^2 angle/dt^2``), and
    ``sqrt(q) = std(residual over a lag h) * sqrt(h)`` taken at the lag (0.01 .. 5 s) and
    scenario (plain, mountain) where it is largest, with a margin of about 1.25. Measured
    (plain / mountain, worst lag): jerk x 0.31 / 0.16 (at 5 s: the driver's slow
    accelerations), y 0.017 / 0.030 at one sample, 0.13 / 0.16 at 5 s (the soft lateral
    mode about its side-slip equilibrium, with the driver's lane keeping and lane changes:
    taken at 5 s, 0.2, since at the one-sample figure, 0.04, the EKF's and the RTS pass's
    normalised errors through the 5-min outage of Table I's plain drives with the driver were
    2.7 / 2.2 e/n and the RTS's max error 44 m, at 0.2 about 1.1 / 0.9 and 15 m; without the
    driver, on the road's reference line, the RTS's 21 m became about 31 m), z (heave, about
    the vertical equilibrium of
    :mod:`models.vehicle`, at one sample) 1.19 / 1.53; angular jerk x 1.38 / 1.82,
    y 0.90 / 1.18 (road roughness, content up to ~20 Hz), z 0.012 / 0.024; suspension-law
    residual at one sample x 1.26 / 1.67, y 0.82 / 1.10; road curvature 0.0028 / 0.0085
    rad/s^2/sqrt(Hz).

    Parameters
    ----------
    jerk_x : float, m/s^3/sqrt(Hz), longitudinal jerk
    jerk_y, jerk_z : float, m/s^3/sqrt(Hz), lateral / vertical body jerk (soft nonholonomic
        mode: the residual of its damped lateral/vertical law)
    alpha_x, alpha_y : float, rad/s^3/sqrt(Hz), roll / pitch angular jerk (model error of the
        suspension law, or the random walk of the kinematic model)
    alpha_z : float, rad/s^3/sqrt(Hz), yaw angular jerk
    road : float, rad/s^2/sqrt(Hz), road bank/grade curvature
    grade : float or None, rad/s^2/sqrt(Hz), the grade's own. None: for a swarm held to a
        level road, the intensity whose stationary spread is the grade the drive's fixes see
        (:mod:`mhe.road_grade`), else ``road``
    bias_walk : float or None, m/s^2/sqrt(s), bias random walk (None: the drive's class figure,
        ``drive.json``'s ``accel.bias_walk_ms2_rts``, where it has one, else 1e-5)
    gyro_bias_walk : float or None, rad/s/sqrt(s), a gyro axis's bias random walk (None:
        :data:`GYRO_BIAS_WALK`)
    steering : float, rad/s^3/sqrt(Hz), the road model's yaw angular jerk about its driver's
        law (in place of ``alpha_z``; measured at 1 s on 300-s drives with the driver: 0.021
        plain, 0.038 mountain; without it 0.005 / 0.025)
    lateral_jerk : float, m/s^3/sqrt(Hz), the lateral yaw prior's jerk of the lateral
        acceleration (in place of ``alpha_z``; measured on the truth's ``a_lat`` at the worst
        lag, 1-2 s: 0.28 plain, 0.37 mountain with the driver; 0.15 / 0.34 without it)
    curvature : float, 1/m^2/sqrt(m), the road model's random walk of the curvature slope in
        the arclength (per metre driven; measured at 1 s: 3.2e-6 plain, 1.4e-4 mountain, the
        plain road's with a margin: at the mountain's the EKF lost the track in the outage)
    """

    jerk_x: float = 0.4
    jerk_y: float = 0.2
    jerk_z: float = 2.0
    alpha_x: float = 2.3
    alpha_y: float = 1.5
    alpha_z: float = 0.03
    road: float = 0.01
    grade: float | None = None
    bias_walk: float | None = None
    gyro_bias_walk: float | None = None
    steering: float = 0.12
    curvature: float = 1e-5
    lateral_jerk: float = 0.45

    @property
    def accel_walk(self) -> float:
        """The accelerometer bias random walk, m/s^2/sqrt(s)."""
        return 1e-5 if self.bias_walk is None else float(self.bias_walk)

    @property
    def gyro_walk(self) -> float:
        """The gyro bias random walk, rad/s/sqrt(s)."""
        return GYRO_BIAS_WALK if self.gyro_bias_walk is None else float(self.gyro_bias_walk)

    @property
    def grade_intensity(self) -> float:
        """The grade's intensity in use, rad/s^2/sqrt(Hz): ``grade``, else ``road``."""
        return self.road if self.grade is None else float(self.grade)

    def vector(self, config: VehicleConfig) -> np.ndarray:
        """``sqrt_q`` in the order of :func:`models.vehicle.noise_names`, (nw,)."""
        road = [self.road, self.grade_intensity] if config.suspension else []
        road += [self.curvature] if config.road else []
        yaw = {"road": self.steering, "lateral": self.lateral_jerk}.get(config.vehicle_model,
                                                                        self.alpha_z)
        return np.array([self.jerk_x, self.jerk_y, self.jerk_z, self.alpha_x, self.alpha_y,
                         yaw] + road + [self.accel_walk] * config.n_sensors
                        + [self.gyro_walk] * config.n_gyros, float)


GYRO_BIAS_WALK = 1e-6
"""rad/s/sqrt(s): a consumer MEMS gyro's in-run bias wanders by some 4 deg/h in 5 minutes at
this intensity (the BMI088's data sheet bias stability is 2 deg/h; the margin is for
temperature)."""


SLIP_GRADIENT = float(np.radians(0.2) / 3.0)   # rad per m/s^2: 0.2 deg at 3 m/s^2, a van
ESTIMATOR_PARAMETERS = VehicleParameters()
"""The van's parameters as the estimator uses them (the 1-Hz soft lateral/vertical mode). Its
side-slip equilibrium (``slip_gradient``) matters: without it the spring pulled ``v_by`` to zero
while a rear axle slides outwards in every turn, which put the slip angle into the yaw
(docs/defaults.md)."""


@dataclass(frozen=True)
class GpsErrorModel:
    """How the estimator models the errors of the fixes.

    A fix's error is white plus a first-order Gauss-Markov part per axis (the slowly wandering
    part of real GNSS errors); the correlated part is three more states ``gps_e, gps_n, gps_u``
    (``b' = -b / tau + w``), so that averaging many fixes does not make the estimator
    overconfident. The ``sigma_h_m`` / ``sigma_v_m`` of ``gps.csv`` are the total sigmas:
    ``correlated_fraction`` of them (as a standard deviation) is the Gauss-Markov part and
    ``sqrt(1 - fraction^2)`` the white part.

    Parameters
    ----------
    correlated_fraction : float in [0, 1), 0 switches the states off (white fixes)
    tau_s : float, s, correlation time

    The defaults match the simulator's RTK preset (1.7 of 2.0 cm horizontal, 30 s).
    """

    correlated_fraction: float = 0.85
    tau_s: float = 30.0

    def __post_init__(self):
        if not 0 <= self.correlated_fraction < 1:
            raise ValueError(f"correlated_fraction must be in [0, 1), got "
                             f"{self.correlated_fraction}")
        if not self.tau_s > 0:
            raise ValueError(f"tau_s must be positive, got {self.tau_s}")

    @property
    def enabled(self) -> bool:
        return self.correlated_fraction > 0




@functools.lru_cache(maxsize=None)
def estimator_model(config: VehicleConfig, gps_tau_s: float | None,
                    slip_gradient: float = 0.0) -> VehicleModel:
    """The vehicle model as the estimator uses it: :func:`models.vehicle.vehicle_model` with
    the Gauss-Markov GPS error states when ``gps_tau_s`` is given and the side-slip
    equilibrium of the soft lateral mode (``slip_gradient`` rad per m/s^2)."""
    return vehicle_model(replace(config, gps_error_tau_s=gps_tau_s,
                                 slip_gradient=float(slip_gradient)))


VEHICLE_MODEL_CHOICES = ("auto",) + VEHICLE_MODELS    # ProblemConfig.vehicle_model


@dataclass(frozen=True)
class ProblemConfig:
    """How the vehicle problem is set up (all documented defaults).

    Parameters
    ----------
    nonholonomic, attitude, earth_rotation : see :class:`models.vehicle.VehicleConfig`
    vehicle_model : {"auto", "kinematic", "lateral", "road"}, the yaw line
        (:class:`models.vehicle.VehicleConfig`); ``auto`` (the default) resolves to
        ``lateral`` for a swarm with weak lever arms (one IMU, sensors on a line, consumer
        sensors spread over the van: :func:`weak_lever_arms`) without aiding sensors and to
        ``kinematic`` otherwise (:func:`auto_vehicle_model`)
    node_rate_hz : float or None, nodes of the multiple shooting; None (the default): a node
        at every accelerometer time stamp (the swarm sees the angular acceleration almost
        instantly, so the model must let it vary at the sample rate)
    accel_average_hz : float or None, the node rate the accelerometer samples are averaged
        to (default 20 Hz): consecutive blocks of ``n = round(rate / accel_average_hz)``
        samples, each block's mean a measurement at a node at its mean time, with the
        sample's sigma over ``sqrt(n)`` (:func:`mhe.stages.block_means`). A node's state is
        then the block's mean motion: vibration within a block (the simulator's wheel hop,
        +-0.2 m/s^2 at 10 Hz) is averaged into it, which moves the position by micrometres,
        and the stages are ``1/n`` as many. None: a node at every sample. Not used with
        ``node_rate_hz``
    window_stages : int, stages of an MHE window (default 100: 5 s at the 20-Hz nodes)
    shift : int, stages per MHE solve (default 50)
    arrival : {"linearised", "second-order"}, how the MHE carries its arrival prior over the
        stages a window drops (:class:`mhe.filter.FilterConfig`): the Kalman update
        linearised at the window's solution (the default), or the second-order
        divided-difference filter (:mod:`mhe.second_order`). The second keeps a one-IMU
        filter's height consistent through simulated 120-s outages, but diverges on the shared
        real segment through 20-30-s windows (docs/real_recordings.md)
    noise : NoiseIntensities
    huber_k : float, Huber threshold on GPS residuals, in sigmas
    bias_k : float, bias bound in calibration sigmas
    nonholonomic_bound_ms : float, soft mode's bound on ``|v_by|``, ``|v_bz|`` (the simulator's
        plain road: RMS 0.009 / 0.031 m/s, max 0.035 / 0.14 m/s over 300 s; heave)
    accel_sigma_ms2 : float or None, per-sample accelerometer sigma of every sensor (None: each
        sensor's own noise density from its calibration, else the drive's, times sqrt(rate),
        else ACCEL_SIGMA_UNKNOWN)
    max_iter : int, IPOPT iterations per window
    parameters : VehicleParameters, default :data:`ESTIMATOR_PARAMETERS`
    gps_error : GpsErrorModel, the correlated part of the fixes' errors as states
    slip_gradient : float, rad per m/s^2, the rear axle's side slip per lateral acceleration
        (the soft lateral mode's equilibrium, :func:`_slip_noise`; 0 switches it off)
    compile : bool, build the window's stage derivatives as C (a one-off compile of some
        seconds per configuration, cached; evaluation then ~10x faster)
    level_road_bank_hz : float, Hz, the bank's reversion to a level road
        (``VehicleParameters.bank_reversion_hz``) for a swarm with weak lever arms
        (:func:`weak_lever_arms`): without them nothing but this prior tells the bank from a
        yaw rate (``g droll ~ v dwz``); 0 keeps the random walk
    level_road_grade_hz : float, Hz, the grade's reversion to a level road
        (``VehicleParameters.grade_reversion_hz``) for such a swarm: through an outage nothing
        else observes the pitch rate but ``v_bx q`` in the vertical specific force, so a speed
        error turns into a pitch error and that, through ``g theta``, into a larger speed
        error; the prior bounds the loop (``docs/real_recordings.md``), its spread the grade
        the drive's fixes see (:mod:`mhe.road_grade`); 0 keeps the random walk
    gnss_velocity : bool, use the fixes' velocities where ``gps.csv`` has them
        (:mod:`mhe.gnss_velocity`; default off: on the simulator's drives they changed the
        smoothed 30-s outage error by -10 % to +30 % with RTK fixes, and with standalone
        fixes they halved it on two of three drives and the smoother did not converge on the
        third)
    gnss_velocity_sigma_ms : float, m/s per axis, their sigma
    aiding : tuple of str, the optional aiding channels, a subset of :data:`AIDING`: ``gyro``
        (the swarm's gyro entries against the drive's ``gyro.csv``), ``odometry`` (the
        drive's CAN speed), ``wheels`` (with ``odometry``: the rear wheels' yaw rate, eq. (W)
        of :mod:`models.aiding`, through the odometer's scale and delay) and ``standstill``
        (eq. (Z) over the intervals :mod:`mhe.standstill` detects); default none (the
        gyro-free swarm)
    gyro_sigma_rads : float or None, per-sample gyro sigma (None: each axis's noise density,
        else the drive's, else :data:`mhe.aiding_channels.GYRO_NOISE_DENSITY_UNKNOWN`, times sqrt(rate), at least
        the noise the samples show above :data:`mhe.noise.HIGH_BAND_HZ`)
    odometry_sigma_ms : float, m/s, the odometer's white noise per sample (the resolution's
        quantisation is added, :func:`models.aiding.odometer_sigma`); the default 0.02 is the
        CAN speed's noise on the shared comma2k19 segment (1.6 cm/s from its second
        differences, :mod:`models.sim.odometry`)
    wheel_sigma_ms : float, m/s, a wheel speed's white noise per sample (the default 0.03 is
        the shared segment's, 2.6-3.4 cm/s)
    standstill : StandstillConfig, the detector's settings
    standstill_sigma_ms, standstill_sigma_rads : float, m/s and rad/s, eq. (Z)'s sigmas per
        pseudo-measurement (at :data:`mhe.aiding_channels.STANDSTILL_RATE_HZ`): a standing vehicle still rocks by
        millimetres per second
    axis_error_sigma : (float, float) or None, the prior sigmas of each accelerometer's scale
        error (fraction) and misalignment (rad, per tangent) as states
        (:class:`models.vehicle.VehicleConfig` ``axis_errors``), for a swarm known only by its
        nominal scales and axes: the sensor class's figures (an MPU6050, 0.01 and 1 deg); None
        (the default): the swarm's scales and axes are taken as exact. Run them on the
        nodes of :func:`axis_error_nodes`
    """

    nonholonomic: str = "soft"
    attitude: str = "suspension"
    earth_rotation: bool = True
    node_rate_hz: float | None = None
    accel_average_hz: float | None = 20.0
    window_stages: int = 100
    shift: int = 50
    arrival: str = "linearised"
    noise: NoiseIntensities = field(default_factory=NoiseIntensities)
    huber_k: float = 2.0
    bias_k: float = 4.0
    nonholonomic_bound_ms: float = 0.3
    accel_sigma_ms2: float | None = None
    max_iter: int = 50
    parameters: VehicleParameters = field(default_factory=lambda: ESTIMATOR_PARAMETERS)
    gps_error: GpsErrorModel = field(default_factory=GpsErrorModel)
    slip_gradient: float = SLIP_GRADIENT
    compile: bool = True
    level_road_bank_hz: float = 0.05
    level_road_grade_hz: float = 0.05
    gnss_velocity: bool = False
    gnss_velocity_sigma_ms: float = VELOCITY_SIGMA_MS
    aiding: tuple = ()
    gyro_sigma_rads: float | None = None
    odometry_sigma_ms: float = 0.02
    wheel_sigma_ms: float = 0.03
    standstill: StandstillConfig = field(default_factory=StandstillConfig)
    standstill_sigma_ms: float = 0.01
    standstill_sigma_rads: float = 1e-3
    vehicle_model: str = "auto"
    axis_error_sigma: tuple | None = None

    def __post_init__(self):
        aid = (self.aiding,) if isinstance(self.aiding, str) else tuple(self.aiding)
        unknown = [a for a in aid if a not in AIDING]
        if unknown:
            raise ValueError(f"aiding must be a subset of {AIDING}, got {unknown}")
        object.__setattr__(self, "aiding", tuple(a for a in AIDING if a in aid))
        if self.arrival not in ARRIVALS:
            raise ValueError(f"arrival must be one of {ARRIVALS}, got {self.arrival!r}")
        if "wheels" in self.aiding and "odometry" not in self.aiding:
            raise ValueError("aiding 'wheels' needs 'odometry' too: the wheels share the "
                             "odometer's scale state and delay")
        for name in ("wheel_sigma_ms", "standstill_sigma_ms", "standstill_sigma_rads"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.gyro_sigma_rads is not None and not self.gyro_sigma_rads > 0:
            raise ValueError(f"gyro_sigma_rads must be positive, got {self.gyro_sigma_rads}")
        if not self.gnss_velocity_sigma_ms > 0:
            raise ValueError("gnss_velocity_sigma_ms must be positive, got "
                             f"{self.gnss_velocity_sigma_ms}")
        if self.vehicle_model not in VEHICLE_MODEL_CHOICES:
            raise ValueError(f"vehicle_model must be one of {VEHICLE_MODEL_CHOICES}, "
                             f"got {self.vehicle_model!r}")
        if not self.odometry_sigma_ms > 0:
            raise ValueError(f"odometry_sigma_ms must be positive, got {self.odometry_sigma_ms}")
        if self.axis_error_sigma is not None:
            sig = tuple(float(v) for v in self.axis_error_sigma)
            if len(sig) != 2 or not all(v > 0 for v in sig):
                raise ValueError("axis_error_sigma must be None or (scale sigma, misalignment "
                                 f"sigma rad), both positive, got {self.axis_error_sigma!r}")
            object.__setattr__(self, "axis_error_sigma", sig)
        if self.node_rate_hz is not None and not self.node_rate_hz > 0:
            raise ValueError(f"node_rate_hz must be positive, got {self.node_rate_hz}")
        if self.accel_average_hz is not None and not self.accel_average_hz > 0:
            raise ValueError(f"accel_average_hz must be positive, got {self.accel_average_hz}")
        if self.window_stages < 1 or not 1 <= self.shift <= self.window_stages:
            raise ValueError(f"need 1 <= shift <= window_stages, got shift={self.shift}, "
                             f"window_stages={self.window_stages}")

    def accel_block(self, accel_rate_hz: float) -> int:
        """Accelerometer samples averaged per node (1: a node at every sample, or the
        uniform grid of ``node_rate_hz``)."""
        if self.node_rate_hz is not None or self.accel_average_hz is None:
            return 1
        return max(1, int(round(float(accel_rate_hz) / self.accel_average_hz)))


ACCEL_SIGMA_UNKNOWN = 2.5e-3    # m/s^2 per sample: ADXL355 class at 100 Hz
AXIS_ERROR_AVERAGE_HZ = 10.0    # Hz, the axis-error states' nodes (axis_error_nodes)
GRAVITY_LEVEL_MS2 = 9.81       # m/s^2, the gravity a level sensor reads (axis-error priors)
AIDING = ("gyro", "odometry", "wheels", "standstill")   # the optional aiding channels, in the
#                                                       order of their states and channels


def state_scale(model: VehicleModel) -> np.ndarray:
    """Typical magnitude of each state (the NLP's variable scaling), (nx,)."""
    typical = {"e": 10.0, "n": 10.0, "u": 1.0, "s": 10.0, "yaw": 0.1, "pitch": 0.01,
               "roll": 0.01, "vx": 1.0, "vy": 0.01, "vz": 0.01, "ax": 0.3, "ay": 0.1, "az": 0.1,
               "wx": 0.01, "wy": 0.01, "wz": 0.05, "alx": 0.1, "aly": 0.1, "alz": 0.05,
               "road_roll": 0.01, "road_pitch": 0.01, "road_roll_rate": 0.01,
               "road_pitch_rate": 0.01, "gps_e": 0.01, "gps_n": 0.01, "gps_u": 0.01,
               "odo_scale": 0.01, "road_yaw": 0.1, "kappa": 1e-3, "dkappa": 1e-5, "d": 0.3,
               "bank_gain": 1.0, "heave": 0.01}
    axis = {"ks": 0.01, "ma": 0.01, "mb": 0.01}     # scale errors, misalignments (rad)
    return np.array([typical.get(n, axis.get(n[:2], 1e-3) if n[2:].isdigit() else 1e-3)
                     for n in model.state_names])


@functools.lru_cache(maxsize=None)
def _channel_functions(config: VehicleConfig, gps_tau_s: float | None = None,
                       slip: float = 0.0):
    model = estimator_model(config, gps_tau_s, slip)
    s = config.n_sensors
    x = ca.SX.sym("x", model.nx)
    # c = [origin; positions; axes; scales], with axis errors also the axes' tangents
    c = ca.SX.sym("c", 3 + (13 if config.axis_errors else 7) * s)
    origin = c[:3]
    positions = ca.reshape(c[3:3 + 3 * s], 3, s)
    axes = ca.reshape(c[3 + 3 * s:3 + 6 * s], 3, s)
    scale = c[3 + 6 * s:3 + 7 * s]
    tangents = ([ca.reshape(c[3 + 7 * s:3 + 10 * s], 3, s),
                 ca.reshape(c[3 + 10 * s:3 + 13 * s], 3, s)] if config.axis_errors else [])
    accel = ca.Function("swarm_channel", [x, c],
                        [model.accel(x, origin, positions, axes, scale, *tangents)])
    # the fix at tau after the node: the noise-free step there (against the simulator's true
    # motion within 2 mm over a 50-ms stage, a tenth of an RTK fix's sigma; the held noise
    # would enter every fix's rows); c = [theta; antenna_b]
    cg, tau = ca.SX.sym("c", len(VehicleParameters.names()) + 3), ca.SX.sym("tau")
    x_tau = model.step(x, ca.SX.zeros(model.nw), tau, cg[:-3])
    gps = ca.Function("gps_channel", [x, cg, tau], [model.gps(x_tau, cg[-3:])])
    nh = model.nonholonomic(x)
    hard = ca.Function("nonholonomic_hard", [x], [nh[0]])       # v_by - v_eq
    soft = ca.Function("nonholonomic_soft", [x], [nh[:2]])
    return accel, gps, hard, soft


@functools.lru_cache(maxsize=None)
def _aiding_channel_functions(config: VehicleConfig, gps_tau_s: float | None = None,
                              slip: float = 0.0):
    """The gyro ``(x, c, tau) -> w[G]`` (``c = [origin; axes (3G, column-major); scales
    (G)]``) and odometer ``(x, c[0], tau) -> v`` channel functions (None without them)."""
    model = estimator_model(config, gps_tau_s, slip)
    x, tau = ca.SX.sym("x", model.nx), ca.SX.sym("tau")
    gyro = odo = None
    if config.n_gyros:
        g = config.n_gyros
        c = ca.SX.sym("c", 3 + 4 * g)
        w = model.gyro(x, c[:3], ca.reshape(c[3:3 + 3 * g], 3, g), c[3 + 3 * g:], tau)
        gyro = ca.Function("gyro_channel", [x, c, tau], [w])
    if config.odometer:
        c = ca.SX.sym("c", 0)
        odo = ca.Function("odometer_channel", [x, c, tau], [model.odometer(x, tau)])
    return gyro, odo


@functools.lru_cache(maxsize=None)
def _state_channel_functions(config: VehicleConfig, gps_tau_s: float | None = None,
                             slip: float = 0.0):
    """The wheels' ``(x, c[0], tau) -> wz`` (None without the odometer state) and the
    standstill's ``(x, c[0], tau) -> (v_b, omega_b)`` channel functions, eqs. (W), (Z)."""
    model = estimator_model(config, gps_tau_s, slip)
    fns = state_aiding_functions(model.state_names)
    x, c, tau = ca.SX.sym("x", model.nx), ca.SX.sym("c", 0), ca.SX.sym("tau")
    out = {k: ca.Function(f"{k}_channel", [x, c, tau], [fns[k](x, tau)])
           for k in ("wheels", "standstill") if k in fns}
    return out.get("wheels"), out["standstill"]


@dataclass(frozen=True)
class VehicleProblem:
    """A configured vehicle problem for one swarm (sensors in the order of ``sensor_ids``).

    Build with :func:`vehicle_problem`; :meth:`spec` gives the window spec of ``n`` stages,
    :meth:`bundle` the stage data of a drive.
    """

    config: ProblemConfig
    vehicle: VehicleConfig
    model: VehicleModel
    sensor_ids: tuple
    positions: np.ndarray       # (S, 3) m
    axes: np.ndarray            # (S, 3)
    scales: np.ndarray          # (S,)
    bias_cal: np.ndarray        # (S,) m/s^2
    bias_sigma: np.ndarray      # (S,) m/s^2
    accel_slots: int
    gps_slots: int
    noise_floor: np.ndarray = field(default_factory=lambda: np.zeros(0))   # (S,) m/s^2
    noise_density: np.ndarray | None = None  # (S,) m/s^2/sqrt(Hz), each sensor's own (nan:
    #                                          unknown, the drive's class is used)
    gyro: GyroAiding | None = None
    odometer: OdometerAiding | None = None
    accel_block: int = 1        # accelerometer samples averaged per node
    gnss_velocity: bool = False  # the fixes' velocities are a channel (the last)
    wheels: WheelAiding | None = None
    standstill: StandstillAiding | None = None

    @property
    def gps_tau_s(self) -> float | None:
        """The GPS error states' correlation time, None without them."""
        ge = self.config.gps_error
        return float(ge.tau_s) if ge.enabled else None

    def gravity_loadings(self) -> np.ndarray:
        """``(S, 3)``: how much of gravity each sensor's scale error and two misalignments put
        into its reading at a level attitude, m/s^2 per unit error, ``s g (a_u, t_a,u,
        t_b,u)`` (``u`` the body's up axis): what a bias fitted with the nominal scales and
        axes has absorbed (eq. (E)); zeros without axis-error states."""
        if not self.vehicle.axis_errors:
            return np.zeros((len(self.sensor_ids), 3))
        t_a, t_b = self.tangents()
        up = np.column_stack([self.axes[:, 2], t_a[:, 2], t_b[:, 2]])
        return GRAVITY_LEVEL_MS2 * self.scales[:, None] * up

    def bias_prior_sigma(self) -> np.ndarray:
        """``(S,)`` m/s^2, each bias's prior sigma: the calibration's, widened with axis-error
        states by what its bias holds of them (:meth:`gravity_loadings`, at the class sigmas
        :attr:`ProblemConfig.axis_error_sigma`)."""
        if not self.vehicle.axis_errors:
            return self.bias_sigma
        scale_sigma, tilt_sigma = self.config.axis_error_sigma
        load = self.gravity_loadings() * np.array([scale_sigma, tilt_sigma, tilt_sigma])
        return np.sqrt(self.bias_sigma ** 2 + np.sum(load ** 2, axis=1))

    def tangents(self) -> tuple:
        """The nominal axes' tangents ``(t_a, t_b)`` (S, 3) the misalignment states tilt them
        along (:func:`models.swarm.axis_tangents`); empty without axis-error states."""
        return axis_tangents(self.axes) if self.vehicle.axis_errors else ()

    @property
    def key(self) -> tuple:
        """What determines the structure of every built function of this problem."""
        aiding = tuple(a.slots for a in (self.gyro, self.odometer) if a is not None)
        aiding += tuple((k, a.slots) for k, a in (("wheels", self.wheels),
                                                  ("standstill", self.standstill)) if a)
        return (self.vehicle, self.gps_tau_s, self.config.slip_gradient, self.accel_slots,
                self.gps_slots) + ((aiding,) if aiding else ()) + (
                    ("gnss_velocity",) if self.gnss_velocity else ())

    def channels(self) -> tuple:
        """The measurement channels, in the order of the bundle's data: the swarm, GPS, the
        aiding channels asked for, the GNSS velocity where the fixes have it."""
        out = self._channels()
        if self.gnss_velocity:
            out += (Channel("gnss_velocity", velocity_channel(self.model.state_names),
                            self.gps_slots, robust=True, own_offset=True),)
        return out

    def _channels(self) -> tuple:
        accel, gps, _, _ = _channel_functions(self.vehicle, self.gps_tau_s,
                                              self.config.slip_gradient)
        out = (Channel("swarm", accel, self.accel_slots, robust=False),
               Channel("gps", gps, self.gps_slots, robust=True, own_offset=True))
        if self.gyro is None and self.odometer is None and self.standstill is None:
            return out
        gyro, odo = _aiding_channel_functions(self.vehicle, self.gps_tau_s,
                                              self.config.slip_gradient)
        if self.gyro is not None:
            out += (Channel("gyro", gyro, self.gyro.slots, own_offset=True),)
        if self.odometer is not None:
            out += (Channel("odometry", odo, self.odometer.slots, own_offset=True),)
        if self.wheels is not None or self.standstill is not None:
            wheels, still = _state_channel_functions(self.vehicle, self.gps_tau_s,
                                                     self.config.slip_gradient)
            if self.wheels is not None:
                out += (Channel("wheels", wheels, self.wheels.slots, own_offset=True),)
            if self.standstill is not None:
                out += (Channel("standstill", still, self.standstill.slots, own_offset=True),)
        return out

    def antenna_at(self, x_nodes: np.ndarray, tau: np.ndarray, antenna_b) -> np.ndarray:
        """The GPS channel's antenna positions (n, 3) m: ``tau`` (n,) s after nodes ``x_nodes``
        (n, nx), as the estimator models a fix there (the noise-free step)."""
        gps = self.channels()[1].fn
        n = len(tau)
        c = np.concatenate([self.config.parameters.vector(), np.asarray(antenna_b, float)])
        return np.array(gps.map(n)(np.asarray(x_nodes, float).T, np.tile(c[:, None], (1, n)),
                                   np.asarray(tau, float)[None, :])).T

    def spec(self, n_stages: int, n_report: int | None = None, max_iter: int | None = None,
             name: str = "mhe_window", compile_: bool | None = None, expand: bool = False,
             with_covariance: bool = False) -> WindowSpec:
        """The window spec of ``n_stages``: by default the structured NLP (``map`` over the
        stage Functions, compiled to C, no expansion; :mod:`mhe.window`) without the KKT
        covariance in the step (the driver takes the covariances from the Kalman pass about
        the solution, :mod:`mhe.filter`)."""
        _, _, hard, soft = _channel_functions(self.vehicle, self.gps_tau_s,
                                              self.config.slip_gradient)
        is_hard = self.vehicle.nonholonomic == "hard"
        return WindowSpec(self.model.step, self.channels(), n_stages,
                          tuple(state_scale(self.model)), hard if is_hard else soft, is_hard,
                          n_report=1 if n_report is None else n_report,
                          max_iter=self.config.max_iter if max_iter is None else max_iter,
                          tol=1e-6,
                          compile=self.config.compile if compile_ is None else compile_,
                          expand=expand,
                          with_covariance=with_covariance, name=name)

    def node_grid(self, drive: Drive, gps_t: np.ndarray) -> np.ndarray:
        """Node times (K+1,) s: see :func:`node_grid`."""
        return node_grid(drive, gps_t, self.config.node_rate_hz, self.accel_block)

    def accel_sigma(self, drive: Drive) -> np.ndarray:
        """Per-sample sigma (S,) m/s^2 of each sensor (:func:`accel_sigma`)."""
        own = (np.full(len(self.sensor_ids), np.nan) if self.noise_density is None
               else self.noise_density)
        return accel_sigma(drive, own, self.config)

    def gps_error_sigma(self, drive: Drive) -> np.ndarray:
        """Standard deviations (3,) m of the Gauss-Markov GPS error states (empty without)."""
        if self.gps_tau_s is None:
            return np.zeros(0)
        f = self.config.gps_error.correlated_fraction
        h, v = float(np.median(drive.gps.sigma_h)), float(np.median(drive.gps.sigma_v))
        return f * np.array([h, h, v])

    def gps_noise(self, drive: Drive) -> np.ndarray:
        """``sqrt(q)`` of the GPS error states' driving noise, ``sigma sqrt(2 / tau)`` (3,)."""
        sig = self.gps_error_sigma(drive)
        return sig * np.sqrt(2.0 / self.gps_tau_s) if sig.size else sig

    def bundle(self, drive: Drive, gps_keep: np.ndarray | None = None,
               t_nodes: np.ndarray | None = None) -> Bundle:
        """Stage data of a drive. ``gps_keep`` (M,) bool selects the fixes used (outages)."""
        accel = sensor_columns(drive, self.sensor_ids)
        sig = self.accel_sigma(drive)
        if self.noise_floor.size:       # the vibration a real drive shows (mhe.noise)
            sig = np.maximum(sig, self.noise_floor)[None, :]
        gps = drive.gps
        keep = np.ones(len(gps), bool) if gps_keep is None else np.asarray(gps_keep, bool)
        t_nodes = self.node_grid(drive, gps.t) if t_nodes is None else t_nodes
        a_samples = block_means(ChannelSamples(drive.accel_t, accel,
                                               np.broadcast_to(1.0 / sig, accel.shape).copy()),
                                self.accel_block)
        white = np.sqrt(1 - self.config.gps_error.correlated_fraction ** 2)
        sw = np.column_stack([1 / gps.sigma_h, 1 / gps.sigma_h, 1 / gps.sigma_v]) / white
        g_samples = ChannelSamples(gps.t[keep], gps.p_n[keep], sw[keep])
        d_a, n_a = place(t_nodes, a_samples, self.accel_slots)
        d_g, n_g = place(t_nodes, g_samples, self.gps_slots)
        origin = np.array([np.radians(drive.origin_deg[0]), np.radians(drive.origin_deg[1]),
                           drive.origin_deg[2]])
        cpar = np.concatenate([origin, self.positions.T.ravel(order="F"),
                               self.axes.T.ravel(order="F"), self.scales,
                               *(t.T.ravel(order="F") for t in self.tangents()),
                               self.config.parameters.vector(),
                               np.asarray(drive.antenna_b, float)])
        cfg, model = self.config, self.model
        sqrt_q = np.concatenate([cfg.noise.vector(self.vehicle), self.gps_noise(drive)])
        x_lb = np.full(model.nx, -np.inf)
        x_ub = np.full(model.nx, np.inf)
        span = t_nodes[-1] - t_nodes[0]
        b_idx = model.index(*names.bias_names(self.vehicle.n_sensors))
        walk = cfg.noise.accel_walk if self.vehicle.n_sensors else 0.0
        half = cfg.bias_k * np.sqrt(self.bias_prior_sigma() ** 2 + walk ** 2 * span) \
            if self.vehicle.n_sensors else np.zeros(0)
        x_lb[b_idx] = self.bias_cal - half
        x_ub[b_idx] = self.bias_cal + half
        if self.vehicle.nonholonomic == "hard":
            c_lb = c_ub = np.zeros(1)
        else:
            c_ub = np.full(2, cfg.nonholonomic_bound_ms)
            c_lb = -c_ub
        data, counts = [d_a, d_g], [n_a, n_g]
        if self.gyro is not None or self.odometer is not None or self.standstill is not None:
            cpar = self._aiding_stages(drive, t_nodes, origin, span, data, counts, cpar, x_lb,
                                       x_ub)
        if self.gnss_velocity:
            d_v, n_v = place(t_nodes, velocity_samples(gps, keep, cfg.gnss_velocity_sigma_ms),
                             self.gps_slots)
            data.append(d_v)
            counts.append(n_v)
            cpar = np.concatenate([cpar, np.asarray(drive.antenna_b, float)])
        return Bundle(t_nodes, np.vstack(data), np.vstack(counts), cpar,
                      cfg.parameters.vector(), sqrt_q, cfg.huber_k, x_lb, x_ub, c_lb, c_ub)

    def _aiding_stages(self, drive: Drive, t_nodes, origin, span, data, counts, cpar, x_lb,
                       x_ub) -> np.ndarray:
        """Append the aiding channels' stage data and counts (in place), set their states'
        bounds (``|x - x_cal| <= bias_k sqrt(sigma_cal^2 + q T)``, in place) and return the
        channel constants with theirs appended."""
        k, model = self.config.bias_k, self.model
        if self.gyro is not None:
            gy = self.gyro
            cols = [drive.gyro.sensor_ids.index(i) for i in gy.ids]
            rate = np.asarray(drive.gyro.rate, float)[:, cols]
            samples = ChannelSamples(drive.gyro.t, rate, np.tile(1.0 / gy.sigma,
                                                                 (len(rate), 1)))
            d, n = place(t_nodes, samples, gy.slots)
            data.append(d)
            counts.append(n)
            cpar = np.concatenate([cpar, origin, gy.axes.T.ravel(order="F"), gy.scales])
            idx = model.index(*names.gyro_bias_names(len(gy.ids)))
            half = k * np.sqrt(gy.bias_sigma ** 2 + self.config.noise.gyro_walk ** 2 * span)
            x_lb[idx], x_ub[idx] = gy.bias_cal - half, gy.bias_cal + half
        if self.odometer is not None:
            od = self.odometer
            speed = np.asarray(drive.odometry.speed, float)
            samples = ChannelSamples(odometer_times(drive.odometry.t, od.delay_s), speed,
                                     1.0 / odometer_sigmas(drive.odometry, od.sigma))
            d, n = place(t_nodes, samples, od.slots)
            data.append(d)
            counts.append(n)
            i = model.index(names.ODOMETER_STATE[0])[0]
            x_lb[i], x_ub[i] = od.scale_cal - k * od.scale_sigma, od.scale_cal + k * od.scale_sigma
        if self.wheels is not None:
            samples = wheel_samples(drive.odometry, self.odometer.delay_s, self.wheels)
            d, n = place(t_nodes, samples, self.wheels.slots)
            data.append(d)
            counts.append(n)
        if self.standstill is not None:
            st = self.standstill
            samples = ChannelSamples(st.t, np.zeros((st.t.size, 6)),
                                     np.tile(1.0 / st.sigma, (st.t.size, 1)))
            d, n = place(t_nodes, samples, st.slots)
            data.append(d)
            counts.append(n)
        return cpar


def node_grid(drive: Drive, gps_t: np.ndarray, rate_hz: float | None, block: int = 1
              ) -> np.ndarray:
    """Node times (K+1,) s over the span covered by the accelerometers, from the first GPS fix
    (the initialisation needs one) or the first sample.

    ``rate_hz=None``: the accelerometer time stamps themselves, or with ``block > 1`` the mean
    times of consecutive blocks of that many stamps (:func:`mhe.stages.block_means`; every
    sample or block mean then sits at its stage's start, ``tau = 0``; non-uniform stamps give
    non-uniform stages). Otherwise a uniform grid at ``rate_hz``.
    """
    t0 = max(drive.accel_t[0], gps_t[0]) if gps_t.size else drive.accel_t[0]
    if rate_hz is None:
        t = np.asarray(drive.accel_t, float)
        if block > 1:
            t = t[:(t.size // block) * block].reshape(-1, block).mean(axis=1)
        t = t[t >= t0 - 1e-9]
        t = t[np.concatenate([[True], np.diff(t) > 1e-9])]
        if t.size < 2:
            raise ValueError("the drive is shorter than one node interval")
        # one node after the last sample, so that it too starts a stage of its own
        return np.append(t, t[-1] + np.median(np.diff(t)))
    h = 1.0 / rate_hz
    k = int(np.floor((drive.accel_t[-1] - t0) / h + 1e-9))
    if k < 1:
        raise ValueError("the drive is shorter than one node interval")
    return t0 + h * np.arange(k + 1)


def check_swarm(drive: Drive, swarm: Swarm) -> Swarm:
    """The usable accelerometers of ``swarm``; ValueError naming the ids when they do not
    match the drive's columns."""
    swarm = swarm.of_kind("accel")
    missing = [s.id for s in swarm.sensors if s.id not in drive.sensor_ids]
    if missing:
        raise ValueError(f"swarm sensors {missing} are not columns of the drive's accel.csv "
                         f"(it has {list(drive.sensor_ids)})")
    usable = swarm.usable()
    if not usable.sensors:
        raise ValueError("every sensor of the swarm is rejected; nothing to reconstruct with")
    return usable


WEAK_LEVER_ARMS_RADS2 = 2e-3   # rad/s^2/sqrt(Hz): above it a swarm's lever arms count as weak


def lever_arm_sigma(positions: np.ndarray, axes: np.ndarray, density: np.ndarray) -> float:
    """The noise density (rad/s^2/sqrt(Hz)) of the worst-observed angular acceleration that
    the swarm's readings give through their lever arms, the common acceleration estimated
    alongside: eq. (7) to first order, ``f_i = s_i . a + (r_i x s_i) . alpha``, weighted by
    each sensor's white-noise density (S,) m/s^2/sqrt(Hz). ``inf`` where the lever arms leave
    an axis unobserved (one IMU, sensors on a line, fewer than six axes)."""
    r = np.asarray(positions, float).reshape(-1, 3)
    s = np.asarray(axes, float).reshape(-1, 3)
    h = np.hstack([s, np.cross(r, s)]) / np.asarray(density, float).reshape(-1, 1)
    info = h.T @ h
    if np.linalg.matrix_rank(info, tol=1e-9 * max(np.trace(info), 1e-300)) < 6:
        return float("inf")
    return float(np.sqrt(np.max(np.diag(np.linalg.inv(info))[3:])))


def weak_lever_arms(positions: np.ndarray, axes: np.ndarray, density: np.ndarray) -> bool:
    """Whether a swarm's lever arms see its angular acceleration too weakly for the yaw's and
    the road's random walks (:func:`lever_arm_sigma` above :data:`WEAK_LEVER_ARMS_RADS2`):
    one IMU, two triads, six or twelve consumer (MPU6050-class) axes spread over a van; not
    twelve ADXL355 (about 2.5e-4), whose figures are better with the random walks
    (docs/real_recordings.md)."""
    return lever_arm_sigma(positions, axes, density) > WEAK_LEVER_ARMS_RADS2


def auto_vehicle_model(weak: bool, aiding=()) -> str:
    """The yaw line ``vehicle_model="auto"`` takes: ``lateral`` for a swarm with weak lever
    arms (:func:`weak_lever_arms`: no yaw rate through them, so the lateral reading
    ``v_x w_z`` carries the heading, and the lateral acceleration's random walk keeps a speed
    error out of it) when no aiding sensor is asked for, else ``kinematic``."""
    return "lateral" if weak and not tuple(aiding) else "kinematic"


def accel_sigma(drive: Drive, density: np.ndarray, config: ProblemConfig) -> np.ndarray:
    """Per-sample sigma (S,) m/s^2 of each sensor: the config's, else the sensor's own noise
    density ``density`` (S,) m/s^2/sqrt(Hz) from its calibration (nan: none), else the
    drive's, times ``sqrt(rate)``, else :data:`ACCEL_SIGMA_UNKNOWN`."""
    density = np.asarray(density, float)
    if config.accel_sigma_ms2 is not None:
        return np.full(density.shape, float(config.accel_sigma_ms2))
    root = np.sqrt(drive.accel_rate_hz)
    fallback = (float(drive.noise_density_ms2_rthz) * root if drive.noise_density_ms2_rthz
                else ACCEL_SIGMA_UNKNOWN)
    return np.where(np.isfinite(density), density * root, fallback)


def _level_road_grade_noise(drive: Drive, config: ProblemConfig, keep) -> ProblemConfig:
    """``config`` with ``noise.grade`` from the kept fixes' grade (:mod:`mhe.road_grade`)
    where the grade reverts to a level road and the intensity is not set; never above
    ``noise.road``, the loosest intensity at which the one-IMU smoother still converges on
    the simulator's mountain road (docs/real_recordings.md)."""
    hz = config.parameters.grade_reversion_hz
    if config.noise.grade is not None or not hz or drive.gps is None:
        return config
    fixes = drive.gps if keep is None else drive.gps.slice(np.asarray(keep, bool))
    sigma = grade_sigma(fixes)
    if sigma is None:
        return config
    grade = min(float(config.noise.road), grade_noise(sigma, hz))
    log.info("level-road grade: %.1f mrad stationary sigma from the fixes' climb, intensity "
             "%.2g rad/s^2/sqrt(Hz)", 1e3 * sigma, grade)
    return replace(config, noise=replace(config.noise, grade=grade))


def vehicle_problem(drive: Drive, swarm: Swarm, config: ProblemConfig = ProblemConfig(),
                    keep: np.ndarray | None = None) -> VehicleProblem:
    """Set up the vehicle problem of a drive with a calibrated swarm (rejected sensors left
    out). The slots per stage are sized from the drive's sampling; ``vehicle_model="auto"``
    is resolved (:func:`auto_vehicle_model`); a swarm with weak lever arms
    (:func:`weak_lever_arms`) gets the level-road bank and grade priors
    (:attr:`ProblemConfig.level_road_bank_hz`, ``level_road_grade_hz``), the grade's spread
    from the fixes ``keep`` (bool, one per fix; default all) selects (:mod:`mhe.road_grade`,
    unless ``config.noise.grade`` is set); the aiding channels asked for
    (:attr:`ProblemConfig.aiding`) join with their states."""
    usable = check_swarm(drive, swarm)
    density = np.array([np.nan if s.noise_density is None else s.noise_density
                        for s in usable.sensors], float)
    weak = weak_lever_arms(usable.positions(), usable.axes(),      # the sigmas as densities
                           accel_sigma(drive, density, config) / np.sqrt(drive.accel_rate_hz))
    if config.vehicle_model == "auto":
        config = replace(config, vehicle_model=auto_vehicle_model(weak, config.aiding))
    if config.noise.bias_walk is None and drive.bias_walk_ms2_rts:     # the sensors' class
        config = replace(config, noise=replace(config.noise,
                                               bias_walk=float(drive.bias_walk_ms2_rts)))
    if weak:
        par = config.parameters
        config = replace(config, parameters=replace(
            par, bank_reversion_hz=float(par.bank_reversion_hz or config.level_road_bank_hz),
            grade_reversion_hz=float(par.grade_reversion_hz or config.level_road_grade_hz)))
        config = _level_road_grade_noise(drive, config, keep)
    if drive.gps is None or len(drive.gps) == 0:
        raise ValueError("the drive has no GPS fixes; reconstruction needs gps.csv")
    block = config.accel_block(drive.accel_rate_hz)
    t_grid = node_grid(drive, drive.gps.t, config.node_rate_hz, block)
    gyro = gyro_aiding(drive, swarm, config, t_grid) if "gyro" in config.aiding else None
    odometer = (odometer_aiding(drive, swarm, config, t_grid) if "odometry" in config.aiding
                else None)
    vc = VehicleConfig(len(usable.sensors), config.nonholonomic, config.attitude,
                       config.earth_rotation, n_gyros=0 if gyro is None else len(gyro.ids),
                       odometer=odometer is not None, vehicle_model=config.vehicle_model,
                       axis_errors=config.axis_error_sigma is not None)
    model = estimator_model(vc, float(config.gps_error.tau_s) if config.gps_error.enabled
                            else None, float(config.slip_gradient))
    sig = []
    for s in usable.sensors:
        std = (s.std or {}).get("bias_ms2")
        sig.append(float(std) if std is not None else BIAS_SIGMA_UNKNOWN_MS2)
    nz = config.noise
    floor = excess_noise_sigma(sensor_columns(drive, usable.ids), drive.accel_rate_hz,
                               usable.positions(), usable.axes(),
                               [nz.jerk_x, nz.jerk_y, nz.jerk_z],
                               [nz.alpha_x, nz.alpha_y, nz.alpha_z])
    if floor.any():
        log.info("accelerometer noise beyond the model's motion (vibration): %s m/s^2",
                 np.array2string(floor, precision=3))
    wheels = wheel_aiding(drive, config, t_grid) if "wheels" in config.aiding else None
    problem = VehicleProblem(config, vc, model, tuple(usable.ids), usable.positions(),
                             usable.axes(), usable.scales(), usable.biases(), np.array(sig),
                             count_slots(t_grid, t_grid[:-1] if block > 1 else drive.accel_t),
                             count_slots(t_grid, drive.gps.t), noise_floor=floor,
                             noise_density=density, gyro=gyro, odometer=odometer,
                             wheels=wheels, accel_block=block,
                             gnss_velocity=config.gnss_velocity and drive.gps.v_n is not None)
    if "standstill" in config.aiding:
        problem = replace(problem, standstill=standstill_aiding(drive, problem, t_grid))
    return problem


def axis_error_nodes(config: ProblemConfig) -> ProblemConfig:
    """``config`` on the node grid the axis-error states need: the accelerometer samples
    averaged to :data:`AXIS_ERROR_AVERAGE_HZ`, the MHE window and shift kept as long in
    seconds.

    A scale state multiplies its sensor's whole reading, so the part of the reading the
    model's states follow only in part, the body's vibration on the road, is fitted by a
    scale above the true one (errors in the variables). A 0.1-s block holds one period of the
    wheel hop (about 10 Hz) and averages it out: on two exact triads of the MPU6050 class, the
    Kalman filter about the truth puts the vertical scales at +4.7 % (7.4 sigma) on 20-Hz
    nodes and +1.1 % (1.9 sigma) on 10-Hz ones (``benchmarks/axis_error_bias.py``). The RK4
    step of the 0.05-s suspension lag is stable to 0.14 s, so 10 Hz is as low as the model
    goes. ``config`` unchanged without axis-error states, with ``node_rate_hz`` set or with a
    node at every sample.
    """
    if (config.axis_error_sigma is None or config.node_rate_hz is not None
            or config.accel_average_hz is None):
        return config
    f = AXIS_ERROR_AVERAGE_HZ / config.accel_average_hz
    window = max(1, int(round(config.window_stages * f)))
    return replace(config, accel_average_hz=AXIS_ERROR_AVERAGE_HZ, window_stages=window,
                   shift=min(window, max(1, int(round(config.shift * f)))))


def with_config(problem: VehicleProblem, **changes) -> VehicleProblem:
    """A copy with some :class:`ProblemConfig` fields changed (same sensors and slots)."""
    return replace(problem, config=replace(problem.config, **changes))
