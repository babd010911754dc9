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
* ``gps`` at ``gps_rate_hz``: antenna position with the preset's errors, no rows in outages.
* ``reference`` (the tactical GPS/INS) at its own rate, ``truth`` exact at the accelerometer
  time stamps (``f_b`` is eq. (7)'s ``f_O``: gravity where the vehicle is and the Coriolis term),
  ``swarm_truth`` the true sensor parameters with the *turn-on* bias (the bias at ``t = 0``;
  with bias instability it then drifts as a random walk).

Random streams: one seed feeds independent streams (``numpy.random.SeedSequence.spawn``) for
the road, the placement, the sensor errors, the accelerometer noise, the timing jitter, GPS and
the reference, so changing e.g. the number of sensors leaves the road and the GPS errors alone.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.interpolate import CubicSpline

from models import swarm as swarm_model
from models.records import Drive, GpsFixes, NavTrack, SensorCalibration, Swarm
from models.sim import gps as gps_sim
from models.sim import placement as placement_sim
from models.sim import recorded as recorded_sim
from models.sim import scenarios
from models.sim.motion import TruthMotion
from models.sim.profile import DrivingLimits
from models.sim.reference import REFERENCE_PRESETS, ReferenceSpec, reference_track
from models.sim.sensors import ACCEL_PRESETS, AccelSpec, add_errors, draw_errors
from models.sim.gps import GPS_PRESETS, GpsSpec
from models.sim.suspension import VanParameters

log = logging.getLogger(__name__)

STREAMS = ("road", "placement", "errors", "noise", "jitter", "gps", "reference")
EDGE_S = 1.0          # s of truth grid beyond [0, duration]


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
    outages : tuple of (start_s, length_s), windows without GPS fixes
    outage_period_s : float or None, repeat each window every period
    seed : int
    accel_rate_hz, gps_rate_hz : float, Hz
    reference : str, ReferenceSpec or None, the GPS/INS (``"tactical"``)
    earth_rotation : bool, Coriolis and Earth-rate terms in the specific force
    placement : Swarm or None; None places ``n_sensors`` at random (seeded), a Swarm gives the
        nominal positions and axes (the misalignment is then applied)
    same_sensors : bool, with ``placement``: its positions, axes, turn-on biases and scales are
        the true ones (the same physical sensors on another drive, e.g. a calibration drive's
        ``swarm_truth``); no new misalignment, bias or scale error is drawn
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
    placement: Swarm | None = None
    same_sensors: bool = False
    recorded: object = None
    origin_deg: tuple = (45.4064, 11.8768, 12.0)
    antenna_b: tuple = (0.0, 0.0, 1.9)
    van: VanParameters = field(default_factory=VanParameters)
    driving: DrivingLimits = field(default_factory=DrivingLimits)

    def __post_init__(self):
        if self.scenario not in scenarios.SCENARIOS:
            raise ValueError(f"scenario must be one of {scenarios.SCENARIOS}, got "
                             f"{self.scenario!r}")
        for name in ("duration_s", "accel_rate_hz", "gps_rate_hz"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if self.same_sensors and self.placement is None:
            raise ValueError("same_sensors needs a placement (the Swarm of the true sensors)")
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
                           info={"duration_s": duration})
    rng = cfg.rngs()["road"]
    road = scenarios.ROAD_BUILDERS[cfg.scenario](
        scenarios.road_length_for(cfg.scenario, cfg.duration_s + EDGE_S), rng, cfg.van)
    t, p_n, euler, info = scenarios.drive_along(road, cfg.duration_s + EDGE_S, cfg.van,
                                                cfg.driving, dt, t_start=-EDGE_S)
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
    Drive with ``accel``, ``gps``, ``reference``, ``truth`` and ``swarm_truth``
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
    else:
        ids, positions, nominal_axes = placement_sim.nominal_placement(cfg.placement)
    errors = draw_errors(spec, nominal_axes, rng["errors"])
    if cfg.same_sensors:
        errors = replace(errors, axes=nominal_axes, bias0=cfg.placement.biases(),
                         scale=cfg.placement.scales())
    clean = swarm_model.readings_np(terms["f_o"], terms["m"], positions, errors.axes,
                                    errors.bias0, errors.scale)              # eq. (7)
    jitter = rng["jitter"].normal(0.0, spec.jitter_sigma_s, size=clean.shape)
    clean = jittered_readings(t_acc, clean, jitter)
    accel = add_errors(clean, t_acc, spec, errors, cfg.accel_rate_hz, rng["noise"])
    swarm_truth = Swarm([SensorCalibration(id=i, position_m=p.copy(), axis=a.copy(),
                                           bias_ms2=float(b), scale=float(s))
                         for i, p, a, b, s in zip(ids, positions, errors.axes, errors.bias0,
                                                  errors.scale)])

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
        fixes = GpsFixes(t=t_gps[keep], p_n=p_fix[keep],
                         sigma_h=np.full(keep.sum(), gspec.sigma_h),
                         sigma_v=np.full(keep.sum(), gspec.sigma_v))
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
                 range_ms2=float(spec.range_ms2), gps=fixes, reference=reference, truth=truth,
                 swarm_truth=swarm_truth)
