"""The vehicle model: the seed's eq. (3) state, its continuous dynamics and their discretisation.

State (names and order in :mod:`models.names`): ENU position, arclength, ZYX Euler angles,
body-axis velocity ``v_b`` and its derivative ``a_b``, body angular rate ``omega_b`` and its
derivative ``alpha_b``, optionally the road's bank/grade angles and rates, and one bias per
accelerometer. Continuous dynamics (``w`` are the process-noise inputs, white, per second)::

    p_n'   = mat_nb v_b                                  (3)  position
    s'     = v_bx                                        (3)  arclength
    euler' = E(pitch, roll)^-1 omega_b                   (2)  inverse of the seed's eq. (2)
    v_b'   = a_b
    a_bx'  = w_jx                                             longitudinal jerk
    a_by'  = -2 z w a_by - w^2 (v_by - v_eq) + w_jy  (soft)   small lateral and vertical body
    a_bz'  = -2 z_h w_h a_bz - w_h^2 (v_bz - v_zeq) + w_jz    velocity dynamics, ref. [7]
                                                              (a_by' = w_jy when hard;
                                                              the suspension model's heave: (H))
    omega' = alpha
    alpha' = w_alpha                         (kinematic)
    alpha_{x,y}' = (alpha_susp - alpha_{x,y}) / tau + w  (suspension, below)
    b'     = w_b                                              bias random walks
    bg'    = w_bg,  k' = 0                                    gyro biases, odometer scale
    g'     = -g / tau_g + w_g                                 GPS error (optional), Gauss-Markov

``v_eq = -k_slip v_bx a_lat`` is the side-slip equilibrium: in a turn the rear axle slides
outwards (``v_by < 0`` in a left turn), by ``slip_gradient`` rad per m/s^2 of lateral
acceleration. ``v_zeq = v_bx sin(theta_s)`` is the vertical one (suspension attitude model; 0 in
the kinematic one): the wheels follow the road, so with the body pitched by ``theta_s = pitch -
road_pitch`` on its suspension ``O_B``'s velocity along the road has that body-z component (the
simulator's ``v_bz = v sin(theta_s) + h'``); what remains is the heave ``h'``, a mode at the
heave frequency. Without it the mode pulled ``v_bz`` to zero and the estimate of the pitch to
the road's grade (docs/defaults.md). The suspension model also carries the heave itself, ``h' =
v_bz - v_zeq``, the body's height over the road under its wheels, which the suspension holds
within centimetres: its third pole ``p_h`` (``heave_reversion_hz``, about the longest waves of
a road's roughness, 100 m at 10 m/s) bounds it, where the velocity mode alone let the height
walk by ``sqrt(q_z t) / w_h^2`` (0.45 m in 4 min at the default ``q_z``)::

    a_bz' = -(2 z_h w_h + p_h) a_bz - (w_h^2 + 2 z_h w_h p_h) (v_bz - v_zeq) - w_h^2 p_h h
            + w_jz                                                                       (H)

with the poles ``(lambda + p_h)(lambda^2 + 2 z_h w_h lambda + w_h^2)``. The optional states
``g = (gps_e, gps_n, gps_u)`` are the time-correlated part of the GPS error, which the GPS
measurement then includes: ``fix = p_n + mat_nb antenna_b + g``.

The optional aiding states (``n_gyros``, ``odometer``) are the gyro axes' biases (random
walks) and the odometer's scale factor (a random constant); their measurements are
:mod:`models.aiding`'s, with the biases and the scale taken from the state.

The optional axis-error states (``axis_errors``: a swarm known only by its nominal scales and
axes, one consumer IMU say) are each accelerometer's scale error ``k_i`` and its misalignment
``(m_a, m_b)_i`` along the two tangents of its nominal axis (:func:`models.swarm.axis_tangents`),
random constants that eq. (7) takes as (to first order in the misalignment)::

    s_i -> s_i (1 + k_i),   beta_i -> beta_i + m_a t_a + m_b t_b                       (E)

With ``nonholonomic="hard"`` the lateral line is a plain jerk input and the estimator imposes
``v_by = v_eq`` as an equality constraint (read from :attr:`VehicleModel.nonholonomic`); the
vertical line keeps its heave mode in both modes, since the body's heave is real motion that the
accelerometers see (constraining ``v_bz = a_bz = 0`` as well failed 19 of 39 MHE windows of a
20-s plain drive, with normalised innovations about 100 per row; lateral only: none; and
``v_by = 0`` instead of the slip equilibrium put the slip angle into the yaw, normalised yaw
errors 2.8 RMS on a 60-s drive).

Roll/pitch suspension dynamics (load transfer, the seed's ref. [7]): the body's roll and pitch
relative to the road, ``phi_s = roll - road_roll`` and ``theta_s = pitch - road_pitch``, are
damped second-order modes driven by the lateral and longitudinal accelerations of ``O_B``::

    alpha_x,susp = -w_r^2 (phi_s - k_r a_lat) - 2 z_r w_r phi_s'       a_lat = a_by + w_z v_bx - w_x v_bz
    alpha_y,susp = -w_p^2 (theta_s + k_p a_lon) - 2 z_p w_p theta_s'    a_lon = a_bx - w_z v_by + w_y v_bz

(turning left, ``a_lat > 0``, rolls the body outwards: left side up, positive roll; braking,
``a_lon < 0``, pitches it nose-down, positive pitch). The angular acceleration follows that law
through a short lag ``tau`` so that the state layout is the same for both attitude models; the
road angles are integrated random walks (``road_*_rate' = w_road``); the bank and the grade can
instead revert to a level road, ``road_roll'' = w - w_b^2 road_roll - 2 w_b road_roll'`` (and
``road_pitch`` at ``w_g``), which bounds them (stationary variance ``q / (4 w^3)``) where nothing
else observes them (a single triad). At road angles of a few
degrees ``alpha_x ~ phi''`` and ``alpha_y ~ theta''`` to first order.

Lateral yaw prior (``vehicle_model="lateral"``): the white noise drives the lateral
acceleration of ``O_B``, ``a_lat = a_by + w_z v_bx - w_x v_bz``, in place of the yaw's angular
jerk; the yaw acceleration follows the one that makes ``a_lat' = w_lat`` through a lag
``tau`` (:data:`LATERAL_LAG_S`)::

    alpha_z' = (alpha_z* - alpha_z) / tau                                                 (L)
    alpha_z* = (w_lat - a_by' - w_z a_bx + alpha_x v_bz + w_x a_bz) v_bx / (v_bx^2 + v_0^2)

(``a_lat' = a_by' + alpha_z v_bx + w_z a_bx - alpha_x v_bz - w_x a_bz``). A car's yaw rate is
its speed times its path's curvature; under this prior a speed error leaves the lateral
acceleration, which the swarm reads, as it is, and turns the heading only through ``a_lat /
v_bx``, where under the yaw's random walk it trades against the yaw rate in ``v_bx w_z``.

Road vehicle model (``vehicle_model="road"``): the yaw line knows how roads are built. Four
states follow the suspension's road states (:data:`models.names.ROAD_MODEL_STATE`): the heading
``psi_r``, curvature ``kappa`` and curvature slope ``kappa_s = dkappa/ds`` of the road's
reference line at the foot point of ``O_B``, the lateral offset ``d`` of ``O_B`` from it, and
the road's bank gain ``K`` (m, a random constant)::

    u      = (e' cos psi_r + n' sin psi_r) (1 + kappa d)      speed of the foot point
    d'     = -e' sin psi_r + n' cos psi_r                       exact: the velocity across
    psi_r' = u kappa,   kappa' = u kappa_s
    kappa_s' = h(kappa) g(u) w_k,   g(u) = (u^2 + eps^2)^(1/4) - eps^(1/2)   a walk in s
    h(kappa) = 1 + (kappa R_t)^2                       looser in curves tighter than R_t
    alpha_z' = w_alz - c0 d - c1 delta - c2 r - c3 j                the driver
    K' = 0
    b(kappa) = -e_max sat(K kappa / e_max),  sat(z) = z / (1 + z^8)^(1/8)   the capped rule
    road_roll'' = b'' + w - w_k^2 (road_roll - b) - 2 w_k (road_roll' - b')
                                          the bank on the rule, within a tolerance
    delta = d' / sqrt(V_h^2 + v_0^2),  r = psi' - u kappa,  j = alpha_z - a_bx kappa - u^2 kappa_s

(``u`` to first order in ``kappa d``: no singularity where an unobserved offset reaches the
radius.) ``g(u) ~ sqrt(|u|)`` turns a white noise of intensity ``q`` per metre into its time equivalent,
so that a standing vehicle's road does not move. The driver's law makes the heading follow the
road: linearised at a constant speed ``v``, ``d^(4) = v w_alz - c0 v d - c1 d' - c2 d'' - c3
d^(3)`` with the poles ``(lambda + p_0)(lambda + w_l)^3`` (``c3 = 3 w_l + p_0``, ``c2 = 3 w_l^2
+ 3 w_l p_0``, ``c1 = w_l^3 + 3 w_l^2 p_0``, ``c0 ~ w_l^3 p_0 / v``): the
heading's offset from the road is a stationary process (lane keeping, lane changes), the
offset ``d`` itself reverts slowly (:data:`OFFSET_REVERSION_S`: the van stays in a lane for
minutes), and a heading error can only grow through the curvature's random walk in the
arclength. With the suspension model the road's bank follows the design rule ``e = K kappa``
(superelevation proportional to curvature, ``K = e_max R_min``, learnt from the drive), capped
at :data:`SUPERELEVATION_MAX` as built roads cap it (a hairpin far tighter than ``R_min`` is
banked at ``e_max``, not beyond), within a tolerance: critically damped about it at
:data:`BANK_TIE_HZ`, the road noise's stationary
deviation ``sqrt(q / (4 w_k^3))`` is 5 mrad at the default ``q``. It is what tells a curvature
from a bank in the lateral specific force. A swarm held to a level road
(``bank_reversion_hz > 0``: weak lever arms) keeps that prior instead, and ``K`` goes unused:
with one IMU only a prior tells a bank from a curvature, and a gain learnt from the drive's
first seconds held the bank worse than the level road did (docs/road_model.md). Everything
else (the yaw's Euler kinematics, the swarm's and GPS' measurements) is as in the kinematic
model.

Discretisation: classical RK4 with the noise held over the step (:attr:`VehicleModel.step`),
exact enough at 100 Hz that the truncation error is far below the process noise; calling it with
a fraction of a step evaluates the state between nodes, so each accelerometer sample is
modelled at its own time stamp (DESIGN.md).
"""
from __future__ import annotations

