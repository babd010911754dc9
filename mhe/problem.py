"""The vehicle's window problem: channels, scaling, noise intensities, bounds, and the bundling of
a drive's measurements into stages.

Two channels (:mod:`mhe.window`): the swarm (eq. (7) through ``VehicleModel.accel``, every
sample at its own time stamp, one row per sensor, a NaN reading is a missing one) and GPS
(``VehicleModel.gps``, the antenna's position with its lever arm, sigmas from ``gps.csv``,
Huber loss). The node constraint is the nonholonomic one: ``v_by = v_bz = a_by = a_bz = 0``
(hard), or ``|v_by|, |v_bz| <= nonholonomic_bound_ms`` (soft, the model's own lateral mode
does the rest). Bias states are bounded by ``|b - b_cal| <= k sqrt(sigma_cal^2 + q_b T)``
(calibration uncertainty plus the random walk over the record) and their random walk is the
process-noise cost.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from models import names
from models.records import Drive, Swarm
from models.vehicle import VehicleConfig, VehicleParameters, VehicleModel, vehicle_model
from mhe.stages import Bundle, ChannelSamples, count_slots, place
from mhe.window import Channel, WindowSpec

BIAS_SIGMA_UNKNOWN_MS2 = 2e-3   # a calibration without std: a MEMS turn-on bias class figure


@dataclass(frozen=True)
class NoiseIntensities:
    """Square roots of the process-noise intensities (white-noise densities).

    Defaults are tuned to a panel van on ordinary roads (see benchmarks/reconstruction.py for
    how they were measured).

    Parameters
    ----------
    jerk_x : m/s^3/sqrt(Hz), longitudinal jerk
    jerk_yz : m/s^3/sqrt(Hz), lateral/vertical body jerk (soft nonholonomic mode)
    alpha_xy : rad/s^3/sqrt(Hz), roll/pitch angular jerk (model error of the suspension law)
    alpha_z : rad/s^3/sqrt(Hz), yaw angular jerk
    road : rad/s^2/sqrt(Hz), road bank/grade curvature
    bias_walk : m/s^2/sqrt(s) or None, bias random walk (None: 1e-5, a MEMS figure)
    """

    jerk_x: float = 1.5
    jerk_yz: float = 0.3
    alpha_xy: float = 0.5
    alpha_z: float = 0.3
    road: float = 0.01
    bias_walk: float | None = None

    def vector(self, config: VehicleConfig) -> np.ndarray:
        """``sqrt_q`` in the order of :func:`models.vehicle.noise_names`, (nw,)."""
        walk = 1e-5 if self.bias_walk is None else self.bias_walk
        road = [self.road, self.road] if config.suspension else []
        return np.array([self.jerk_x, self.jerk_yz, self.jerk_yz, self.alpha_xy, self.alpha_xy,
                         self.alpha_z] + road + [walk] * config.n_sensors, float)


@dataclass(frozen=True)
class ProblemConfig:
    """How the vehicle problem is set up (all documented defaults).

    Parameters
    ----------
    nonholonomic, attitude, earth_rotation : see :class:`models.vehicle.VehicleConfig`
    node_rate_hz : float, nodes of the multiple shooting (default 10 Hz)
    window_stages : int, stages of an MHE window (default 10, 1 s)
    shift : int, stages per MHE solve (default 5)
    noise : NoiseIntensities
    huber_k : float, Huber threshold on GPS residuals, in sigmas
    bias_k : float, bias bound in calibration sigmas
    nonholonomic_bound_ms : float, soft mode's bound on ``|v_by|``, ``|v_bz|``
    accel_sigma_ms2 : float or None, per-sample accelerometer sigma (None: the drive's noise
        density times sqrt(rate), or ACCEL_SIGMA_UNKNOWN)
    max_iter : int, IPOPT iterations per window
    parameters : VehicleParameters
    """

    nonholonomic: str = "soft"
    attitude: str = "suspension"
    earth_rotation: bool = True
    node_rate_hz: float = 10.0
    window_stages: int = 10
    shift: int = 5
    noise: NoiseIntensities = field(default_factory=NoiseIntensities)
    huber_k: float = 2.0
    bias_k: float = 4.0
    nonholonomic_bound_ms: float = 0.2
    accel_sigma_ms2: float | None = None
    max_iter: int = 50
    parameters: VehicleParameters = field(default_factory=VehicleParameters)

    def __post_init__(self):
        if self.node_rate_hz <= 0:
            raise ValueError(f"node_rate_hz must be positive, got {self.node_rate_hz}")
        if self.window_stages < 1 or not 1 <= self.shift <= self.window_stages:
            raise ValueError(f"need 1 <= shift <= window_stages, got shift={self.shift}, "
                             f"window_stages={self.window_stages}")


ACCEL_SIGMA_UNKNOWN = 2.5e-3    # m/s^2 per sample: ADXL355 class at 100 Hz


def state_scale(model: VehicleModel) -> np.ndarray:
    """Typical magnitude of each state (the NLP's variable scaling), (nx,)."""
    typical = {"e": 10.0, "n": 10.0, "u": 1.0, "s": 10.0, "yaw": 0.1, "pitch": 0.01,
               "roll": 0.01, "vx": 1.0, "vy": 0.01, "vz": 0.01, "ax": 0.3, "ay": 0.1, "az": 0.1,
               "wx": 0.01, "wy": 0.01, "wz": 0.05, "alx": 0.1, "aly": 0.1, "alz": 0.05,
               "road_roll": 0.01, "road_pitch": 0.01, "road_roll_rate": 0.01,
               "road_pitch_rate": 0.01}
    return np.array([typical.get(n, 1e-3) for n in model.state_names])


@functools.lru_cache(maxsize=None)
def _channel_functions(config: VehicleConfig):
    model = vehicle_model(config)
    s = config.n_sensors
    x = ca.SX.sym("x", model.nx)
    c = ca.SX.sym("c", 3 + 7 * s)
    origin = c[:3]
    positions = ca.reshape(c[3:3 + 3 * s], 3, s)
    axes = ca.reshape(c[3 + 3 * s:3 + 6 * s], 3, s)
    scale = c[3 + 6 * s:]
    accel = ca.Function("swarm_channel", [x, c], [model.accel(x, origin, positions, axes, scale)])
    ant = ca.SX.sym("antenna_b", 3)
    gps = ca.Function("gps_channel", [x, ant], [model.gps(x, ant)])
    nh = model.nonholonomic(x)
    hard = ca.Function("nonholonomic_hard", [x], [nh])
    soft = ca.Function("nonholonomic_soft", [x], [nh[:2]])
    return accel, gps, hard, soft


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

    def channels(self) -> tuple:
        accel, gps, _, _ = _channel_functions(self.vehicle)
        return (Channel("swarm", accel, self.accel_slots, robust=False),
                Channel("gps", gps, self.gps_slots, robust=True))

    def spec(self, n_stages: int, n_report: int | None = None, max_iter: int | None = None,
             name: str = "mhe_window", compile_: bool = False) -> WindowSpec:
        """The window spec of ``n_stages`` (default the config's window)."""
        _, _, hard, soft = _channel_functions(self.vehicle)
        is_hard = self.vehicle.nonholonomic == "hard"
        return WindowSpec(self.model.step, self.channels(), n_stages,
                          tuple(state_scale(self.model)), hard if is_hard else soft, is_hard,
                          n_report=self.config.shift if n_report is None else n_report,
                          max_iter=self.config.max_iter if max_iter is None else max_iter,
                          tol=1e-6, compile=compile_, name=name)

    def node_grid(self, drive: Drive, gps_t: np.ndarray) -> np.ndarray:
        """Uniform node times (K+1,) s: see :func:`node_grid`."""
        return node_grid(drive, gps_t, self.config.node_rate_hz)

    def accel_sigma(self, drive: Drive) -> float:
        if self.config.accel_sigma_ms2 is not None:
            return float(self.config.accel_sigma_ms2)
        if drive.noise_density_ms2_rthz:
            return float(drive.noise_density_ms2_rthz * np.sqrt(drive.accel_rate_hz))
        return ACCEL_SIGMA_UNKNOWN

    def bundle(self, drive: Drive, gps_keep: np.ndarray | None = None,
               t_nodes: np.ndarray | None = None) -> Bundle:
        """Stage data of a drive. ``gps_keep`` (M,) bool selects the fixes used (outages)."""
        accel = _sensor_columns(drive, self.sensor_ids)
        sig = self.accel_sigma(drive)
        gps = drive.gps
        keep = np.ones(len(gps), bool) if gps_keep is None else np.asarray(gps_keep, bool)
        t_nodes = self.node_grid(drive, gps.t) if t_nodes is None else t_nodes
        a_samples = ChannelSamples(drive.accel_t, accel, np.full(accel.shape, 1.0 / sig))
        sw = np.column_stack([1 / gps.sigma_h, 1 / gps.sigma_h, 1 / gps.sigma_v])
        g_samples = ChannelSamples(gps.t[keep], gps.p_n[keep], sw[keep])
        d_a, n_a = place(t_nodes, a_samples, self.accel_slots)
        d_g, n_g = place(t_nodes, g_samples, self.gps_slots)
        origin = np.array([np.radians(drive.origin_deg[0]), np.radians(drive.origin_deg[1]),
                           drive.origin_deg[2]])
        cpar = np.concatenate([origin, self.positions.T.ravel(order="F"),
                               self.axes.T.ravel(order="F"), self.scales,
                               np.asarray(drive.antenna_b, float)])
        cfg, model = self.config, self.model
        sqrt_q = cfg.noise.vector(self.vehicle)
        x_lb = np.full(model.nx, -np.inf)
        x_ub = np.full(model.nx, np.inf)
        span = t_nodes[-1] - t_nodes[0]
        b_idx = model.index(*names.bias_names(self.vehicle.n_sensors))
        half = cfg.bias_k * np.sqrt(self.bias_sigma ** 2 + sqrt_q[-1] ** 2 * span) \
            if self.vehicle.n_sensors else np.zeros(0)
        x_lb[b_idx] = self.bias_cal - half
        x_ub[b_idx] = self.bias_cal + half
        if self.vehicle.nonholonomic == "hard":
            c_lb = c_ub = np.zeros(4)
        else:
            c_ub = np.full(2, cfg.nonholonomic_bound_ms)
            c_lb = -c_ub
        return Bundle(t_nodes, np.vstack([d_a, d_g]), np.vstack([n_a, n_g]), cpar,
                      cfg.parameters.vector(), sqrt_q, cfg.huber_k, x_lb, x_ub, c_lb, c_ub)


def node_grid(drive: Drive, gps_t: np.ndarray, rate_hz: float) -> np.ndarray:
    """Uniform node times over the span covered by the accelerometers, from the first GPS
    fix (the initialisation needs one) or the first sample, (K+1,) s."""
    t0 = max(drive.accel_t[0], gps_t[0]) if gps_t.size else drive.accel_t[0]
    h = 1.0 / rate_hz
    k = int(np.floor((drive.accel_t[-1] - t0) / h + 1e-9))
    if k < 1:
        raise ValueError("the drive is shorter than one node interval")
    return t0 + h * np.arange(k + 1)


def _sensor_columns(drive: Drive, ids) -> np.ndarray:
    cols = [drive.sensor_ids.index(i) for i in ids]
    return np.asarray(drive.accel, float)[:, cols]


def check_swarm(drive: Drive, swarm: Swarm) -> Swarm:
    """The usable sensors of ``swarm``; ValueError naming the ids when they do not match the
    drive's columns."""
    missing = [s.id for s in swarm.sensors if s.id not in drive.sensor_ids]
    if missing:
        raise ValueError(f"swarm sensors {missing} are not columns of the drive's accel.csv "
                         f"(it has {list(drive.sensor_ids)})")
    usable = swarm.usable()
    if not usable.sensors:
        raise ValueError("every sensor of the swarm is rejected; nothing to reconstruct with")
    return usable


def vehicle_problem(drive: Drive, swarm: Swarm, config: ProblemConfig = ProblemConfig()
                    ) -> VehicleProblem:
    """Set up the vehicle problem of a drive with a calibrated swarm (rejected sensors left
    out). The slots per stage are sized from the drive's sampling."""
    usable = check_swarm(drive, swarm)
    if drive.gps is None or len(drive.gps) == 0:
        raise ValueError("the drive has no GPS fixes; reconstruction needs gps.csv")
    vc = VehicleConfig(len(usable.sensors), config.nonholonomic, config.attitude,
                       config.earth_rotation)
    model = vehicle_model(vc)
    sig = []
    for s in usable.sensors:
        std = (s.std or {}).get("bias_ms2")
        sig.append(float(std) if std is not None else BIAS_SIGMA_UNKNOWN_MS2)
    t_grid = node_grid(drive, drive.gps.t, config.node_rate_hz)
    return VehicleProblem(config, vc, model, tuple(usable.ids), usable.positions(),
                          usable.axes(), usable.scales(), usable.biases(), np.array(sig),
                          count_slots(t_grid, drive.accel_t),
                          count_slots(t_grid, drive.gps.t))


def with_config(problem: VehicleProblem, **changes) -> VehicleProblem:
    """A copy with some :class:`ProblemConfig` fields changed (same sensors and slots)."""
    return replace(problem, config=replace(problem.config, **changes))
