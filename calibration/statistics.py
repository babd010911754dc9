"""Per-sensor sufficient statistics of the known-motion calibration.

With the motion known, each sample of sensor ``i`` is linear in the coefficient vector ``w``
of :func:`calibration.parameters.coefficients`::

    xi_k = phi_k . w + noise,   phi_k = [f_O,k (3), M_k (9, row-major), e_k (K), f_O,k' (3), M_k' (9)]

with ``e_k`` the indicator of the bias segment holding sample ``k``. The sum of squared
residuals over any set of samples is therefore the quadratic form::

    J(w) = sum_k (xi_k - phi_k . w)^2 = c - 2 h . w + w^T G w,
    G = sum phi_k phi_k^T,   h = sum xi_k phi_k,   c = sum xi_k^2                      (S1)

so a whole horizon reduces to ``(G, h, c, n)`` per sensor, a few hundred numbers whatever the
sample count. Statistics of disjoint sample sets add (:meth:`SensorStatistics.__add__`), which
gives the estimates against the amount of data at the cost of one pass.

For the NLP (S1) is rewritten without the cancellation of ``c`` against ``w^T G w``::

    J(w) = |R (w - w*)|^2 + J*,   R^T R = G,   w* = G^+ h,   J* = c - h . w*            (S2)

``R`` comes from the eigen-decomposition of the column-equilibrated ``G``; directions the data
did not excite (eigenvalues below ``RANK_TOLERANCE`` of the largest) get zero rows, and so do
features whose RMS is below ``FEATURE_FLOOR_RMS`` (the Earth-rate-only entries of ``M`` on a
drive without roll or pitch motion, say), which equilibration would otherwise inflate into
spurious information.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.motion import MotionSamples

N_BASE = 12                 # f_O (3) and M (9)
N_RATE = 12                 # their time derivatives
RANK_TOLERANCE = 1e-12      # relative eigenvalue below which a direction counts as unexcited
FEATURE_FLOOR_RMS = 1e-4    # a feature whose RMS is below this (SI units) counts as unexcited


def n_features(n_bias: int, with_rate: bool = True) -> int:
    """Length of ``phi``: 12 motion terms, ``n_bias`` segment indicators, 12 rate terms."""
    return N_BASE + n_bias + (N_RATE if with_rate else 0)


def feature_matrix(motion: MotionSamples, segment, n_bias: int,
                   with_rate: bool = True) -> np.ndarray:
    """The rows ``phi_k`` of eq. (S1).

    Parameters
    ----------
    motion : MotionSamples, N samples
    segment : (N,) int, bias segment of each sample, in ``[0, n_bias)``
    n_bias : int
    with_rate : bool, include the derivative terms

    Returns
    -------
    (N, n_features) float
    """
    n = len(motion)
    seg = np.zeros((n, n_bias))
    seg[np.arange(n), np.asarray(segment, int)] = 1.0
    parts = [motion.f_o, motion.m.reshape(n, 9), seg]
    if with_rate:
        parts += [motion.f_rate, motion.m_rate.reshape(n, 9)]
    return np.concatenate(parts, axis=1)


@dataclass
class SensorStatistics:
    """``(G, h, c, n)`` of eq. (S1) for one sensor over a set of samples.

    Attributes
    ----------
    gram : (F, F), moment : (F,), sumsq : float (m/s^2)^2, count : int samples
    n_bias : int, with_rate : bool (the feature layout)
    """

    gram: np.ndarray
    moment: np.ndarray
    sumsq: float
    count: int
    n_bias: int = 1
    with_rate: bool = True

    def __add__(self, other: "SensorStatistics") -> "SensorStatistics":
        if (self.n_bias, self.with_rate) != (other.n_bias, other.with_rate):
            raise ValueError("statistics of different feature layouts cannot be added")
        return SensorStatistics(self.gram + other.gram, self.moment + other.moment,
                                self.sumsq + other.sumsq, self.count + other.count,
                                self.n_bias, self.with_rate)

    def cost(self, w) -> float:
        """Eq. (S1): sum of squared residuals (m/s^2)^2 at coefficients ``w``."""
        w = np.asarray(w, float)
        return float(self.sumsq - 2 * self.moment @ w + w @ self.gram @ w)

    def rms(self, w) -> float:
        """Residual RMS (m/s^2) at ``w``."""
        return float(np.sqrt(max(self.cost(w), 0.0) / max(self.count, 1)))

    def reduced(self):
        """Eq. (S2): ``(R (F, F), w_star (F,), j_star)``; unexcited directions give zero rows."""
        d = np.sqrt(np.clip(np.diag(self.gram), 0, None))
        dead = d <= FEATURE_FLOOR_RMS * np.sqrt(max(self.count, 1))
        d[dead] = 1.0
        gs = self.gram / np.outer(d, d)
        gs[dead, :] = 0.0
        gs[:, dead] = 0.0
        lam, vec = np.linalg.eigh(gs)
        keep = lam > RANK_TOLERANCE * max(lam[-1], 0.0)
        root = np.where(keep, np.sqrt(np.clip(lam, 0, None)), 0.0)
        r = (root[:, None] * vec.T) * d[None, :]          # R^T R = D Gs D = G
        inv = np.where(keep, 1.0 / np.where(keep, lam, 1.0), 0.0)
        moment = np.where(dead, 0.0, self.moment)
        w_star = (vec @ (inv * (vec.T @ (moment / d)))) / d
        j_star = float(self.sumsq - moment @ w_star)
        return r, w_star, max(j_star, 0.0)

    def linear_solution(self) -> np.ndarray:
        """The unconstrained least-squares ``w*`` (minimum norm in unexcited directions)."""
        return self.reduced()[1]

    def without_rate(self) -> "SensorStatistics":
        """The statistics of the base features only (the time offset held fixed)."""
        f = N_BASE + self.n_bias
        return SensorStatistics(self.gram[:f, :f].copy(), self.moment[:f].copy(), self.sumsq,
                                self.count, self.n_bias, False)

    def single_bias(self) -> "SensorStatistics":
        """The same samples with one constant bias (segment indicators summed)."""
        k = self.n_bias
        f = n_features(k, self.with_rate)
        t = np.zeros((f, n_features(1, self.with_rate)))
        t[:N_BASE, :N_BASE] = np.eye(N_BASE)
        t[N_BASE:N_BASE + k, N_BASE] = 1.0
        if self.with_rate:
            t[N_BASE + k:, N_BASE + 1:] = np.eye(N_RATE)
        return SensorStatistics(t.T @ self.gram @ t, t.T @ self.moment, self.sumsq, self.count,
                                1, self.with_rate)


def _gram(a: np.ndarray) -> np.ndarray:
    """``a^T a`` for a tall, narrow ``a`` (einsum: several times faster here than a threaded
    BLAS call on such shapes)."""
    return np.einsum("ni,nj->ij", a, a, optimize=False)


def sensor_statistics(phi: np.ndarray, readings, mask=None, n_bias: int = 1,
                      with_rate: bool = True, gram_all: np.ndarray | None = None,
                      moment: np.ndarray | None = None) -> SensorStatistics:
    """Eq. (S1) for one sensor.

    Parameters
    ----------
    phi : (N, F) feature rows (:func:`feature_matrix`)
    readings : (N,) m/s^2
    mask : (N,) bool or None, samples to use (None: all)
    n_bias, with_rate : the layout ``phi`` was built with
    gram_all : (F, F) or None, ``phi^T phi`` over all samples, to save work for sensors with
        few excluded samples
    moment : (F,) or None, ``phi^T xi`` (masked samples zeroed) when already computed
    """
    xi = np.asarray(readings, float)
    if mask is None:
        mask = np.isfinite(xi)
    else:
        mask = np.asarray(mask, bool) & np.isfinite(xi)
    x = np.where(mask, xi, 0.0)
    n_out = int(np.count_nonzero(~mask))
    if gram_all is not None and n_out < 0.5 * len(xi):
        gram = gram_all - _gram(phi[~mask]) if n_out else gram_all.copy()
    else:
        gram = _gram(phi[mask])
    if moment is None:
        moment = phi.T @ x
    return SensorStatistics(gram, moment, float(x @ x), int(np.count_nonzero(mask)),
                            n_bias, with_rate)


def swarm_statistics(motion: MotionSamples, readings, masks, segment, n_bias: int,
                     with_rate: bool = True) -> list[SensorStatistics]:
    """Eq. (S1) for every sensor: ``readings`` and ``masks`` (N, S) -> S statistics."""
    phi = feature_matrix(motion, segment, n_bias, with_rate)
    gram_all = _gram(phi)
    readings = np.asarray(readings, float)
    masks = np.asarray(masks, bool) & np.isfinite(readings)
    moments = phi.T @ np.where(masks, readings, 0.0)                  # (F, S), one product
    return [sensor_statistics(phi, readings[:, i], masks[:, i], n_bias, with_rate, gram_all,
                              moments[:, i]) for i in range(readings.shape[1])]


def chunk_statistics(motion: MotionSamples, readings, mask, n_chunks: int
                     ) -> list[SensorStatistics]:
    """Constant-bias statistics of one sensor over ``n_chunks`` consecutive sample blocks
    (their cumulative sums give the estimates against the amount of data)."""
    phi = feature_matrix(motion, np.zeros(len(motion), int), 1, with_rate=False)
    edges = np.linspace(0, len(motion), n_chunks + 1).astype(int)
    return [sensor_statistics(phi[a:b], np.asarray(readings)[a:b], np.asarray(mask)[a:b], 1,
                              False) for a, b in zip(edges[:-1], edges[1:])]