import functools
from dataclasses import astuple, dataclass, fields

import casadi as ca
import numpy as np

from models import aiding, frames, names, swarm

NONHOLONOMIC_MODES = ("hard", "soft")
ATTITUDE_MODELS = ("kinematic", "suspension")
VEHICLE_MODELS = ("kinematic", "lateral", "road")
LANE_KEEPING_HZ = 0.3           # Hz, the road model's heading-to-road poles (w_l / 2 pi)
OFFSET_REVERSION_S = 120.0      # s, 1 / p_0: the lateral offset's slow return to the line
OFFSET_SPEED_MS = 2.0           # m/s, v_1: no offset feedback at a standstill
HEADING_SPEED_MS = 1.0          # m/s, v_0: the offset angle's regularisation
CURVATURE_NOISE_SPEED_MS = 0.1  # m/s, eps of g(u)
BANK_TIE_HZ = 0.16              # Hz, w_k / 2 pi: the bank's return to the design rule
SUPERELEVATION_MAX = 0.08       # e_max, the design rule's cap (rise per width)
TIGHT_CURVE_RADIUS_M = 128.0    # m, R_t: the curvature slope's noise grows in tighter curves
LATERAL_LAG_S = 0.2             # s, tau of eq. (L): the yaw acceleration's lag


