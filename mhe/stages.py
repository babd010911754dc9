"""Measurements placed into stages: each sample in the stage ``t_k <= t < t_{k+1}`` that owns it,
at its own offset ``tau = t - t_k`` (generic; the vehicle's channels are in :mod:`mhe.problem`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class ChannelSamples:
    """Samples of one channel.

    Attributes
    ----------
    t : (M,) s;  y : (M, ny) measured values;  sw : (M, ny) 1/sigma, 0 where missing
    """

    t: np.ndarray
    y: np.ndarray
    sw: np.ndarray

    def __post_init__(self):
        self.t = np.asarray(self.t, float).ravel()
        self.y = np.asarray(self.y, float).reshape(self.t.size, -1)
        self.sw = np.asarray(self.sw, float).reshape(self.y.shape)
        bad = ~np.isfinite(self.y) | ~np.isfinite(self.sw)
        self.y = np.where(bad, 0.0, self.y)          # a missing value has no weight
        self.sw = np.where(bad, 0.0, self.sw)


@dataclass
class Bundle:
    """Every stage's data of a whole record, to be cut into windows.

    Attributes
    ----------
    t_nodes : (K+1,) s, node times;  data : (nd, K) stage data (:class:`mhe.window.Channel`)
    counts : (n_channels, K) int, samples with weight per stage
    cpar : (nc,) channel constants;  theta : (P,);  sqrt_q : (nw,) sqrt noise intensities
    huber_k : float;  x_lb, x_ub : (nx,) state bounds;  c_lb, c_ub : node-constraint bounds
    """

    t_nodes: np.ndarray
    data: np.ndarray
    counts: np.ndarray
    cpar: np.ndarray
    theta: np.ndarray
    sqrt_q: np.ndarray
    huber_k: float
    x_lb: np.ndarray
    x_ub: np.ndarray
    c_lb: np.ndarray
    c_ub: np.ndarray

    @property
    def n_stages(self) -> int:
        return self.t_nodes.size - 1

    @property
    def dt(self) -> np.ndarray:
        return np.diff(self.t_nodes)

    def window(self, k0: int, n: int) -> dict:
        """Step-Function inputs of the window of stages ``k0 .. k0+n-1`` (without the prior and
        the warm start)."""
        return dict(data=self.data[:, k0:k0 + n], dt=self.dt[None, k0:k0 + n], cpar=self.cpar,
                    theta=self.theta, sqrt_q=self.sqrt_q, huber_k=self.huber_k, x_lb=self.x_lb,
                    x_ub=self.x_ub, c_lb=self.c_lb, c_ub=self.c_ub)

    def stage_args(self, k: int) -> tuple:
        """``(dt, d, theta, sqrt_q, cpar, huber_k)`` of stage ``k`` for the linearisation."""
        return (float(self.dt[k]), self.data[:, k], self.theta, self.sqrt_q, self.cpar,
                self.huber_k)


def sensor_columns(drive, ids) -> np.ndarray:
    """The accelerometer samples (N, S) m/s^2 of the sensors ``ids`` of a drive, in that
    order."""
    cols = [drive.sensor_ids.index(i) for i in ids]
    return np.asarray(drive.accel, float)[:, cols]


def stage_index(t_nodes: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The stage owning each time (-1 outside ``[t_0, t_K]``; ``t_K`` goes to the last stage)."""
    k = np.searchsorted(t_nodes, t, side="right") - 1
    k = np.where(np.isclose(t, t_nodes[-1], rtol=0, atol=1e-9), t_nodes.size - 2, k)
    return np.where((k < 0) | (k > t_nodes.size - 2), -1, k)


def block_means(samples: ChannelSamples, n: int) -> ChannelSamples:
    """Means of consecutive blocks of ``n`` samples at the blocks' mean times (a last, partial
    block is dropped): each value the mean of the block's samples with weight, its ``1/sigma``
    that of the mean (``m / sqrt(sum sigma^2)`` over the ``m`` of them), 0 where none has one.

    A node at the block's mean time then carries the block's mean motion (the mean of a
    smooth signal equals its value at the mean time to second order; faster content, such as
    a car's vibration, is averaged into the node's state), and the held noise does not enter
    the mean's model.
    """
    if n <= 1:
        return samples
    m = (samples.t.size // n) * n
    t = samples.t[:m].reshape(-1, n).mean(axis=1)
    y = samples.y[:m].reshape(-1, n, samples.y.shape[1])
    sw = samples.sw[:m].reshape(y.shape)
    has = sw > 0
    count = has.sum(axis=1)
    var = np.where(has, 1.0 / np.where(has, sw, 1.0) ** 2, 0.0).sum(axis=1)
    mean = np.where(has, y, 0.0).sum(axis=1) / np.maximum(count, 1)
    w = np.where(count > 0, count / np.sqrt(np.where(count > 0, var, 1.0)), 0.0)
    return ChannelSamples(t, mean, w)


def count_slots(t_nodes: np.ndarray, t: np.ndarray) -> int:
    """Most samples any stage owns (at least 1)."""
    k = stage_index(t_nodes, np.asarray(t, float))
    k = k[k >= 0]
    return max(1, int(np.bincount(k).max())) if k.size else 1


def place(t_nodes: np.ndarray, samples: ChannelSamples, slots: int) -> tuple[np.ndarray,
                                                                             np.ndarray]:
    """Stage data ``(slots*(1+2 ny), K)`` of one channel, and the count per stage ``(K,)``.

    Samples beyond ``slots`` in one stage are dropped (the caller sizes ``slots`` with
    :func:`count_slots`).
    """
    n_stage = t_nodes.size - 1
    ny = samples.y.shape[1]
    tau = np.zeros((slots, n_stage))
    y = np.zeros((slots, ny, n_stage))
    sw = np.zeros((slots, ny, n_stage))
    k = stage_index(t_nodes, samples.t)
    fill = np.zeros(n_stage, int)
    for i in np.flatnonzero(k >= 0):
        kk = k[i]
        j = fill[kk]
        if j >= slots:
            continue
        tau[j, kk] = samples.t[i] - t_nodes[kk]
        y[j, :, kk] = samples.y[i]
        sw[j, :, kk] = samples.sw[i]
        fill[kk] += 1
    counts = np.zeros(n_stage, int)
    np.add.at(counts, k[k >= 0], np.any(samples.sw[k >= 0] > 0, axis=1).astype(int))
    # column-major per slot, as the window unpacks it: reshape(d, ny, slots)
    d = np.vstack([tau, y.reshape(slots * ny, n_stage), sw.reshape(slots * ny, n_stage)])
    return d, counts
