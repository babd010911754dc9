"""The reference GPS/INS: a tactical-grade navigation solution, with its errors.

Each output is the truth plus a slowly varying first-order Gauss-Markov error and white noise
(position, velocity, attitude), or a constant turn-on bias plus white noise (the gyro's angular
rate and the accelerometers' specific force), sampled at ``rate_hz``. White noise of density
``N`` at rate ``f_s`` has standard deviation ``N sqrt(f_s)`` (:func:`models.sim.sensors.white_noise_std`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from models.records import NavTrack
from models.sim.gps import gauss_markov
from models.sim.sensors import UG, white_noise_std

ARCSEC = np.pi / 180 / 3600


@dataclass(frozen=True)
class ReferenceSpec:
    """Errors of a GPS/INS solution (standard deviations; GM = Gauss-Markov, per axis).

    Attributes
    ----------
    rate_hz : float, Hz
    pos_gm_h_m, pos_gm_v_m, pos_white_m, pos_tau_s : position error, m and s
    vel_gm_ms, vel_white_ms : velocity error, m/s (same correlation time as the position)
    att_gm_rad : (3,) rad, (yaw, pitch, roll) slowly varying error;  att_white_rad : (3,) rad
    att_tau_s : float, s
    gyro_density_rads_rthz, gyro_bias_rads : angular rate white noise and constant bias
    accel_density_ms2_rthz, accel_bias_ms2 : specific force white noise and constant bias
    """

    name: str
    rate_hz: float = 100.0
    pos_gm_h_m: float = 0.02
    pos_gm_v_m: float = 0.03
    pos_white_m: float = 0.003
    pos_tau_s: float = 100.0
    vel_gm_ms: float = 0.005
    vel_white_ms: float = 0.003
    att_gm_rad: tuple[float, float, float] = (float(np.radians(0.02)), float(np.radians(0.007)),
                                              float(np.radians(0.007)))
    att_white_rad: tuple[float, float, float] = (float(np.radians(0.005)),
                                                 float(np.radians(0.002)),
                                                 float(np.radians(0.002)))
    att_tau_s: float = 300.0
    gyro_density_rads_rthz: float = float(np.radians(0.1) / 60)      # 0.1 deg/sqrt(h) ARW
    gyro_bias_rads: float = float(np.radians(1.0) / 3600)            # 1 deg/h
    accel_density_ms2_rthz: float = 50 * UG
    accel_bias_ms2: float = 100 * UG


REFERENCE_PRESETS = {"tactical": ReferenceSpec("tactical")}


def reference_track(truth: NavTrack, spec: ReferenceSpec, rng: np.random.Generator) -> NavTrack:
    """The reference solution: ``truth`` (sampled at ``spec.rate_hz``) plus the errors of
    ``spec``; yaw wrapped to ``[-pi, pi)``."""
    n = len(truth)
    dt = 1.0 / spec.rate_hz
    pos = (gauss_markov(n, dt, [spec.pos_gm_h_m, spec.pos_gm_h_m, spec.pos_gm_v_m],
                        spec.pos_tau_s, rng) + rng.normal(size=(n, 3)) * spec.pos_white_m)
    vel = (gauss_markov(n, dt, [spec.vel_gm_ms] * 3, spec.pos_tau_s, rng)
           + rng.normal(size=(n, 3)) * spec.vel_white_ms)
    att = (gauss_markov(n, dt, spec.att_gm_rad, spec.att_tau_s, rng)
           + rng.normal(size=(n, 3)) * np.asarray(spec.att_white_rad))
    gyro = (rng.normal(size=3) * spec.gyro_bias_rads
            + rng.normal(size=(n, 3)) * white_noise_std(spec.gyro_density_rads_rthz, spec.rate_hz))
    acc = (rng.normal(size=3) * spec.accel_bias_ms2
           + rng.normal(size=(n, 3)) * white_noise_std(spec.accel_density_ms2_rthz, spec.rate_hz))
    euler = truth.euler + att
    euler[:, 0] = (euler[:, 0] + np.pi) % (2 * np.pi) - np.pi
    return NavTrack(t=truth.t.copy(), p_n=truth.p_n + pos, euler=euler, v_n=truth.v_n + vel,
                    omega_b=truth.omega_b + gyro, f_b=truth.f_b + acc)