@dataclass(frozen=True)
class VehicleConfig:
    """The structure of a vehicle model (what gets compiled; one build per configuration).

    Parameters
    ----------
    n_sensors : int
        Accelerometers whose biases are states, >= 0.
    nonholonomic : {"soft", "hard"}
        Lateral/vertical body velocity as small damped dynamics, or constrained to zero.
    attitude : {"suspension", "kinematic"}
        Roll/pitch driven by load transfer through the suspension, or a pure random walk on the
        angular acceleration.
    earth_rotation : bool
        Coriolis and Earth-rate terms in the measurement model (off reproduces the seed).
    slip_gradient : float
        Side-slip equilibrium of the soft lateral mode, rad per m/s^2 (0: none).
    gps_error_tau_s : float or None
        Correlation time of the GPS error states, s (None: no such states).
    n_gyros : int
        Gyro axes whose biases are states, >= 0 (0: no gyro).
    odometer : bool
        The odometer's scale factor as a state.
    vehicle_model : {"kinematic", "lateral", "road"}
        The yaw line: a random walk on the yaw acceleration, a random walk on the lateral
        acceleration of ``O_B`` with the yaw rate following it, or the road's geometry in the
        arclength and the driver's offset from it (module docstring).
    axis_errors : bool
        Each accelerometer's scale error and misalignment as states (random constants), for a
        swarm whose scales and axes are nominal only (module docstring).
    """

    n_sensors: int = 12
    nonholonomic: str = "soft"
    attitude: str = "suspension"
    earth_rotation: bool = True
    slip_gradient: float = 0.0
    gps_error_tau_s: float | None = None
    n_gyros: int = 0
    odometer: bool = False
    vehicle_model: str = "kinematic"
    axis_errors: bool = False

    def __post_init__(self):
        if not isinstance(self.n_sensors, (int, np.integer)) or self.n_sensors < 0:
            raise ValueError(f"n_sensors must be a non-negative integer, got {self.n_sensors!r}")
        if not isinstance(self.n_gyros, (int, np.integer)) or self.n_gyros < 0:
            raise ValueError(f"n_gyros must be a non-negative integer, got {self.n_gyros!r}")
        if self.nonholonomic not in NONHOLONOMIC_MODES:
            raise ValueError(f"nonholonomic must be one of {NONHOLONOMIC_MODES}, "
                             f"got {self.nonholonomic!r}")
        if self.attitude not in ATTITUDE_MODELS:
            raise ValueError(f"attitude must be one of {ATTITUDE_MODELS}, got {self.attitude!r}")
        if self.vehicle_model not in VEHICLE_MODELS:
            raise ValueError(f"vehicle_model must be one of {VEHICLE_MODELS}, "
                             f"got {self.vehicle_model!r}")
        if self.axis_errors and not self.n_sensors:
            raise ValueError("axis_errors needs accelerometers (n_sensors > 0)")
        if self.gps_error_tau_s is not None and not self.gps_error_tau_s > 0:
            raise ValueError(f"gps_error_tau_s must be positive or None, got {self.gps_error_tau_s!r}")

    @property
    def suspension(self) -> bool:
        return self.attitude == "suspension"

    @property
    def road(self) -> bool:
        return self.vehicle_model == "road"

    @property
    def gps_error(self) -> bool:
        return self.gps_error_tau_s is not None

    def state_names(self) -> tuple[str, ...]:
        return names.state_names(self.n_sensors, self.suspension, self.gps_error,
                                 self.n_gyros, self.odometer, self.road, self.axis_errors)


