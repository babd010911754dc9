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

by a banded Cholesky factorisation ``H_mm = L L^T`` (cost linear in the knot count) and a dense
one of the parameters' Schur complement ``S``. Only the forward substitution runs on the many
right-hand sides (``W = L^-1 [H_mt, g_m]``, then ``S = H_tt - W^T W`` and the reduced gradient
from one product ``W^T W``), the back substitution on one (``dm = -L^-T (w_g + W dt)``).
``lambda`` is the Levenberg-Marquardt damping (``D`` the diagonal of ``H``), zero while
Gauss-Newton steps (full, or shortened by backtracking) decrease the objective. The problem is
ill-conditioned (with the motion free, common changes of all sensors -- a shift of the whole
swarm, say -- are pinned only by the reference's noisy specific force and rate; the reduced
matrix ``S`` has relative eigenvalues ~1e-6 on short drives), so a damping that stays on turns
Gauss-Newton into a crawl along those directions: it is removed as soon as steps succeed.

The same banded factorisation gives the parameters' information with the motion eliminated
(eq. (JU1) of :mod:`calibration.joint`). The solver takes the normal equations either from a
sparse Jacobian (:func:`normal_from_jacobian`) or assembled by the problem itself
(:class:`NormalEquations`, :meth:`calibration.joint_nlp.JointProblem.normal_equations`).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.linalg.lapack as lapack
import scipy.sparse as sp

log = logging.getLogger(__name__)

DECREMENT_TOL = 1e-4     # stop when the GN decrement -g.dx (objective units: half chi-square)
                         # falls below this (a step of ~0.01 sigma in the worst direction)
MAX_DAMPING = 1e8
BACKTRACK = (1.0, 0.5, 0.25, 0.1)   # step lengths tried before damping more
ARMIJO = 1e-4            # sufficient decrease, fraction of the decrement
MAX_EXTRAPOLATION = 64.0  # longest step tried along one Gauss-Newton direction


def motion_permutation(n_coef: int) -> np.ndarray:
    """``perm`` (6 K,): interleaved position ``6 c + a`` (``a`` < 3 rate, else specific force)
    takes the :class:`~calibration.joint_nlp.JointProblem` variable ``perm[6 c + a]``
    (``cw`` at ``a + 3 c``, ``cf`` at ``3 K + (a - 3) + 3 c``)."""
    c, a = np.meshgrid(np.arange(n_coef), np.arange(6), indexing="ij")
    return np.where(a < 3, a + 3 * c, 3 * n_coef + (a - 3) + 3 * c).ravel()


class BandedBlock:
    """The Cholesky factor ``L`` of a symmetric positive definite banded matrix.

    Parameters
    ----------
    h : (n, n) scipy sparse, symmetric, in the banded (interleaved) ordering (or None with
        ``band``)
    band : (bw + 1, n) or None, its lower band storage ``band[d, c] = h[c + d, c]``
    """

    def __init__(self, h=None, band=None):
        if band is None:
            band = band_storage(h)
        self.bandwidth = band.shape[0] - 1
        self.factor = sla.cholesky_banded(band, lower=True, check_finite=False)

    def solve(self, b) -> np.ndarray:
        """``h^-1 b`` for ``b`` (n,) or (n, m)."""
        return sla.cho_solve_banded((self.factor, True), b, check_finite=False)

    def forward(self, b) -> np.ndarray:
        """``L^-1 b`` for ``b`` (n,) or (n, m) (Fortran order avoids a copy)."""
        out, info = lapack.dtbtrs(self.factor, b, uplo="L", trans="N")
        if info != 0:
            raise np.linalg.LinAlgError(f"banded triangular solve failed (info {info})")
        return out

    def backward(self, b) -> np.ndarray:
        """``L^-T b`` for ``b`` (n,) or (n, m)."""
        out, info = lapack.dtbtrs(self.factor, b, uplo="L", trans="T")
        if info != 0:
            raise np.linalg.LinAlgError(f"banded triangular solve failed (info {info})")
        return out


def band_storage(h) -> np.ndarray:
    """The lower band storage ``(bw + 1, n)`` of a symmetric sparse matrix (``bw`` its lower
    bandwidth): ``band[d, c] = h[c + d, c]``."""
    coo = sp.tril(h).tocoo()
    n = h.shape[0]
    bandwidth = int((coo.row - coo.col).max()) if coo.nnz else 0
    band = np.zeros((bandwidth + 1, n))
    np.add.at(band, (coo.row - coo.col, coo.col), coo.data)
    return band


