"""The constraint layer: a :class:`~calibration.constraints.ConstraintSet` as bounds and
constraint functions ``g(theta, z)`` that any calibration NLP adds to its own.

Variables
---------
``theta`` is the stacked sensor vector of :mod:`calibration.parameters`, ``theta_i = [p (3),
d (2), s, b (K)]`` with the axis ``beta_i = (a0_i + E_i d_i) / |.|`` (eq. A1) about the chart
centre ``a0_i``. Each rigid board adds six variables ``z_B = [p_B (3), r_B (3)]``: the board's
position and a Cayley rotation vector about the board's rotation centre ``R0_B`` (re-centred
after every solve, like the axis chart)::

    R_B = R0_B (I + 2 / (1 + r.r) ([r x] + [r x]^2))                                    (C1)

Rows of ``g``
-------------
========================  ========================================  ================
board, per sensor         ``p_i - (p_B + R_B o_i)``                 = 0 (3 rows)
                          ``d_i - E_i^T v / (a0_i . v)``, v = R_B a_i = 0 (2 rows; eq. A1
                          inverted, so the axis is exactly ``R_B a_i``)
orthogonal, per pair      ``beta_i . beta_j``                         = 0
plane                     ``n . beta_i``                              = 0
cone                      ``c . beta_i``                              >= cos(half angle)
common scale / bias       ``s_i - s_1``, ``b_i,k - b_1,k``            = 0
========================  ========================================  ================

Fixes and boxes are bounds on ``theta`` (a fixed axis: the chart is centred on it and ``d`` is
fixed at 0). Rows that a fix makes redundant (a plane through a fixed axis, say) are left out so
that the constraint Jacobian keeps full row rank (IPOPT's LICQ).

Calling it from an NLP (see :func:`calibration.nlp.build_constrained_nlp`)::

    layer = ConstraintLayer(constraint_set.resolved(ids), ids, n_bias)
    params, poses = layer.start(params)                  # consistent, re-centred start
    x = [theta_1 .. theta_S, z, (the NLP's own)];  p += [layer.pose_parameters(poses)]
    g = layer.expressions(thetas, axis0s, bases, z, pz)  # SX or MX; bounds layer.lbg, layer.ubg
    lbx, ubx = layer.bounds(params)                      # over [theta, z]
    ... solve ...;  params = [pa.from_theta(...)];  poses = layer.update_poses(poses, z_opt)

and :func:`calibration.uncertainty.constrained_covariance` with
:meth:`ConstraintLayer.active_jacobian` gives the covariance on the constraint manifold.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from calibration.constraints import (AxisInCone, AxisInPlane, Bounds, Common, ConstraintSet,
                                     Orthogonal, RigidBoard, _fixed)
from calibration.nlp import BIAS_BOUND_MS2, CHART_BOUND, POSITION_BOUND_M, SCALE_BOUNDS
from calibration.parameters import SensorLayout, SensorParameters, axis_from_chart

N_BOARD = 6                  # [p_B (3), r_B (3)]
ROTATION_BOUND = 1.0         # |r_B| box of the Cayley vector (90 deg; re-centred every solve)
FEASIBILITY_TOL = 1e-6       # a row violated by more than this is reported (m, rad, cosine)
ACTIVE_TOL = 1e-6            # relative distance to a bound below which it counts as active
_CACHE_SIZE = 32             # compiled constraint sets kept (a comparison runs a few)
_BUILT: dict = {}


@dataclass
class BoardPose:
    """A board's position (3,) m and rotation (3, 3) (board frame -> body FLU)."""

    position: np.ndarray
    rotation: np.ndarray


def cayley(r):
    """Eq. (C1)'s rotation of a Cayley vector ``r`` (3,) (NumPy or CasADi)."""
    if isinstance(r, (ca.SX, ca.MX)):
        k = ca.vertcat(ca.horzcat(0, -r[2], r[1]), ca.horzcat(r[2], 0, -r[0]),
                       ca.horzcat(-r[1], r[0], 0))
        return ca.SX.eye(3) + 2.0 / (1.0 + ca.sumsqr(r)) * (k + ca.mtimes(k, k))
    r = np.asarray(r, float)
    k = np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])
    return np.eye(3) + 2.0 / (1.0 + r @ r) * (k + k @ k)


