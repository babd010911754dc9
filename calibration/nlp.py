"""The known-motion NLP on sufficient statistics, built once per structure, solved by IPOPT.

For S sensors with K bias segments each, and optionally the common time-offset step ``dt``::

    min  sum_i 0.5 |R_i (w_i(theta_i, dt) - w_i*)|^2 / (sigma_i^2 N)
         + sum_i 0.5 sum_k (b_i,k+1 - b_i,k)^2 / (q_i N)                                 (N1)

with ``(R_i, w_i*)`` from eq. (S2), ``w_i`` from eq. (A2) and the gnomonic axis chart (A1),
``q_i`` the variance of a step of the bias random walk between segment means and ``N`` the
total sample count. Gyro axes enter as sensors of the same layout (their statistics have no
lever-arm features, :mod:`calibration.aiding`); the odometer, where given, adds its scale ``k``
and delay step ``dtau`` with the term ``0.5 |R_o (w_o - w_o*)|^2 / (sigma_o^2 N)``, ``w_o = [k,
k (dt - dtau)]`` (eq. (O1) of :mod:`calibration.aiding`) (it only scales the objective to O(1) for IPOPT's tolerances). A proximal
term ``0.5 PROXIMAL |x - x_start|^2`` keeps a direction the drive did not excite (``p_z``
without roll or pitch motion) at its start instead of leaving IPOPT a flat valley; its weight
is some 1e-9 of an excited direction's curvature, so it moves no identified parameter. Every datum
(the statistics, the chart centres, the weights) is an NLP parameter, so one solver object
serves every sensor set of that size and is warm-started from the previous solution.
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from calibration.parameters import SensorLayout, SensorParameters, axis_from_chart, coefficients
from calibration.statistics import SensorStatistics, n_features

POSITION_BOUND_M = 50.0      # |p| box, m (a van is a few metres)
CHART_BOUND = 1.0            # |d| box of the axis chart (re-centred, so far inside pi/2)
SCALE_BOUNDS = (0.1, 10.0)
BIAS_BOUND_MS2 = 50.0
PROXIMAL = 1e-6              # weight of the proximal term (objective units per unit^2)
# IPOPT statuses taken as converged: its step fell below machine precision relative to x (on
# these tiny least-squares problems that happens at the optimum, the gradient already ~1e-9)
CONVERGED_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level",
                      "Search_Direction_Becomes_Too_Small")


MAX_DELAY_STEP_S = 0.5      # bound on the odometer's delay step (re-linearised), s


@dataclass(frozen=True)
class OdometerTerm:
    """The odometer's data for one solve (eq. (O1) of :mod:`calibration.aiding`).

    stats : SensorStatistics of the features ``[v_bx, a_bx]`` at the current offset and delay
    sigma : float, m/s, the noise weight;  scale : float, the start
    scale_bounds : (lo, hi);  delay_step_bounds : (lo, hi) s, on the delay's step
    """

    stats: SensorStatistics
    sigma: float
    scale: float
    scale_bounds: tuple = SCALE_BOUNDS
    delay_step_bounds: tuple = (-MAX_DELAY_STEP_S, MAX_DELAY_STEP_S)

    def parameters(self, total: float) -> list:
        r, w_star, _ = self.stats.reduced()
        return [r.ravel(order="F"), w_star, [1.0 / (self.sigma ** 2 * total)],
                [self.scale, 0.0]]

    def start(self) -> np.ndarray:
        lo, hi = self.scale_bounds
        return np.array([float(np.clip(self.scale, lo, hi)),
                         float(np.clip(0.0, *self.delay_step_bounds))])

    def bounds(self):
        return (np.array([self.scale_bounds[0], self.delay_step_bounds[0]]),
                np.array([self.scale_bounds[1], self.delay_step_bounds[1]]))


def _odometer_objective(x_o, dt):
    """Eq. (O1)'s term in ``x_o = [k, dtau]`` and its NLP parameters ``[vec R_o, w_o*, weight,
    x_o0]``."""
    r = ca.SX.sym("r_odo", 2, 2)
    w_star, weight, x0 = ca.SX.sym("w_star_odo", 2), ca.SX.sym("weight_odo"), ca.SX.sym("x0_odo", 2)
    w = ca.vertcat(x_o[0], x_o[0] * (dt - x_o[1]))
    obj = 0.5 * weight * ca.sumsqr(ca.mtimes(r, w - w_star))
    obj += 0.5 * PROXIMAL * ca.sumsqr(x_o - x0)
    return obj, [ca.vec(r), w_star, weight, x0]


def _odometer_solution(x, odometer):
    """``(scale, delay step)`` from the solution's last two entries (or None)."""
    return None if odometer is None else (float(x[-2]), float(x[-1]))


