"""Canonical names: vehicle states, sensor parameters, file columns.

Every other module takes names and index slices from here rather than counting by hand.

The vehicle state (the seed's eq. (3) plus what eq. (7) needs), in this order:

====================  =====  ===============================================================
name                  unit   meaning
====================  =====  ===============================================================
e, n, u               m      position of ``O_B`` in the ENU navigation frame
s                     m      arclength travelled
yaw, pitch, roll      rad    ZYX Euler angles of the body (FLU) in ENU
vx, vy, vz            m/s    velocity of ``O_B`` relative to the Earth, body axes
ax, ay, az            m/s^2  time derivative of (vx, vy, vz) (body-axis components)
wx, wy, wz            rad/s  angular rate of the body relative to ENU, body axes
alx, aly, alz         rad/s^2 time derivative of (wx, wy, wz)
====================  =====  ===============================================================

With the ``suspension`` attitude model five states follow: the road surface's bank and grade
angles seen by the body and their rates, ``road_roll, road_pitch, road_roll_rate,
road_pitch_rate``, and ``heave`` (m, the body's height over the road under its wheels, the
integral of its vertical velocity relative to the road). With the ``road`` vehicle model five
more follow, the road's own geometry and the vehicle's place on it (:mod:`models.vehicle`):
``road_yaw`` (rad, the heading of the road's reference line at the foot point), ``kappa`` (1/m,
its curvature, positive to the left), ``dkappa`` (1/m^2, the curvature's derivative in the
arclength), ``d`` (m, the lateral offset of ``O_B`` from the reference line, positive to the
left) and ``bank_gain`` (m, the road's superelevation per unit curvature, a constant of its
design). Per-sensor biases ``b00 .. bNN`` (m/s^2) follow; with the optional aiding sensors
then one bias per gyro axis ``bg00 .. bgNN`` (rad/s) and the odometer's scale factor
``odo_scale``; and last, when the GPS error is modelled, its time-correlated part ``gps_e,
gps_n, gps_u`` (m).
"""
from __future__ import annotations

# --- vehicle state -------------------------------------------------------------------------
POSITION = ("e", "n", "u")
ARCLENGTH = ("s",)
EULER = ("yaw", "pitch", "roll")
VELOCITY = ("vx", "vy", "vz")
ACCELERATION = ("ax", "ay", "az")
RATE = ("wx", "wy", "wz")
ANGULAR_ACCELERATION = ("alx", "aly", "alz")
KINEMATIC_STATE = (POSITION + ARCLENGTH + EULER + VELOCITY + ACCELERATION + RATE
                   + ANGULAR_ACCELERATION)
ROAD_STATE = ("road_roll", "road_pitch", "road_roll_rate", "road_pitch_rate")
HEAVE_STATE = ("heave",)      # the body's height on its suspension, m (suspension model)
ROAD_MODEL_STATE = ("road_yaw", "kappa", "dkappa", "d", "bank_gain")   # the road vehicle model's
GPS_ERROR_STATE = ("gps_e", "gps_n", "gps_u")   # time-correlated GPS error, m (ENU)
ODOMETER_STATE = ("odo_scale",)                 # the odometer's scale factor (1: exact)


def bias_names(n_sensors: int) -> tuple[str, ...]:
    """Names of the per-sensor bias states, ``('b00', 'b01', ...)``."""
    return tuple(f"b{i:02d}" for i in range(n_sensors))


def gyro_bias_names(n_gyros: int) -> tuple[str, ...]:
    """Names of the per-gyro-axis bias states, ``('bg00', 'bg01', ...)``."""
    return tuple(f"bg{i:02d}" for i in range(n_gyros))


def axis_error_names(n_sensors: int) -> tuple[str, ...]:
    """Names of the per-sensor axis-error states: the scale errors ``('ks00', ...)`` (fraction),
    then the misalignments along the two tangents of each nominal axis, ``('ma00', ...)`` and
    ``('mb00', ...)`` (rad)."""
    return tuple(f"{p}{i:02d}" for p in ("ks", "ma", "mb") for i in range(n_sensors))


