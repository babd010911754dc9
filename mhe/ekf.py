"""The baseline: an extended Kalman filter on the same stage model, and its RTS smoother.

The forward pass is :func:`mhe.arrival.stage_update` stage after stage, linearised at the
prior mean and iterated once about the posterior (the accelerometer samples between nodes
depend on the held noise, so the update is on ``[x_k; ws_k]``). The Rauch-Tung-Striebel pass
runs backwards over the same stages::

    C_k = Sigma_k Phi_k' P_{k+1}^-1
    z_k^s = mu_k + C_k (x_{k+1}^s - m_{k+1}),  Sigma_k^s = Sigma_k + C_k (P_{k+1}^s - P_{k+1}) C_k'

:func:`linearised_rts` runs both passes about a given trajectory without iterating: about the
full-horizon NLP's solution it gives the marginal covariances of its Gauss-Newton information
(the smoother's covariances, :mod:`mhe.smoother`).
"""
from __future__ import annotations

import numpy as np

from mhe.arrival import constraint_jacobian, stage_update
from mhe.result import Estimate
from mhe.stages import Bundle


def _pseudo(problem):
    spec = problem.spec(1, n_report=1)
    return constraint_jacobian(spec.node_constraint) if spec.equality_constraint else None


def _solve_right(a: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``a P^-1`` for a symmetric ``P`` that may be nearly singular."""
    try:
        return np.linalg.solve(p, a.T).T
    except np.linalg.LinAlgError:
        return a @ np.linalg.pinv(p)


def forward_backward(stage_lin, bundle: Bundle, x0, p0, pseudo=None, x_lin=None, ws_lin=None,
                     progress=None):
    """EKF forward pass and RTS backward pass.

    Returns ``(x_filt (K+1, nx), var_filt, x_smooth (K+1, nx), var_smooth, nis (K,))``.
    """
    k_total = bundle.n_stages
    m, p = np.asarray(x0, float), np.asarray(p0, float)
    nx = m.size
    ups, means, covs = [], [m], [p]
    for k in range(k_total):
        if x_lin is None:
            up = stage_update(stage_lin, m, p, m, np.zeros(bundle.sqrt_q.size),
                              *bundle.stage_args(k), pseudo=pseudo, relinearise=True)
        else:
            up = stage_update(stage_lin, m, p, x_lin[k], ws_lin[k], *bundle.stage_args(k),
                              pseudo=pseudo)
        ups.append(up)
        m, p = up.m_next, up.p_next
        means.append(m)
        covs.append(p)
        if progress is not None and (k % 50 == 0 or k == k_total - 1):
            progress(k + 1, 2 * k_total)
    xs_f = np.array(means)
    var_f = np.array([np.diag(c) for c in covs])
    xs, ps = means[-1], covs[-1]
    x_s, v_s = [xs], [np.diag(ps)]
    for k in range(k_total - 1, -1, -1):
        up = ups[k]
        gain = _solve_right(up.sigma @ up.phi.T, up.p_next)
        z_s = up.mu + gain @ (xs - up.m_next)
        s_s = up.sigma + gain @ (ps - up.p_next) @ gain.T
        xs, ps = z_s[:nx], 0.5 * (s_s[:nx, :nx] + s_s[:nx, :nx].T)
        x_s.append(xs)
        v_s.append(np.diag(ps))
        if progress is not None and (k % 50 == 0 or k == 0):
            progress(2 * k_total - k, 2 * k_total)
    return xs_f, var_f, np.array(x_s[::-1]), np.array(v_s[::-1]), np.array([u.nis for u in ups])


def stage_model(problem, compile_: bool = True):
    """The compiled stage model (:class:`mhe.kalman.StageModel`) of a problem, built once per
    structure (``compile_=False``: not compiled, not cached; its CasADi Function is what a C
    export generates)."""
    from mhe.kalman import StageModel
    if not compile_:
        return StageModel(_stage_lin(problem), _pseudo(problem), compile_=False)
    key = ("model", problem.key)
    if key not in _LIN:
        _LIN[key] = StageModel(_stage_lin(problem), _pseudo(problem))
    return _LIN[key]


def ekf_rts(problem, bundle: Bundle, x0, p0, progress=None) -> tuple[Estimate, Estimate]:
    """The EKF (``method="ekf"``) and its RTS smoother (``method="rts"``) over a bundle."""
    from mhe.kalman import forward_backward as fb
    res = fb(stage_model(problem), bundle, x0, p0, progress=progress)
    names = problem.model.state_names
    ok = np.full(bundle.t_nodes.size, "ok", dtype=object)
    info = {"nis_mean": float(np.nanmean(res.nis[res.n_meas > 0]) if np.any(res.n_meas) else
                              float("nan")),
            "nis_per_row": float(np.nansum(res.nis) / max(1, res.n_meas.sum()))}
    return (Estimate("ekf", bundle.t_nodes.copy(), res.x_filt, res.var_filt, ok.copy(), names,
                     info=info),
            Estimate("rts", bundle.t_nodes.copy(), res.x_smooth, res.var_smooth, ok.copy(),
                     names, info=info))


_LIN: dict = {}


def _stage_lin(problem):
    from mhe.window import stage_linearisation
    key = (problem.key)
    if key not in _LIN:
        _LIN[key] = stage_linearisation(problem.spec(1, n_report=1))
    return _LIN[key]