def converged(stats: dict) -> bool:
    """IPOPT's verdict (``solver.stats()``) read with :data:`CONVERGED_STATUSES`."""
    return bool(stats.get("success", False)) or stats.get("return_status") in CONVERGED_STATUSES


@dataclass(frozen=True)
class NlpSolution:
    """One IPOPT solve: new parameters (re-centred), offset step, and the solver's verdict."""

    params: list[SensorParameters]
    dt_step: float
    success: bool
    status: str
    iterations: int
    objective: float
    wall_s: float
    odometer: tuple | None = None     # (scale, delay step s) with an odometer term


@dataclass(frozen=True)
class KnownMotionNlp:
    """Eq. (N1) for ``n_sensors`` x ``n_bias`` segments, with or without the offset step."""

    n_sensors: int
    n_bias: int
    with_offset: bool
    solver: ca.Function
    n_theta: int
    n_features: int
    n_param_sensor: int
    with_odometer: bool = False

    def solve(self, stats: list[SensorStatistics], params: list[SensorParameters], sigmas,
              rw_variance=None, max_offset_step: float = 0.5,
              odometer: OdometerTerm | None = None) -> NlpSolution:
        """Solve from ``params`` (the chart centres and the warm start).

        Parameters
        ----------
        stats : S statistics with this layout (rate features iff ``with_offset``)
        params : S starting parameters
        sigmas : (S,) m/s^2 (rad/s for a gyro), noise weights
        rw_variance : (S,) (m/s^2)^2 or None, variance of a bias step between segments
            (inf: segments not tied)
        max_offset_step : float, s, bound on ``dt``
        odometer : OdometerTerm, iff built ``with_odometer``
        """
        if len(stats) != self.n_sensors or len(params) != self.n_sensors:
            raise ValueError(f"this NLP is built for {self.n_sensors} sensors, got "
                             f"{len(stats)} statistics and {len(params)} parameter sets")
        if (odometer is not None) != self.with_odometer:
            raise ValueError("an odometer term must be given iff the NLP is built with one")
        total = float(sum(s.count for s in stats))
        total += 0.0 if odometer is None else float(odometer.stats.count)
        pvec, x0, lbx, ubx = [], [], [], []
        for i, (st, pa) in enumerate(zip(stats, params)):
            if st.with_rate != self.with_offset or st.n_bias != self.n_bias:
                raise ValueError(f"statistics {i} have layout (K={st.n_bias}, rate="
                                 f"{st.with_rate}); expected (K={self.n_bias}, "
                                 f"rate={self.with_offset})")
            r, w_star, _ = st.reduced()
            rw = 0.0 if rw_variance is None else 1.0 / (rw_variance[i] * total)
            pvec += [r.ravel(order="F"), w_star, pa.axis, pa.basis.ravel(order="F"),
                     [1.0 / (sigmas[i] ** 2 * total), rw], pa.theta()]
            x0.append(pa.theta())
            lbx.append(np.concatenate([-POSITION_BOUND_M * np.ones(3), -CHART_BOUND * np.ones(2),
                                       [SCALE_BOUNDS[0]], -BIAS_BOUND_MS2 * np.ones(self.n_bias)]))
            ubx.append(-lbx[-1])
            ubx[-1][5] = SCALE_BOUNDS[1]
        if self.with_offset:
            x0.append([0.0])
            lbx.append([-max_offset_step])
            ubx.append([max_offset_step])
        if odometer is not None:
            pvec += odometer.parameters(total)
            x0.append(odometer.start())
            lo, hi = odometer.bounds()
            lbx.append(lo)
            ubx.append(hi)
        start = time.perf_counter()
        sol = self.solver(x0=np.concatenate(x0), p=np.concatenate(pvec),
                          lbx=np.concatenate(lbx), ubx=np.concatenate(ubx))
        wall = time.perf_counter() - start
        st = self.solver.stats()
        x = np.asarray(sol["x"]).ravel()
        n = self.n_theta
        new = [pa.from_theta(x[i * n:(i + 1) * n]) for i, pa in enumerate(params)]
        return NlpSolution(new, float(x[self.n_sensors * n]) if self.with_offset else 0.0,
                           converged(st), str(st.get("return_status", "?")),
                           int(st.get("iter_count", -1)), float(sol["f"]), wall,
                           _odometer_solution(x, odometer))


