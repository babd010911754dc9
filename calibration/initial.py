"""A coarse initialisation that needs no guess.

The unconstrained linear least squares of eq. (S1) gives the coefficient vector ``w*`` with
``u = s beta``, ``U = u p^T``, the segment biases and, with the rate features, ``dt u``. The
nearest parameters (the seed's premise: sensors at unknown random positions and axes)::

    s = |u|,   beta = u / s,   p = U^T u / |u|^2,   dt = (dt u) . u / |u|^2          (I1)

(``p`` is the least-squares ``p`` of ``U ~ u p^T`` for that ``u``). In directions the drive
did not excite the minimum-norm solution puts ``p`` at 0.
"""
from __future__ import annotations

import numpy as np

from calibration.parameters import SensorParameters
from calibration.statistics import N_BASE, SensorStatistics

MIN_GAIN = 1e-6     # |u| below this: the sensor shows no specific force at all


def coarse_parameters(stats: SensorStatistics) -> tuple[SensorParameters, float]:
    """Eq. (I1): starting parameters and the time-offset step (s; 0 without rate features)."""
    w = stats.linear_solution()
    k = stats.n_bias
    u = w[0:3]
    gain = float(np.linalg.norm(u))
    if gain < MIN_GAIN:
        return SensorParameters(np.zeros(3), np.array([0.0, 0.0, 1.0]), 1.0, w[N_BASE:N_BASE + k]), 0.0
    big_u = w[3:12].reshape(3, 3)
    position = big_u.T @ u / gain ** 2
    dt = coarse_offset(stats) if stats.with_rate else 0.0
    return SensorParameters(position, u / gain, gain, w[N_BASE:N_BASE + k]), dt


def best_start(stats: SensorStatistics, candidates: list[SensorParameters]) -> SensorParameters:
    """The candidate with the least cost (S1) at zero offset step."""
    base = stats.without_rate() if stats.with_rate else stats
    costs = [base.cost(c.coefficients(with_rate=False)) for c in candidates]
    return candidates[int(np.argmin(costs))]


def guess_start(stats: SensorStatistics, position, axis) -> SensorParameters:
    """Parameters from a guessed position and axis, with scale and bias from the linear least
    squares of ``xi = s beta.(f + M p) + b`` for that pose."""
    base = stats.without_rate() if stats.with_rate else stats
    k = base.n_bias
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    # w = T [s, b]: u = s beta, U = s beta p^T, b
    t = np.zeros((base.gram.shape[0], 1 + k))
    t[0:3, 0] = axis
    t[3:12, 0] = np.outer(axis, position).ravel()
    t[N_BASE:N_BASE + k, 1:] = np.eye(k)
    sol, *_ = np.linalg.lstsq(t.T @ base.gram @ t, t.T @ base.moment, rcond=None)
    scale = float(sol[0]) if sol[0] > 0.1 else 1.0
    return SensorParameters(position, axis, scale, sol[1:])


def coarse_offset(stats: SensorStatistics) -> float:
    """The offset step (s) of the lever-arm-free model ``xi ~ u.f + b + dt u.f'``: the linear
    least squares over ``[f, b, f']`` only, better conditioned than the full one (I1)."""
    k = stats.n_bias
    idx = np.r_[0:3, N_BASE:N_BASE + k, N_BASE + k:N_BASE + k + 3]
    g = stats.gram[np.ix_(idx, idx)]
    sol, *_ = np.linalg.lstsq(g, stats.moment[idx], rcond=None)
    u, dtu = sol[0:3], sol[3 + k:6 + k]
    return float(dtu @ u / max(float(u @ u), MIN_GAIN ** 2))
