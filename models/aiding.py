"""The aiding sensors' measurement models: a gyro axis and the odometer (the CAN speed).

A gyro axis ``j`` (unit axis ``beta_j`` in body FLU, scale ``s_j``, bias ``b_j`` rad/s) reads
the body's inertial angular rate about its axis::

    w_j = s_j beta_j . (omega_nb_b + mat_bn Omega_n) + b_j + noise                (G)

``omega_nb_b`` is the body rate relative to the ENU frame (the vehicle state's ``wx, wy,
wz``) and ``Omega_n`` the Earth's rotation in ENU axes at the origin's latitude, the same
``omega_ib`` as the accelerometers' eq. (7) (:mod:`models.swarm`); ``earth_rotation=False``
leaves it out. A gyro has no lever arm: a rigid body turns at one rate everywhere.

The odometer reads the forward speed of ``O_B`` (the rear-axle centre, the mean of the rear
wheels), scaled by the tyres' rolling-radius error ``k``, ``delay`` late::

    v(t) = k v_bx(t - delay) + noise                                             (O)

The delay is a calibrated fixed shift of the samples' times (a sample stamped ``t`` is
modelled at ``t - delay``, :func:`odometer_times`), and a resolution ``r`` (the CAN LSB)
adds the variance ``r^2 / 12`` of uniform quantisation to the noise
(:func:`odometer_sigma`).

Two more come from the vehicle's own state. While it stands still, its body velocity and its
rate relative to the ground are zero, a pseudo-measurement (:mod:`mhe.standstill` detects the
intervals)::

    0 = (v_b, omega_b) + noise                                                   (Z)

The rear wheels roll at ``y = -+B/2`` from ``O_B`` (``B`` the track width), at ``v_bx -+
omega_z B/2`` each (rigid body, no longitudinal slip), with the odometer's scale ``k``; their
difference over the track is the yaw rate::

    (v_rr - v_rl) / B = k omega_z + noise                                        (W)

The front wheels are steered and left out. A left/right difference of the rolling radii would
add ``dk v_bx / B`` to (W); it is not modelled.

Inputs as in :mod:`models.swarm`: ``euler`` (yaw, pitch, roll) rad, ``omega_b`` rad/s, ``v_b``
m/s, ``origin`` (lat0 rad, lon0 rad, alt0 m).
"""
from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from models import frames, names


def inertial_rate_sym(euler, omega_b, origin, earth_rotation: bool = True):
    """``omega_ib_b = omega_nb_b + mat_bn Omega_n`` (3,) rad/s, symbolic."""
    if not earth_rotation:
        return omega_b
    r_bn = frames.mat_nb(euler[0], euler[1], euler[2]).T
    return omega_b + ca.mtimes(r_bn, frames.earth_rate_n(origin[0]))


def gyro_readings_sym(euler, omega_b, origin, axes, bias, scale, earth_rotation: bool = True):
    """Eq. (G) for G axes at once: ``axes`` (3, G), ``bias``, ``scale`` (G,) -> (G,) rad/s."""
    w_ib = inertial_rate_sym(euler, omega_b, origin, earth_rotation)
    return scale * ca.mtimes(axes.T, w_ib) + bias


def odometer_speed_sym(v_b, scale):
    """Eq. (O) without the delay: ``k v_bx`` m/s, symbolic."""
    return scale * v_b[0]


def standstill_sym(v_b, omega_b):
    """Eq. (Z)'s model: ``(v_b, omega_b)`` (6,), m/s then rad/s, symbolic."""
    return ca.vertcat(v_b, omega_b)


def wheel_yaw_rate_sym(omega_b, scale):
    """Eq. (W)'s model: ``k omega_z`` rad/s, symbolic."""
    return scale * omega_b[2]