def _sensor_objective(theta, dt, lay: SensorLayout, nf: int, with_offset: bool, tag: str):
    """One sensor's terms of eq. (N1) and its NLP parameters ``[vec R, w*, a0, vec E, weight,
    rw, theta0]``; returns ``(objective, parameters, axis0, basis)``."""
    r = ca.SX.sym(f"r_{tag}", nf, nf)
    w_star = ca.SX.sym(f"w_star_{tag}", nf)
    axis0, basis = ca.SX.sym(f"axis0_{tag}", 3), ca.SX.sym(f"basis_{tag}", 3, 2)
    weight, rw = ca.SX.sym(f"weight_{tag}"), ca.SX.sym(f"rw_{tag}")
    theta0 = ca.SX.sym(f"theta0_{tag}", lay.size)
    axis = axis_from_chart(axis0, basis, theta[lay.axis])                        # (A1)
    w = coefficients(theta[lay.position], axis, theta[lay.scale], theta[lay.bias], dt,
                     with_offset)                                                # (A2)
    obj = 0.5 * weight * ca.sumsqr(ca.mtimes(r, w - w_star))                     # (N1)
    obj += 0.5 * PROXIMAL * ca.sumsqr(theta - theta0)
    if lay.n_bias > 1:
        b = theta[lay.bias]
        obj += 0.5 * rw * ca.sumsqr(b[1:] - b[:-1])
    return obj, [ca.vec(r), w_star, axis0, ca.vec(basis), weight, rw, theta0], axis0, basis


def _shared_terms(xs: list, ps: list, dt, with_offset: bool, with_odometer: bool):
    """The variables every sensor shares (the time offset, the odometer's ``(k, dtau)``),
    appended to ``xs`` and their parameters to ``ps`` (in place); returns their objective."""
    obj = 0
    if with_offset:
        xs.append(dt)
        obj += 0.5 * PROXIMAL * dt ** 2
    if with_odometer:
        x_o = ca.SX.sym("odometer", 2)
        o, p = _odometer_objective(x_o, dt)
        obj += o
        xs.append(x_o)
        ps += p
    return obj


