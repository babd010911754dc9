"""The structured Gauss-Newton (Levenberg-Marquardt) solver of the joint calibration's
least-squares problem (eq. (J1) of :mod:`calibration.joint_nlp`).

The Gauss-Newton matrix ``H = J^T J + P`` (``P`` the proximal weights) has the bundle-adjustment
structure: the motion's spline coefficients couple only within four knot intervals (a banded
block ``H_mm``), the sensor parameters with everything (a small dense block ``H_tt``). With the
motion coefficients interleaved knot by knot (``[cw_k, cf_k]``, 6 per knot) the lower bandwidth
of ``H_mm`` is 23, and one step solves::

    S = H_tt + lambda D_t - H_tm (H_mm + lambda D_m)^-1 H_mt                            (GN1)
    dt = -S^-1 (g_t - H_tm (H_mm + lambda D_m)^-1 g_m)
    dm = -(H_mm + lambda D_m)^-1 (g_m + H_mt dt)

by a banded Cholesky factorisation (cost linear in the knot count) and a dense one of the
parameters' Schur complement ``S``. ``lambda`` is the Levenberg-Marquardt damping (``D`` the
diagonal of ``H``), zero while Gauss-Newton steps (full, or shortened by backtracking) decrease
the objective. The problem is ill-conditioned (with the motion free, common changes of all
sensors -- a shift of the whole swarm, say -- are pinned only by the reference's noisy specific
force and rate; the reduced matrix ``S`` has relative eigenvalues ~1e-6 on short drives), so a
damping that stays on turns Gauss-Newton into a crawl along those directions: it is removed as
soon as steps succeed.

The same banded factorisation gives the parameters' information with the motion eliminated
(eq. (JU1) of :mod:`calibration.joint`).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

log = logging.getLogger(__name__)

DECREMENT_TOL = 1e-4     # stop when the GN decrement -g.dx (objective units: half chi-square)
                         # falls below this (a step of ~0.01 sigma in the worst direction)
MAX_DAMPING = 1e8
BACKTRACK = (1.0, 0.5, 0.25, 0.1)   # step lengths tried before damping more


def motion_permutation(n_coef: int) -> np.ndarray:
    """``perm`` (6 K,): interleaved position ``6 c + a`` (``a`` < 3 rate, else specific force)
    takes the :class:`~calibration.joint_nlp.JointProblem` variable ``perm[6 c + a]``
    (``cw`` at ``a + 3 c``, ``cf`` at ``3 K + (a - 3) + 3 c``)."""
    c, a = np.meshgrid(np.arange(n_coef), np.arange(6), indexing="ij")
    return np.where(a < 3, a + 3 * c, 3 * n_coef + (a - 3) + 3 * c).ravel()


class BandedBlock:
    """The Cholesky factor of a symmetric positive definite banded sparse matrix.

    Parameters
    ----------
    h : (n, n) scipy sparse, symmetric, in the banded (interleaved) ordering
    """

    def __init__(self, h):
        coo = sp.tril(h).tocoo()
        n = h.shape[0]
        self.bandwidth = int((coo.row - coo.col).max()) if coo.nnz else 0
        ab = np.zeros((self.bandwidth + 1, n))
        np.add.at(ab, (coo.row - coo.col, coo.col), coo.data)
        self.factor = sla.cholesky_banded(ab, lower=True, check_finite=False)

    def solve(self, b) -> np.ndarray:
        """``h^-1 b`` for ``b`` (n,) or (n, m)."""
        return sla.cho_solve_banded((self.factor, True), b, check_finite=False)


def split_hessian(jac: sp.spmatrix, prox_w, n_motion: int, perm: np.ndarray):
    """``(H_mm (sparse, interleaved), H_mt (n_m, n_t) dense, H_tt (n_t, n_t))`` of
    ``J^T J + diag(prox_w)`` with the motion columns (the first ``n_motion``) permuted by
    ``perm``."""
    jac = sp.csc_matrix(jac)
    jm = jac[:, perm]
    jt = jac[:, n_motion:]
    h_mm = (jm.T @ jm).tocsc() + sp.diags(np.asarray(prox_w)[perm])
    h_mt = np.asarray((jm.T @ jt).todense())
    h_tt = np.asarray((jt.T @ jt).todense()) + np.diag(np.asarray(prox_w)[n_motion:])
    return h_mm, h_mt, h_tt


def reduced_information(jac: sp.spmatrix, prox_w, n_motion: int, perm: np.ndarray):
    """Eq. (JU1): ``H_tt - H_tm H_mm^-1 H_mt`` (n_t, n_t), the parameters' Gauss-Newton
    information with the motion coefficients eliminated."""
    h_mm, h_mt, h_tt = split_hessian(jac, prox_w, n_motion, perm)
    info = h_tt - h_mt.T @ BandedBlock(h_mm).solve(h_mt)
    return 0.5 * (info + info.T)


@dataclass
class GaussNewtonResult:
    """The outcome of :func:`solve_structured`.

    Attributes
    ----------
    x : (n,) the solution;  success : bool;  status : str;  iterations : int
    objective : float, half the weighted sum of squares (with the proximal terms)
    decrement : float, the last step's Gauss-Newton decrement
    history : list of (objective, decrement, damping) per iteration;  wall_s : float, s
    """

    x: np.ndarray
    success: bool
    status: str
    iterations: int
    objective: float
    decrement: float
    history: list = field(default_factory=list)
    wall_s: float = 0.0


def solve_structured(residual_jacobian, x0, n_motion: int, n_coef: int, prox_w, anchor,
                     fixed=(), max_iter: int = 30, decrement_tol: float = DECREMENT_TOL,
                     progress=None) -> GaussNewtonResult:
    """Minimise ``0.5 |r(x)|^2 + 0.5 sum prox_w (x - anchor)^2`` by the reduced steps (GN1).

    Parameters
    ----------
    residual_jacobian : callable x -> (r (n_r,), J (n_r, n) scipy sparse)
    x0 : (n,) start;  n_motion : int, leading motion variables (6 ``n_coef``)
    prox_w, anchor : (n,) proximal weights and centres
    fixed : indices (among the parameters after the motion) held at ``x0``
    max_iter : int;  decrement_tol : float, objective units
    progress : callable(iteration, objective) or None

    Returns
    -------
    GaussNewtonResult
        ``success`` when the decrement fell below ``decrement_tol``; ``status``
        "converged", "max_iter" or "damping" (no decreasing step found).
    """
    tic = time.perf_counter()
    perm = motion_permutation(n_coef)
    x = np.asarray(x0, float).copy()
    prox_w = np.asarray(prox_w, float)
    anchor = np.asarray(anchor, float)
    n = len(x)
    keep = np.setdiff1d(np.arange(n - n_motion), np.asarray(fixed, int))

    def objective(r, xx):
        return 0.5 * float(r @ r) + 0.5 * float(np.sum(prox_w * (xx - anchor) ** 2))

    r, jac = residual_jacobian(x)
    obj = objective(r, x)
    lam, history, status, dec = 0.0, [], "max_iter", np.inf
    it = 0
    for it in range(1, max_iter + 1):
        g = jac.T @ r + prox_w * (x - anchor)
        g_m, g_t = g[perm], g[n_motion:][keep]
        cols = np.concatenate([np.arange(n_motion), n_motion + keep])
        h_mm, h_mt, h_tt = split_hessian(jac[:, cols], prox_w[cols], n_motion, perm)
        d_m, d_t = h_mm.diagonal(), np.diag(h_tt).copy()
        accepted = False
        while not accepted:
            band = BandedBlock(h_mm + sp.diags(lam * d_m)) if lam else BandedBlock(h_mm)
            y = band.solve(np.column_stack([h_mt, g_m]))
            schur = h_tt + np.diag(lam * d_t) - h_mt.T @ y[:, :-1]
            dt = (-np.linalg.solve(0.5 * (schur + schur.T), g_t - h_mt.T @ y[:, -1])
                  if len(keep) else np.zeros(0))
            dm = -(y[:, -1] + y[:, :-1] @ dt)
            dx = np.zeros(n)
            dx[perm] = dm
            dx[n_motion + keep] = dt
            dec = float(-g @ dx)
            if dec < decrement_tol:
                break
            # backtracking along the (damped) Gauss-Newton direction (Armijo), then more damping
            for step in BACKTRACK:
                x_new = x + step * dx
                r_new, jac_new = residual_jacobian(x_new)
                obj_new = objective(r_new, x_new)
                if obj_new <= obj - 1e-4 * step * dec:
                    accepted = True
                    break
            if not accepted:
                lam = max(10.0 * lam, 1e-9)
                if lam > MAX_DAMPING:
                    status = "damping"
                    break
        history.append((obj, dec, lam))
        log.debug("joint GN %d: objective %.8g, decrement %.3g, damping %.3g, step %.3g", it,
                  obj, dec, lam, step if accepted else 0.0)
        if status == "damping":
            break
        if accepted:
            x, r, jac, obj = x_new, r_new, jac_new, obj_new
            lam = lam / 10.0 if lam > 1e-8 else 0.0
        if progress is not None:
            progress(it, obj)
        if dec < decrement_tol:
            status = "converged"
            break
    return GaussNewtonResult(x, status == "converged", status, it, obj, dec, history,
                             time.perf_counter() - tic)
