"""Arrival cost: an EKF-style update of the prior over the stages a window drops.

When a window shifts by ``s`` stages, the prior ``(x_prior, P)`` on its first node is carried over
those stages by the extended Kalman filter of the same stage model, linearised at the window's
solution (so a linear-Gaussian model reproduces the Kalman filter exactly). Stage ``k``'s
measurements depend on ``x_k`` and on the held noise ``ws_k`` (samples between nodes), so the
update is done on the augmented ``z = [x_k; ws_k]`` with prior ``N([m; 0], blkdiag(P, I))``
(``ws`` is the noise normalised to unit variance, :mod:`mhe.window`)::

    e(z) ~ e0 + J (z - z0)                       residuals of the stage, normalised
    S = J P_z J' + R,  R = diag(1 / irls)         (1 for plain rows, min(1, k/|e|) for Huber rows)
    K = P_z J' S^-1
    mu = m_z - K (e0 + J (m_z - z0)),  Sigma = (I - K J) P_z (I - K J)' + K R K'   (Joseph)
    m+ = f(z0) + Phi (mu - z0),  P+ = Phi Sigma Phi',  Phi = [df/dx, df/dws]

Equality node constraints (the hard nonholonomic one) enter as pseudo-measurements with a tiny
sigma.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

PSEUDO_SIGMA = 1e-5     # sigma of an equality constraint used as a measurement, its own units


@dataclass
class StageUpdate:
    """One stage of the EKF-style update.

    Attributes
    ----------
    mu : (nx+nw,) posterior mean of ``[x_k; ws_k]``;  sigma : (nx+nw, nx+nw) its covariance
    m_next : (nx,) predicted mean of ``x_{k+1}``;  p_next : (nx, nx) its covariance
    phi : (nx, nx+nw) transition Jacobian;  z_lin : (nx+nw,) linearisation point
    f_lin : (nx,) ``f(z_lin)``;  nis : float, normalised innovation squared (chi^2-like)
    n_meas : int, rows with information
    """

    mu: np.ndarray
    sigma: np.ndarray
    m_next: np.ndarray
    p_next: np.ndarray
    phi: np.ndarray
    z_lin: np.ndarray
    f_lin: np.ndarray
    nis: float
    n_meas: int


def constraint_jacobian(fn: ca.Function) -> ca.Function:
    """``(x) -> (c, jac_c)`` of a node constraint ``fn(x) -> c``."""
    x = ca.SX.sym("x", fn.numel_in(0))
    c = fn(x)
    return ca.Function(f"{fn.name()}_jac", [x], [c, ca.jacobian(c, x)])


def stage_update(stage_lin: ca.Function, m, p, x_lin, ws_lin, dt, d, theta, sqrt_q, cpar,
                 huber_k, pseudo: ca.Function | None = None, relinearise: bool = False
                 ) -> StageUpdate:
    """Measurement update of stage ``k`` and prediction to node ``k+1`` (module docstring).

    Parameters
    ----------
    stage_lin : ca.Function
        :func:`mhe.window.stage_linearisation`.
    m : (nx,) prior mean of ``x_k``;  p : (nx, nx) its covariance
    x_lin : (nx,) and ws_lin : (nw,)
        Linearisation point (the window's solution; the prior mean with zero noise in an EKF).
    dt : float, s;  d : (nd,) stage data;  theta, sqrt_q, cpar, huber_k : as the window's
    pseudo : ca.Function or None
        ``(x) -> (c, jac_c)`` of an equality node constraint, applied to ``x_k``.
    relinearise : bool
        Iterate the update once more about the posterior mean (iterated EKF).
    """
    m = np.asarray(m, float)
    nx = m.size
    z_lin = np.concatenate([np.asarray(x_lin, float), np.asarray(ws_lin, float)])
    nw = z_lin.size - nx
    m_z = np.concatenate([m, np.zeros(nw)])
    p_z = np.zeros((nx + nw, nx + nw))
    p_z[:nx, :nx] = p
    p_z[nx:, nx:] = np.eye(nw)
    for _ in range(2 if relinearise else 1):
        out = stage_lin(z_lin[:nx], z_lin[nx:], dt, d, theta, sqrt_q, cpar, huber_k)
        e, jx, jw, ew, xn, fx, fw = (np.array(o) for o in out)
        e, ew, xn = e.ravel(), ew.ravel(), xn.ravel()
        jac = np.hstack([jx, jw])
        keep = np.any(jac != 0, axis=1) | (e != 0)
        e, jac, r = e[keep], jac[keep], 1.0 / ew[keep]
        if pseudo is not None:
            c, jc = (np.array(o) for o in pseudo(z_lin[:nx]))
            e = np.concatenate([e, c.ravel() / PSEUDO_SIGMA])
            jac = np.vstack([jac, np.hstack([jc, np.zeros((jc.shape[0], nw))]) / PSEUDO_SIGMA])
            r = np.concatenate([r, np.ones(c.size)])
        innov = -(e + jac @ (m_z - z_lin))
        s_mat = jac @ p_z @ jac.T + np.diag(r)
        pj = p_z @ jac.T
        try:
            gain = np.linalg.solve(s_mat, pj.T).T
            nis = float(innov @ np.linalg.solve(s_mat, innov))
        except np.linalg.LinAlgError:
            gain = np.linalg.lstsq(s_mat, pj.T, rcond=None)[0].T
            nis = float("nan")
        mu = m_z + gain @ innov
        ikj = np.eye(nx + nw) - gain @ jac
        sigma = ikj @ p_z @ ikj.T + gain @ (r[:, None] * gain.T)
        sigma = 0.5 * (sigma + sigma.T)
        if relinearise:
            z_lin = mu.copy()
            relinearise = False
    phi = np.hstack([fx, fw])
    m_next = xn + phi @ (mu - z_lin)
    p_next = phi @ sigma @ phi.T
    return StageUpdate(mu, sigma, m_next, 0.5 * (p_next + p_next.T), phi, z_lin, xn, nis,
                       int(e.size))


def sqrt_information(p: np.ndarray, scale=None) -> np.ndarray:
    """``L`` with ``L' L = P^-1`` (the arrival cost's weight), ``p`` (nx, nx).

    The eigen-decomposition is done on ``P`` scaled by ``scale`` (nx,) (the states' typical
    sizes), so that states of very different units do not mix, and a nearly singular ``P``
    gives a large but finite weight.
    """
    p = 0.5 * (np.asarray(p, float) + np.asarray(p, float).T)
    scale = np.ones(p.shape[0]) if scale is None else np.asarray(scale, float)
    ps = p / np.outer(scale, scale)
    vals, vecs = np.linalg.eigh(ps)
    vals = np.maximum(vals, max(vals.max(), 1e-300) * 1e-14)
    return (vecs / np.sqrt(vals)).T / scale