@dataclass
class NormalEquations:
    """The Gauss-Newton normal equations ``J^T J``, ``J^T r`` of stacked residuals at one point,
    without the proximal terms, split into the motion (the first ``n_m`` variables, in the
    interleaved order of :func:`motion_permutation`) and the parameters (the ``n_t`` after).

    Attributes
    ----------
    r : (n_r,) residuals;  g : (n_m + n_t,) ``J^T r`` in the variables' own order
    band : (bw + 1, n_m) lower band storage of ``J_m^T J_m``, ``band[d, c] = H[c + d, c]``
    h_mt : (n_m, n_t) ``J_m^T J_t`` (rows interleaved);  h_tt : (n_t, n_t) ``J_t^T J_t``
    """

    r: np.ndarray
    g: np.ndarray
    band: np.ndarray
    h_mt: np.ndarray
    h_tt: np.ndarray


def normal_from_jacobian(r, jac, n_motion: int, perm: np.ndarray) -> NormalEquations:
    """:class:`NormalEquations` from residuals ``r`` (n_r,) and their sparse Jacobian
    ``jac`` (n_r, n)."""
    jac = sp.csc_matrix(jac)
    h_mm, h_mt, h_tt = split_hessian(jac, np.zeros(jac.shape[1]), n_motion, perm)
    return NormalEquations(np.asarray(r, float), np.asarray(jac.T @ r).ravel(),
                           band_storage(h_mm), h_mt, h_tt)


def _reduced_system(band, h_mt, h_tt, g_m, g_t):
    """Eq. (GN1) through the factor ``L`` of the motion block: ``(L, w, S, g_red)`` with
    ``w = L^-1 [H_mt, g_m]`` (n_m, n_t + 1), ``S = H_tt - W^T W`` and ``g_red = g_t - W^T w_g``
    (``W``, ``w_g`` the columns of ``w``)."""
    fac = BandedBlock(band=band)
    rhs = np.empty((band.shape[1], h_mt.shape[1] + 1), order="F")
    rhs[:, :-1] = h_mt
    rhs[:, -1] = g_m
    w = fac.forward(rhs)
    gram = w.T @ w
    schur = h_tt - gram[:-1, :-1]
    return fac, w, 0.5 * (schur + schur.T), g_t - gram[:-1, -1]


def _reduced_step(fac, w, schur, g_red):
    """The step ``(dm, dt)`` of (GN1) from :func:`_reduced_system`."""
    dt = -np.linalg.solve(schur, g_red) if len(g_red) else np.zeros(0)
    dm = -fac.backward(w[:, -1] + w[:, :-1] @ dt)
    return dm, dt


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