def fit_board_pose(positions, axes, offsets, board_axes, length_m: float = 0.1,
                   located=None) -> BoardPose:
    """Least-squares board pose (Wahba's problem by SVD) from the sensors' current positions
    (n, 3) and axes (n, 3) and their known board offsets and axes. The rotation comes from the
    axes alone when they span at least two directions (the axes are identified by any drive,
    positions not always: a p_z metres off must not tilt the board); otherwise position
    differences weigh in as axes over ``length_m``. ``located`` (n,) bool: the sensors whose
    position counts (a gyro's does not; default all; none: the board at the origin)."""
    p, a = np.asarray(positions, float), np.asarray(axes, float)
    o, b = np.asarray(offsets, float), np.asarray(board_axes, float)
    loc = np.ones(len(p), bool) if located is None else np.asarray(located, bool)
    m = a.T @ b
    if loc.any() and np.linalg.matrix_rank(b, tol=1e-3) < 2:
        pc, oc = p[loc] - p[loc].mean(axis=0), o[loc] - o[loc].mean(axis=0)
        m = m + pc.T @ oc / length_m ** 2
    u, _, vt = np.linalg.svd(m)
    rot = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    centre = np.median(p[loc] - o[loc] @ rot.T, axis=0) if loc.any() else np.zeros(3)
    return BoardPose(centre, rot)


