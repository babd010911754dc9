"""The joint (errors-in-variables) calibration NLP: the motion over the identification window and
every sensor's parameters in one least-squares problem, solved by IPOPT.

Decision variables
------------------
* ``C_w``, ``C_f`` (3, K): uniform cubic B-spline coefficients (:mod:`calibration.joint_spline`)
  of the body rate ``omega(t)`` (relative to ENU, rad/s) and the specific force ``f_O(t)``
  (m/s^2) on the reference's clock; ``alpha = omega'`` exactly;
* ``theta_i = [p (3), d (2), s, b (K_b)]`` per sensor (:mod:`calibration.parameters`);
* ``delta`` (s): the step of the common time offset from its centre ``dt0`` (first order: the
  motion at ``t + dt0 + delta`` is that at ``t + dt0`` plus ``delta`` times its derivative).

Objective (every residual divided by its noise standard deviation)::

    0.5 sum_{j,i} w_ij^2 (xi_ij - s_i beta_i . (f + delta f' + (M + delta M') p_i) - b_i)^2
  + 0.5 sum_k |omega_ref,k - omega(t_k)|^2 / sigma_g^2 + |f_ref,k - f_O(t_k)|^2 / sigma_f^2
  + 0.5 sum_i sum_k (b_i,k+1 - b_i,k)^2 / q_i + proximal                                  (J1)

with ``M = [alpha_ib x] + [omega_ib x]^2``, ``omega_ib = omega + e_b``, ``alpha_ib = alpha -
omega x e_b`` (``e_b`` the Earth's rate in body axes, from the reference attitude, as in
:mod:`models.swarm`), ``M' = [alpha_ib' x] + [alpha_ib x][omega_ib x] + [omega_ib x][alpha_ib x]``
(``e_b`` taken constant over ``delta``) and the accelerometer sample ``j`` at reference time
``t_j + dt0``. The first sum is eq. (7) at every sample's own time; the second is the reference
GPS/INS as a measurement of the motion, weighted by its white-noise levels.

The per-sample residuals are compiled once (SX) and mapped over the samples (MX); the
Jacobian of the stacked residual vector gives the Gauss-Newton information (eq. (JU1) in
:mod:`calibration.joint`).
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.sparse as sp

from calibration.joint_solver import motion_permutation, reduced_information, solve_structured
from calibration.nlp import BIAS_BOUND_MS2, CHART_BOUND, POSITION_BOUND_M, PROXIMAL, SCALE_BOUNDS
from calibration.parameters import (SensorLayout, SensorParameters, axis_error_in_chart,
                                   axis_from_chart)
from models import frames

MOTION_PROXIMAL = 1e-6      # weight of the motion's proximal term, relative to the reference's


@functools.lru_cache(maxsize=None)
def sensor_residual_function(n_sensors: int, n_bias: int = 1) -> ca.Function:
    """One accelerometer sample time: ``n_sensors`` weighted residuals of eq. (J1) and their
    Jacobian's nonzeros with respect to the sample's local variables
    ``z = [cw (12), cf (12), theta (S n_theta), delta]`` (``cw``, ``cf`` the four (3,) spline
    coefficients of the sample's interval, column-major).

    Inputs: ``z``; ``basis`` (12,) = ``[B, B', B'']``; ``earth_b`` (3,) rad/s; ``xi``,
    ``weight`` (S,); ``segment`` (K_b,) one-hot bias segment; ``axis0`` (3 S,) and ``chart``
    (6 S,) the axis charts' centres and tangent bases (column-major). Outputs: ``r`` (S,),
    ``jac_nz`` (nnz,) in the order of :func:`sensor_jacobian_sparsity`.
    """
    s = n_sensors
    lay = SensorLayout(n_bias)
    n_z = 25 + s * lay.size
    z = ca.SX.sym("z", n_z)
    cw, cf = ca.reshape(z[0:12], 3, 4), ca.reshape(z[12:24], 3, 4)
    theta = ca.reshape(z[24:24 + s * lay.size], lay.size, s)
    delta = z[-1]
    basis = ca.SX.sym("basis", 12)
    earth_b = ca.SX.sym("earth_b", 3)
    xi, weight = ca.SX.sym("xi", s), ca.SX.sym("weight", s)
    segment = ca.SX.sym("segment", n_bias)
    axis0, chart = ca.SX.sym("axis0", 3 * s), ca.SX.sym("chart", 6 * s)
    b0, b1, b2 = basis[0:4], basis[4:8], basis[8:12]
    omega, alpha, alpha_rate = ca.mtimes(cw, b0), ca.mtimes(cw, b1), ca.mtimes(cw, b2)  # (B1)
    f_o, f_rate = ca.mtimes(cf, b0), ca.mtimes(cf, b1)
    omega_ib = omega + earth_b
    alpha_ib = alpha - ca.cross(omega, earth_b)
    alpha_ib_rate = alpha_rate - ca.cross(alpha, earth_b)
    w, a = frames.skew(omega_ib), frames.skew(alpha_ib)
    m = a + ca.mtimes(w, w)                                                  # eq. (7)'s M
    m_rate = frames.skew(alpha_ib_rate) + ca.mtimes(a, w) + ca.mtimes(w, a)
    f_tot = f_o + delta * f_rate
    m_tot = m + delta * m_rate
    res = []
    for i in range(s):
        th = theta[:, i]
        axis = axis_from_chart(axis0[3 * i:3 * i + 3],
                               ca.reshape(chart[6 * i:6 * i + 6], 3, 2), th[3:5])   # (A1)
        bias = ca.dot(th[6:6 + n_bias], segment)
        model = th[5] * ca.dot(axis, f_tot + ca.mtimes(m_tot, th[0:3])) + bias       # eq. (7)
        res.append(weight[i] * (xi[i] - model))                                     # (J1)
    r = ca.vertcat(*res)
    jac = ca.jacobian(r, z)
    return ca.Function("joint_sensor_residual",
                       [z, basis, earth_b, xi, weight, segment, axis0, chart],
                       [r, jac.nz[:]],
                       ["z", "basis", "earth_b", "xi", "weight", "segment", "axis0", "chart"],
                       ["r", "jac_nz"])


@functools.lru_cache(maxsize=None)
def sensor_residual_only(n_sensors: int, n_bias: int = 1) -> ca.Function:
    """:func:`sensor_residual_function` without the Jacobian (the line search's evaluations)."""
    f = sensor_residual_function(n_sensors, n_bias)
    args = f.sx_in()
    return ca.Function("joint_sensor_residual_only", args, [f(*args)[0]],
                       f.name_in(), ["r"])


def sensor_jacobian_sparsity(n_sensors: int, n_bias: int = 1):
    """``(rows, cols)`` (nnz,) of the local Jacobian of :func:`sensor_residual_function`."""
    f = sensor_residual_function(n_sensors, n_bias)
    z = f.sx_in(0)
    r = f(z, *f.sx_in()[1:])[0]
    rows, cols = ca.jacobian(r, z).sparsity().get_triplet()
    return np.asarray(rows), np.asarray(cols)


@dataclass
class JointData:
    """The numbers of one joint problem (N accelerometer samples, R reference samples).

    Attributes
    ----------
    n_coef : int, spline coefficients K per axis
    k_acc : (N,) int, first coefficient of each accelerometer sample's interval
    basis_acc : (N, 12), ``[B, B', B'']`` at each accelerometer sample
    earth_b : (N, 3) rad/s;  xi, weight : (N, S) (weight 0 drops a sample);  segment : (N,) int
    k_ref : (R,) int;  basis_ref : (R, 4);  omega_ref, f_ref : (R, 3);  w_g, w_f : float
    rw_weight : (S,) 1/(m/s^2)^2 or None, inverse variance of a bias step between segments
    """

    n_coef: int
    k_acc: np.ndarray
    basis_acc: np.ndarray
    earth_b: np.ndarray
    xi: np.ndarray
    weight: np.ndarray
    segment: np.ndarray
    k_ref: np.ndarray
    basis_ref: np.ndarray
    omega_ref: np.ndarray
    f_ref: np.ndarray
    w_g: float
    w_f: float
    rw_weight: np.ndarray | None = None


@dataclass(frozen=True)
class JointSolution:
    """One IPOPT solve of eq. (J1)."""

    x: np.ndarray
    coef_omega: np.ndarray      # (K, 3)
    coef_f: np.ndarray          # (K, 3)
    params: list[SensorParameters]
    delta: float
    success: bool
    status: str
    iterations: int
    objective: float
    wall_s: float


def _reference_jacobian(data: JointData) -> sp.csc_matrix:
    """The constant Jacobian (6 R, 6 K) of the reference residuals (linear in the coefficients):
    row ``6 j + a`` (``a`` < 3: rate, else specific force) has ``-w B_r`` at coefficient
    ``k_j + r`` of that axis (``cw`` at ``a + 3 c``, ``cf`` at ``3 K + (a - 3) + 3 c``)."""
    n, k = len(data.k_ref), data.n_coef
    j, a, r = np.meshgrid(np.arange(n), np.arange(6), np.arange(4), indexing="ij")
    coef = data.k_ref[j] + r
    cols = np.where(a < 3, a + 3 * coef, 3 * k + (a - 3) + 3 * coef)
    w = np.where(a < 3, data.w_g, data.w_f)
    vals = -w * data.basis_ref[j, r]
    return sp.csc_matrix((vals.ravel(), ((6 * j + a).ravel(), cols.ravel())), (6 * n, 6 * k))


class JointProblem:
    """Eq. (J1) for one drive window, built once, solved (and re-solved warm) by IPOPT.

    IPOPT gets the exact gradient and the Gauss-Newton Hessian ``J^T J`` of the least-squares
    objective: the per-sample residuals and their Jacobians are compiled once (SX) and mapped
    over the samples (MX); their nonzeros are scattered into the global sparse Jacobian whose
    pattern is assembled here from the samples' knot intervals (a generic sparsity detection of
    the whole horizon would cost minutes). The reference and bias random-walk residuals are
    linear, their Jacobian a constant.

    Parameters
    ----------
    data : JointData
    centres : list of S SensorParameters, the axis-chart centres (and the proximal anchors)
    n_bias : int, bias segments per sensor
    max_iter, tol : IPOPT settings;  threads : int, parallel evaluations of the map
    """

    def __init__(self, data: JointData, centres: list[SensorParameters], n_bias: int = 1,
                 max_iter: int = 100, tol: float = 1e-8, threads: int = 2,
                 with_ipopt: bool = True):
        tic = time.perf_counter()
        self.data, self.centres, self.n_bias = data, centres, n_bias
        s, k = len(centres), data.n_coef
        n = len(data.k_acc)
        lay = SensorLayout(n_bias)
        self.layout = lay
        self.n_motion = 6 * k
        self.n_theta = lay.size
        n_par = s * lay.size
        self.n_x = self.n_motion + n_par + 1
        x = ca.MX.sym("x", self.n_x)
        # local variables of every sample: its interval's coefficients, all theta, delta
        kk = np.asarray(data.k_acc, int)
        loc = np.arange(12)
        idx = np.concatenate([3 * kk[:, None] + loc, 3 * k + 3 * kk[:, None] + loc,
                              np.broadcast_to(6 * k + np.arange(n_par + 1), (n, n_par + 1))],
                             axis=1)                                          # (N, n_z)
        z = ca.reshape(x[idx.ravel().tolist()], idx.shape[1], n)
        onehot = np.zeros((n, n_bias))
        onehot[np.arange(n), np.asarray(data.segment, int)] = 1.0
        axis0 = np.concatenate([c.axis for c in centres])
        chart = np.concatenate([c.basis.ravel(order="F") for c in centres])
        fun = sensor_residual_function(s, n_bias)
        fmap = fun.map(n, "thread" if threads > 1 else "serial", max(threads, 1))
        r_acc, jnz = fmap(z, data.basis_acc.T, data.earth_b.T, data.xi.T, data.weight.T,
                          onehot.T, axis0, chart)
        # global pattern of the accelerometer rows: sample j, sensor i -> row j S + i
        lr, lc = sensor_jacobian_sparsity(s, n_bias)
        rows = (np.arange(n)[:, None] * s + lr[None, :]).ravel()
        cols = idx[:, lc].ravel()
        order = np.lexsort((rows, cols))                       # column-major (CCS) order
        spj = ca.Sparsity.triplet(n * s, self.n_x, rows[order].tolist(), cols[order].tolist())
        jac_acc = ca.MX(spj, ca.vec(jnz)[order.tolist()])
        r_acc = ca.vec(r_acc)
        # constant parts: the reference residuals and the bias random walk (linear)
        j_ref = _reference_jacobian(data)
        r0_ref = np.concatenate([data.w_g * data.omega_ref, data.w_f * data.f_ref], 1).ravel()
        n_rw = s * (n_bias - 1) if (n_bias > 1 and data.rw_weight is not None) else 0
        lin_rows = 6 * len(data.k_ref) + n_rw
        j_ref = j_ref.tocoo()
        rr, cc, vv = [j_ref.row], [j_ref.col], [j_ref.data]
        if n_rw:
            q = np.repeat(np.sqrt(np.asarray(data.rw_weight, float)), n_bias - 1)
            step_rows = j_ref.shape[0] + np.arange(n_rw)
            first = (self.n_motion + 6 + np.arange(s)[:, None] * lay.size
                     + np.arange(n_bias - 1)[None, :]).ravel()
            rr += [step_rows, step_rows]
            cc += [first, first + 1]
            vv += [-q, q]                                       # (b_k+1 - b_k) / sqrt(q_i)
        j_lin = sp.csc_matrix((np.concatenate(vv), (np.concatenate(rr), np.concatenate(cc))),
                              (lin_rows, self.n_x))
        r0_lin = np.concatenate([r0_ref, np.zeros(n_rw)])
        self.j_lin = j_lin
        self.r0_lin = r0_lin
        jl = ca.DM(ca.Sparsity(j_lin.shape[0], j_lin.shape[1], j_lin.indptr.tolist(),
                               j_lin.indices.tolist()), j_lin.data)
        r_lin = r0_lin + ca.mtimes(jl, x)                                       # linear rows
        resid = ca.vertcat(r_acc, r_lin)
        jac = ca.vertcat(jac_acc, jl)
        # proximal terms: the parameters (as in calibration.nlp) and the motion coefficients,
        # the latter weighted MOTION_PROXIMAL times the reference's own weight (pins the end
        # coefficients that few samples touch; a negligible pull elsewhere)
        p_anchor = ca.MX.sym("anchor", self.n_x - 1)
        wm = np.concatenate([np.full(3 * k, data.w_g ** 2), np.full(3 * k, data.w_f ** 2)])
        prox_w = np.concatenate([MOTION_PROXIMAL * wm, np.full(n_par + 1, PROXIMAL)])
        dx = x - ca.vertcat(p_anchor, 0)
        obj = 0.5 * ca.sumsqr(resid) + 0.5 * ca.sumsqr(np.sqrt(prox_w) * dx)
        grad = ca.mtimes(jac.T, resid) + prox_w * dx
        self.prox_w = prox_w
        self.residual = ca.Function("joint_residuals", [x], [resid, jac])
        fun_r = sensor_residual_only(s, n_bias)
        rmap = fun_r.map(n, "thread" if threads > 1 else "serial", max(threads, 1))
        r_only = ca.vec(rmap(z, data.basis_acc.T, data.earth_b.T, data.xi.T, data.weight.T,
                             onehot.T, axis0, chart))
        self.residual_only = ca.Function("joint_residuals_only", [x],
                                         [ca.vertcat(r_only, r_lin)])
        spy = jac.sparsity()
        colind, row = spy.get_ccs()
        self._jac_pattern = (np.asarray(row), np.asarray(colind), (spy.size1(), spy.size2()))
        # numeric evaluation through buffers (a DM's conversion to NumPy costs more than the
        # evaluation itself): residuals and the Jacobian's nonzeros in CCS order
        self._eval_rj = self._buffered(ca.Function("joint_rj", [x], [resid, jac.nz[:]]))
        self._eval_r = self._buffered(self.residual_only)
        self.solver = None
        if with_ipopt:
            self._build_ipopt(x, p_anchor, obj, grad, jac, prox_w, max_iter, tol)
        self.build_s = time.perf_counter() - tic

    def _build_ipopt(self, x, p_anchor, obj, grad, jac, prox_w, max_iter, tol):
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", 0)
        prox_h = ca.diag(ca.DM(prox_w))
        hess = lam_f * ca.triu(ca.mtimes(jac.T, jac) + ca.MX(prox_h))             # Gauss-Newton
        grad_f = ca.Function("grad_f", [x, p_anchor], [obj, grad], ["x", "p"],
                             ["f", "grad_f_x"])
        hess_lag = ca.Function("hess_lag", [x, p_anchor, lam_f, lam_g], [hess],
                               ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        nlp = {"x": x, "p": p_anchor, "f": obj}
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": int(max_iter), "ipopt.tol": float(tol),
                "ipopt.linear_solver": "mumps", "ipopt.mu_strategy": "adaptive",
                "ipopt.acceptable_tol": 1e-5, "ipopt.acceptable_iter": 2,
                "ipopt.acceptable_obj_change_tol": 1e-9, "grad_f": grad_f, "hess_lag": hess_lag}
        self.solver = ca.nlpsol("joint_calibration", "ipopt", nlp, opts)

    def bounds(self, max_offset_step: float, offset_centre: float = 0.0):
        s = len(self.centres)
        lb = np.full(self.n_x, -np.inf)
        ub = np.full(self.n_x, np.inf)
        one = np.concatenate([-POSITION_BOUND_M * np.ones(3), -CHART_BOUND * np.ones(2),
                              [SCALE_BOUNDS[0]], -BIAS_BOUND_MS2 * np.ones(self.n_bias)])
        top = -one
        top[5] = SCALE_BOUNDS[1]
        m = self.n_motion
        lb[m:m + s * self.n_theta] = np.tile(one, s)
        ub[m:m + s * self.n_theta] = np.tile(top, s)
        lb[-1], ub[-1] = offset_centre - max_offset_step, offset_centre + max_offset_step
        return lb, ub

    def pack(self, coef_omega, coef_f, params: list[SensorParameters], delta=0.0) -> np.ndarray:
        """The decision vector from spline coefficients (K, 3) and parameters, expressed in the
        charts of ``self.centres``."""
        thetas = []
        for c, pa in zip(self.centres, params):
            d = axis_error_in_chart(c.axis, pa.axis)
            thetas.append(np.concatenate([pa.position, d, [pa.scale], pa.bias]))
        return np.concatenate([np.asarray(coef_omega).T.ravel(order="F"),
                               np.asarray(coef_f).T.ravel(order="F"),
                               np.concatenate(thetas), [delta]])

    def unpack(self, x):
        """``(coef_omega (K, 3), coef_f (K, 3), params (re-centred), delta)``."""
        k = self.data.n_coef
        x = np.asarray(x, float).ravel()
        cw = x[0:3 * k].reshape(3, k, order="F").T
        cf = x[3 * k:6 * k].reshape(3, k, order="F").T
        n = self.n_theta
        params = [c.from_theta(x[6 * k + i * n:6 * k + (i + 1) * n])
                  for i, c in enumerate(self.centres)]
        return cw, cf, params, float(x[-1])

    def anchor(self, x0) -> np.ndarray:
        """The proximal centres (n_x,): the starting motion, the charts' centres, offset 0."""
        return np.concatenate([np.asarray(x0, float)[:self.n_motion]]
                              + [c.theta() for c in self.centres] + [[0.0]])

    def solve(self, x0, solver: str = "structured", max_iter: int = 30,
              max_offset_step: float = 0.0, progress=None, anchor=None,
              free_offset: bool = False, offset_centre: float = 0.0) -> JointSolution:
        """Minimise eq. (J1) from ``x0``.

        Parameters
        ----------
        x0 : (n_x,) start (:meth:`pack`)
        solver : "structured" (:func:`calibration.joint_solver.solve_structured`) or "ipopt"
            (built with ``with_ipopt``)
        free_offset : bool, structured only: the first-order offset step ``delta`` is free
            (else held at its centre)
        offset_centre : float, s, IPOPT only: the centre of ``delta``'s box (a polish holds
            the structured solution's step)
        max_iter : int, Gauss-Newton iterations (IPOPT's are set at construction)
        max_offset_step : float, s, IPOPT only: bound on the offset step (0 holds it)
        progress : callable(iteration, objective) or None, structured solver only
        anchor : (n_x,) or None, the proximal centres (None: :meth:`anchor` of ``x0``)
        """
        anchor = self.anchor(x0) if anchor is None else np.asarray(anchor, float)
        if solver == "structured":
            fixed = [] if free_offset else [self.n_x - self.n_motion - 1]
            res = solve_structured(self.residual_jacobian, x0, self.n_motion, self.data.n_coef,
                                   self.prox_w, anchor, fixed=fixed,
                                   max_iter=max_iter, progress=progress,
                                   residual=self.residuals)
            cw, cf, params, delta = self.unpack(res.x)
            return JointSolution(res.x, cw, cf, params, delta, res.success, res.status,
                                 res.iterations, res.objective, res.wall_s)
        if solver != "ipopt" or self.solver is None:
            raise ValueError(f"solver {solver!r} is not available (IPOPT needs with_ipopt)")
        lb, ub = self.bounds(max_offset_step, offset_centre)
        tic = time.perf_counter()
        sol = self.solver(x0=x0, lbx=lb, ubx=ub, p=anchor[:-1])
        wall = time.perf_counter() - tic
        st = self.solver.stats()
        x = np.asarray(sol["x"]).ravel()
        cw, cf, params, delta = self.unpack(x)
        return JointSolution(x, cw, cf, params, delta, bool(st.get("success", False)),
                             str(st.get("return_status", "?")), int(st.get("iter_count", -1)),
                             float(sol["f"]), wall)

    def reduced_information(self, jac) -> np.ndarray:
        """Eq. (JU1) of :mod:`calibration.joint`: the sensor parameters' Gauss-Newton
        information (S n_theta, S n_theta) from the Jacobian ``jac`` (possibly row-weighted) of
        :meth:`residual_jacobian`, the motion eliminated, the time offset held."""
        cols = np.arange(self.n_x - 1)
        return reduced_information(sp.csc_matrix(jac)[:, cols], self.prox_w[cols],
                                   self.n_motion, motion_permutation(self.data.n_coef))

    def residual_jacobian(self, x):
        """``(r (n_r,), J (n_r, n_x) scipy CSC)`` of the stacked weighted residuals at ``x``:
        the accelerometer rows first (sample-major), then the reference and random-walk rows."""
        r, nz = self._eval_rj(x)
        row, colind, shape = self._jac_pattern
        return r, sp.csc_matrix((nz, row, colind), shape=shape)

    def residuals(self, x) -> np.ndarray:
        """The stacked weighted residuals alone (as :meth:`residual_jacobian`'s first output)."""
        return self._eval_r(x)[0]

    @staticmethod
    def _buffered(fun: ca.Function):
        """``x -> tuple of fresh (n_out_k,) arrays``: ``fun`` evaluated into NumPy buffers."""
        buf, run = fun.buffer()
        n_in = fun.nnz_in(0)
        sizes = [fun.nnz_out(k) for k in range(fun.n_out())]

        def evaluate(x):
            xin = np.ascontiguousarray(np.asarray(x, float).ravel())
            if len(xin) != n_in:
                raise ValueError(f"x must have {n_in} entries, got {len(xin)}")
            outs = [np.zeros(m) for m in sizes]
            buf.set_arg(0, memoryview(xin))
            for k, o in enumerate(outs):
                buf.set_res(k, memoryview(o))
            run()
            return tuple(outs)
        return evaluate