@dataclass(frozen=True)
class VehicleParameters:
    """Per-vehicle numbers of the model, passed to the compiled functions as ``theta``.

    Defaults describe a loaded panel van. Frequencies in Hz, gradients in rad per m/s^2.
    """

    roll_frequency_hz: float = 1.2
    roll_damping: float = 0.4
    roll_gradient: float = np.radians(5.0) / 9.81     # 5 deg/g
    pitch_frequency_hz: float = 1.4
    pitch_damping: float = 0.4
    pitch_gradient: float = np.radians(2.0) / 9.81    # 2 deg/g
    suspension_lag_s: float = 0.05
    lateral_frequency_hz: float = 1.0                 # soft nonholonomic mode, lateral
    lateral_damping: float = 0.7
    heave_frequency_hz: float = 1.3                   # soft nonholonomic mode, vertical
    heave_damping: float = 0.35
    bank_reversion_hz: float = 0.0                    # 0: the road's bank a random walk
    grade_reversion_hz: float = 0.0                   # 0: the road's grade a random walk
    heave_reversion_hz: float = 0.1                   # p_h / 2 pi of (H); 0: the heave a walk

    def vector(self) -> np.ndarray:
        """The parameters as the ``theta`` input, shape (P,)."""
        return np.array(astuple(self), float)

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


def noise_names(config: VehicleConfig) -> tuple[str, ...]:
    """Names of the process-noise inputs ``w`` in order."""
    road = ("w_road_roll", "w_road_pitch") if config.suspension else ()
    road += ("w_kappa_s",) if config.road else ()
    gps = tuple(f"w_{g}" for g in names.GPS_ERROR_STATE) if config.gps_error else ()
    return (("w_jx", "w_jy", "w_jz", "w_alx", "w_aly", "w_alz") + road
            + tuple(f"w_{b}" for b in names.bias_names(config.n_sensors))
            + tuple(f"w_{b}" for b in names.gyro_bias_names(config.n_gyros)) + gps)


@dataclass(frozen=True)
class VehicleModel:
    """Compiled functions of one vehicle configuration (build with :func:`vehicle_model`).

    Attributes
    ----------
    ode : ``(x[nx], w[nw], theta[P]) -> xdot[nx]``
    step : ``(x[nx], w[nw], dt, theta[P]) -> x_next[nx]``, RK4 over ``dt`` seconds
    step_jacobian : ``(x, w, dt, theta) -> (jac_x[nx x nx], jac_w[nx x nw])``
    accel : ``(x, origin[3], positions[3xS], axes[3xS], scale[S]) -> xi[S]``, eq. (7) with the
        biases taken from the state; with axis errors two more inputs, ``tangent_a[3xS],
        tangent_b[3xS]``, and the scale errors and misalignments of the state (E)
    accel_jacobian : same inputs ``-> jac_x[S x nx]``
    gps : ``(x, antenna_b[3]) -> p_ant_n[3]``, the antenna position ``p_n + mat_nb antenna_b``
    gps_jacobian : same inputs ``-> jac_x[3 x nx]``
    nonholonomic : ``(x) -> c[4]`` = ``(v_by - v_eq, v_bz - v_zeq, a_by, a_bz)``, the body
        velocity's departures from what the wheels allow; the hard constraint holds the first
        at zero, the soft mode bounds the first two
    gyro : ``(x, origin[3], axes[3xG], scale[G], tau) -> w[G]``, eq. (G) of
        :mod:`models.aiding` with the gyro biases from the state, ``tau`` s after the state's
        time to first order in its own derivative (``omega_b + tau alpha_b``); None without
        gyro states
    odometer : ``(x, tau) -> v``, eq. (O) with the scale from the state, ``k (v_bx + tau
        a_bx)``; None without the odometer state
    gyro_jacobian, odometer_jacobian : the same inputs ``-> jac_x``
    """

    config: VehicleConfig
    state_names: tuple[str, ...]
    noise_names: tuple[str, ...]
    ode: ca.Function
    step: ca.Function
    step_jacobian: ca.Function
    accel: ca.Function
    accel_jacobian: ca.Function
    gps: ca.Function
    gps_jacobian: ca.Function
    nonholonomic: ca.Function
    gyro: ca.Function | None = None
    gyro_jacobian: ca.Function | None = None
    odometer: ca.Function | None = None
    odometer_jacobian: ca.Function | None = None

    @property
    def nx(self) -> int:
        return len(self.state_names)

    @property
    def nw(self) -> int:
        return len(self.noise_names)

    def index(self, *wanted: str) -> list[int]:
        """Indices of state names (see :func:`models.names.index`)."""
        return names.index(self.state_names, *wanted)