class ConstraintLayer:
    """Bounds and constraint rows of one resolved constraint set over the sensors ``ids``.

    Attributes
    ----------
    constraints : ConstraintSet (resolved: no ``ALL``, only these sensors)
    ids : list of S sensor ids, the order of ``theta``;  positionless : set of the ids whose
        position is in no model (gyros: a board's start ignores it)
    layout : SensorLayout;  n_theta : int (per sensor)
    boards : list of RigidBoard;  n_extra : int, ``6 len(boards)``;  n_pose_param : int
    rows : list of str, the constraint each row of ``g`` belongs to;  lbg, ubg : (m,)
    """

    def __init__(self, constraints: ConstraintSet, ids, n_bias: int = 1, positionless=()):
        self.constraints = constraints
        self.ids = list(ids)
        self.positionless = set(positionless)     # sensors with no position (gyros)
        self.layout = SensorLayout(n_bias)
        self.n_theta = self.layout.size
        self.boards = [c for c in constraints.constraints if isinstance(c, RigidBoard)]
        self.n_extra = N_BOARD * len(self.boards)
        self.n_pose_param = 9 * len(self.boards)
        self.fixed = {s: _fixed(constraints, s) for s in self.ids}
        key = (constraints, tuple(self.ids), n_bias)
        try:
            built = _BUILT.get(key)
        except TypeError:                       # an unhashable constraint value: no cache
            key, built = None, None
        if built is None:
            built = self._build()
            if key is not None:
                if len(_BUILT) >= _CACHE_SIZE:
                    _BUILT.pop(next(iter(_BUILT)))
                _BUILT[key] = built
        self._g, self._jac, rows, self.lbg, self.ubg = built
        self.rows = list(rows)

    def _build(self):
        """The compiled rows and their Jacobian (cached per constraint set, ids, n_bias)."""
        s = len(self.ids)
        th = ca.SX.sym("theta", s * self.n_theta)
        a0, bs = ca.SX.sym("axis0", 3 * s), ca.SX.sym("basis", 6 * s)
        z, pz = ca.SX.sym("z", self.n_extra), ca.SX.sym("pose", self.n_pose_param)
        thetas = [th[i * self.n_theta:(i + 1) * self.n_theta] for i in range(s)]
        axis0s = [a0[3 * i:3 * i + 3] for i in range(s)]
        bases = [ca.reshape(bs[6 * i:6 * i + 6], 3, 2) for i in range(s)]
        g, rows, lbg, ubg = self._rows(thetas, axis0s, bases, z, pz)
        xz = ca.vertcat(th, z)
        return (ca.Function("constraints_g", [th, a0, bs, z, pz], [g]),
                ca.Function("constraints_jac", [th, a0, bs, z, pz], [ca.jacobian(g, xz)]),
                rows, np.asarray(lbg, float), np.asarray(ubg, float))

    @property
    def n_rows(self) -> int:
        return len(self.rows)

    # --- symbolic rows ------------------------------------------------------------------------
    def expressions(self, thetas, axis0s, bases, z, pose_param):
        """``g`` (m,) of the table above for SX or MX inputs: per-sensor ``thetas`` (n_theta,),
        chart centres ``axis0s`` (3,) and ``bases`` (3, 2), board variables ``z`` (n_extra,) and
        board rotation centres ``pose_param`` (n_pose_param,) (:meth:`pose_parameters`)."""
        th = ca.vertcat(*thetas)
        a0 = ca.vertcat(*axis0s)
        bs = ca.vertcat(*[ca.vec(b) for b in bases])
        return self._g(th, a0, bs, z, pose_param)

    def _rows(self, thetas, axis0s, bases, z, pz):
        lay = self.layout
        idx = {s: i for i, s in enumerate(self.ids)}
        axes = [axis_from_chart(axis0s[i], bases[i], thetas[i][lay.axis])       # (A1)
                for i in range(len(self.ids))]
        fixed_axis = {s for s in self.ids if "axis" in self.fixed[s]}
        g, rows, lo, hi = [], [], [], []

        def add(expr, name, lb=0.0, ub=0.0):
            g.append(expr)
            rows.append(name)
            lo.append(lb)
            hi.append(ub)

        board_of = {}
        for b, c in enumerate(self.boards):
            zb = z[N_BOARD * b:N_BOARD * (b + 1)]
            rot = ca.mtimes(ca.reshape(pz[9 * b:9 * b + 9], 3, 3), cayley(zb[3:6]))    # (C1)
            for k, s in enumerate(c.sensors):
                i = idx[s]
                board_of[s] = c.name
                p_model = zb[0:3] + ca.mtimes(rot, ca.DM(c.offsets_m[k]))
                for r in range(3):
                    add(thetas[i][r] - p_model[r], c.name)
                v = ca.mtimes(rot, ca.DM(c.axes[k]))
                d_model = ca.mtimes(bases[i].T, v) / ca.dot(axis0s[i], v)      # (A1) inverted
                for r in range(2):
                    add(thetas[i][3 + r] - d_model[r], c.name)
        for c in self.constraints.constraints:
            if isinstance(c, Orthogonal):
                for a in range(len(c.sensors)):
                    for b in range(a + 1, len(c.sensors)):
                        sa, sb = c.sensors[a], c.sensors[b]
                        if {sa, sb} <= fixed_axis or (sa in board_of and
                                                      board_of.get(sb) == board_of[sa]):
                            continue          # implied by the fixes or by the board
                        add(ca.dot(axes[idx[sa]], axes[idx[sb]]), c.name)
            elif isinstance(c, AxisInPlane):
                for s in c.sensors:
                    if s not in fixed_axis:
                        add(ca.dot(ca.DM(c.normal), axes[idx[s]]), c.name)
            elif isinstance(c, AxisInCone):
                for s in c.sensors:
                    if s not in fixed_axis:
                        add(ca.dot(ca.DM(c.direction), axes[idx[s]]), c.name,
                            float(np.cos(c.half_angle_rad)), np.inf)
            elif isinstance(c, Common):
                first = c.sensors[0]
                for s in c.sensors[1:]:
                    i, j = idx[s], idx[first]
                    if c.scale and not ("scale" in self.fixed[s] and "scale" in self.fixed[first]):
                        add(thetas[i][lay.scale] - thetas[j][lay.scale], c.name)
                    if c.bias and not ("bias" in self.fixed[s] and "bias" in self.fixed[first]):
                        bi, bj = thetas[i][lay.bias], thetas[j][lay.bias]
                        for k in range(lay.n_bias):
                            add(bi[k] - bj[k], c.name)
        expr = ca.vertcat(*g) if g else ca.SX(0, 1)
        return expr, rows, lo, hi

    # --- bounds and starts --------------------------------------------------------------------
    def bounds(self, params: list[SensorParameters]):
        """``(lbx, ubx)`` over ``[theta_1 .. theta_S, z]``: the NLP's default boxes intersected
        with the fixes and boxes (``params``: the chart centres; a fixed axis must be the
        centre, as :meth:`start` makes it)."""
        lay, n = self.layout, self.n_theta
        lb = np.tile(np.concatenate([-POSITION_BOUND_M * np.ones(3), -CHART_BOUND * np.ones(2),
                                     [SCALE_BOUNDS[0]], -BIAS_BOUND_MS2 * np.ones(lay.n_bias)]),
                     len(self.ids))
        ub = np.tile(np.concatenate([POSITION_BOUND_M * np.ones(3), CHART_BOUND * np.ones(2),
                                     [SCALE_BOUNDS[1]], BIAS_BOUND_MS2 * np.ones(lay.n_bias)]),
                     len(self.ids))
        for i, s in enumerate(self.ids):
            o = i * n
            for c in self.constraints.constraints:
                if isinstance(c, Bounds) and s in c.sensors:
                    plo, phi = c.position_box()
                    lb[o:o + 3] = np.maximum(lb[o:o + 3], plo)
                    ub[o:o + 3] = np.minimum(ub[o:o + 3], phi)
                    if c.bias is not None:
                        lb[o + 6:o + n] = np.maximum(lb[o + 6:o + n], c.bias[0])
                        ub[o + 6:o + n] = np.minimum(ub[o + 6:o + n], c.bias[1])
                    if c.scale is not None:
                        lb[o + 5] = max(lb[o + 5], c.scale[0])
                        ub[o + 5] = min(ub[o + 5], c.scale[1])
            for key, (value, _) in self.fixed[s].items():
                if key == "axis":
                    lb[o + 3:o + 5] = ub[o + 3:o + 5] = 0.0
                elif key == "scale":
                    lb[o + 5] = ub[o + 5] = value
                elif key == "bias":
                    lb[o + 6:o + n] = ub[o + 6:o + n] = value
                else:
                    k = "xyz".index(key[1])
                    lb[o + k] = ub[o + k] = value
        zb = np.tile(np.concatenate([-POSITION_BOUND_M * np.ones(3),
                                     -ROTATION_BOUND * np.ones(3)]), len(self.boards))
        return np.concatenate([lb, zb]), np.concatenate([ub, -zb])

    def start(self, params: list[SensorParameters]):
        """A start consistent with the fixes and the boards: fixed values set, boards fitted to
        the current estimates (:func:`fit_board_pose`) and their sensors put on them, values
        clipped into their boxes. Returns ``(params, poses)``."""
        out = [SensorParameters(p.position.copy(), p.axis.copy(), p.scale, p.bias.copy())
               for p in params]
        idx = {s: i for i, s in enumerate(self.ids)}
        poses = []
        for c in self.boards:
            ii = [idx[s] for s in c.sensors]
            pose = fit_board_pose([out[i].position for i in ii], [out[i].axis for i in ii],
                                  c.offsets_m, c.axes,
                                  located=[s not in self.positionless for s in c.sensors])
            poses.append(pose)
            for k, i in enumerate(ii):
                out[i].position = pose.position + pose.rotation @ np.asarray(c.offsets_m[k])
                out[i].axis = pose.rotation @ np.asarray(c.axes[k])
        for i, s in enumerate(self.ids):
            for key, (value, _) in self.fixed[s].items():
                if key == "axis":
                    out[i].axis = np.asarray(value, float)
                elif key == "scale":
                    out[i].scale = float(value)
                elif key == "bias":
                    out[i].bias = np.full(len(out[i].bias), float(value))
                else:
                    out[i].position["xyz".index(key[1])] = value
        lb, ub = self.bounds(out)
        for i, pa in enumerate(out):
            th = np.clip(pa.theta(), lb[i * self.n_theta:(i + 1) * self.n_theta],
                         ub[i * self.n_theta:(i + 1) * self.n_theta])
            out[i] = SensorParameters(th[0:3], pa.axis, th[5], th[6:])
        return out, poses

    def pose_parameters(self, poses: list[BoardPose]) -> np.ndarray:
        """The boards' rotation centres ``R0_B`` (column-major, as CasADi reshapes)."""
        if not poses:
            return np.zeros(0)
        return np.concatenate([p.rotation.ravel(order="F") for p in poses])

    def pose_start(self, poses: list[BoardPose]) -> np.ndarray:
        """``z`` at the poses (rotation step 0)."""
        if not poses:
            return np.zeros(0)
        return np.concatenate([np.concatenate([p.position, np.zeros(3)]) for p in poses])

    def update_poses(self, poses: list[BoardPose], z) -> list[BoardPose]:
        """The poses at ``z``, re-centred (eq. C1)."""
        z = np.asarray(z, float)
        return [BoardPose(z[N_BOARD * b:N_BOARD * b + 3].copy(),
                          p.rotation @ cayley(z[N_BOARD * b + 3:N_BOARD * (b + 1)]))
                for b, p in enumerate(poses)]

    # --- numeric evaluation -------------------------------------------------------------------
    def _args(self, params, poses, z=None):
        th = np.concatenate([p.theta() for p in params])
        a0 = np.concatenate([p.axis for p in params])
        bs = np.concatenate([p.basis.ravel(order="F") for p in params])
        zz = self.pose_start(poses) if z is None else z
        return th, a0, bs, zz, self.pose_parameters(poses)

    def values(self, params, poses) -> np.ndarray:
        """``g`` (m,) at the chart centres."""
        if not self.n_rows:
            return np.zeros(0)
        return np.asarray(self._g(*self._args(params, poses))).ravel()

    def violations(self, params, poses) -> np.ndarray:
        """How far each row is outside ``[lbg, ubg]`` (m,), >= 0."""
        g = self.values(params, poses)
        return np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0)

    def violated(self, params, poses, tol: float = FEASIBILITY_TOL) -> list[str]:
        """Names of the constraints (rows and bounds) violated by more than ``tol``."""
        out = [r for r, v in zip(self.rows, self.violations(params, poses)) if v > tol]
        lb, ub = self.bounds(params)
        th = np.concatenate([p.theta() for p in params])
        bad = np.flatnonzero((th < lb[:len(th)] - tol) | (th > ub[:len(th)] + tol))
        out += [self.bound_owner(int(k)) for k in bad]
        return list(dict.fromkeys(o for o in out if o))

    def bound_owner(self, k: int) -> str:
        """The constraint that bounds entry ``k`` of ``theta`` (or "" for a default box)."""
        i, j = divmod(k, self.n_theta)
        s = self.ids[i]
        key = {0: "px", 1: "py", 2: "pz", 3: "axis", 4: "axis", 5: "scale"}.get(j, "bias")
        if key in self.fixed[s]:
            return self.fixed[s][key][1]
        for c in self.constraints.constraints:
            if isinstance(c, Bounds) and s in c.sensors:
                return c.name
        return ""

    def active_jacobian(self, params, poses) -> np.ndarray:
        """Jacobian (m_active, S n_theta + n_extra) of the active constraints at the chart
        centres: every equality row, the inequality rows at their bound, and a unit row for each
        fixed or active bound of ``[theta, z]``."""
        th, a0, bs, z, pz = self._args(params, poses)
        return self.active_jacobian_at(th, a0, bs, z, pz)

    def evaluate_at(self, theta, axis0, basis, z, pose_param):
        """``(g (m,), dg/d[theta, z] (m, S n_theta + n_extra))`` at explicit values: the
        stacked ``theta`` in the charts of ``axis0`` (3 S,) and ``basis`` (6 S, column-major),
        board variables ``z`` about the rotation centres ``pose_param``."""
        n_x = len(self.ids) * self.n_theta + self.n_extra
        if not self.n_rows:
            return np.zeros(0), np.zeros((0, n_x))
        args = (theta, axis0, basis, z, pose_param)
        return (np.asarray(self._g(*args)).ravel(), np.asarray(self._jac(*args)))

    def active_jacobian_at(self, theta, axis0, basis, z, pose_param) -> np.ndarray:
        """:meth:`active_jacobian` at explicit values (see :meth:`evaluate_at`): the rows of
        the equalities, of the inequalities at a bound and of the fixed or active bounds of
        ``[theta, z]``."""
        n_x = len(self.ids) * self.n_theta + self.n_extra
        parts = []
        if self.n_rows:
            g, jac = self.evaluate_at(theta, axis0, basis, z, pose_param)
            scale = 1.0 + np.abs(g)
            active = ((self.lbg == self.ubg) | (np.abs(g - self.lbg) < ACTIVE_TOL * scale)
                      | (np.abs(g - self.ubg) < ACTIVE_TOL * scale))
            parts.append(jac[active])
        lb, ub = self.bounds(None)
        x = np.concatenate([np.asarray(theta, float), np.asarray(z, float)])
        tol = ACTIVE_TOL * (1.0 + np.abs(x))
        at = (lb == ub) | (np.abs(x - lb) < tol) | (np.abs(x - ub) < tol)
        # the default boxes are far away; only the user's bounds can be active here
        parts.append(np.eye(n_x)[at])
        return np.vstack(parts) if parts else np.zeros((0, n_x))
