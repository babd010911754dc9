"""Results of the estimators: states at the nodes with their marginal variances, per-node status,
and per-window solver records. Solver failure is data here (``status``), never an exception.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class WindowRecord:
    """One MHE window solve.

    Attributes
    ----------
    k0 : int, first stage;  status : str, IPOPT's return status (or "ok")
    success : bool;  iterations : int;  solve_s : float, wall time of the step
    recovered : str or None, how a failure was recovered ("retry", "prediction")
    """

    k0: int
    status: str
    success: bool
    iterations: int
    solve_s: float
    recovered: str | None = None


@dataclass
class Estimate:
    """A state estimate at the nodes.

    Attributes
    ----------
    method : str ("mhe", "smoother", "ekf", "rts")
    t : (K+1,) s;  x : (K+1, nx);  var : (K+1, nx) marginal variances (physical units)
    status : (K+1,) str, "ok" or what went wrong at that node
    state_names : tuple of str
    windows : list of WindowRecord (MHE)
    info : dict, summary figures (iterations, times, ...)
    """

    method: str
    t: np.ndarray
    x: np.ndarray
    var: np.ndarray
    status: np.ndarray
    state_names: tuple
    windows: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        """One state over time, (K+1,)."""
        return self.x[:, self.state_names.index(name)]

    def sigma(self, name: str) -> np.ndarray:
        """Its standard deviation, (K+1,)."""
        return np.sqrt(np.maximum(self.var[:, self.state_names.index(name)], 0.0))

    @property
    def success(self) -> bool:
        return bool(np.all(self.status == "ok"))
