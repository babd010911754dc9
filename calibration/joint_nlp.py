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

from calibration.nlp import BIAS_BOUND_MS2, CHART_BOUND, POSITION_BOUND_M, PROXIMAL, SCALE_BOUNDS
from calibration.parameters import SensorLayout, SensorParameters, axis_from_chart
from models import frames


@functools.lru_cache(maxsize=None)
def sensor_residual_function(n_sensors: int) -> ca.Function:
    """One accelerometer sample time, ``n_sensors`` weighted residuals of eq. (J1).

    Inputs: ``cw``, ``cf`` (3, 4) spline coefficients; ``basis`` (12,) = ``[B, B', B'']``;
    ``earth_b`` (3,) rad/s; ``xi``, ``weight``, ``bias`` (S,); ``positions``, ``axes`` (3, S);
    ``scale`` (S,); ``delta`` (1,) s. Output: ``r`` (S,) (dimensionless).
    """
    s = n_sensors
    cw, cf = ca.SX.sym("cw", 3, 4), ca.SX.sym("cf", 3, 4)
    basis = ca.SX.sym("basis", 12)
    earth_b = ca.SX.sym("earth_b", 3)
    xi, weight, bias = ca.SX.sym("xi", s), ca.SX.sym("weight", s), ca.SX.sym("bias", s)
    pos, axes = ca.SX.sym("positions", 3, s), ca.SX.sym("axes", 3, s)
    scale, delta = ca.SX.sym("scale", s), ca.SX.sym("delta")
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
    total = ca.mtimes(m_tot, pos) + ca.repmat(f_tot, 1, s)                    # f + M p_i
    model = scale * ca.sum1(axes * total).T + bias                           # eq. (7)
    r = weight * (xi - model)                                                # (J1)
    return ca.Function("joint_sensor_residual",
                       [cw, cf, basis, earth_b, xi, weight, bias, pos, axes, scale, delta], [r],
                       ["cw", "cf", "basis", "earth_b", "xi", "weight", "bias", "positions",
                        "axes", "scale", "delta"], ["r"])


@functools.lru_cache(maxsize=None)
def reference_residual_function() -> ca.Function:
    """One reference sample: ``(cw, cf (3, 4), b (4,), omega_ref, f_ref (3,), w_g, w_f) -> r (6,)``
    with ``r = [w_g (omega_ref - omega), w_f (f_ref - f_O)]`` (eq. (J1), second sum)."""
    cw, cf = ca.SX.sym("cw", 3, 4), ca.SX.sym("cf", 3, 4)
    b = ca.SX.sym("b", 4)
    w_ref, f_ref = ca.SX.sym("omega_ref", 3), ca.SX.sym("f_ref", 3)
    wg, wf = ca.SX.sym("w_g"), ca.SX.sym("w_f")
    r = ca.vertcat(wg * (w_ref - ca.mtimes(cw, b)), wf * (f_ref - ca.mtimes(cf, b)))
    return ca.Function("joint_reference_residual", [cw, cf, b, w_ref, f_ref, wg, wf], [r])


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


def _gather(coef, k):
    """Columns ``k_j .. k_j + 3`` of ``coef`` (3, K) for every j: (3, 4 N)."""
    idx = (np.asarray(k, int)[:, None] + np.arange(4)).ravel().tolist()
    return coef[:, idx]


