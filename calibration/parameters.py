"""Sensor parametrisation shared by every calibration formulation.

Per sensor ``i`` the unknowns are its position ``p_i`` (3,) m in body FLU axes, its unit sensing
axis ``beta_i`` (2 degrees of freedom), its scale ``s_i`` and its bias: one value, or ``K``
piecewise-constant segment values tied by a random-walk prior.

The axis chart
--------------
``beta`` lives on the unit sphere. Around a centre ``beta0`` with an orthonormal tangent basis
``E = [e1 e2]`` (3, 2) (``E^T beta0 = 0``) the *gnomonic* chart::

    beta(d) = (beta0 + E d) / |beta0 + E d|,      d in R^2                           (A1)

is smooth, has no singularity for ``|d| < pi/2`` and its Jacobian at ``d = 0`` is ``E``, so the
two chart coordinates are the two tangent-plane angles (rad) to first order. Every solve starts
at ``d = 0`` and the chart is re-centred on the result between solves, so the estimate never
approaches the chart's edge. The scale/axis-norm ambiguity of ``u = s beta`` is removed by
``|beta| = 1``.

The linear coefficients
-----------------------
With the motion known, eq. (7) ``xi = s beta . (f_O + M p) + b`` is linear in::

    u = s beta (3,),   U = u p^T (3, 3, flattened row-major to match ``M.reshape(9)``),   b  (A2)

and a time offset ``dt`` (small, re-linearised) adds ``dt u`` and ``dt U`` as coefficients of
the derivative motion terms ``f_O'`` and ``M'``. :func:`coefficients` returns that vector ``w``
(``n_features`` long, the order of :mod:`calibration.statistics`' features) for NumPy or CasADi
inputs alike.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

N_POSITION = 3
N_AXIS = 2          # tangent-plane coordinates of the axis
N_SCALE = 1


def tangent_basis(axis) -> np.ndarray:
    """An orthonormal basis ``E`` (3, 2) of the plane orthogonal to ``axis`` (3,).

    ``e1`` is built from the coordinate axis least aligned with ``axis``, so the basis is well
    conditioned for every direction; ``e2 = axis x e1``.
    """
    a = np.asarray(axis, float).reshape(3)
    norm = np.linalg.norm(a)
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"axis must be a non-zero finite 3-vector, got {a}")
    a = a / norm
    k = int(np.argmin(np.abs(a)))
    # e1 = a x unit_k (written out: numpy's cross is slow on single 3-vectors)
    x, y, z = a
    e1 = (np.array([0.0, z, -y]), np.array([-z, 0.0, x]), np.array([y, -x, 0.0]))[k]
    e1 = e1 / np.sqrt(e1 @ e1)
    e2 = np.array([y * e1[2] - z * e1[1], z * e1[0] - x * e1[2], x * e1[1] - y * e1[0]])
    return np.column_stack([e1, e2])


def axis_from_chart(axis0, basis, d):
    """Eq. (A1): the unit axis at chart coordinates ``d`` (2,) about ``axis0`` (3,).

    Works on NumPy arrays and CasADi expressions.
    """
    if isinstance(d, (ca.SX, ca.MX)) or isinstance(axis0, (ca.SX, ca.MX)):
        v = axis0 + ca.mtimes(basis, d)
        return v / ca.sqrt(ca.sumsqr(v))
    v = np.asarray(axis0, float) + np.asarray(basis, float) @ np.asarray(d, float)
    return v / np.linalg.norm(v)


def coefficients(position, axis, scale, bias, dt=0.0, with_rate: bool = True):
    """Eq. (A2): the coefficient vector ``w`` of the sensor's linear model.

    Parameters
    ----------
    position : (3,) m
    axis : (3,) unit vector
    scale : float
    bias : (K,) m/s^2, segment biases
    dt : float, s, time-offset step of the first-order expansion
    with_rate : bool
        Append the derivative-term coefficients ``dt u``, ``dt U``.

    Returns
    -------
    (12 + K [+ 12],) NumPy array or CasADi column: ``[u, U (row-major), b, dt u, dt U]``.
    """
    symbolic = any(isinstance(x, (ca.SX, ca.MX)) for x in (position, axis, scale, bias, dt))
    if symbolic:
        u = scale * axis
        big_u = ca.vertcat(*[u[i] * position[j] for i in range(3) for j in range(3)])
        parts = [u, big_u, bias]
        if with_rate:
            parts += [dt * u, dt * big_u]
        return ca.vertcat(*parts)
    u = float(scale) * np.asarray(axis, float).reshape(3)
    big_u = np.outer(u, np.asarray(position, float).reshape(3)).ravel()
    parts = [u, big_u, np.atleast_1d(np.asarray(bias, float))]
    if with_rate:
        parts += [dt * u, dt * big_u]
    return np.concatenate(parts)


@dataclass(frozen=True)
class SensorLayout:
    """Where each parameter of one sensor sits in its parameter vector
    ``theta = [p (3), d (2), s (1), b (K)]``."""

    n_bias: int = 1

    @property
    def size(self) -> int:
        return N_POSITION + N_AXIS + N_SCALE + self.n_bias

    @property
    def position(self) -> slice:
        return slice(0, 3)

    @property
    def axis(self) -> slice:
        return slice(3, 5)

    @property
    def scale(self) -> int:
        return 5

    @property
    def bias(self) -> slice:
        return slice(6, 6 + self.n_bias)

    def names(self) -> list[str]:
        """Parameter names, e.g. ``['px', 'py', 'pz', 'axis_1', 'axis_2', 'scale', 'bias']``."""
        b = ["bias"] if self.n_bias == 1 else [f"bias_{k}" for k in range(self.n_bias)]
        return ["px", "py", "pz", "axis_1", "axis_2", "scale"] + b


@dataclass
class SensorParameters:
    """One sensor's parameters at a chart centre.

    Attributes
    ----------
    position : (3,) m, body FLU from ``O_B``
    axis : (3,) unit vector (also the chart centre)
    scale : float
    bias : (K,) m/s^2, piecewise-constant segment values (K = 1: constant)
    """

    position: np.ndarray
    axis: np.ndarray
    scale: float = 1.0
    bias: np.ndarray = field(default_factory=lambda: np.zeros(1))

    def __post_init__(self):
        self.position = np.asarray(self.position, float).reshape(3)
        a = np.asarray(self.axis, float).reshape(3)
        self.axis = a / np.linalg.norm(a)
        self.scale = float(self.scale)
        self.bias = np.atleast_1d(np.asarray(self.bias, float))

    @property
    def basis(self) -> np.ndarray:
        """Tangent basis (3, 2) of the chart centred at ``axis``."""
        return tangent_basis(self.axis)

    def layout(self) -> SensorLayout:
        return SensorLayout(len(self.bias))

    def with_bias_segments(self, n_bias: int) -> "SensorParameters":
        """A copy whose bias has ``n_bias`` segments (each set to the mean of the current ones)."""
        return SensorParameters(self.position.copy(), self.axis.copy(), self.scale,
                                np.full(n_bias, float(np.mean(self.bias))))

    def theta(self) -> np.ndarray:
        """The parameter vector at the chart centre (``d = 0``)."""
        return np.concatenate([self.position, np.zeros(2), [self.scale], self.bias])

    def from_theta(self, theta) -> "SensorParameters":
        """The parameters at ``theta`` of this chart, re-centred (new axis, ``d = 0``)."""
        lay = self.layout()
        theta = np.asarray(theta, float)
        axis = axis_from_chart(self.axis, self.basis, theta[lay.axis])
        return SensorParameters(theta[lay.position], axis, theta[lay.scale], theta[lay.bias])

    def coefficients(self, dt: float = 0.0, with_rate: bool = True) -> np.ndarray:
        return coefficients(self.position, self.axis, self.scale, self.bias, dt, with_rate)


def angle_between(a, b) -> float:
    """Angle (rad) between two 3-vectors, accurate for small angles."""
    a = np.asarray(a, float) / np.linalg.norm(a)
    b = np.asarray(b, float) / np.linalg.norm(b)
    return float(np.arctan2(np.linalg.norm(np.cross(a, b)), np.dot(a, b)))


def axis_error_in_chart(estimate, truth) -> np.ndarray:
    """The two tangent-plane angles (rad) of ``truth`` relative to ``estimate`` in the chart
    centred at ``estimate`` (the coordinates the reported ``axis_rad`` sigmas refer to)."""
    e = np.asarray(estimate, float) / np.linalg.norm(estimate)
    t = np.asarray(truth, float) / np.linalg.norm(truth)
    basis = tangent_basis(e)
    # invert eq. (A1): t ~ (e + E d)/|.|  =>  d = E^T t / (e . t)
    return basis.T @ t / float(e @ t)
