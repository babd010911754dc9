"""The swarm measurement model: specific force at each sensor along its axis.

The seed's eq. (7) with gravity, bias, scale and Earth rotation (see :mod:`models`)::

    xi_i = s_i * beta_i . (f_O + alpha_ib x p_i + omega_ib x (omega_ib x p_i)) + b_i      (7)

    f_O      = mat_bn (a_rel_n + 2 Omega_n x v_n - gamma_n)   specific force of O_B, body axes
    omega_ib = omega_nb + mat_bn Omega_n                       inertial body rate
    alpha_ib = alpha_nb - omega_nb x (mat_bn Omega_n)          its derivative (body axes)

Given the motion, the reading is linear in ``p_i`` for fixed ``beta_i`` and the other way round
(bilinear), through the *motion terms* ``f_O`` (3,) and ``M = [alpha_ib x] + [omega_ib x]^2``
(3, 3): ``xi_i = s_i beta_i . (f_O + M p_i) + b_i``. Calibration builds its sufficient statistics
from them.

Motion inputs are the vehicle state's quantities: ``euler`` (yaw, pitch, roll) rad, ``v_b`` m/s
and ``a_b`` m/s^2 (body-axis velocity of ``O_B`` and the time derivative of its components),
``omega_b`` rad/s and ``alpha_b`` rad/s^2 (body rate relative to ENU and its derivative),
``p_n`` m (ENU position, for gravity) and ``origin`` (lat0 rad, lon0 rad, alt0 m).
"""
from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from models import frames, gravity


def motion_terms_sym(euler, v_b, a_b, omega_b, alpha_b, p_n, origin, earth_rotation=True):
    """Symbolic motion terms of eq. (7): ``f_O`` (3,) m/s^2 and ``M`` (3, 3) 1/s^2."""
    r_nb = frames.mat_nb(euler[0], euler[1], euler[2])
    r_bn = r_nb.T
    gamma_n = gravity.gravity_n_sym(p_n, origin)
    # a_rel_n = d/dt (mat_nb v_b) = mat_nb (a_b + omega x v_b)
    a_rel_b = a_b + ca.cross(omega_b, v_b)
    if earth_rotation:
        earth_n = frames.earth_rate_n(origin[0])
        earth_b = ca.mtimes(r_bn, earth_n)
        coriolis_b = 2 * ca.cross(earth_b, v_b)                 # mat_bn (2 Omega_n x v_n)
        omega_ib = omega_b + earth_b
        alpha_ib = alpha_b - ca.cross(omega_b, earth_b)
    else:
        coriolis_b = ca.DM.zeros(3)
        omega_ib, alpha_ib = omega_b, alpha_b
    f_o = a_rel_b + coriolis_b - ca.mtimes(r_bn, gamma_n)
    w = frames.skew(omega_ib)
    return f_o, frames.skew(alpha_ib) + ca.mtimes(w, w)


def _motion_symbols():
    names = ("euler", "v_b", "a_b", "omega_b", "alpha_b", "p_n", "origin")
    return names, [ca.SX.sym(n, 3) for n in names]


@functools.lru_cache(maxsize=None)
def motion_function(earth_rotation: bool = True) -> ca.Function:
    """Compiled ``motion(euler, v_b, a_b, omega_b, alpha_b, p_n, origin) -> (f_o[3], m[3x3])``."""
    names, syms = _motion_symbols()
    f_o, m = motion_terms_sym(*syms, earth_rotation=earth_rotation)
    return ca.Function("motion_terms", syms, [f_o, m], list(names), ["f_o", "m"])


def readings_sym(f_o, m, positions, axes, bias, scale):
    """Eq. (7) for S sensors at once: ``positions``, ``axes`` (3, S), ``bias``, ``scale`` (S,);
    returns the readings (S,) m/s^2."""
    lever = ca.mtimes(m, positions)                                   # (3, S): M p_i
    total = lever + ca.repmat(f_o, 1, positions.shape[1])
    along = ca.sum1(axes * total).T                                  # beta_i . (f_O + M p_i)
    return scale * along + bias


