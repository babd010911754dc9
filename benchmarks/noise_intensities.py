"""Measure the process-noise intensities of the estimator's vehicle model on the simulator's
truth (the defaults of :class:`mhe.problem.NoiseIntensities`).

The truth motion of a drive is sampled at the accelerometer rate and the residual of each noise
input of the model is reconstructed from it: longitudinal jerk ``d a_bx/dt``; the soft
lateral/vertical mode's residual ``a_b' + 2 z w a_b + w^2 (v_b - v_eq)`` (y, z; the lateral one
about the side-slip equilibrium ``v_eq = -k_slip v_bx a_lat``, the vertical one about the
body-z component of the velocity along the road, ``v_bx sin(theta_s)``, at the heave mode's
frequency and damping, with the heave's third pole, eq. (H) of :mod:`models.vehicle`, on the
simulator's own heave); the angular jerk ``d alpha/dt``
(kinematic model) and the suspension law's residual ``alpha' - (alpha_susp -
alpha) / tau`` with the road's own bank and grade (suspension model); the road's
``d^2 angle / dt^2``. A white input of intensity ``q`` held over a lag ``h`` has discrete
variance ``q / h``, so ``sqrt(q) = std(residual over h) * sqrt(h)``; the residuals are not white
(the driver's accelerations are slow, the road roughness fast), so the figure is printed for
lags from one sample to 5 s, and the defaults take the largest with a margin (the residuals of
the suspension law and of the soft mode are rates only at one sample: their growth with the lag
is the laws' proportional terms, not a slower noise, and is not used). Also printed: the
body-axis lateral and vertical velocity the soft nonholonomic bound must allow.

    python benchmarks/noise_intensities.py [--duration 300] [--seed 3]

Writes benchmarks/results/noise_intensities.json.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from mhe.problem import ESTIMATOR_PARAMETERS, SLIP_GRADIENT, NoiseIntensities
from models.sim import SimConfig, simulate_motion

LAGS_S = (0.01, 0.1, 1.0, 5.0)


def residuals(scenario: str, duration: float, seed: int, rate_hz: float = 100.0) -> dict:
    """The sqrt intensities of every noise input, per lag, and the v_b statistics."""
    par = ESTIMATOR_PARAMETERS
    motion = simulate_motion(SimConfig(scenario=scenario, duration_s=duration, seed=seed))
    dt = 1.0 / rate_hz
    t = np.arange(0.0, duration, dt)
    ev = motion.evaluate(t, specific_force=False)
    a_b, alpha, v_b, omega = ev["a_b"], ev["alpha_b"], ev["v_b"], ev["omega_b"]
    euler, euler_rate = ev["euler"], ev["euler_rate"]
    info = motion.info
    road_roll = np.interp(t, motion.grid_t, -np.arctan(info["superelevation"]))
    road_pitch = np.interp(t, motion.grid_t, -np.arctan(info["grade"]))
    rr_dot, rp_dot = np.gradient(road_roll, dt), np.gradient(road_pitch, dt)
    wr = 2 * np.pi * par.roll_frequency_hz
    wp = 2 * np.pi * par.pitch_frequency_hz
    a_lat = a_b[:, 1] + omega[:, 2] * v_b[:, 0] - omega[:, 0] * v_b[:, 2]
    a_lon = a_b[:, 0] - omega[:, 2] * v_b[:, 1] + omega[:, 1] * v_b[:, 2]
    alx_susp = (-wr ** 2 * (euler[:, 2] - road_roll - par.roll_gradient * a_lat)
                - 2 * par.roll_damping * wr * (euler_rate[:, 2] - rr_dot))
    aly_susp = (-wp ** 2 * (euler[:, 1] - road_pitch + par.pitch_gradient * a_lon)
                - 2 * par.pitch_damping * wp * (euler_rate[:, 1] - rp_dot))
    wl, zl = 2 * np.pi * par.lateral_frequency_hz, par.lateral_damping
    wh, zh = 2 * np.pi * par.heave_frequency_hz, par.heave_damping
    tau = par.suspension_lag_s
    ph = 2 * np.pi * par.heave_reversion_hz
    heave = np.interp(t, motion.grid_t, info["body"].heave)

    def rate(x, k):            # derivative over a lag of k samples
        return (x[k:] - x[:-k]) / (k * dt)

    out = {}
    for h in LAGS_S:
        k = max(1, int(round(h / dt)))
        root = np.sqrt(k * dt)
        v_eq = np.stack([-SLIP_GRADIENT * v_b[:, 0] * a_lat,
                         v_b[:, 0] * np.sin(euler[:, 1] - road_pitch)], axis=1)
        soft = [rate(a_b[:, i], k) + (2 * z * w * a_b[:-k, i]
                                      + w ** 2 * (v_b[:-k, i] - v_eq[:-k, i - 1]))
                for i, w, z in ((1, wl, zl), (2, wh, zh))]
        soft[1] = soft[1] + ph * (a_b[:-k, 2] + 2 * zh * wh * (v_b[:-k, 2] - v_eq[:-k, 1])
                                  + wh ** 2 * heave[:-k])                       # (H)
        susp = [rate(alpha[:, 0], k) - (alx_susp[:-k] - alpha[:-k, 0]) / tau,
                rate(alpha[:, 1], k) - (aly_susp[:-k] - alpha[:-k, 1]) / tau]
        out[f"{h:g}s"] = {
            "jerk_x": float(np.std(rate(a_b[:, 0], k)) * root),
            "jerk_y": float(np.std(soft[0]) * root), "jerk_z": float(np.std(soft[1]) * root),
            "alpha_x_kinematic": float(np.std(rate(alpha[:, 0], k)) * root),
            "alpha_y_kinematic": float(np.std(rate(alpha[:, 1], k)) * root),
            "alpha_x_suspension": float(np.std(susp[0]) * root),
            "alpha_y_suspension": float(np.std(susp[1]) * root),
            "alpha_z": float(np.std(rate(alpha[:, 2], k)) * root),
            "road": float(max(np.std(rate(rr_dot, k)), np.std(rate(rp_dot, k))) * root)}
    out["v_b_rms"] = np.sqrt(np.mean(v_b[:, 1:] ** 2, axis=0)).tolist()
    out["v_b_max"] = np.abs(v_b[:, 1:]).max(axis=0).tolist()
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=300.0)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    result = {s: residuals(s, args.duration, args.seed) for s in ("plain", "mountain")}
    result["defaults"] = NoiseIntensities().__dict__
    for scen in ("plain", "mountain"):
        print(scen)
        for lag in LAGS_S:
            row = result[scen][f"{lag:g}s"]
            print(f"  lag {lag:5g} s: " + "  ".join(f"{k} {v:.3g}" for k, v in row.items()))
        print(f"  v_by, v_bz RMS {result[scen]['v_b_rms']}, max {result[scen]['v_b_max']} m/s")
    print("defaults", result["defaults"])
    out = Path(__file__).parent / "results"
    out.mkdir(exist_ok=True)
    (out / "noise_intensities.json").write_text(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
