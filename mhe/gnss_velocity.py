"""GNSS velocity: the antenna's ENU velocity, a channel where ``gps.csv`` has the optional
``ve_ms, vn_ms, vu_ms`` columns (Doppler velocity of a receiver, RTKLIB's ``.pos`` with
velocities, the simulator's ``--gps-velocity``).

The model (eq. (V)), ``tau`` s after the node to first order in the state's own derivatives as
the other aiding channels are (:mod:`models.aiding`)::

    v_ant_n = mat_nb(yaw, pitch, roll) ((v_b + tau a_b) + (omega_b + tau alpha_b) x antenna_b)

with Huber weighting (a receiver's velocity has outliers where its fix has). A GNSS velocity is
the heading and speed where the position's differences are noisy: through an outage it tells
the estimator the heading and speed at the gap's edges.
"""
from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from models import frames, names
from mhe.stages import ChannelSamples

VELOCITY_SIGMA_MS = 0.05    # m/s per axis: a u-blox receiver's Doppler velocity (M8 data
#                             sheet: 0.05 m/s), where the file gives no sigma


@functools.lru_cache(maxsize=None)
def velocity_channel(state_names: tuple) -> ca.Function:
    """``(x, antenna_b[3], tau) -> v_ant_n[3]`` of eq. (V) for a state layout."""
    x, tau = ca.SX.sym("x", len(state_names)), ca.SX.sym("tau")
    antenna = ca.SX.sym("antenna_b", 3)

    def part(group):
        return x[names.block(state_names, group)]

    euler = part(names.EULER)
    v_b = part(names.VELOCITY) + tau * part(names.ACCELERATION)
    omega = part(names.RATE) + tau * part(names.ANGULAR_ACCELERATION)
    v_n = ca.mtimes(frames.mat_nb(euler[0], euler[1], euler[2]),
                    v_b + ca.cross(omega, antenna))
    return ca.Function("gnss_velocity_channel", [x, antenna, tau], [v_n],
                       ["x", "antenna_b", "tau"], ["v_ant_n"])


def velocity_samples(gps, keep: np.ndarray, sigma_ms: float) -> ChannelSamples:
    """The kept fixes' velocities (M, 3) m/s with weight ``1 / sigma_ms`` (none where a value
    is missing)."""
    keep = np.asarray(keep, bool)
    v = np.asarray(gps.v_n, float)[keep]
    return ChannelSamples(gps.t[keep], v, np.full(v.shape, 1.0 / sigma_ms))
