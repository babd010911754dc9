"""Uniform cubic B-splines for the joint calibration's motion: the body rate ``omega(t)`` and the
specific force ``f_O(t)`` as splines on one knot grid, so that the angular acceleration is the
exact derivative of the estimated rate.

On knots ``tau_j = t0 + j h`` a uniform cubic B-spline with coefficients ``c_0 .. c_{K-1}`` is,
for ``t`` in ``[tau_k, tau_{k+1})`` and ``u = (t - tau_k) / h`` in ``[0, 1)``::

    x(t) = sum_{r=0..3} B_r(u) c_{k+r},                                                   (B1)
    B_0 = (1 - u)^3 / 6,  B_1 = (3u^3 - 6u^2 + 4) / 6,  B_2 = (-3u^3 + 3u^2 + 3u + 1) / 6,
    B_3 = u^3 / 6

and ``x'``, ``x''`` use ``dB_r/du / h`` and ``d^2B_r/du^2 / h^2``. The spline is defined on
``[t0, t0 + (K - 3) h]``; it is twice continuously differentiable (``x''`` piecewise linear).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

ORDER = 4               # cubic: 4 coefficients per interval


def basis_values(u) -> np.ndarray:
    """Eq. (B1): ``[B, dB/du, d^2B/du^2]`` (N, 3, 4) at local coordinates ``u`` (N,) in [0, 1]."""
    u = np.asarray(u, float)
    u2, u3 = u * u, u * u * u
    b = np.stack([(1 - u) ** 3, 3 * u3 - 6 * u2 + 4, -3 * u3 + 3 * u2 + 3 * u + 1, u3], -1) / 6
    d1 = np.stack([-3 * (1 - u) ** 2, 9 * u2 - 12 * u, -9 * u2 + 6 * u + 3, 3 * u2], -1) / 6
    d2 = np.stack([6 * (1 - u), 18 * u - 12, -18 * u + 6, 6 * u], -1) / 6
    return np.stack([b, d1, d2], -2)


@dataclass(frozen=True)
class UniformSpline:
    """The knot grid: ``n_coef`` coefficients, first knot ``t0`` s, spacing ``h`` s."""

    t0: float
    h: float
    n_coef: int

    @classmethod
    def covering(cls, t_start: float, t_end: float, h: float) -> "UniformSpline":
        """The smallest grid of spacing ``h`` whose domain holds ``[t_start, t_end]``."""
        if not h > 0:
            raise ValueError(f"knot spacing must be positive, got {h}")
        n_int = max(1, int(np.ceil((t_end - t_start) / h - 1e-9)))
        return cls(float(t_start), float(h), n_int + 3)

    @property
    def t_end(self) -> float:
        return self.t0 + (self.n_coef - 3) * self.h

    def locate(self, t):
        """``(k, u)`` for times ``t`` (N,) in the domain: first coefficient index and local
        coordinate; raises ValueError outside."""
        t = np.asarray(t, float)
        s = (t - self.t0) / self.h
        n_int = self.n_coef - 3
        if np.any(s < -1e-9) or np.any(s > n_int + 1e-9):
            raise ValueError(f"times {t.min():.3f}-{t.max():.3f} s leave the spline's domain "
                             f"{self.t0:.3f}-{self.t_end:.3f} s")
        k = np.clip(np.floor(s).astype(int), 0, n_int - 1)
        return k, s - k

    def basis(self, t):
        """``(k (N,), values (N, 3, 4))``: value, first and second time derivative weights."""
        k, u = self.locate(t)
        vals = basis_values(u)
        vals[:, 1] /= self.h
        vals[:, 2] /= self.h ** 2
        return k, vals

    def design_matrix(self, t, derivative: int = 0) -> sp.csr_matrix:
        """Sparse (N, n_coef) matrix mapping coefficients to ``x^(derivative)(t)``."""
        k, vals = self.basis(t)
        n = len(k)
        rows = np.repeat(np.arange(n), ORDER)
        cols = (k[:, None] + np.arange(ORDER)).ravel()
        return sp.csr_matrix((vals[:, derivative].ravel(), (rows, cols)), (n, self.n_coef))

    def fit(self, t, values, smoothing: float = 1e-9) -> np.ndarray:
        """Least-squares coefficients (n_coef, d) of samples ``values`` (N, d) at ``t`` (N,);
        ``smoothing`` (relative) damps the second differences of coefficients no sample
        constrains."""
        a = self.design_matrix(t)
        d2 = sp.diags([1.0, -2.0, 1.0], [0, 1, 2], (self.n_coef - 2, self.n_coef))
        lhs = (a.T @ a + smoothing * len(t) / self.n_coef * (d2.T @ d2)).tocsc()
        return spla.spsolve(lhs, a.T @ np.asarray(values, float)).reshape(self.n_coef, -1)

    def evaluate(self, coef, t, derivative: int = 0) -> np.ndarray:
        """``x^(derivative)(t)`` (N, d) for coefficients (n_coef, d)."""
        return self.design_matrix(t, derivative) @ np.asarray(coef, float)