def reduced_information(ne: NormalEquations, prox_w, keep) -> np.ndarray:
    """Eq. (JU1): ``H_tt - H_tm H_mm^-1 H_mt`` (n_keep, n_keep), the parameters' Gauss-Newton
    information with the motion coefficients eliminated, from :class:`NormalEquations` and the
    proximal weights ``prox_w`` (n,) (the motion's first, in the variables' own order), over
    the parameters ``keep`` (indices among the ``n_t``; the others held)."""
    n_m = ne.band.shape[1]
    band = ne.band.copy()
    band[0] += np.asarray(prox_w)[motion_permutation(n_m // 6)]
    h_tt = ne.h_tt[np.ix_(keep, keep)] + np.diag(np.asarray(prox_w)[n_m:][keep])
    _, _, info, _ = _reduced_system(band, ne.h_mt[:, keep], h_tt, np.zeros(n_m),
                                    np.zeros(len(keep)))
    return info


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
                     progress=None, residual=None, normal=None) -> GaussNewtonResult:
    """Minimise ``0.5 |r(x)|^2 + 0.5 sum prox_w (x - anchor)^2`` by the reduced steps (GN1).

    Globalisation: along each (damped) Gauss-Newton direction a line search that backtracks
    (Armijo) when the full step fails and extrapolates (doubling, then a parabola through the
    last three points) while longer steps keep decreasing the objective. The common-swarm
    directions are curved (the objective's true curvature there is a fraction of the
    Gauss-Newton one), so plain Gauss-Newton creeps along them at a linear rate close to 1;
    the extrapolation takes the whole way in a few evaluations.

    Convergence (``decrement_tol`` in objective units, half a chi-square): the decrement
    ``-g.dx = dx^T H dx`` is the squared step in the information metric (sigma units). With the
    observed linear rate ``rho`` of the decrements (the distance left is about the step over
    ``1 - rho``) the test is ``decrement / (1 - rho)^2 < decrement_tol``.

    Parameters
    ----------
    residual_jacobian : callable x -> (r (n_r,), J (n_r, n) scipy sparse), or None with
        ``normal``
    x0 : (n,) start;  n_motion : int, leading motion variables (6 ``n_coef``)
    prox_w, anchor : (n,) proximal weights and centres
    fixed : indices (among the parameters after the motion) held at ``x0``
    max_iter : int;  decrement_tol : float, objective units
    progress : callable(iteration, objective) or None
    residual : callable x -> r (n_r,) or None, the residuals alone (cheaper line search)
    normal : callable x -> NormalEquations or None, the normal equations assembled by the
        problem (instead of from ``residual_jacobian``'s sparse Jacobian)

    Returns
    -------
    GaussNewtonResult
        ``success`` when the test above passed; ``status`` "converged", "max_iter" or
        "damping" (no decreasing step found).
    """
    tic = time.perf_counter()
    perm = motion_permutation(n_coef)
    x = np.asarray(x0, float).copy()
    prox_w = np.asarray(prox_w, float)
    anchor = np.asarray(anchor, float)
    n = len(x)
    keep = np.setdiff1d(np.arange(n - n_motion), np.asarray(fixed, int))
    if normal is None:
        def normal(xx):
            rr, jj = residual_jacobian(xx)
            return normal_from_jacobian(rr, jj, n_motion, perm)
    resid = residual or (lambda xx: normal(xx).r)
    prox_m, prox_t = prox_w[perm], prox_w[n_motion:][keep]

    def objective(r, xx):
        return 0.5 * float(r @ r) + 0.5 * float(np.sum(prox_w * (xx - anchor) ** 2))

    def phi(step, dx):
        xx = x + step * dx
        return objective(resid(xx), xx)

    ne = normal(x)
    obj = objective(ne.r, x)
    lam, history, status, dec = 0.0, [], "max_iter", np.inf
    prev_dec, rho = None, 0.0
    it, step = 0, 0.0
    for it in range(1, max_iter + 1):
        g = ne.g + prox_w * (x - anchor)
        g_m, g_t = g[perm], g[n_motion:][keep]
        band = ne.band.copy()
        band[0] += prox_m
        h_mt = ne.h_mt if len(keep) == ne.h_mt.shape[1] else ne.h_mt[:, keep]
        h_tt = ne.h_tt[np.ix_(keep, keep)] + np.diag(prox_t)
        d_m, d_t = band[0].copy(), np.diag(h_tt).copy()
        system0 = _reduced_system(band, h_mt, h_tt, g_m, g_t)      # (GN1), undamped
        accepted, converged = False, False
        while not accepted:
            if lam:
                band_l = band.copy()
                band_l[0] += lam * d_m
                reduced = _reduced_system(band_l, h_mt, h_tt + np.diag(lam * d_t), g_m, g_t)
            else:
                reduced = system0
            dm, dt = _reduced_step(*reduced)
            dx = np.zeros(n)
            dx[perm] = dm
            dx[n_motion + keep] = dt
            dec = float(-g @ dx)
            if lam == 0.0 and prev_dec is not None and prev_dec > 0:
                rho = min(dec / prev_dec, 0.99) ** 0.5 if dec < prev_dec else 0.0
            if dec / (1.0 - rho) ** 2 < decrement_tol:
                converged = True
                break
            step, obj_new = _line_search(phi, dx, obj, dec)
            if step > 0:
                accepted = True
                break
            lam = max(10.0 * lam, 1e-9)
            if lam > MAX_DAMPING:
                status = "damping"
                break
        history.append((obj, dec, lam, step if accepted else 0.0))
        log.debug("joint GN %d: objective %.8g, decrement %.3g, rate %.3g, damping %.3g, "
                  "step %.3g", it, obj, dec, rho, lam, step if accepted else 0.0)
        if status == "damping":
            break
        if converged:
            status = "converged"
            break
        x = x + step * dx
        ne = normal(x)
        obj = objective(ne.r, x)
        prev_dec = dec if lam == 0.0 else None
        lam = lam / 10.0 if lam > 1e-8 else 0.0
        if progress is not None:
            progress(it, obj)
    return GaussNewtonResult(x, status == "converged", status, it, obj, dec, history,
                             time.perf_counter() - tic)


def _line_search(phi, dx, obj, dec):
    """``(step, objective)`` along ``dx`` from objective ``obj`` with Gauss-Newton decrement
    ``dec``: backtracking (Armijo) from the full step, or, when the full step succeeds,
    doubling while the objective keeps falling and a parabolic refinement; ``(0, obj)`` when
    no tried step decreases enough."""
    f1 = phi(1.0, dx)
    if not f1 <= obj - ARMIJO * dec:
        for step in BACKTRACK[1:]:
            f = phi(step, dx)
            if f <= obj - ARMIJO * step * dec:
                return step, f
        return 0.0, obj
    pts = [(0.0, obj), (1.0, f1)]
    step = 1.0
    while step < MAX_EXTRAPOLATION:
        f = phi(2.0 * step, dx)
        if not f < pts[-1][1]:
            pts.append((2.0 * step, f))
            break
        step *= 2.0
        pts.append((step, f))
    best = min(pts, key=lambda p: p[1])
    if len(pts) >= 3 and pts[-1][1] > best[1] and best[0] > 0:
        (a, fa), (b, fb), (c, fc) = pts[-3], pts[-2], pts[-1]
        den = (b - a) * (fb - fc) - (b - c) * (fb - fa)
        if den != 0:
            t = b - 0.5 * ((b - a) ** 2 * (fb - fc) - (b - c) ** 2 * (fb - fa)) / den
            if a < t < c:
                ft = phi(t, dx)
                if ft < best[1]:
                    best = (t, ft)
    return best


FEASIBILITY_TOL = 1e-9      # largest constraint violation at convergence (m, rad, cosines)
MERIT_FACTOR = 2.0          # penalty weight over the largest QP multiplier
BOARD_REGULARISATION = 1e-9  # relative Hessian weight of the board variables (only constrained)


@dataclass
class ConstrainedProblem:
    """The constraints of :func:`solve_structured_constrained` over ``y = [theta (n_t), z]``.

    Attributes
    ----------
    evaluate : callable (theta, z) -> (g (m,), dg/dy (m, n_t + n_z))
    lbg, ubg : (m,) row bounds;  lby, uby : (n_t + n_z,) variable bounds
    z0 : (n_z,) start of the extra (board) variables
    """

    evaluate: object
    lbg: np.ndarray
    ubg: np.ndarray
    lby: np.ndarray
    uby: np.ndarray
    z0: np.ndarray


def _violation(g, y, cp: ConstrainedProblem) -> float:
    """Sum of the constraint and bound violations (the merit's penalty term)."""
    v = np.maximum(cp.lbg - g, 0.0).sum() + np.maximum(g - cp.ubg, 0.0).sum()
    return float(v + np.maximum(cp.lby - y, 0.0).sum() + np.maximum(y - cp.uby, 0.0).sum())


def solve_structured_constrained(residual_jacobian, x0, n_motion: int, n_coef: int, prox_w,
                                 anchor, n_theta: int, cp: ConstrainedProblem,
                                 max_iter: int = 60, decrement_tol: float = DECREMENT_TOL,
                                 progress=None, residual=None):
    """:func:`solve_structured` under constraints on the parameters: a sequential quadratic
    programme whose Hessian is the Gauss-Newton Schur complement (GN1) of the motion.

    Each step solves the small dense QP over ``(dtheta, dz)``::

        min 0.5 dtheta^T S dtheta + g_red^T dtheta
        s.t. lbg - g <= A [dtheta; dz] <= ubg - g,   lby - y <= [dtheta; dz] <= uby - y     (GN3)

    (``S``, ``g_red`` as in (GN1), the motion following by ``dm = -H_mm^-1 (g_m + H_mt
    dtheta)``), then a line search on the exact-penalty merit ``f + mu * violation`` with ``mu``
    above the QP's largest multiplier. The variables after ``n_motion + n_theta`` in ``x`` (the
    time offset) are held.

    Returns
    -------
    (GaussNewtonResult, z (n_z,)): ``success`` when the decrement test of
    :func:`solve_structured` passed and the violation is below ``FEASIBILITY_TOL``.
    """
    import casadi as ca
    tic = time.perf_counter()
    perm = motion_permutation(n_coef)
    x = np.asarray(x0, float).copy()
    z = np.asarray(cp.z0, float).copy()
    prox_w, anchor = np.asarray(prox_w, float), np.asarray(anchor, float)
    n, n_z = len(x), len(z)
    cols = np.arange(n_motion + n_theta)
    th = slice(n_motion, n_motion + n_theta)
    resid = residual or (lambda xx: residual_jacobian(xx)[0])
    n_y = n_theta + n_z
    g0, a0 = cp.evaluate(x[th], z)
    m = len(g0)
    qp = ca.conic("joint_step", "qpoases", {"h": ca.Sparsity.dense(n_y, n_y),
                                            "a": ca.Sparsity.dense(max(m, 1), n_y)},
                  {"printLevel": "none", "error_on_fail": False, "sparse": False})

    def objective(r, xx):
        return 0.5 * float(r @ r) + 0.5 * float(np.sum(prox_w * (xx - anchor) ** 2))

    r, jac = residual_jacobian(x)
    obj = objective(r, x)
    mu, history, status, dec = 1.0, [], "max_iter", np.inf
    prev_dec, rho, it, step = None, 0.0, 0, 0.0
    for it in range(1, max_iter + 1):
        g = jac.T @ r + prox_w * (x - anchor)
        g_m, g_t = g[perm], g[th]
        h_mm, h_mt, h_tt = split_hessian(jac[:, cols], prox_w[cols], n_motion, perm)
        y_sol = BandedBlock(h_mm).solve(np.column_stack([h_mt, g_m]))
        schur = h_tt - h_mt.T @ y_sol[:, :-1]
        schur = 0.5 * (schur + schur.T)
        g_red = g_t - h_mt.T @ y_sol[:, -1]
        gc, ac = cp.evaluate(x[th], z)
        yv = np.concatenate([x[th], z])
        hq = np.zeros((n_y, n_y))
        hq[:n_theta, :n_theta] = schur
        reg = BOARD_REGULARISATION * max(float(np.max(np.diag(schur))), 1.0)
        hq[n_theta:, n_theta:] = reg * np.eye(n_z)
        gq = np.concatenate([g_red, np.zeros(n_z)])
        if m:
            aq, lba, uba = ac, cp.lbg - gc, cp.ubg - gc
        else:
            aq, lba, uba = np.zeros((1, n_y)), -np.inf * np.ones(1), np.inf * np.ones(1)
        sol = qp(h=hq, g=gq, a=aq, lba=lba, uba=uba, lbx=cp.lby - yv, ubx=cp.uby - yv)
        if not qp.stats().get("success", False):
            status = f"qp_failed ({qp.stats().get('return_status', '?')})"
            break
        dy = np.asarray(sol["x"]).ravel()
        lam_max = max(float(np.max(np.abs(np.asarray(sol["lam_a"])), initial=0.0)),
                      float(np.max(np.abs(np.asarray(sol["lam_x"])), initial=0.0)))
        mu = max(mu, MERIT_FACTOR * lam_max)
        dt, dz = dy[:n_theta], dy[n_theta:]
        dm = -(y_sol[:, -1] + y_sol[:, :-1] @ dt)
        dx = np.zeros(n)
        dx[perm] = dm
        dx[th] = dt
        dec = float(-g @ dx)
        viol = _violation(gc, yv, cp)
        if prev_dec is not None and prev_dec > 0:
            rho = min(dec / prev_dec, 0.99) ** 0.5 if 0 <= dec < prev_dec else 0.0
        history.append((obj, dec, viol, step))
        log.debug("joint SQP %d: objective %.8g, decrement %.3g, violation %.3g, mu %.3g", it,
                  obj, dec, viol, mu)
        if abs(dec) / (1.0 - rho) ** 2 < decrement_tol and viol < 10 * FEASIBILITY_TOL:
            status = "converged"
            break

        def merit(t):
            xx, zz = x + t * dx, z + t * dz
            gg, _ = cp.evaluate(xx[th], zz)
            return (objective(resid(xx), xx)
                    + mu * _violation(gg, np.concatenate([xx[th], zz]), cp))

        m0 = obj + mu * viol
        # the merit's directional derivative: -dec for the objective, -viol for the
        # linearised penalty (the QP step removes the linearised violation)
        slope = dec + mu * viol
        step, _ = _line_search(lambda t, _d: merit(t), dx, m0, slope)
        if step <= 0:
            status = "line_search"
            break
        x, z = x + step * dx, z + step * dz
        r, jac = residual_jacobian(x)
        obj = objective(r, x)
        prev_dec = dec
        if progress is not None:
            progress(it, obj)
    gc, _ = cp.evaluate(x[th], z)
    feasible = _violation(gc, np.concatenate([x[th], z]), cp) < 10 * FEASIBILITY_TOL
    res = GaussNewtonResult(x, status == "converged" and feasible, status, it, obj, dec,
                            history, time.perf_counter() - tic)
    return res, z