def state_names(n_sensors: int = 0, suspension: bool = False,
                gps_error: bool = False, n_gyros: int = 0,
                odometer: bool = False, road: bool = False,
                axis_errors: bool = False) -> tuple[str, ...]:
    """The full state vector's names for a vehicle model configuration.

    Parameters
    ----------
    n_sensors : int
        Number of accelerometers whose biases are states.
    suspension : bool
        Whether the roll/pitch suspension dynamics (and so the road states and the heave) are
        included.
    gps_error : bool
        Whether the time-correlated GPS error states follow the biases.
    n_gyros : int
        Number of gyro axes whose biases are states (after the accelerometers').
    odometer : bool
        Whether the odometer's scale factor is a state (after the gyro biases).
    road : bool
        Whether the road vehicle model's states (:data:`ROAD_MODEL_STATE`) follow the
        suspension's road states.
    axis_errors : bool
        Whether each accelerometer's scale error and misalignment are states
        (:func:`axis_error_names`, after the aiding states).
    """
    return (KINEMATIC_STATE + (ROAD_STATE + HEAVE_STATE if suspension else ())
            + (ROAD_MODEL_STATE if road else ()) + bias_names(n_sensors)
            + gyro_bias_names(n_gyros) + (ODOMETER_STATE if odometer else ())
            + (axis_error_names(n_sensors) if axis_errors else ())
            + (GPS_ERROR_STATE if gps_error else ()))


def index(names: tuple[str, ...], *wanted: str) -> list[int]:
    """Indices of ``wanted`` in ``names``; raises ``KeyError`` naming the missing one."""
    out = []
    for w in wanted:
        try:
            out.append(names.index(w))
        except ValueError:
            raise KeyError(f"state {w!r} is not in {names}") from None
    return out


def block(names: tuple[str, ...], group: tuple[str, ...]) -> slice:
    """The contiguous slice of ``group`` inside ``names`` (e.g. ``block(x, VELOCITY)``)."""
    first = names.index(group[0])
    if names[first:first + len(group)] != group:
        raise KeyError(f"{group} is not contiguous in {names}")
    return slice(first, first + len(group))


# --- sensor parameters ---------------------------------------------------------------------
SENSOR_PARAMETERS = ("px", "py", "pz", "beta_x", "beta_y", "beta_z", "bias", "scale")

# --- file columns (../shared/FORMATS.md) ---------------------------------------------------
TIME = "t_s"
GPS_COLUMNS = ("t_s", "lat_deg", "lon_deg", "alt_m", "sigma_h_m", "sigma_v_m")
GPS_VELOCITY_COLUMNS = ("ve_ms", "vn_ms", "vu_ms")  # optional extra columns (RTKLIB importer)
REFERENCE_COLUMNS = ("t_s", "lat_deg", "lon_deg", "alt_m", "roll_deg", "pitch_deg", "yaw_deg",
                     "ve_ms", "vn_ms", "vu_ms", "wx_rads", "wy_rads", "wz_rads",
                     "fx_ms2", "fy_ms2", "fz_ms2")
TRAJECTORY_COLUMNS = ("t_s", "lat_deg", "lon_deg", "alt_m", "e_m", "n_m", "u_m",
                      "roll_deg", "pitch_deg", "yaw_deg", "speed_ms",
                      "wx_rads", "wy_rads", "wz_rads", "sigma_e_m", "sigma_n_m", "sigma_u_m",
                      "sigma_roll_deg", "sigma_pitch_deg", "sigma_yaw_deg", "gps_used", "status")

DRIVE_FORMAT = "swarmnav.drive/1"
SWARM_FORMAT = "swarmnav.swarm/1"
SWARM_FRAME = "body FLU, origin at the centre of the rear axle"