def _equilibria(config: VehicleConfig, get: dict):
    """The lateral and vertical body velocities ``(v_eq, vz_eq)`` m/s the wheels allow: the rear
    axle's side slip ``-k_slip v_bx a_lat`` and the body-z component ``v_bx sin(theta_s)`` of the
    velocity along the road with the body pitched by ``theta_s = pitch - road_pitch`` on its
    suspension (0 with the kinematic attitude model)."""
    a_lat = get["ay"] + get["wz"] * get["vx"] - get["wx"] * get["vz"]     # lateral, of O_B
    v_eq = -config.slip_gradient * get["vx"] * a_lat
    vz_eq = get["vx"] * ca.sin(get["pitch"] - get["road_pitch"]) if config.suspension else 0.0
    return v_eq, vz_eq


def _dynamics(config: VehicleConfig, x, w, theta):
    """Right-hand side of the continuous dynamics (module docstring), symbolic."""
    sn = config.state_names()
    nn = noise_names(config)
    get = {k: x[i] for i, k in enumerate(sn)}
    par = {k: theta[i] for i, k in enumerate(VehicleParameters.names())}
    euler = ca.vertcat(get["yaw"], get["pitch"], get["roll"])
    v_b = ca.vertcat(get["vx"], get["vy"], get["vz"])
    a_b = ca.vertcat(get["ax"], get["ay"], get["az"])
    omega = ca.vertcat(get["wx"], get["wy"], get["wz"])
    alpha = ca.vertcat(get["alx"], get["aly"], get["alz"])
    euler_rate = frames.euler_rates_from_body_rate(get["pitch"], get["roll"], omega)

    p_dot = ca.mtimes(frames.mat_nb(euler[0], euler[1], euler[2]), v_b)
    a_lat = get["ay"] + get["wz"] * get["vx"] - get["wx"] * get["vz"]     # lateral, of O_B
    # the vertical mode in both nonholonomic modes (the body heaves on its suspension)
    wh = 2 * ca.pi * par["heave_frequency_hz"]
    zh = par["heave_damping"]
    v_eq, vz_eq = _equilibria(config, get)
    heave_rate = get["vz"] - vz_eq                      # h', the heave's rate
    jerk_z = -2 * zh * wh * get["az"] - wh ** 2 * heave_rate + w[2]
    if config.suspension:                               # (H): the heave bounded
        ph = 2 * ca.pi * par["heave_reversion_hz"]
        jerk_z -= ph * (get["az"] + 2 * zh * wh * heave_rate + wh ** 2 * get["heave"])
    jerk_y = w[1]                                       # hard: v_by = v_eq constrained
    if config.nonholonomic == "soft":
        wl = 2 * ca.pi * par["lateral_frequency_hz"]
        zl = par["lateral_damping"]
        jerk_y = -2 * zl * wl * get["ay"] - wl ** 2 * (get["vy"] - v_eq) + w[1]
    jerk = ca.vertcat(w[0], jerk_y, jerk_z)
    alpha_dot = w[3:6]
    road_dot = []
    if config.suspension:
        wr = 2 * ca.pi * par["roll_frequency_hz"]
        wp = 2 * ca.pi * par["pitch_frequency_hz"]
        a_lon = get["ax"] - get["wz"] * get["vy"] + get["wy"] * get["vz"]
        phi_s = get["roll"] - get["road_roll"]
        phi_s_dot = euler_rate[2] - get["road_roll_rate"]
        theta_s = get["pitch"] - get["road_pitch"]
        theta_s_dot = euler_rate[1] - get["road_pitch_rate"]
        alx_susp = (-wr ** 2 * (phi_s - par["roll_gradient"] * a_lat)
                    - 2 * par["roll_damping"] * wr * phi_s_dot)
        aly_susp = (-wp ** 2 * (theta_s + par["pitch_gradient"] * a_lon)
                    - 2 * par["pitch_damping"] * wp * theta_s_dot)
        tau = par["suspension_lag_s"]
        alpha_dot = ca.vertcat((alx_susp - get["alx"]) / tau + w[3],
                               (aly_susp - get["aly"]) / tau + w[4],
                               w[5])
        wb = 2 * ca.pi * par["bank_reversion_hz"]       # critically damped about a level road
        wg = 2 * ca.pi * par["grade_reversion_hz"]      # the same for the grade
        roll_eq = roll_eq_rate = roll_eq_acc = 0.0
        if config.road:             # about the design rule, unless held to a level road
            tie = ca.if_else(par["bank_reversion_hz"] > 0, 0.0, 1.0)
            wb = tie * 2 * ca.pi * BANK_TIE_HZ + (1 - tie) * wb
            u = _foot_speed(get, p_dot)
            kap, kap_s = get["kappa"], get["dkappa"]
            kap_s_dot = _curvature_slope_rate(kap, u, w[nn.index("w_kappa_s")])
            roll_eq, roll_eq_rate, roll_eq_acc = _bank_rule(
                tie * get["bank_gain"], kap, u * kap_s, get["ax"] * kap_s + u * kap_s_dot)
        road_dot = [get["road_roll_rate"], get["road_pitch_rate"],
                    roll_eq_acc + w[6] - wb ** 2 * (get["road_roll"] - roll_eq)
                    - 2 * wb * (get["road_roll_rate"] - roll_eq_rate),
                    w[7] - wg ** 2 * get["road_pitch"] - 2 * wg * get["road_pitch_rate"],
                    heave_rate]                         # the heave, (H)
    if config.vehicle_model == "lateral":
        alpha_dot = ca.vertcat(alpha_dot[0], alpha_dot[1],
                               _lateral_yaw_dynamics(get, w[5], jerk_y, LATERAL_LAG_S))
    road_model_dot = []
    if config.road:
        alz_dot, road_model_dot = _road_dynamics(get, w[5], w[nn.index("w_kappa_s")],
                                                 p_dot, euler_rate[0])
        alpha_dot = ca.vertcat(alpha_dot[0], alpha_dot[1], alz_dot)
    first_bias = nn.index(f"w_{names.bias_names(1)[0]}") if config.n_sensors else 0
    bias_dot = w[first_bias:first_bias + config.n_sensors] if config.n_sensors else ca.SX(0, 1)
    aiding_dot = []
    if config.n_gyros:
        first_gyro = nn.index(f"w_{names.gyro_bias_names(1)[0]}")
        aiding_dot.append(w[first_gyro:first_gyro + config.n_gyros])     # random walks
    if config.odometer:
        aiding_dot.append(ca.SX.zeros(1))                                # a random constant
    if config.axis_errors:
        aiding_dot.append(ca.SX.zeros(3 * config.n_sensors))             # random constants
    gps_dot = []
    if config.gps_error:
        g = ca.vertcat(*(get[k] for k in names.GPS_ERROR_STATE))
        w_g = ca.vertcat(*(w[nn.index(f"w_{k}")] for k in names.GPS_ERROR_STATE))
        gps_dot = [-g / config.gps_error_tau_s + w_g]                      # Gauss-Markov
    return ca.vertcat(p_dot, get["vx"], euler_rate, a_b, jerk, alpha, alpha_dot,
                      *road_dot, *road_model_dot, bias_dot, *aiding_dot, *gps_dot)