@functools.lru_cache(maxsize=None)
def swarm_function(n_sensors: int, earth_rotation: bool = True) -> ca.Function:
    """Compiled swarm model for ``n_sensors``: the motion inputs (see module docstring), then
    ``positions`` (3, S), ``axes`` (3, S), ``bias`` (S,), ``scale`` (S,) -> ``xi`` (S,)."""
    names, syms = _motion_symbols()
    f_o, m = motion_terms_sym(*syms, earth_rotation=earth_rotation)
    positions = ca.SX.sym("positions", 3, n_sensors)
    axes = ca.SX.sym("axes", 3, n_sensors)
    bias, scale = ca.SX.sym("bias", n_sensors), ca.SX.sym("scale", n_sensors)
    xi = readings_sym(f_o, m, positions, axes, bias, scale)
    return ca.Function("swarm", syms + [positions, axes, bias, scale], [xi],
                       list(names) + ["positions", "axes", "bias", "scale"], ["xi"])


@functools.lru_cache(maxsize=None)
def swarm_jacobian_function(n_sensors: int, earth_rotation: bool = True) -> ca.Function:
    """Jacobians of :func:`swarm_function`'s ``xi`` (S,) with respect to every input, named
    ``jac_xi_<input>`` (S x size of that input, column-major for matrices)."""
    f = swarm_function(n_sensors, earth_rotation)
    syms = f.sx_in()
    xi = f(*syms)
    jacs = [ca.jacobian(xi, s) for s in syms]
    return ca.Function("swarm_jacobian", syms, jacs, f.name_in(),
                       [f"jac_xi_{n}" for n in f.name_in()])


# --- numeric, vectorised ---------------------------------------------------------------------
def motion_terms_np(euler, v_b, a_b, omega_b, alpha_b, p_n, origin_deg, earth_rotation=True):
    """Motion terms for N samples: arrays (N, 3) in, ``f_o`` (N, 3) and ``m`` (N, 3, 3) out.

    ``origin_deg = (lat0_deg, lon0_deg, alt0_m)``.
    """
    n = len(euler)
    origin = np.array([np.radians(origin_deg[0]), np.radians(origin_deg[1]), origin_deg[2]])
    f = motion_function(bool(earth_rotation)).map(n, "serial")
    args = [np.asarray(a, float).T for a in (euler, v_b, a_b, omega_b, alpha_b, p_n)]
    f_o, m = f(*args, np.tile(origin[:, None], (1, n)))
    f_o = np.asarray(f_o).T
    m = np.asarray(m).reshape(3, 3, n, order="F").transpose(2, 0, 1)   # (N, 3, 3)
    return f_o, m


def readings_np(f_o, m, positions, axes, bias, scale):
    """Eq. (7) on arrays: ``f_o`` (N, 3), ``m`` (N, 3, 3), ``positions`` and ``axes`` (S, 3),
    ``bias`` and ``scale`` (S,) -> readings (N, S) m/s^2, noise-free."""
    positions, axes = np.asarray(positions, float), np.asarray(axes, float)
    along = f_o @ axes.T + np.einsum("nij,sj,si->ns", m, positions, axes)
    return along * np.asarray(scale, float) + np.asarray(bias, float)


def axis_tangents(axes) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents ``(t_a, t_b)`` (S, 3) of unit axes ``axes`` (S, 3), orthogonal to the
    axis and to each other: the directions a small misalignment tilts an axis in
    (``t_a = axis x e``, ``e`` the x unit vector, or y for an axis near x; ``t_b = axis x t_a``)."""
    axes = np.asarray(axes, float)
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    helper = np.where(np.abs(axes[:, [0]]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    t_a = np.cross(axes, helper)
    t_a /= np.linalg.norm(t_a, axis=1, keepdims=True)
    return t_a, np.cross(axes, t_a)
