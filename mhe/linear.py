"""A linear-Gaussian test case for the window machinery, and the Kalman filter it must match.

A constant-velocity model per axis, ``x = [p (d); v (d)]``, driven by white acceleration of
intensity ``q`` held over each stage::

    p+ = p + v dt + w dt^2 / 2,   v+ = v + w dt,   y = p + noise (sigma)

With the arrival prior carried by the (here exact) EKF-style update, the MHE's estimate at a
window's last measured node equals the Kalman filter's filtered estimate, and its last node the
Kalman prediction (DESIGN.md: check the arrival cost against a Kalman filter).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from mhe.stages import Bundle, ChannelSamples, count_slots, place
from mhe.window import Channel, WindowSpec


@dataclass(frozen=True)
class LinearCase:
    """The model's compiled pieces. ``step(x, w, dt, theta)``, ``measure(x, c) -> p``."""

    dim: int
    step: ca.Function
    measure: ca.Function

    @property
    def nx(self) -> int:
        return 2 * self.dim


def linear_case(dim: int = 2) -> LinearCase:
    """Build the constant-velocity model of ``dim`` axes."""
    x, w, dt = ca.SX.sym("x", 2 * dim), ca.SX.sym("w", dim), ca.SX.sym("dt")
    theta = ca.SX.sym("theta", 1)
    p, v = x[:dim], x[dim:]
    step = ca.Function("cv_step", [x, w, dt, theta],
                       [ca.vertcat(p + v * dt + w * dt ** 2 / 2, v + w * dt)])
    c = ca.SX.sym("c", 1)
    measure = ca.Function("cv_measure", [x, c], [p + 0 * c])
    return LinearCase(dim, step, measure)


def transition(case: LinearCase, dt: float, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(A, Q)`` of one stage: ``x+ = A x + noise``, ``Q`` its covariance (noise held)."""
    d = case.dim
    a = np.eye(2 * d)
    a[:d, d:] = dt * np.eye(d)
    g = np.vstack([dt ** 2 / 2 * np.eye(d), dt * np.eye(d)])
    return a, g @ np.diag(np.asarray(q, float) / dt) @ g.T


def simulate_linear(case: LinearCase, k: int, dt: float, q, sigma: float,
                    rng: np.random.Generator, x0=None) -> tuple[np.ndarray, np.ndarray]:
    """A seeded record of the linear-Gaussian case: ``k`` stages of ``dt`` s with process noise
    intensities ``q`` and measurement noise ``sigma``.

    Returns
    -------
    t : (k + 1,) s, the node times;  y : (k, dim) the measurements at the first k nodes
    """
    d = case.dim
    if x0 is None:                        # at the origin, moving at (1, -0.5, 0, ...) m/s
        x0 = np.zeros(2 * d)
        x0[d:d + 2] = (1.0, -0.5)[:d]
    x = np.asarray(x0, float)
    a, qd = transition(case, dt, q)
    xs = []
    for _ in range(k):
        xs.append(x)
        x = a @ x + rng.multivariate_normal(np.zeros(2 * d), qd)
    y = np.array(xs)[:, :d] + sigma * rng.normal(size=(k, d))
    return np.arange(k + 1) * dt, y


def kalman_filter(case: LinearCase, t_nodes, y, sigma, q, x0, p0):
    """Textbook Kalman filter, measurements at the nodes ``y`` (K, d) (NaN = missing).

    Returns ``(filtered (K, nx), predicted (K+1, nx))``: ``filtered[k]`` uses ``y[0..k]``,
    ``predicted[k]`` uses ``y[0..k-1]``.
    """
    h = np.hstack([np.eye(case.dim), np.zeros((case.dim, case.dim))])
    m, p = np.asarray(x0, float), np.asarray(p0, float)
    filt, pred = [], [m]
    for k in range(len(t_nodes) - 1):
        if np.all(np.isfinite(y[k])):
            s = h @ p @ h.T + sigma ** 2 * np.eye(case.dim)
            gain = p @ h.T @ np.linalg.inv(s)
            m = m + gain @ (y[k] - h @ m)
            p = (np.eye(case.nx) - gain @ h) @ p
        filt.append(m)
        a, qd = transition(case, t_nodes[k + 1] - t_nodes[k], q)
        m, p = a @ m, a @ p @ a.T + qd
        pred.append(m)
    return np.array(filt), np.array(pred)


def linear_spec(case: LinearCase, n_stages: int, slots: int = 1, robust: bool = False,
                n_report: int = 1) -> WindowSpec:
    """The window spec of the linear case."""
    return WindowSpec(case.step, (Channel("position", case.measure, slots, robust),),
                      n_stages, tuple(np.ones(case.nx)), n_report=n_report, tol=1e-12,
                      name="cv_window")


def linear_bundle(case: LinearCase, t_nodes, t_meas, y, sigma, q, huber_k=1e6) -> Bundle:
    """Stage data of position fixes ``y`` (M, d) at times ``t_meas`` (M,)."""
    t_nodes = np.asarray(t_nodes, float)
    samples = ChannelSamples(t_meas, y, np.full(np.shape(y), 1.0 / sigma))
    d, counts = place(t_nodes, samples, count_slots(t_nodes, samples.t))
    return Bundle(t_nodes, d, counts[None], np.zeros(1), np.zeros(1), np.sqrt(q), huber_k,
                  np.full(case.nx, -np.inf), np.full(case.nx, np.inf), np.zeros(0), np.zeros(0))
