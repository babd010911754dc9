"""Drives synthesised with the vehicle model itself (for tests and quick benchmarks).

The truth is the RK4 step of :mod:`models.vehicle` at the accelerometer rate, driven by a
"driver" (feedback on speed and yaw rate towards a reference) plus seeded white process noise
of the given intensities; readings are eq. (7) through ``VehicleModel.accel`` plus white noise,
GPS the antenna position plus white noise. This checks the estimator against its own model; the
simulator of :mod:`models.sim` is the independent test.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models import frames, names
from models.records import Drive, GpsFixes, NavTrack, SensorCalibration, Swarm
from models.vehicle import VehicleConfig, VehicleParameters, vehicle_model

ORIGIN_DEG = (45.4064, 11.8768, 12.0)


@dataclass(frozen=True)
class SyntheticDrive:
    """Settings of a synthetic drive.

    Parameters
    ----------
    duration_s : float;  rate_hz : float, accelerometer rate;  gps_rate_hz : float
    n_sensors : int;  speed_ms : float, cruise speed;  turn_rate : float, rad/s, amplitude of
    the reference yaw rate;  turn_period_s : float;  accel_sigma : float, m/s^2 per sample;
    gps_sigma_h, gps_sigma_v : float, m;  noise : (nw,) sqrt intensities of the truth's noise
    (None: small defaults);  bias_sigma : float, m/s^2, turn-on biases;  seed : int
    start_speed_ms : float or None, initial speed (None: ``speed_ms``)
    """

    duration_s: float = 30.0
    rate_hz: float = 100.0
    gps_rate_hz: float = 10.0
    n_sensors: int = 6
    speed_ms: float = 12.0
    turn_rate: float = 0.15
    turn_period_s: float = 20.0
    accel_sigma: float = 2.5e-3
    gps_sigma_h: float = 0.02
    gps_sigma_v: float = 0.04
    bias_sigma: float = 2e-3
    bias_walk: float = 1e-5
    seed: int = 1
    start_speed_ms: float | None = None


def swarm_layout(n_sensors: int, rng: np.random.Generator) -> Swarm:
    """Sensors spread over a van's floor and roof (about 4 x 1.6 x 1.5 m) with random axes."""
    sensors = []
    for i in range(n_sensors):
        pos = np.array([rng.uniform(-0.5, 3.5), rng.uniform(-0.8, 0.8), rng.uniform(0.3, 1.8)])
        ax = rng.normal(size=3)
        ax /= np.linalg.norm(ax)
        sensors.append(SensorCalibration(f"a{i:02d}", pos, ax, 0.0, 1.0))
    return Swarm(sensors)


def synthesise(settings: SyntheticDrive = SyntheticDrive(), config: VehicleConfig | None = None
               ) -> Drive:
    """A drive of the vehicle model with its truth (``Drive.truth``, ``Drive.swarm_truth``).

    The returned ``Drive`` has an extra attribute ``truth_states`` (N, nx): the full state.
    """
    cfg = config or VehicleConfig(settings.n_sensors)
    model = vehicle_model(cfg)
    rng = np.random.default_rng(settings.seed)
    swarm = swarm_layout(cfg.n_sensors, rng)
    theta = VehicleParameters().vector()
    dt = 1.0 / settings.rate_hz
    n = int(round(settings.duration_s * settings.rate_hz)) + 1
    t = np.arange(n) * dt
    sn = model.state_names
    ix = {k: i for i, k in enumerate(sn)}
    x = np.zeros(model.nx)
    x[ix["vx"]] = settings.speed_ms if settings.start_speed_ms is None else settings.start_speed_ms
    x[ix["yaw"]] = 0.3
    biases = rng.normal(0, settings.bias_sigma, cfg.n_sensors)
    x[len(sn) - cfg.n_sensors:] = biases
    for s, b in zip(swarm.sensors, biases):
        s.bias_ms2 = float(b)
    sq = np.zeros(model.nw)
    nn = model.noise_names
    small = {"w_jx": 0.3, "w_jy": 0.05, "w_jz": 0.05, "w_alx": 0.1, "w_aly": 0.1,
             "w_alz": 0.02, "w_road_roll": 0.003, "w_road_pitch": 0.003}
    for i, name in enumerate(nn):
        sq[i] = small.get(name, settings.bias_walk)
    xs = np.zeros((n, model.nx))
    xs[0] = x
    for k in range(n - 1):
        w = rng.normal(size=model.nw) * sq / np.sqrt(dt)
        wz_ref = settings.turn_rate * np.sin(2 * np.pi * t[k] / settings.turn_period_s)
        v_ref = settings.speed_ms
        # the driver: second-order tracking of the speed and yaw-rate references
        w[0] += -2.0 * x[ix["ax"]] - 1.0 * (x[ix["vx"]] - v_ref)
        w[nn.index("w_alz")] += -4.0 * x[ix["alz"]] - 4.0 * (x[ix["wz"]] - wz_ref)
        if cfg.suspension:     # roads stay within a few degrees of level
            for a in ("roll", "pitch"):
                w[nn.index(f"w_road_{a}")] += (-0.5 * x[ix[f"road_{a}_rate"]]
                                               - 0.05 * x[ix[f"road_{a}"]])
        x = np.array(model.step(x, w, dt, theta)).ravel()
        xs[k + 1] = x
    origin = np.array([np.radians(ORIGIN_DEG[0]), np.radians(ORIGIN_DEG[1]), ORIGIN_DEG[2]])
    pos, axes = swarm.positions().T, swarm.axes().T
    xi = np.array(model.accel.map(n)(xs.T, np.tile(origin[:, None], (1, n)),
                                     np.tile(pos, (1, n)), np.tile(axes, (1, n)),
                                     np.ones((cfg.n_sensors, n)))).T
    accel = xi + settings.accel_sigma * rng.normal(size=xi.shape)
    antenna = np.array([0.4, 0.0, 1.9])
    step_g = int(round(settings.rate_hz / settings.gps_rate_hz))
    gi = np.arange(0, n, step_g)
    p_ant = np.array(model.gps.map(gi.size)(xs[gi].T, np.tile(antenna[:, None], (1, gi.size)))).T
    sig = np.array([settings.gps_sigma_h, settings.gps_sigma_h, settings.gps_sigma_v])
    gps = GpsFixes(t[gi], p_ant + sig * rng.normal(size=p_ant.shape),
                   np.full(gi.size, settings.gps_sigma_h), np.full(gi.size, settings.gps_sigma_v))
    truth = truth_track(model, t, xs)
    drive = Drive(ORIGIN_DEG, swarm.ids, t, accel, settings.rate_hz, antenna, gps=gps,
                  truth=truth, swarm_truth=swarm)
    drive.truth_states = xs
    return drive


def truth_track(model, t, xs) -> NavTrack:
    """The NavTrack of a state history ``xs`` (N, nx)."""
    sn = model.state_names
    get = lambda *k: xs[:, names.index(sn, *k)]  # noqa: E731
    euler = get(*names.EULER)
    v_b = get(*names.VELOCITY)
    mats = frames.mat_nb_np(euler[:, 0], euler[:, 1], euler[:, 2])
    v_n = np.einsum("nij,nj->ni", mats, v_b)
    return NavTrack(t, get(*names.POSITION), euler, v_n, get(*names.RATE),
                    np.zeros((len(t), 3)))