def road_coefficients(speed2):
    """The driver's feedback gains ``(c0, c1, c2, c3)`` of the road model at the squared
    horizontal speed ``speed2`` (m^2/s^2; symbolic or float): poles ``(lambda + p_0)(lambda +
    w_l)^3`` (module docstring), with ``c0 = w_l^3 p_0 v^2 / (v^2 + v_1^2)^(3/2)``, ``~ w_l^3
    p_0 / v`` in motion and smooth through a standstill, where it vanishes."""
    wl, p0 = 2 * np.pi * LANE_KEEPING_HZ, 1.0 / OFFSET_REVERSION_S
    c0 = wl ** 3 * p0 * speed2 / (speed2 + OFFSET_SPEED_MS ** 2) ** 1.5
    return c0, wl ** 3 + 3 * wl ** 2 * p0, 3 * wl ** 2 + 3 * wl * p0, 3 * wl + p0


def _curvature_slope_rate(kappa, u, w_kappa):
    """``kappa_s' = h(kappa) g(u) w_k``: a random walk in the arclength, whose noise grows as
    ``h(kappa) = 1 + (kappa R_t)^2`` in curves tighter than :data:`TIGHT_CURVE_RADIUS_M`, where
    clothoids are short and steep (a hairpin's); the road dynamics and the bank's tie share it."""
    return (1 + (kappa * TIGHT_CURVE_RADIUS_M) ** 2) * _curvature_gain(u) * w_kappa


