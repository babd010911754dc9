"""Simulate a drive: the truth motion, the swarm's readings, GPS fixes and the reference.

:func:`simulate_motion` builds the continuous truth (:class:`~models.sim.motion.TruthMotion`) of
a scenario; :func:`simulate` samples it into a :class:`~models.records.Drive`:

* ``accel`` at ``accel_rate_hz``, time stamps ``k / rate``: eq. (7) through
  :func:`models.swarm.motion_terms_np` and :func:`models.swarm.readings_np` with each sensor's
  true position, misaligned axis, scale and turn-on bias, evaluated at the sample's own jittered
  instant, then bias random walk, white noise, saturation and quantisation
  (:mod:`models.sim.sensors`). The jittered instants ``t_k + d`` (``|d|`` of tens of
  microseconds) are reached by the second-order Taylor expansion of the noise-free reading
  through a cubic spline in time of the readings at the time stamps. That avoids evaluating
  eq. (7) once per sensor and sample; its error is that of the spline's derivative at the
  sample rate, a few per cent of the jitter's own effect (3e-5 m/s^2 at 100 us of jitter over
  the speed bumps of the calibration track, a thousandth of an MPU-6050's white noise).
* ``gyro`` (optional) at ``gyro_rate_hz``: the inertial rate along each gyro's misaligned
  axis with scale, turn-on bias, bias random walk, white noise, range and LSB
  (:mod:`models.sim.gyros`); ``odometry`` (optional): the CAN speed (:mod:`models.sim.odometry`).
* ``gps`` at ``gps_rate_hz``: antenna position with the preset's errors, no rows in outages.
* ``reference`` (the tactical GPS/INS) at its own rate, ``truth`` exact at the accelerometer
  time stamps (``f_b`` is eq. (7)'s ``f_O``: gravity where the vehicle is and the Coriolis term),
  ``swarm_truth`` the true sensor parameters with the *turn-on* bias (the bias at ``t = 0``;
  with bias instability it then drifts as a random walk), then the gyros' (``kind="gyro"``)
  and the odometer's scale and delay (``swarm_truth.odometry``).

The driver (:mod:`models.sim.driver`: lane keeping, lane changes) is on by default on the
``plain`` and ``mountain`` roads; ``driver=False`` drives the road's reference line as before.

Random streams: one seed feeds independent streams (``numpy.random.SeedSequence.spawn``, in
the order of :data:`STREAMS`; a new stream is appended, so the earlier ones keep their draws)
for the road, the placement, the sensor errors, the accelerometer noise, the timing jitter,
GPS, the reference, the driver, the gyros' placement, errors and noise, and the odometer. So
changing e.g. the number of sensors leaves the road and the GPS errors alone, and the driver,
the gyros and the odometer leave every other stream's draws as they were.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import CubicSpline

from models import swarm as swarm_model
from models.records import Drive, GpsFixes, GyroSamples, NavTrack, SensorCalibration, Swarm
from models.sim import gps as gps_sim
from models.sim import gyros as gyro_sim
from models.sim import placement as placement_sim
from models.sim import recorded as recorded_sim
from models.sim import scenarios
from models.sim.driver import Driver
from models.sim.gyros import GyroSpec
from models.sim.motion import TruthMotion
from models.sim.odometry import OdometrySpec, simulate_odometry
from models.sim.profile import DrivingLimits
from models.sim.reference import REFERENCE_PRESETS, ReferenceSpec, reference_track
from models.sim.sensors import (ACCEL_PRESETS, AccelSpec, add_errors, add_noise,
                                draw_axis_errors, draw_errors)
from models.sim.gps import GPS_PRESETS, GpsSpec
from models.sim.suspension import VanParameters

log = logging.getLogger(__name__)

STREAMS = ("road", "placement", "errors", "noise", "jitter", "gps", "reference", "driver",
           "gyro_placement", "gyro_errors", "gyro_noise", "odometry", "gps_velocity")
EDGE_S = 1.0          # s of truth grid beyond [0, duration]
DRIVER_SCENARIOS = ("plain", "mountain")      # the driver is on by default on these roads


def _wrap(angle):
    return (angle + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True, eq=False)
class SimConfig:
    """What to simulate.

    Parameters
    ----------
    scenario : {"plain", "mountain", "calibration", "recorded"}
    duration_s : float, s, > 0 (for ``recorded``: at most the track's span; longer is cut to it)
    n_sensors : int, >= 1 (ignored when ``placement`` is given)
    accel : str or AccelSpec, a key of :data:`~models.sim.sensors.ACCEL_PRESETS` or a spec
    gps : str or GpsSpec, a key of :data:`~models.sim.gps.GPS_PRESETS`, or None for no GPS
    gps_velocity : bool, the fixes also carry the antenna's velocity (Doppler: white noise of
        the spec's ``velocity_sigma_ms`` per axis; the ``ve_ms, vn_ms, vu_ms`` columns)
    outages : tuple of (start_s, length_s), windows without GPS fixes
    outage_period_s : float or None, repeat each window every period
    seed : int
    accel_rate_hz, gps_rate_hz : float, Hz
    reference : str, ReferenceSpec or None, the GPS/INS (``"tactical"``)
    earth_rotation : bool, Coriolis and Earth-rate terms in the specific force
    placement : Swarm, str or None; None places ``n_sensors`` at random (seeded), a Swarm gives
        the nominal positions and axes of its accelerometers (the misalignment is then
        applied), a name a named placement (``"triad"``, ``"triads:N"``,
        :mod:`models.sim.placement`)
    same_sensors : bool, with a Swarm ``placement`` (and a Swarm ``gyro``): its positions, axes,
        turn-on biases and scales are the true ones (the same physical sensors on another
        drive, e.g. a calibration drive's ``swarm_truth``); no new misalignment, bias or scale
        error is drawn
    driver : bool, Driver or None; None: on for ``plain`` and ``mountain``
        (:data:`DRIVER_SCENARIOS`), off elsewhere; False: along the road's reference line
    gyro : str, int, Swarm or None, gyro axes (:func:`models.sim.placement.gyro_placement`):
        letters of the body axes at the IMU point (``"z"``, ``"xyz"``), a count (random), or
        the gyro entries of a Swarm; None: no gyros
    gyro_class : str or GyroSpec, a class (``consumer``, ``industrial``, ``tactical``) or part
        of :mod:`models.sim.gyros`
    gyro_rate_hz : float or None, Hz; None: ``accel_rate_hz``
    odometry : bool, OdometrySpec or None, the CAN speed (True: the default spec)
    recorded : NavTrack or (NavTrack, origin_deg), for ``recorded``
    origin_deg : (lat_deg, lon_deg, alt_m), the ENU origin (a recorded track's origin wins)
    antenna_b : (3,) m, GPS antenna in body FLU from ``O_B``
    van : VanParameters;  driving : DrivingLimits
    """

    scenario: str = "plain"
    duration_s: float = 600.0
    n_sensors: int = 12
    accel: str | AccelSpec = "adxl355"
    gps: str | GpsSpec | None = "rtk"
    outages: tuple = ()
    outage_period_s: float | None = None
    seed: int = 1
    accel_rate_hz: float = 100.0
    gps_rate_hz: float = 10.0
    reference: str | ReferenceSpec | None = "tactical"
    earth_rotation: bool = True
    placement: Swarm | str | None = None
    same_sensors: bool = False
    recorded: object = None
    origin_deg: tuple = (45.4064, 11.8768, 12.0)
    antenna_b: tuple = (0.0, 0.0, 1.9)
    van: VanParameters = field(default_factory=VanParameters)
    driving: DrivingLimits = field(default_factory=DrivingLimits)
    driver: bool | Driver | None = None
    gyro: str | int | Swarm | None = None
    gyro_class: str | GyroSpec = "consumer"
    gyro_rate_hz: float | None = None
    odometry: bool | OdometrySpec | None = None
    gps_velocity: bool = False

    def __post_init__(self):
        if self.scenario not in scenarios.SCENARIOS:
            raise ValueError(f"scenario must be one of {scenarios.SCENARIOS}, got "
                             f"{self.scenario!r}")
        for name in ("duration_s", "accel_rate_hz", "gps_rate_hz"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if self.same_sensors and not isinstance(self.placement, Swarm):
            raise ValueError("same_sensors needs a placement (the Swarm of the true sensors)")
        if isinstance(self.placement, str):            # raises for a bad name
            placement_sim.named_placement(self.placement, np.random.default_rng(0))
        self._check_aiding()
        if self.placement is None and (not isinstance(self.n_sensors, (int, np.integer))
                                       or self.n_sensors < 1):
            raise ValueError(f"n_sensors must be a positive integer, got {self.n_sensors!r}")
        if isinstance(self.accel, str) and self.accel not in ACCEL_PRESETS:
            raise ValueError(f"unknown accelerometer preset {self.accel!r}; presets: "
                             f"{sorted(ACCEL_PRESETS)}")
        if isinstance(self.gps, str) and self.gps not in GPS_PRESETS:
            raise ValueError(f"unknown GPS preset {self.gps!r}; presets: {sorted(GPS_PRESETS)}")
        if isinstance(self.reference, str) and self.reference not in REFERENCE_PRESETS:
            raise ValueError(f"unknown reference preset {self.reference!r}; presets: "
                             f"{sorted(REFERENCE_PRESETS)}")
        if self.accel_rate_hz > self.accel_spec.max_rate_hz:
            raise ValueError(f"accel_rate_hz {self.accel_rate_hz:g} exceeds the "
                             f"{self.accel_spec.name}'s {self.accel_spec.max_rate_hz:g} Hz")
        if self.scenario == "recorded" and self.recorded is None:
            raise ValueError("the recorded scenario needs SimConfig.recorded (a NavTrack or "
                             "(NavTrack, origin_deg))")
        if len(tuple(self.antenna_b)) != 3 or len(tuple(self.origin_deg)) != 3:
            raise ValueError("antenna_b and origin_deg must have 3 numbers each")
        if self.outage_period_s is not None and not self.outage_period_s > 0:
            raise ValueError(f"outage_period_s must be > 0, got {self.outage_period_s!r}")
        if self.scenario != "recorded":
            gps_sim.outage_windows(self.outages, self.outage_period_s, self.duration_s)

    def _check_aiding(self):
        if not (self.driver is None or isinstance(self.driver, (bool, Driver))):
            raise ValueError(f"driver must be True, False, None or a Driver, got "
                             f"{self.driver!r}")
        if self.scenario == "recorded" and self.driver not in (None, False):
            raise ValueError("the driver needs a built road (plain, mountain, calibration); a "
                             "recorded track is driven as it was")
        if self.gyro is not None:
            if isinstance(self.gyro, bool) or (isinstance(self.gyro, (int, np.integer))
                                               and self.gyro < 1):
                raise ValueError(f"gyro must be axis letters, a count >= 1 or a Swarm, got "
                                 f"{self.gyro!r}")
            placement_sim.gyro_placement(self.gyro, np.random.default_rng(0))
            spec = self.gyro_spec
            if not (isinstance(self.gyro_rate, (int, float)) and np.isfinite(self.gyro_rate)
                    and self.gyro_rate > 0):
                raise ValueError(f"gyro_rate_hz must be a positive number, got "
                                 f"{self.gyro_rate_hz!r}")
            if self.gyro_rate > spec.max_rate_hz:
                raise ValueError(f"gyro rate {self.gyro_rate:g} Hz exceeds the {spec.name}'s "
                                 f"{spec.max_rate_hz:g} Hz")
        if not (self.odometry is None or isinstance(self.odometry, (bool, OdometrySpec))):
            raise ValueError(f"odometry must be True, False, None or an OdometrySpec, got "
                             f"{self.odometry!r}")

    @property
    def driver_spec(self) -> Driver | None:
        """The driver of the drive, or None along the reference line."""
        if self.driver is None:
            return Driver() if self.scenario in DRIVER_SCENARIOS else None
        if isinstance(self.driver, Driver):
            return self.driver
        return Driver() if self.driver else None

    @property
    def gyro_spec(self) -> GyroSpec:
        return (gyro_sim.gyro_spec(self.gyro_class) if isinstance(self.gyro_class, str)
                else self.gyro_class)

    @property
    def gyro_rate(self) -> float:
        """The gyros' sample rate, Hz."""
        return self.accel_rate_hz if self.gyro_rate_hz is None else self.gyro_rate_hz

    @property
    def odometry_spec(self) -> OdometrySpec | None:
        if isinstance(self.odometry, OdometrySpec):
            return self.odometry
        return OdometrySpec() if self.odometry else None

    @property
    def accel_spec(self) -> AccelSpec:
        return ACCEL_PRESETS[self.accel] if isinstance(self.accel, str) else self.accel

    @property
    def gps_spec(self) -> GpsSpec | None:
        return GPS_PRESETS[self.gps] if isinstance(self.gps, str) else self.gps

    @property
    def reference_spec(self) -> ReferenceSpec | None:
        return (REFERENCE_PRESETS[self.reference] if isinstance(self.reference, str)
                else self.reference)

    def recorded_track(self):
        """``(NavTrack, origin_deg)`` of the ``recorded`` scenario."""
        rec = self.recorded
        if isinstance(rec, NavTrack):
            return rec, tuple(self.origin_deg)
        if isinstance(rec, tuple) and len(rec) == 2 and isinstance(rec[0], NavTrack):
            return rec[0], tuple(rec[1])
        raise ValueError("SimConfig.recorded must be a NavTrack or (NavTrack, origin_deg)")

    def rngs(self) -> dict:
        """The independent random generators of the module docstring, by stream name."""
        children = np.random.SeedSequence(int(self.seed)).spawn(len(STREAMS))
        return {name: np.random.default_rng(c) for name, c in zip(STREAMS, children)}


def _call(progress, fraction, message):
    if progress is not None:
        progress(float(fraction), message)


def simulate_motion(cfg: SimConfig) -> TruthMotion:
    """The continuous truth motion of ``cfg``'s scenario, defined on ``[-1, duration + 1]`` s
    (for ``recorded``, the duration is cut to the track's span: see ``motion.info``)."""
    dt = scenarios.TRUTH_GRID_S
    if cfg.scenario == "recorded":
        track, origin = cfg.recorded_track()
        t, p_n, euler, duration = recorded_sim.recorded_grid(track, dt, cfg.duration_s, EDGE_S)
        if duration < cfg.duration_s:
            log.warning("the recorded track is %.1f s long; simulating %.1f s instead of %.1f s",
                        duration, duration, cfg.duration_s)
        return TruthMotion(t, p_n, euler, origin, cfg.earth_rotation,
                           info={"duration_s": duration, **recorded_sim.road_of(p_n, euler)})
    rng = cfg.rngs()
    road = scenarios.ROAD_BUILDERS[cfg.scenario](
        scenarios.road_length_for(cfg.scenario, cfg.duration_s + EDGE_S), rng["road"], cfg.van)
    t, p_n, euler, info = scenarios.drive_along(road, cfg.duration_s + EDGE_S, cfg.van,
                                                cfg.driving, dt, t_start=-EDGE_S,
                                                driver=cfg.driver_spec, rng=rng["driver"])
    info.update(road=road, duration_s=float(cfg.duration_s))
    return TruthMotion(t, p_n, euler, cfg.origin_deg, cfg.earth_rotation, info=info)


def truth_track(motion: TruthMotion, t) -> tuple[NavTrack, dict]:
    """The exact :class:`NavTrack` at times ``t`` and the motion terms of eq. (7) there
    (``{"f_o": (N, 3), "m": (N, 3, 3), "motion": evaluate(t)}``)."""
    ev = motion.evaluate(t, specific_force=False)
    f_o, m = swarm_model.motion_terms_np(ev["euler"], ev["v_b"], ev["a_b"], ev["omega_b"],
                                         ev["alpha_b"], ev["p_n"], motion.origin_deg,
                                         motion.earth_rotation)
    euler = ev["euler"].copy()
    euler[:, 0] = _wrap(euler[:, 0])
    track = NavTrack(t=np.asarray(t, float).copy(), p_n=ev["p_n"], euler=euler, v_n=ev["v_n"],
                     omega_b=ev["omega_b"], f_b=f_o)
    return track, {"f_o": f_o, "m": m, "motion": ev}


def jittered_readings(t, clean, jitter):
    """Noise-free readings at ``t_k + jitter_ks`` from those at the time stamps ``clean``
    (N, S): second-order Taylor expansion through a cubic spline in time."""
    spline = CubicSpline(t, clean, axis=0)
    return clean + jitter * spline(t, 1) + 0.5 * jitter ** 2 * spline(t, 2)


def simulate(cfg: SimConfig, progress=None) -> Drive:
    """Simulate the drive of ``cfg``.

    Parameters
    ----------
    cfg : SimConfig
    progress : callable(fraction, message), optional

    Returns
    -------
    Drive with ``accel``, ``gps``, ``reference``, ``truth`` and ``swarm_truth``, and ``gyro``
    and ``odometry`` when asked for
    """
    rng = cfg.rngs()
    spec = cfg.accel_spec
    _call(progress, 0.0, "road and truth motion")
    motion = simulate_motion(cfg)
    duration = float(motion.info["duration_s"])
    windows = gps_sim.outage_windows(cfg.outages, cfg.outage_period_s, duration)

    _call(progress, 0.35, "truth and motion terms")
    n = int(round(duration * cfg.accel_rate_hz))
    t_acc = np.arange(n) / cfg.accel_rate_hz
    truth, terms = truth_track(motion, t_acc)

    _call(progress, 0.6, "accelerometers")
    if cfg.placement is None:
        ids = placement_sim.sensor_ids(cfg.n_sensors)
        positions, nominal_axes = placement_sim.random_placement(cfg.n_sensors, rng["placement"])
    elif isinstance(cfg.placement, str):
        positions, nominal_axes = placement_sim.named_placement(cfg.placement, rng["placement"])
        ids = placement_sim.sensor_ids(len(positions))
    else:
        ids, positions, nominal_axes = placement_sim.nominal_placement(cfg.placement)
    errors = draw_errors(spec, nominal_axes, rng["errors"])
    if cfg.same_sensors:
        accels = cfg.placement.of_kind("accel")
        errors = replace(errors, axes=nominal_axes, bias0=accels.biases(),
                         scale=accels.scales())
    clean = swarm_model.readings_np(terms["f_o"], terms["m"], positions, errors.axes,
                                    errors.bias0, errors.scale)              # eq. (7)
    jitter = rng["jitter"].normal(0.0, spec.jitter_sigma_s, size=clean.shape)
    clean = jittered_readings(t_acc, clean, jitter)
    accel = add_errors(clean, t_acc, spec, errors, cfg.accel_rate_hz, rng["noise"])
    swarm_truth = Swarm([SensorCalibration(id=i, position_m=p.copy(), axis=a.copy(),
                                           bias_ms2=float(b), scale=float(s))
                         for i, p, a, b, s in zip(ids, positions, errors.axes, errors.bias0,
                                                  errors.scale)])

    gyro = None
    if cfg.gyro is not None:
        _call(progress, 0.7, "gyros")
        gyro, gyro_truth = _gyros(cfg, motion, terms, duration, rng)
        swarm_truth.sensors.extend(gyro_truth)
    odometry = None
    if cfg.odometry_spec is not None:
        odometry, swarm_truth.odometry = simulate_odometry(
            motion, duration, cfg.odometry_spec, cfg.van.track_m, cfg.van.wheelbase_m,
            rng["odometry"])

    _call(progress, 0.8, "GPS and reference")
    antenna_b = np.asarray(cfg.antenna_b, float)
    fixes = None
    gspec = cfg.gps_spec
    if gspec is not None:
        t_gps = np.arange(int(round(duration * cfg.gps_rate_hz))) / cfg.gps_rate_hz
        ev = motion.evaluate(t_gps, specific_force=False)
        p_ant = ev["p_n"] + ev["mat_nb"] @ antenna_b                         # lever arm
        p_fix = p_ant + gps_sim.gps_errors(len(t_gps), 1.0 / cfg.gps_rate_hz, gspec, rng["gps"])
        keep = ~gps_sim.in_outage(t_gps, windows)
        v_fix = None
        if cfg.gps_velocity:            # the antenna's: v_n + mat_nb (omega_b x antenna_b)
            lever = np.cross(ev["omega_b"], antenna_b)
            v_ant = ev["v_n"] + np.einsum("kij,kj->ki", ev["mat_nb"], lever)
            v_fix = (v_ant + rng["gps_velocity"].normal(size=v_ant.shape)
                     * gspec.velocity_sigma_ms)[keep]
        fixes = GpsFixes(t=t_gps[keep], p_n=p_fix[keep],
                         sigma_h=np.full(keep.sum(), gspec.sigma_h),
                         sigma_v=np.full(keep.sum(), gspec.sigma_v), v_n=v_fix)
    reference = None
    rspec = cfg.reference_spec
    if rspec is not None:
        if np.isclose(rspec.rate_hz, cfg.accel_rate_hz):
            ref_truth = truth
        else:
            t_ref = np.arange(int(round(duration * rspec.rate_hz))) / rspec.rate_hz
            ref_truth = truth_track(motion, t_ref)[0]
        reference = reference_track(ref_truth, rspec, rng["reference"])

    _call(progress, 1.0, "done")
    return Drive(origin_deg=tuple(float(x) for x in motion.origin_deg), sensor_ids=list(ids),
                 accel_t=t_acc, accel=accel, accel_rate_hz=float(cfg.accel_rate_hz),
                 antenna_b=antenna_b, noise_density_ms2_rthz=float(spec.noise_density_ms2_rthz),
                 range_ms2=float(spec.range_ms2), bias_walk_ms2_rts=float(spec.bias_walk_ms2_rts),
                 gps=fixes, reference=reference, truth=truth,
                 swarm_truth=swarm_truth, gyro=gyro, odometry=odometry)


def _gyros(cfg: SimConfig, motion: TruthMotion, terms: dict, duration: float, rng: dict):
    """The gyro samples of ``cfg`` and their true parameters (``kind="gyro"`` entries)."""
    spec, rate = cfg.gyro_spec, float(cfg.gyro_rate)
    ids, positions, nominal = placement_sim.gyro_placement(cfg.gyro, rng["gyro_placement"])
    errors = draw_axis_errors(nominal, spec.misalignment_sigma_rad, spec.bias_sigma_rads,
                              spec.scale_sigma, np.full(len(ids), spec.noise_density_rads_rthz),
                              rng["gyro_errors"])
    if cfg.same_sensors and isinstance(cfg.gyro, Swarm):
        true = cfg.gyro.of_kind("gyro")
        errors = replace(errors, axes=nominal, bias0=true.biases(), scale=true.scales())
    t = np.arange(int(round(duration * rate))) / rate
    if np.isclose(rate, cfg.accel_rate_hz):
        omega_ib = terms["motion"]["omega_ib_b"]
    else:
        omega_ib = motion.evaluate(t, specific_force=False)["omega_ib_b"]
    clean = gyro_sim.rate_readings(omega_ib, errors.axes, errors.bias0, errors.scale)
    rates = add_noise(clean, t, spec.bias_walk_rads_rts, errors.density, rate, spec.range_rads,
                      spec.lsb_rads, rng["gyro_noise"])
    samples = GyroSamples(t=t, rate=rates, sensor_ids=list(ids), rate_hz=rate,
                          noise_density_rads_rthz=float(spec.noise_density_rads_rthz),
                          range_rads=float(spec.range_rads))
    truth = [SensorCalibration(id=i, position_m=p.copy(), axis=a.copy(), bias_ms2=float(b),
                               scale=float(s), kind="gyro",
                               noise_density=float(spec.noise_density_rads_rthz))
             for i, p, a, b, s in zip(ids, positions, errors.axes, errors.bias0, errors.scale)]
    return samples, truth