def _ipopt_options(max_iter: int, tol: float) -> dict:
    return {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.max_iter": int(max_iter), "ipopt.tol": float(tol)}


@functools.lru_cache(maxsize=32)
def build_nlp(n_sensors: int, n_bias: int = 1, with_offset: bool = False,
              max_iter: int = 200, tol: float = 1e-10,
              with_odometer: bool = False) -> KnownMotionNlp:
    """Build (once per structure, cached) the IPOPT solver of eq. (N1), ``x = [theta_1 ..
    theta_S, (dt), (k, dtau)]``."""
    lay = SensorLayout(n_bias)
    nf = n_features(n_bias, with_offset)
    dt = ca.SX.sym("dt") if with_offset else ca.SX(0)
    xs, ps, obj = [], [], 0
    for i in range(n_sensors):
        theta = ca.SX.sym(f"theta_{i}", lay.size)
        o, p, _, _ = _sensor_objective(theta, dt, lay, nf, with_offset, str(i))
        obj += o
        xs.append(theta)
        ps += p
    obj += _shared_terms(xs, ps, dt, with_offset, with_odometer)
    nlp = {"x": ca.vertcat(*xs), "f": obj, "p": ca.vertcat(*ps), "g": ca.SX(0, 1)}
    solver = ca.nlpsol(f"cal_{n_sensors}_{n_bias}_{int(with_offset)}{'o' * with_odometer}",
                       "ipopt", nlp, _ipopt_options(max_iter, tol))
    n_param = nf * nf + nf + 3 + 6 + 2 + lay.size
    return KnownMotionNlp(n_sensors, n_bias, with_offset, solver, lay.size, nf, n_param,
                          with_odometer)


@dataclass(frozen=True)
class ConstrainedSolution:
    """One constrained solve: as :class:`NlpSolution` plus the board poses and the
    constraints left violated (names; empty when feasible)."""

    params: list[SensorParameters]
    poses: list
    dt_step: float
    success: bool
    status: str
    iterations: int
    objective: float
    wall_s: float
    violated: list
    odometer: tuple | None = None     # (scale, delay step s) with an odometer term


@dataclass(frozen=True)
class ConstrainedNlp:
    """Eq. (N1) over the layer's sensors with the layer's bounds and rows
    (:mod:`calibration.constraints_layer`): ``x = [theta_1 .. theta_S, z, (dt), (k, dtau)]``."""

    layer: object
    with_offset: bool
    solver: ca.Function
    with_odometer: bool = False

    def solve(self, stats: list[SensorStatistics], params: list[SensorParameters], poses,
              sigmas, rw_variance=None, max_offset_step: float = 0.5,
              odometer: OdometerTerm | None = None) -> ConstrainedSolution:
        """Solve from ``params`` and board ``poses`` (the chart and rotation centres and the
        start; take them from ``layer.start`` the first time); ``odometer`` iff built with
        one (its bounds are the layer's odometer constraint's, set by the caller)."""
        if (odometer is not None) != self.with_odometer:
            raise ValueError("an odometer term must be given iff the NLP is built with one")
        layer = self.layer
        total = float(sum(s.count for s in stats))
        total += 0.0 if odometer is None else float(odometer.stats.count)
        pvec = []
        for i, (st, pa) in enumerate(zip(stats, params)):
            r, w_star, _ = st.reduced()
            rw = 0.0 if rw_variance is None else 1.0 / (rw_variance[i] * total)
            pvec += [r.ravel(order="F"), w_star, pa.axis, pa.basis.ravel(order="F"),
                     [1.0 / (sigmas[i] ** 2 * total), rw], pa.theta()]
        pvec.append(layer.pose_parameters(poses))
        lbx, ubx = layer.bounds(params)
        x0 = [np.concatenate([pa.theta() for pa in params]), layer.pose_start(poses)]
        if self.with_offset:
            lbx, ubx = np.append(lbx, -max_offset_step), np.append(ubx, max_offset_step)
            x0.append([0.0])
        if odometer is not None:
            pvec += odometer.parameters(total)
            lo, hi = odometer.bounds()
            lbx, ubx = np.append(lbx, lo), np.append(ubx, hi)
            x0.append(odometer.start())
        x0 = np.clip(np.concatenate(x0), lbx, ubx)
        args = dict(x0=x0, p=np.concatenate(pvec), lbx=lbx, ubx=ubx)
        if layer.n_rows:
            args.update(lbg=layer.lbg, ubg=layer.ubg)
        start = time.perf_counter()
        sol = self.solver(**args)
        wall = time.perf_counter() - start
        st = self.solver.stats()
        x = np.asarray(sol["x"]).ravel()
        n, s = layer.n_theta, len(params)
        new = [pa.from_theta(x[i * n:(i + 1) * n]) for i, pa in enumerate(params)]
        z = x[s * n:s * n + layer.n_extra]
        new_poses = layer.update_poses(poses, z)
        violated = layer.violated(new, new_poses)
        success = converged(st)
        at = s * n + layer.n_extra
        return ConstrainedSolution(new, new_poses, float(x[at]) if self.with_offset else 0.0,
                                   success, str(st.get("return_status", "?")),
                                   int(st.get("iter_count", -1)), float(sol["f"]), wall,
                                   violated, _odometer_solution(x, odometer))


@functools.lru_cache(maxsize=16)
def _constrained_solver(key, layer, n_bias: int, with_offset: bool, max_iter: int, tol: float,
                        with_odometer: bool = False):
    lay = SensorLayout(n_bias)
    nf = n_features(n_bias, with_offset)
    dt = ca.SX.sym("dt") if with_offset else ca.SX(0)
    thetas, axis0s, bases, ps, obj = [], [], [], [], 0
    for i in range(len(layer.ids)):
        theta = ca.SX.sym(f"theta_{i}", lay.size)
        o, p, a0, e = _sensor_objective(theta, dt, lay, nf, with_offset, str(i))
        obj += o
        thetas.append(theta)
        axis0s.append(a0)
        bases.append(e)
        ps += p
    z = ca.SX.sym("z", layer.n_extra)
    pose = ca.SX.sym("pose", layer.n_pose_param)
    ps.append(pose)
    xs = thetas + [z]
    obj += _shared_terms(xs, ps, dt, with_offset, with_odometer)
    g = layer.expressions(thetas, axis0s, bases, z, pose) if layer.n_rows else ca.SX(0, 1)
    nlp = {"x": ca.vertcat(*xs), "f": obj, "p": ca.vertcat(*ps), "g": g}
    return ca.nlpsol(f"cal_constrained_{len(layer.ids)}_{n_bias}_{int(with_offset)}"
                     f"{'o' * with_odometer}", "ipopt", nlp, _ipopt_options(max_iter, tol))


def build_constrained_nlp(layer, with_offset: bool = False, max_iter: int = 200,
                          tol: float = 1e-10, with_odometer: bool = False) -> ConstrainedNlp:
    """Build (cached per constraint set, sensors and structure) eq. (N1) with the constraint
    layer's rows ``g`` and bounds. ``layer``: a :class:`calibration.constraints_layer.
    ConstraintLayer`."""
    key = (layer.constraints, tuple(layer.ids), layer.layout.n_bias)
    solver = _constrained_solver(key, _Keyed(key, layer), layer.layout.n_bias, with_offset,
                                 int(max_iter), float(tol), bool(with_odometer))
    return ConstrainedNlp(layer, with_offset, solver, bool(with_odometer))


class _Keyed:
    """A layer hashed by its key (the solver cache must not hold on to equal layers twice)."""

    def __init__(self, key, layer):
        self.key, self.layer = key, layer

    def __hash__(self):
        return hash(self.key)

    def __eq__(self, other):
        return isinstance(other, _Keyed) and other.key == self.key

    def __getattr__(self, name):
        return getattr(self.layer, name)