def _bank_rule(gain, kappa, kappa_dot, kappa_acc):
    """``(roll_eq, roll_eq', roll_eq'')`` of the capped design rule ``-e_max sat(K kappa /
    e_max)``, ``sat(z) = z / (1 + z^8)^(1/8)`` (:data:`SUPERELEVATION_MAX`), from the curvature
    and its first two time derivatives (symbolic; ``K`` constant)."""
    e_max = SUPERELEVATION_MAX
    z, z_dot, z_acc = (gain * q / e_max for q in (kappa, kappa_dot, kappa_acc))
    soft = 1 + z ** 8
    sat, sat_1, sat_2 = z * soft ** -0.125, soft ** -1.125, -9 * z ** 7 * soft ** -2.125
    return -e_max * sat, -e_max * sat_1 * z_dot, -e_max * (sat_2 * z_dot ** 2 + sat_1 * z_acc)


def _curvature_gain(u):
    """``g(u) = (u^2 + eps^2)^(1/4) - eps^(1/2)``: a random walk in the arclength in time."""
    eps = CURVATURE_NOISE_SPEED_MS
    return (u ** 2 + eps ** 2) ** 0.25 - np.sqrt(eps)


def _foot_speed(get: dict, p_dot, parts: bool = False):
    """``u`` (with ``parts``: ``(u, along, across)``): the foot point's speed along the reference line and the ENU
    velocity ``p_dot`` along and across the road's heading, m/s (symbolic)."""
    psi_r = get["road_yaw"]
    along = p_dot[0] * ca.cos(psi_r) + p_dot[1] * ca.sin(psi_r)
    across = -p_dot[0] * ca.sin(psi_r) + p_dot[1] * ca.cos(psi_r)
    u = along * (1 + get["kappa"] * get["d"])     # along / (1 - kappa d), first order
    return (u, along, across) if parts else u


def _lateral_yaw_dynamics(get: dict, w_lat, jerk_y, tau):
    """``alpha_z'`` of the lateral yaw prior (module docstring, (L)): the yaw acceleration
    follows, through the lag ``tau``, the one that makes the lateral acceleration's derivative
    the white ``w_lat``; ``jerk_y`` is ``a_by'`` (symbolic)."""
    vx = get["vx"]
    target = ((w_lat - jerk_y - get["wz"] * get["ax"] + get["alx"] * get["vz"]
               + get["wx"] * get["az"]) * vx / (vx ** 2 + HEADING_SPEED_MS ** 2))
    return (target - get["alz"]) / tau


def _road_dynamics(get: dict, w_steer, w_kappa, p_dot, yaw_rate):
    """``(alpha_z', [psi_r', kappa', kappa_s', d'])`` of the road model (module docstring),
    symbolic; ``p_dot`` the ENU velocity (3,), ``yaw_rate`` the Euler yaw rate."""
    kap, kap_s, d = get["kappa"], get["dkappa"], get["d"]
    u, along, across = _foot_speed(get, p_dot, parts=True)
    delta = across / ca.sqrt(along ** 2 + across ** 2 + HEADING_SPEED_MS ** 2)
    r = yaw_rate - u * kap
    j = get["alz"] - get["ax"] * kap - u ** 2 * kap_s
    c0, c1, c2, c3 = road_coefficients(along ** 2 + across ** 2)
    alz_dot = w_steer - c0 * d - c1 * delta - c2 * r - c3 * j
    return alz_dot, [u * kap, u * kap_s, _curvature_slope_rate(kap, u, w_kappa), across,
                     ca.SX.zeros(1)]


def _rk4(f, x, w, dt, theta):
    k1 = f(x, w, theta)
    k2 = f(x + dt / 2 * k1, w, theta)
    k3 = f(x + dt / 2 * k2, w, theta)
    k4 = f(x + dt * k3, w, theta)
    return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


