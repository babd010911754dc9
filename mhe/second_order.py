"""The second-order divided-difference filter (DD2) on the stage model: the MHE's arrival update
where linearising about an estimate would invent information.

Without a gyroscope the lateral specific force reads the product ``v_x w_z``; an EKF linearised
about its own, too-low speed reads more about the speed from it than the drive holds, and the
height's ``v_x sin(theta)`` inherits that confidence (docs/real_recordings.md). DD2 (Norgaard,
Poulsen and Ravn 2000) replaces the Jacobians by central differences along the columns of the
covariance's Cholesky factor, step ``h = sqrt(3)`` sigmas, and adds the second differences'
spread, so the products' curvature enters the covariance. For ``y = g(z)``, ``z ~ N(m, L L')``::

    y+_i, y-_i = g(m +- h L_i),   S1_i = (y+_i - y-_i) / 2h
    S2_i = sqrt(h^2 - 1) / 2h^2 (y+_i + y-_i - 2 g(m))
    E[y] ~ (h^2 - n) / h^2 g(m) + sum_i (y+_i + y-_i) / 2h^2
    Cov[y] ~ S1 S1' + S2 S2',   Cov[z, y] ~ L S1'

Stage ``k`` (:mod:`mhe.kalman`): the measurement update on ``z = [x_k; ws_k]`` with the
residuals ``e(z)`` (normalised, ``R = diag(1 / irls)``), then the prediction of
``x_{k+1} = f(z)`` from the posterior. The equality node constraint's pseudo-rows keep their
first-order part only (their sigma is :data:`mhe.arrival.PSEUDO_SIGMA`).
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from mhe.stages import Bundle

STEP = float(np.sqrt(3.0))      # h: the divided differences' step, sigmas (Gaussian kurtosis)


class StageValues:
    """The stage model's values ``e, irls, f`` at ``2 n_z + 1`` points per call, compiled.

    Parameters
    ----------
    model : mhe.kalman.StageModel
        Its symbolic stage linearisation, pseudo-rows included, gives the values (no
        Jacobians).
    """

    def __init__(self, model):
        from models.compiled import compiled
        ins, outs = model.symbolic          # the pseudo-rows appended, as the Kalman passes'
        e, ew, xn = outs[0], outs[3], outs[4]
        self.n_pseudo = model.n_pseudo
        self.nx, self.nw, self.ne = model.nx, model.nw, model.ne
        self.const = model.const         # a bundle's stage-independent inputs, as the model's
        fn = ca.Function("stage_values", [ins[0], ins[1], ins[2], ins[3], ca.vertcat(*ins[4:])],
                         [ca.vertcat(e, ew, xn)])
        n_points = 2 * (self.nx + self.nw) + 1
        # CasADi's zero-copy buffers: a C-ordered (P, m) array is the column-major (m, P) input
        self._buf, self._eval = compiled(fn.map(n_points)).buffer()
        self._dt = np.zeros(n_points)
        self._d = np.zeros((n_points, model.nd))
        self._const = np.zeros((n_points, int(fn.numel_in(4))))
        self._x, self._ws = np.zeros((n_points, self.nx)), np.zeros((n_points, self.nw))
        self._out = np.zeros((n_points, 2 * self.ne + self.nx))
        for i, a in enumerate((self._x, self._ws, self._dt, self._d, self._const)):
            self._buf.set_arg(i, memoryview(a))
        self._buf.set_res(0, memoryview(self._out))

    def at(self, z: np.ndarray, dt: float, d: np.ndarray, const: np.ndarray):
        """``(e (ne, P), irls (ne, P), f (nx, P))`` at the points ``z`` (nx+nw, P)."""
        nx, ne = self.nx, self.ne
        self._x[:] = z[:nx].T
        self._ws[:] = z[nx:].T
        self._dt[:] = dt
        self._d[:] = d
        self._const[:] = const
        self._eval()
        out = self._out.T
        return out[:ne].copy(), out[ne:2 * ne].copy(), out[2 * ne:].copy()


def _cholesky(p: np.ndarray) -> np.ndarray:
    """A square root ``L`` with ``L L' = p`` (eigenvalues clipped at 0 where ``p`` is not
    numerically positive definite)."""
    p = 0.5 * (p + p.T)
    try:
        return np.linalg.cholesky(p)
    except np.linalg.LinAlgError:
        vals, vecs = np.linalg.eigh(p)
        return vecs * np.sqrt(np.clip(vals, 0.0, None))


def _differences(y: np.ndarray, n: int):
    """``(E[y], S1, S2)`` from ``y`` at ``[m, m + h L, m - h L]`` (module docstring)."""
    h2 = STEP * STEP
    y0, yp, ym = y[:, 0], y[:, 1:n + 1], y[:, n + 1:]
    s1 = (yp - ym) / (2.0 * STEP)
    s2 = np.sqrt(h2 - 1.0) / (2.0 * h2) * (yp + ym - 2.0 * y0[:, None])
    mean = (h2 - n) / h2 * y0 + (yp + ym).sum(axis=1) / (2.0 * h2)
    return mean, s1, s2


def _around(values: StageValues, which: int, centre: np.ndarray, chol: np.ndarray, k: int,
            bundle: Bundle, const: np.ndarray):
    """``(E, S1, S2, irls)`` of output ``which`` (0: residuals, 2: transition) over the points
    ``centre +- h L``, and the IRLS weights at the centre."""
    pts = np.hstack([centre[:, None], centre[:, None] + STEP * chol,
                     centre[:, None] - STEP * chol])
    out = values.at(pts, float(bundle.dt[k]), bundle.data[:, k], const)
    return (*_differences(out[which], centre.size), out[1][:, 0])


def dd2_stage(values: StageValues, bundle: Bundle, k: int, m: np.ndarray, p: np.ndarray,
              const: np.ndarray):
    """One stage of DD2: ``(m_next (nx,), p_next (nx, nx), m_post (nx,), p_post (nx, nx))``,
    the prediction of node ``k + 1`` and the posterior of node ``k``."""
    nx, nw = values.nx, values.nw
    n = nx + nw
    m_z = np.concatenate([m, np.zeros(nw)])
    p_z = np.zeros((n, n))
    p_z[:nx, :nx] = p
    p_z[nx:, nx:] = np.eye(nw)
    chol = _cholesky(p_z)
    e_mean, s1, s2, irls = _around(values, 0, m_z, chol, k, bundle, const)
    rows = np.flatnonzero(np.any(s1 != 0, axis=1) | (e_mean != 0))
    if rows.size:
        a1, a2 = s1[rows], s2[rows].copy()
        a2[rows >= values.ne - values.n_pseudo] = 0.0      # pseudo-rows: first order only
        s = a1 @ a1.T + a2 @ a2.T + np.diag(1.0 / irls[rows])
        cross = chol @ a1.T                                 # Cov[z, e]
        gain = np.linalg.solve(0.5 * (s + s.T), cross.T).T
        m_z = m_z - gain @ e_mean[rows]                     # the residuals' target is 0
        p_z = p_z - gain @ cross.T
        p_z = 0.5 * (p_z + p_z.T)
        chol = _cholesky(p_z)
    f_mean, s1, s2, _ = _around(values, 2, m_z, chol, k, bundle, const)
    p_next = s1 @ s1.T + s2 @ s2.T
    return f_mean, 0.5 * (p_next + p_next.T), m_z[:nx], p_z[:nx, :nx]


def dd2_pass(values: StageValues, bundle: Bundle, m, p, k0: int, n: int):
    """``(m, p)`` of node ``k0 + n``: DD2 from the prior ``(m, p)`` of node ``k0`` over ``n``
    stages (what the arrival cost carries over the stages a window drops)."""
    const = values.const(bundle)
    m, p = np.asarray(m, float).copy(), np.asarray(p, float).copy()
    for k in range(k0, k0 + n):
        m, p, _, _ = dd2_stage(values, bundle, k, m, p, const)
    return m, p