class JointProblem:
    """Eq. (J1) for one drive window, built once, solved (and re-solved warm) by IPOPT.

    Parameters
    ----------
    data : JointData
    centres : list of S SensorParameters, the axis-chart centres (and the proximal anchors)
    n_bias : int, bias segments per sensor
    max_iter, tol : IPOPT settings;  threads : int, parallel evaluations of the map
    """

    def __init__(self, data: JointData, centres: list[SensorParameters], n_bias: int = 1,
                 max_iter: int = 100, tol: float = 1e-8, threads: int = 2):
        tic = time.perf_counter()
        self.data, self.centres, self.n_bias = data, centres, n_bias
        s, k = len(centres), data.n_coef
        n, r = len(data.k_acc), len(data.k_ref)
        lay = SensorLayout(n_bias)
        self.layout = lay
        self.n_motion = 6 * k
        self.n_theta = lay.size
        self.n_x = self.n_motion + s * lay.size + 1
        x = ca.MX.sym("x", self.n_x)
        cw = ca.reshape(x[0:3 * k], 3, k)
        cf = ca.reshape(x[3 * k:6 * k], 3, k)
        theta = ca.reshape(x[6 * k:6 * k + s * lay.size], lay.size, s)
        delta = x[-1]
        pos = theta[0:3, :]
        axes = ca.horzcat(*[axis_from_chart(c.axis, c.basis, theta[3:5, i])      # (A1)
                            for i, c in enumerate(centres)])
        scale = theta[5, :].T
        bias_seg = theta[6:6 + n_bias, :].T                                      # (S, K_b)
        bias = bias_seg[:, np.asarray(data.segment, int).tolist()] if n_bias > 1 else \
            bias_seg[:, 0]
        parallel = "thread" if threads > 1 else "serial"
        fs = sensor_residual_function(s).map(n, parallel, threads) if n > 1 else \
            sensor_residual_function(s)
        r_acc = fs(_gather(cw, data.k_acc), _gather(cf, data.k_acc), data.basis_acc.T,
                   data.earth_b.T, data.xi.T, data.weight.T, bias, pos, axes, scale, delta)
        fr = reference_residual_function().map(r, parallel, threads)
        r_ref = fr(_gather(cw, data.k_ref), _gather(cf, data.k_ref), data.basis_ref.T,
                   data.omega_ref.T, data.f_ref.T, data.w_g, data.w_f)
        parts = [ca.vec(r_acc), ca.vec(r_ref)]
        if n_bias > 1 and data.rw_weight is not None:
            steps = bias_seg[:, 1:] - bias_seg[:, :-1]                           # (S, K_b - 1)
            parts.append(ca.vec(steps * ca.repmat(ca.DM(np.sqrt(data.rw_weight)), 1,
                                                   n_bias - 1)))
        resid = ca.vertcat(*parts)
        self.residual = ca.Function("joint_residuals", [x], [resid])
        anchor = ca.MX.sym("anchor", s * lay.size)
        prox = 0.5 * PROXIMAL * (ca.sumsqr(x[6 * k:6 * k + s * lay.size] - anchor)
                                 + delta ** 2)
        nlp = {"x": x, "p": anchor, "f": 0.5 * ca.sumsqr(resid) + prox}
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                "ipopt.max_iter": int(max_iter), "ipopt.tol": float(tol),
                "ipopt.linear_solver": "mumps"}
        self.solver = ca.nlpsol("joint_calibration", "ipopt", nlp, opts)
        self.build_s = time.perf_counter() - tic

    def bounds(self, max_offset_step: float):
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
        lb[-1], ub[-1] = -max_offset_step, max_offset_step
        return lb, ub

    def pack(self, coef_omega, coef_f, params: list[SensorParameters], delta=0.0) -> np.ndarray:
        """The decision vector from spline coefficients (K, 3) and parameters **in the charts
        of** ``self.centres``."""
        thetas = []
        for c, pa in zip(self.centres, params):
            from calibration.parameters import axis_error_in_chart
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

    def solve(self, x0, max_offset_step: float = 0.05) -> JointSolution:
        lb, ub = self.bounds(max_offset_step)
        anchor = np.concatenate([c.theta() for c in self.centres])
        tic = time.perf_counter()
        sol = self.solver(x0=x0, lbx=lb, ubx=ub, p=anchor)
        wall = time.perf_counter() - tic
        st = self.solver.stats()
        x = np.asarray(sol["x"]).ravel()
        cw, cf, params, delta = self.unpack(x)
        return JointSolution(x, cw, cf, params, delta, bool(st.get("success", False)),
                             str(st.get("return_status", "?")), int(st.get("iter_count", -1)),
                             float(sol["f"]), wall)

    def residual_jacobian(self, x):
        """``(r (n_r,), J (n_r, n_x) scipy CSC)`` of the stacked weighted residuals at ``x``."""
        import scipy.sparse as sp
        jf = self.residual.jacobian()
        tic = time.perf_counter()
        jac = jf(x, self.residual(x))
        self.jacobian_s = time.perf_counter() - tic
        spy = jac.sparsity()
        colind, row = spy.get_ccs()
        j = sp.csc_matrix((np.asarray(jac.nonzeros()), np.asarray(row), np.asarray(colind)),
                          shape=(spy.size1(), spy.size2()))
        return np.asarray(self.residual(x)).ravel(), j