@functools.lru_cache(maxsize=None)
def vehicle_model(config: VehicleConfig = VehicleConfig()) -> VehicleModel:
    """Build (once per configuration, then cached) the compiled vehicle model."""
    sn = config.state_names()
    nn = noise_names(config)
    x = ca.SX.sym("x", len(sn))
    w = ca.SX.sym("w", len(nn))
    theta = ca.SX.sym("theta", len(VehicleParameters.names()))
    dt = ca.SX.sym("dt")
    ode = ca.Function("vehicle_ode", [x, w, theta], [_dynamics(config, x, w, theta)],
                      ["x", "w", "theta"], ["xdot"])
    x_next = _rk4(ode, x, w, dt, theta)
    step = ca.Function("vehicle_step", [x, w, dt, theta], [x_next],
                       ["x", "w", "dt", "theta"], ["x_next"])
    step_jac = ca.Function("vehicle_step_jacobian", [x, w, dt, theta],
                           [ca.jacobian(x_next, x), ca.jacobian(x_next, w)],
                           ["x", "w", "dt", "theta"], ["jac_x", "jac_w"])

    def part(group):
        return x[names.block(sn, group)]

    s = config.n_sensors
    origin = ca.SX.sym("origin", 3)
    positions, axes = ca.SX.sym("positions", 3, s), ca.SX.sym("axes", 3, s)
    scale = ca.SX.sym("scale", s)
    f_o, m = swarm.motion_terms_sym(part(names.EULER), part(names.VELOCITY),
                                    part(names.ACCELERATION), part(names.RATE),
                                    part(names.ANGULAR_ACCELERATION), part(names.POSITION),
                                    origin, earth_rotation=config.earth_rotation)
    first_bias = sn.index(names.bias_names(1)[0]) if s else 0
    bias = x[first_bias:first_bias + s] if s else ca.SX(0, 1)
    accel_in = [x, origin, positions, axes, scale]
    accel_names = ["x", "origin", "positions", "axes", "scale"]
    if config.axis_errors:                  # (7) with the axis errors of the state (E)
        t_a, t_b = ca.SX.sym("tangent_a", 3, s), ca.SX.sym("tangent_b", 3, s)
        err = x[names.block(sn, names.axis_error_names(s))]
        ks, ma, mb = err[:s], err[s:2 * s], err[2 * s:]
        axes = axes + t_a * ca.repmat(ma.T, 3, 1) + t_b * ca.repmat(mb.T, 3, 1)
        scale = scale * (1 + ks)
        accel_in += [t_a, t_b]
        accel_names += ["tangent_a", "tangent_b"]
    xi = swarm.readings_sym(f_o, m, positions, axes, bias, scale)
    accel = ca.Function("vehicle_accel", accel_in, [xi], accel_names, ["xi"])
    accel_jac = ca.Function("vehicle_accel_jacobian", accel_in, [ca.jacobian(xi, x)],
                            accel_names, ["jac_x"])

    antenna = ca.SX.sym("antenna_b", 3)
    euler = part(names.EULER)
    p_ant = part(names.POSITION) + ca.mtimes(frames.mat_nb(euler[0], euler[1], euler[2]),
                                             antenna)
    if config.gps_error:
        p_ant = p_ant + part(names.GPS_ERROR_STATE)
    gps = ca.Function("vehicle_gps", [x, antenna], [p_ant], ["x", "antenna_b"], ["p_ant_n"])
    gps_jac = ca.Function("vehicle_gps_jacobian", [x, antenna], [ca.jacobian(p_ant, x)],
                          ["x", "antenna_b"], ["jac_x"])
    get = {k: x[i] for i, k in enumerate(sn)}
    v_eq, vz_eq = _equilibria(config, get)
    nh = ca.Function("vehicle_nonholonomic", [x],
                     [ca.vertcat(get["vy"] - v_eq, get["vz"] - vz_eq, get["ay"], get["az"])],
                     ["x"], ["c"])
    aiding = _aiding_functions(config, x, part)
    return VehicleModel(config, sn, nn, ode, step, step_jac, accel, accel_jac, gps, gps_jac, nh,
                        *aiding)


def _aiding_functions(config: VehicleConfig, x, part) -> tuple:
    """``(gyro, gyro_jacobian, odometer, odometer_jacobian)`` of :class:`VehicleModel` (None
    where the configuration has no such states)."""
    sn = config.state_names()
    tau = ca.SX.sym("tau")
    gyro = gyro_jac = odo = odo_jac = None
    if config.n_gyros:
        g = config.n_gyros
        origin = ca.SX.sym("origin", 3)
        axes, scale = ca.SX.sym("axes", 3, g), ca.SX.sym("scale", g)
        bias = x[names.block(sn, names.gyro_bias_names(g))]
        omega = part(names.RATE) + tau * part(names.ANGULAR_ACCELERATION)
        w = aiding.gyro_readings_sym(part(names.EULER), omega, origin, axes, bias, scale,
                                     config.earth_rotation)
        ins, labels = [x, origin, axes, scale, tau], ["x", "origin", "axes", "scale", "tau"]
        gyro = ca.Function("vehicle_gyro", ins, [w], labels, ["w"])
        gyro_jac = ca.Function("vehicle_gyro_jacobian", ins, [ca.jacobian(w, x)], labels,
                               ["jac_x"])
    if config.odometer:
        v_b = part(names.VELOCITY) + tau * part(names.ACCELERATION)
        v = aiding.odometer_speed_sym(v_b, x[sn.index(names.ODOMETER_STATE[0])])
        odo = ca.Function("vehicle_odometer", [x, tau], [v], ["x", "tau"], ["v"])
        odo_jac = ca.Function("vehicle_odometer_jacobian", [x, tau], [ca.jacobian(v, x)],
                              ["x", "tau"], ["jac_x"])
    return gyro, gyro_jac, odo, odo_jac
