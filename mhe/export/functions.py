"""The CasADi Functions a C export is generated from, built from a :class:`mhe.window.WindowSolver`.

The window's NLP is rebuilt from the solver's own oracle (``(x, p) -> (f, g)``) and its
Gauss-Newton Hessian, so the exported NLP is the same problem. An expanded window (the linear
case) is one SX graph, differentiated here; a structured window (the vehicle,
``WindowSpec.expand=False``) stays at the matrix level: the MX oracle on ``map`` over the stage
Functions, with the window's own ``nlp_grad_f``, ``nlp_jac_g`` and ``nlp_hess_l`` (each stage
Function is generated once and called in a loop; nothing is expanded). The window must be built
with ``compile=False`` (a compiled stage Function is an external library, which code generation
cannot inline). It is solved by one of two plugins:

* ``"ipopt"``: IPOPT with the window's options (the generated C calls ``libipopt``'s C interface);
* ``"sqp"``: CasADi's ``sqpmethod`` with the ``qrqp`` QP solver on the same Gauss-Newton
  Hessian (the generated C is self-contained C99, libm only).

Four Functions are exported:

``step``
    ``pre -> nlpsol -> post`` of the window (the inputs and outputs of ``WindowSolver.step``) plus
    ``kkt = [primal infeasibility, stationarity]`` of the returned point: ``|grad f + J_g' lam_g
    + lam_x|_inf`` (a solver-independent convergence check; sqpmethod's C code has no return
    status).
``kalman``
    The Kalman pass of :mod:`mhe.kalman` over the window about its solution: the predicted
    prior of every node (the arrival prior of a window shifted by that many stages, the
    EKF-style update of :mod:`mhe.arrival`) and the smoothed marginal variances the Python
    driver hands out (:func:`_kalman_function`).
``ekf``
    The EKF through the window from the prior (the cold start of :class:`mhe.filter.
    SlidingWindow` and its fallback when both solves fail).
``predict``
    ``(x, dt, theta) -> x_next``: one stage with zero noise (the warm start's new tail).
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from mhe.arrival import PSEUDO_SIGMA
from mhe.window import WindowSolver, ipopt_options

SOLVERS = ("ipopt", "sqp")
SOLVER_IN = ("x0", "p", "lbx", "ubx", "lbg", "ubg", "lam_x0", "lam_g0")
SQP_TOL = 1e-10         # sqpmethod's primal and dual tolerances (scaled units)
# MUMPS without its matrix scalings (the window's KKT matrix is scaled already): the same
# iterates to round-off (1e-13 on the vehicle window), 6 % less time per step in Python and
# more in C, where MUMPS' maximum-transversal scaling took about 8 % of the program's time
MUMPS_OPTIONS = {"ipopt.mumps_permuting_scaling": 0, "ipopt.mumps_scaling": 0}


@dataclass(frozen=True)
class StepFunctions:
    """The Functions of one export (module docstring)."""

    solver_name: str
    shift: int
    step: ca.Function
    kalman: ca.Function
    ekf: ca.Function
    predict: ca.Function
    nlpsol: ca.Function

    def functions(self) -> tuple:
        return (self.step, self.kalman, self.ekf, self.predict)


def _nlp_of(win: WindowSolver) -> dict:
    """The window NLP ``{x, p, f, g}`` at the level it was built: one SX graph for an expanded
    window (the linear case), the matrix-level MX oracle (``map`` over the stage Functions) for a
    structured one (the vehicle), never expanded."""
    oracle = win.solver.oracle()
    kind = ca.SX if win.spec.expand else ca.MX
    x = kind.sym("x", oracle.sparsity_in(0))
    p = kind.sym("p", oracle.sparsity_in(1))
    f, g = oracle(x, p)
    return {"x": x, "p": p, "f": f, "g": g}


def _derivatives(win: WindowSolver, nlp: dict) -> tuple:
    """``(grad_f, jac_g)`` Functions ``(x, p) -> (f, grad_f_x)``, ``(x, p) -> (g, jac_g_x)``: the
    structured window's own (assembled from the mapped stage derivatives), or by AD of the
    expanded graph."""
    if not win.spec.expand:
        return win.solver.get_function("nlp_grad_f"), win.solver.get_function("nlp_jac_g")
    x, p = nlp["x"], nlp["p"]
    return (ca.Function("nlp_grad_f", [x, p], [nlp["f"], ca.gradient(nlp["f"], x)],
                        ["x", "p"], ["f", "grad_f_x"]),
            ca.Function("nlp_jac_g", [x, p], [nlp["g"], ca.jacobian(nlp["g"], x)],
                        ["x", "p"], ["g", "jac_g_x"]))


def _jac_fg(win: WindowSolver, nlp: dict) -> ca.Function:
    """sqpmethod's ``(x, p) -> (f, grad_f_x, g, jac_g_x)`` from the window's two Functions."""
    grad_f, jac_g = _derivatives(win, nlp)
    x, p = nlp["x"], nlp["p"]
    f, gf = grad_f(x, p)
    g, jg = jac_g(x, p)
    return ca.Function("nlp_jac_fg", [x, p], [f, gf, g, jg], ["x", "p"],
                       ["f", "grad_f_x", "g", "jac_g_x"])


def _check_exportable(win: WindowSolver) -> None:
    if win.spec.compile:
        raise ValueError("the window's stage derivatives are compiled (external .so Functions "
                         "cannot be code-generated): build the window with compile=False")


def _full_hessian(win: WindowSolver, nlp: dict) -> ca.Function:
    """The window's Gauss-Newton Hessian (IPOPT's is upper-triangular) made symmetric."""
    triu = win.solver.get_function("nlp_hess_l")
    kind = ca.SX if win.spec.expand else ca.MX
    x, p = kind.sym("x", triu.sparsity_in(0)), kind.sym("p", triu.sparsity_in(1))
    lam_f, lam_g = kind.sym("lam_f"), kind.sym("lam_g", triu.sparsity_in(3))
    full = ca.triu2symm(triu(x, p, lam_f, lam_g))
    return ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [full],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])


def solver_options(win: WindowSolver, solver: str) -> dict:
    """The nlpsol options of an export (the window's own for IPOPT, with
    :data:`MUMPS_OPTIONS`)."""
    sp = win.spec
    if solver == "ipopt":
        opts = ipopt_options(sp)
        opts.update(MUMPS_OPTIONS)
        opts["expand"] = sp.expand
        if sp.gauss_newton:
            opts["hess_lag"] = win.solver.get_function("nlp_hess_l")
        if not sp.expand:
            opts["grad_f"] = win.solver.get_function("nlp_grad_f")
            opts["jac_g"] = win.solver.get_function("nlp_jac_g")
        return opts
    if solver == "sqp":
        return {"qpsol": "qrqp", "expand": sp.expand, "error_on_fail": False, "print_time": False,
                "print_header": False, "print_iteration": False, "print_status": False,
                "max_iter": sp.max_iter, "tol_pr": SQP_TOL, "tol_du": SQP_TOL,
                "qpsol_options": {"print_iter": False, "print_header": False,
                                  "error_on_fail": False}}
    raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")


def build_nlpsol(win: WindowSolver, solver: str, name: str) -> ca.Function:
    """The window NLP as an ``nlpsol`` of the given plugin (``ipopt`` or ``sqp``)."""
    _check_exportable(win)
    nlp = _nlp_of(win)
    opts = solver_options(win, solver)
    if solver == "sqp":
        if win.spec.gauss_newton:
            opts["hess_lag"] = _full_hessian(win, nlp)
        if not win.spec.expand:
            opts["jac_fg"] = _jac_fg(win, nlp)
        return ca.nlpsol(name, "sqpmethod", nlp, opts)
    return ca.nlpsol(name, "ipopt", nlp, opts)


def _step_function(win: WindowSolver, solver: ca.Function, name: str) -> ca.Function:
    ref = win.step
    sym = [ca.MX.sym(ref.name_in(i), ref.sparsity_in(i)) for i in range(ref.n_in())]
    args = dict(zip(SOLVER_IN, win.pre(*sym)))
    sol = solver(**args)
    post = win.post(sol["x"], sol["f"], sol["g"], args["p"], args["lbg"], args["ubg"])
    # stationarity of the Lagrangian at the returned point (scaled units)
    grad_f, jac_g = _derivatives(win, _nlp_of(win))
    _, gf = grad_f(sol["x"], args["p"])
    _, jg = jac_g(sol["x"], args["p"])
    grad_lag = gf + ca.mtimes(jg.T, sol["lam_g"])
    du = ca.mmax(ca.fabs(grad_lag + sol["lam_x"]))
    kkt = ca.vertcat(post[3][1], du)
    return ca.Function(name, sym, [sol["x"], sol["lam_x"], sol["lam_g"], *post, kkt],
                       list(ref.name_in()), list(ref.name_out()) + ["kkt"])


def _stage_update(win: WindowSolver, m, p, x_lin, w_lin, d, dt, theta, sqrt_q, cpar,
                  huber_k, pseudo):
    """One stage of :mod:`mhe.arrival` (augmented ``z = [x; ws]``, Joseph form), symbolic (MX):
    ``(mu, sigma, m_next, p_next)``, ``sigma`` the covariance of ``z`` and ``(m_next, p_next)``
    the prediction of the next node."""
    sp = win.spec
    nx, nw = sp.nx, sp.nw
    e, jx, jw, ew, xn, fx, fw = win.stage_lin(x_lin, w_lin, dt, d, theta, sqrt_q, cpar, huber_k)
    jac = ca.horzcat(jx, jw)
    r = 1.0 / ew
    if pseudo is not None:
        c, jc = pseudo(x_lin)
        e = ca.vertcat(e, c / PSEUDO_SIGMA)
        jac = ca.vertcat(jac, ca.horzcat(jc, ca.MX(jc.shape[0], nw)) / PSEUDO_SIGMA)
        r = ca.vertcat(r, ca.DM.ones(c.shape[0]))
    z_lin = ca.vertcat(x_lin, w_lin)
    m_z = ca.vertcat(m, ca.DM.zeros(nw))
    p_z = ca.diagcat(p, ca.DM.eye(nw))
    innov = -(e + ca.mtimes(jac, m_z - z_lin))
    pj = ca.mtimes(p_z, jac.T)
    s_mat = ca.mtimes(jac, pj) + ca.diag(r)
    gain = ca.solve(s_mat, pj.T, "qr").T                   # K = P_z J' S^-1
    mu = m_z + ca.mtimes(gain, innov)
    ikj = ca.DM.eye(nx + nw) - ca.mtimes(gain, jac)
    sigma = ca.mtimes([ikj, p_z, ikj.T]) + ca.mtimes(gain, ca.mtimes(ca.diag(r), gain.T))
    sigma = 0.5 * (sigma + sigma.T)                         # Joseph form
    phi = ca.horzcat(fx, fw)
    m_next = xn + ca.mtimes(phi, mu - z_lin)
    p_next = ca.mtimes([phi, sigma, phi.T])
    return mu, sigma, phi, m_next, 0.5 * (p_next + p_next.T)


def _pseudo(win: WindowSolver):
    sp = win.spec
    if not (sp.nc and sp.equality_constraint):
        return None
    xc = ca.SX.sym("x", sp.nx)
    c = sp.node_constraint(xc)
    return ca.Function("pseudo", [xc], [c, ca.jacobian(c, xc)])


def _kalman_function(win: WindowSolver, name: str, ekf: bool) -> ca.Function:
    """The Kalman pass over a whole window (symbolic, N stages), as :mod:`mhe.kalman`.

    ``ekf=False`` (the pass about the window's solution ``x_nodes, ws``): ``(m, P, x_nodes, ws,
    data, dt, theta, sqrt_q, cpar, huber_k) -> (m_pred, P_pred, var)`` with the predicted mean
    ``m_pred[:, k]`` and covariance ``P_pred[:, k nx:(k+1) nx]`` of node ``k`` (``k = 0``: the
    prior; the arrival prior of the window shifted by ``k`` stages) and ``var`` the smoothed
    (RTS) marginal variances of every node (the Gauss-Newton information's, what
    :class:`mhe.filter.SlidingWindow` hands out).

    ``ekf=True`` (the cold start and the fallback: each stage linearised at the filter's own
    prediction with zero noise): ``(m, P, data, dt, theta, sqrt_q, cpar, huber_k) -> (x_filt,
    var_filt, m_pred, P_pred)``, ``x_filt[:, k]`` the filtered node ``k`` (the last the
    prediction).
    """
    sp = win.spec
    nx, nw, n = sp.nx, sp.nw, sp.n_stages
    m, p = ca.MX.sym("m", nx), ca.MX.sym("P", nx, nx)
    xl, wl = ca.MX.sym("x_nodes", nx, n + 1), ca.MX.sym("ws", nw, n)
    data, dt = ca.MX.sym("data", sp.n_data, n), ca.MX.sym("dt", 1, n)
    theta, sqrt_q = ca.MX.sym("theta", sp.n_theta), ca.MX.sym("sqrt_q", nw)
    cpar, huber_k = ca.MX.sym("cpar", sp.n_cpar), ca.MX.sym("huber_k")
    pseudo = _pseudo(win)
    m_pred, p_pred, x_filt, var_filt, store = [m], [p], [], [], []
    for k in range(n):
        x_lin = m if ekf else xl[:, k]
        w_lin = ca.MX.zeros(nw) if ekf else wl[:, k]
        mu, sigma, phi, m, p = _stage_update(win, m, p, x_lin, w_lin, data[:, k], dt[0, k],
                                             theta, sqrt_q, cpar, huber_k, pseudo)
        x_filt.append(mu[:nx])
        var_filt.append(ca.diag(sigma[:nx, :nx]))
        store.append((mu, sigma, phi))
        m_pred.append(m)
        p_pred.append(p)
    consts = [data, dt, theta, sqrt_q, cpar, huber_k]
    names = ["data", "dt", "theta", "sqrt_q", "cpar", "huber_k"]
    if ekf:
        x_filt.append(m)
        var_filt.append(ca.diag(p))
        return ca.Function(name, [m_pred[0], p_pred[0], *consts],
                           [ca.horzcat(*x_filt), ca.horzcat(*var_filt), ca.horzcat(*m_pred),
                            ca.horzcat(*p_pred)],
                           ["m", "P", *names], ["x_filt", "var_filt", "m_pred", "P_pred"])
    # Rauch-Tung-Striebel: C = Sigma Phi' P+^-1, P^s = Sigma_x + C_x (P^s_next - P+) C_x'
    p_s = p_pred[n]
    var = [ca.diag(p_s)]
    for k in range(n - 1, -1, -1):
        mu, sigma, phi = store[k]
        gain = ca.solve(p_pred[k + 1], ca.mtimes(phi, sigma), "qr").T
        cx = gain[:nx, :]
        p_s = sigma[:nx, :nx] + ca.mtimes([cx, p_s - p_pred[k + 1], cx.T])
        p_s = 0.5 * (p_s + p_s.T)
        var.append(ca.diag(p_s))
    return ca.Function(name, [m_pred[0], p_pred[0], xl, wl, *consts],
                       [ca.horzcat(*m_pred), ca.horzcat(*p_pred), ca.horzcat(*var[::-1])],
                       ["m", "P", "x_nodes", "ws", *names], ["m_pred", "P_pred", "var"])


def _predict_function(win: WindowSolver, name: str) -> ca.Function:
    sp = win.spec
    x, dt, theta = ca.SX.sym("x", sp.nx), ca.SX.sym("dt"), ca.SX.sym("theta", sp.n_theta)
    return ca.Function(name, [x, dt, theta], [sp.step(x, ca.DM.zeros(sp.nw), dt, theta)],
                       ["x", "dt", "theta"], ["x_next"])


def step_functions(win: WindowSolver, solver: str = "sqp", shift: int = 1,
                   prefix: str = "mhe") -> StepFunctions:
    """Build the exported Functions of a window (module docstring).

    Parameters
    ----------
    win : WindowSolver
    solver : {"ipopt", "sqp"}
    shift : int
        Stages per MHE step (1..N).
    prefix : str
        C name prefix: ``<prefix>_window``, ``<prefix>_kalman``, ``<prefix>_ekf``,
        ``<prefix>_predict``.
    """
    if solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS}, got {solver!r}")
    if not 1 <= shift <= win.spec.n_stages:
        raise ValueError(f"shift must be in 1..{win.spec.n_stages}, got {shift}")
    nlpsol = build_nlpsol(win, solver, f"{prefix}_nlp")
    return StepFunctions(solver, shift, _step_function(win, nlpsol, f"{prefix}_window"),
                         _kalman_function(win, f"{prefix}_kalman", ekf=False),
                         _kalman_function(win, f"{prefix}_ekf", ekf=True),
                         _predict_function(win, f"{prefix}_predict"), nlpsol)
