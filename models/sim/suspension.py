"""Van dynamics: body roll, pitch and heave on the suspension, and side slip.

Each body mode relative to the road is a damped second-order system (as the vehicle model's
suspension option, :mod:`models.vehicle`), driven by load transfer and by the road's roughness
under the four wheels::

    phi''   + 2 z_r w_r phi'   + w_r^2 phi   = w_r^2 (k_r a_lat + u_r) + 2 z_r w_r u_r'
    theta'' + 2 z_p w_p theta' + w_p^2 theta = w_p^2 (-k_p a_lon + u_p) + 2 z_p w_p u_p'
    h''     + 2 z_h w_h h'     + w_h^2 h     = w_h^2 u_h + 2 z_h w_h u_h'

with the road inputs under the wheels (``z`` wheel elevations from roughness and bumps, ``L``
wheelbase, ``B`` track, and the road's own bank and grade angles)::

    u_r = road_roll  + (z_left - z_right) / B      left side higher: positive roll
    u_p = road_pitch + (z_rear - z_front) / L      front higher: nose up, negative pitch
    u_h = mean of the four wheels

The wheel inputs first pass the unsprung masses and tyres, a second-order low-pass at the wheel
hop frequency (about 10 Hz), so that what reaches the body is what a real suspension passes.
``phi`` and ``theta`` are the body's total roll and pitch; :class:`BodyMotion` reports them
relative to the road (the suspension's deflection), ``phi - road_roll`` and ``theta -
road_pitch``.

Signs (FLU, positive roll lifts the left side, positive pitch is nose-down): turning left
(``a_lat > 0``) the body leans outwards, to the right, which lifts its left side: positive
roll; braking (``a_lon < 0``) pitches the nose down: positive pitch.

Side slip: the rear axle's velocity points slightly outwards of the turn, ``beta = k_slip
a_lat`` between the body's x axis and the velocity of ``O_B`` (yaw = course + beta), so that
``v_by = -v sin(beta) < 0`` in a left turn. With the body pitched on its suspension, ``v_bz =
v sin(theta) + h'`` is not zero either: the nonholonomic constraint holds only approximately.

The modes are integrated with the bilinear (Tustin) transform at the simulation grid step, far
above the modes' frequencies; the result is then one smooth signal the truth splines take over.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal


@dataclass(frozen=True)
class VanParameters:
    """A loaded panel van (the defaults match :class:`models.vehicle.VehicleParameters`).

    Attributes
    ----------
    wheelbase_m : float, m, rear to front axle
    track_m : float, m, wheel track
    axle_height_m : float, m, height of ``O_B`` above the road (wheel radius)
    roll_frequency_hz, roll_damping : float, Hz and damping ratio of the roll mode
    roll_gradient_rad_per_ms2 : float, rad/(m/s^2), steady roll per lateral acceleration (5 deg/g)
    pitch_frequency_hz, pitch_damping : float
    pitch_gradient_rad_per_ms2 : float, rad/(m/s^2), steady pitch per deceleration (2 deg/g)
    heave_frequency_hz, heave_damping : float
    slip_gradient_rad_per_ms2 : float, rad/(m/s^2), rear-axle side slip per lateral
        acceleration (0.2 deg at 3 m/s^2)
    wheel_frequency_hz, wheel_damping : float, the unsprung masses' low-pass on road inputs
    """

    wheelbase_m: float = 3.3
    track_m: float = 1.7
    axle_height_m: float = 0.35
    roll_frequency_hz: float = 1.2
    roll_damping: float = 0.4
    roll_gradient_rad_per_ms2: float = float(np.radians(5.0) / 9.81)
    pitch_frequency_hz: float = 1.4
    pitch_damping: float = 0.4
    pitch_gradient_rad_per_ms2: float = float(np.radians(2.0) / 9.81)
    heave_frequency_hz: float = 1.3
    heave_damping: float = 0.35
    slip_gradient_rad_per_ms2: float = float(np.radians(0.2) / 3.0)
    wheel_frequency_hz: float = 10.0
    wheel_damping: float = 0.7


def second_order_response(u, u_base, dt: float, frequency_hz: float, damping: float):
    """Response ``x`` (K,) of ``x'' + 2 z w x' + w^2 x = w^2 u + 2 z w u_base'`` from rest (the
    forcing ``u`` enters through the spring, the base motion ``u_base`` also through the damper;
    ``u`` includes ``u_base``)."""
    w = 2 * np.pi * frequency_hz
    den = [1.0, 2 * damping * w, w ** 2]
    out = np.zeros(len(u))
    for inp, num, offset in ((u, [w ** 2], u[0]), (u_base, [2 * damping * w, 0.0], 0.0)):
        b, a, _ = signal.cont2discrete((num, den), dt, method="bilinear")
        out += signal.lfilter(np.ravel(b), a, inp - inp[0]) + offset
    return out


@dataclass(frozen=True)
class BodyMotion:
    """The body relative to the road on a time grid: ``roll``, ``pitch`` (rad, the suspension's
    deflection: body minus road angle), ``heave`` (m), ``slip`` (rad, yaw minus course), and
    the road inputs as the body's suspension sees them, ``roll_input`` and ``pitch_input`` (rad:
    the road's bank and grade angles plus the roughness under the wheels, ``u_r`` and ``u_p``
    after the wheels' low-pass), each (K,)."""

    roll: np.ndarray
    pitch: np.ndarray
    heave: np.ndarray
    slip: np.ndarray
    roll_input: np.ndarray
    pitch_input: np.ndarray


def body_motion(dt: float, a_lat, a_lon, wheels, road_roll=0.0, road_pitch=0.0,
                van: VanParameters = VanParameters()) -> BodyMotion:
    """Suspension response on a uniform time grid.

    Parameters
    ----------
    dt : float, s, grid step
    a_lat : (K,) m/s^2, lateral acceleration of the path, positive to the left (``v^2 kappa``)
    a_lon : (K,) m/s^2, longitudinal acceleration, positive speeding up
    wheels : (4, K) m, road elevation under the front-left, front-right, rear-left and
        rear-right wheels (roughness and bumps only)
    road_roll, road_pitch : (K,) rad, the road's bank and grade angles under the van
    van : VanParameters
    """
    def wheel(x):
        x = np.broadcast_to(np.asarray(x, float), np.shape(a_lat))
        return second_order_response(x, x, dt, van.wheel_frequency_hz, van.wheel_damping)

    fl, fr, rl, rr = wheels
    u_r = wheel(road_roll + ((fl + rl) - (fr + rr)) / (2 * van.track_m))
    u_p = wheel(road_pitch + ((rl + rr) - (fl + fr)) / (2 * van.wheelbase_m))
    u_h = wheel((fl + fr + rl + rr) / 4)
    roll = second_order_response(van.roll_gradient_rad_per_ms2 * a_lat + u_r, u_r, dt,
                                 van.roll_frequency_hz, van.roll_damping)
    pitch = second_order_response(-van.pitch_gradient_rad_per_ms2 * a_lon + u_p, u_p, dt,
                                  van.pitch_frequency_hz, van.pitch_damping)
    heave = second_order_response(u_h, u_h, dt, van.heave_frequency_hz, van.heave_damping)
    return BodyMotion(roll=roll - road_roll, pitch=pitch - road_pitch, heave=heave,
                      slip=van.slip_gradient_rad_per_ms2 * np.asarray(a_lat),
                      roll_input=u_r, pitch_input=u_p)