@functools.lru_cache(maxsize=None)
def state_aiding_functions(state_names: tuple) -> dict:
    """Eqs. (Z) and (W) on a vehicle state of ``state_names`` (:mod:`models.names`), ``tau`` s
    after the state's time to first order in its own derivatives (``v_b + tau a_b``, ``omega_b
    + tau alpha_b``), with their analytic Jacobians:

    ``standstill (x, tau) -> y[6]``, ``standstill_jacobian (x, tau) -> jac_x[6 x nx]``, and,
    where the state has the odometer's scale, ``wheels (x, tau) -> wz`` and
    ``wheels_jacobian``."""
    x, tau = ca.SX.sym("x", len(state_names)), ca.SX.sym("tau")

    def part(group):
        return x[names.block(state_names, group)]

    v_b = part(names.VELOCITY) + tau * part(names.ACCELERATION)
    omega = part(names.RATE) + tau * part(names.ANGULAR_ACCELERATION)
    out = {}
    models = {"standstill": standstill_sym(v_b, omega)}
    if names.ODOMETER_STATE[0] in state_names:
        scale = x[state_names.index(names.ODOMETER_STATE[0])]
        models["wheels"] = wheel_yaw_rate_sym(omega, scale)
    for key, y in models.items():
        out[key] = ca.Function(key, [x, tau], [y], ["x", "tau"], ["y"])
        out[key + "_jacobian"] = ca.Function(key + "_jacobian", [x, tau], [ca.jacobian(y, x)],
                                             ["x", "tau"], ["jac_x"])
    return out


@functools.lru_cache(maxsize=None)
def gyro_function(n_gyros: int, earth_rotation: bool = True) -> ca.Function:
    """Compiled eq. (G): ``(euler[3], omega_b[3], origin[3], axes[3xG], bias[G], scale[G]) ->
    w[G]``."""
    euler, omega, origin = (ca.SX.sym(n, 3) for n in ("euler", "omega_b", "origin"))
    axes = ca.SX.sym("axes", 3, n_gyros)
    bias, scale = ca.SX.sym("bias", n_gyros), ca.SX.sym("scale", n_gyros)
    w = gyro_readings_sym(euler, omega, origin, axes, bias, scale, earth_rotation)
    return ca.Function("gyro", [euler, omega, origin, axes, bias, scale], [w],
                       ["euler", "omega_b", "origin", "axes", "bias", "scale"], ["w"])


# --- numeric, vectorised ---------------------------------------------------------------------
def gyro_readings_np(euler, omega_b, origin_deg, axes, bias, scale,
                     earth_rotation: bool = True) -> np.ndarray:
    """Eq. (G) on arrays: ``euler``, ``omega_b`` (N, 3), ``origin_deg = (lat0_deg, lon0_deg,
    alt0_m)``, ``axes`` (G, 3), ``bias``, ``scale`` (G,) -> readings (N, G) rad/s, noise-free."""
    euler = np.asarray(euler, float).reshape(-1, 3)
    f = gyro_function(len(np.atleast_1d(bias)), bool(earth_rotation)).map(len(euler))
    origin = np.array([np.radians(origin_deg[0]), np.radians(origin_deg[1]), origin_deg[2]])
    w = f(euler.T, np.asarray(omega_b, float).reshape(-1, 3).T,
          np.tile(origin[:, None], (1, len(euler))), np.asarray(axes, float).reshape(-1, 3).T,
          np.asarray(bias, float), np.asarray(scale, float))
    return np.asarray(w).T


def odometer_times(t, delay_s: float) -> np.ndarray:
    """The times (N,) s at which samples stamped ``t`` measure the speed: ``t - delay``."""
    return np.asarray(t, float) - float(delay_s)


def odometer_sigma(noise_ms: float, resolution_ms: float | None) -> float:
    """Per-sample standard deviation (m/s) of the odometer: white noise plus the uniform
    quantisation of a resolution ``r``, ``sqrt(noise^2 + r^2 / 12)``."""
    r = float(resolution_ms or 0.0)
    return float(np.sqrt(noise_ms ** 2 + r ** 2 / 12.0))


def wheel_yaw_rate_np(wheels) -> np.ndarray:
    """The left-hand side of eq. (W) times ``B``: ``v_rr - v_rl`` (N,) m/s from the wheel
    speeds (N, 4) m/s in the order ``rl, rr, fl, fr``."""
    w = np.asarray(wheels, float).reshape(-1, 4)
    return w[:, 1] - w[:, 0]


def wheel_yaw_rate_sigma(noise_ms: float, resolution_ms: float | None, track_m: float
                         ) -> float:
    """Per-sample standard deviation (rad/s) of eq. (W)'s left-hand side: two wheels, each
    with :func:`odometer_sigma`, over the track ``B``."""
    return float(np.sqrt(2.0) * odometer_sigma(noise_ms, resolution_ms) / float(track_m))
