"""The full-horizon smoother (the seed's smoothing phase): the NLP over every stage of the drive,
initialised from a filter pass, so that GPS on both sides of an outage pins the trajectory
through it.

The NLP is the window NLP of :mod:`mhe.window` with ``N = K`` stages and the initial prior as
its arrival cost: multiple shooting with the held process noise as decision variables, every
measurement at its own time, Huber GPS, the nonholonomic and bias bounds. A general NLP solver
on 60 000 nodes (10 minutes at 100 Hz) is slow, but the problem is a nonlinear least squares on
a chain, so it is solved by Gauss-Newton whose linear solve is exact and ``O(K)``: about the
current iterate ``(x_k, ws_k)`` the linearised problem (defects ``x_{k+1} = f + F dx + G dws``,
measurements ``e + J dz``, Huber rows with their IRLS weights ``min(1, k/|e|)``) is minimised by
one forward Kalman pass and one Rauch-Tung-Striebel pass (:func:`mhe.kalman.forward_backward`).
The full step is taken, halved (:func:`mhe.filter.damped`) when steps stop shrinking;
iterations stop when the largest change of any state at any node, in units of its posterior
sigma (:func:`mhe.filter.normalised_step`), is below ``tol`` (or, at the iteration limit,
below :data:`SMOOTHER_ACCEPTABLE`: ``info["steps"]`` tells the two apart). At the fixed point
the first-order conditions of the NLP hold (the IRLS fixed point is Huber's minimiser), so the
result is the NLP's solution, provided its inequality bounds (bias bounds at ``bias_k`` sigmas,
the soft nonholonomic bound) are inactive; an active bound is reported in ``info`` and logged.
The covariances are the marginals of the Gauss-Newton information at the solution, which the
same RTS pass gives.
"""
from __future__ import annotations

import logging
import time

import numpy as np

from mhe.ekf import stage_model
from mhe.kalman import gauss_newton
from mhe.problem import state_scale
from mhe.result import Estimate, WindowRecord
from mhe.stages import Bundle

log = logging.getLogger(__name__)

SMOOTHER_MAX_ITER = 12
SMOOTHER_TOL = 0.01     # largest node change in posterior sigmas
SMOOTHER_ACCEPTABLE = 0.1   # ... at the iteration limit: solved to a tenth of its sigma


def _fill(x: np.ndarray) -> np.ndarray:
    """Fill NaN rows (nodes a failed filter window left empty) by linear interpolation."""
    x = x.copy()
    bad = ~np.all(np.isfinite(x), axis=1)
    if bad.any() and (~bad).any():
        idx = np.arange(len(x))
        for j in range(x.shape[1]):
            x[bad, j] = np.interp(idx[bad], idx[~bad], x[~bad, j])
    return x


def bound_violations(problem, bundle: Bundle, x: np.ndarray) -> dict:
    """How many nodes break the NLP's bounds: state bounds (biases) and the soft node bound."""
    lo = np.sum(np.any(x < bundle.x_lb - 1e-12, axis=1))
    hi = np.sum(np.any(x > bundle.x_ub + 1e-12, axis=1))
    c = (np.array(problem.model.nonholonomic.map(len(x))(x.T))[:2].T
         if problem.vehicle.nonholonomic == "soft" else None)     # v_b's departures, (K+1, 2)
    nh = 0 if c is None else int(np.sum(np.any((c < bundle.c_lb[:2]) | (c > bundle.c_ub[:2]),
                                               axis=1)))
    return {"state_bound_nodes": int(lo + hi), "nonholonomic_bound_nodes": nh}


def smooth_full(problem, bundle: Bundle, x0, p0, initial: Estimate, progress=None,
                max_iter: int = SMOOTHER_MAX_ITER, tol: float = SMOOTHER_TOL,
                ws0: np.ndarray | None = None, give_up: tuple[int, float] | None = None
                ) -> Estimate:
    """Solve the full-horizon NLP by Gauss-Newton from an initial estimate (a filter pass).

    Parameters
    ----------
    problem : VehicleProblem;  bundle : Bundle;  x0 (nx,), p0 (nx, nx) : the initial prior
    initial : Estimate, the starting trajectory (NaN rows are interpolated)
    progress : callable(done, total) or None, per iteration
    max_iter : int;  tol : float, in posterior sigmas
    ws0 : (K, nw) or None, starting process noise (default zero)
    give_up : ``(iterations, step)`` or None, stop (not converged) when the step after that
        many iterations is still above ``step`` sigmas (:func:`mhe.kalman.gauss_newton`)

    Returns
    -------
    Estimate
        ``method="smoother"``; ``status`` "ok" at every node when converged, else ``"not
        converged: ..."``; ``info`` has the iterations, the step sizes, the time and the bound
        check.
    """
    model = stage_model(problem)
    scale = state_scale(problem.model)
    x = _fill(initial.x)
    ws = np.zeros((bundle.n_stages, model.nw)) if ws0 is None else np.asarray(ws0, float)
    tic = time.perf_counter()
    converged, steps, res, x, ws = gauss_newton(model, bundle, x0, p0, x, ws, scale, tol,
                                                max_iter, progress=progress,
                                                give_up=give_up,
                                                acceptable=SMOOTHER_ACCEPTABLE)
    elapsed = time.perf_counter() - tic
    status = "ok" if converged else (f"not converged: step {steps[-1]:.3g} after {len(steps)} "
                                     "iterations" if steps else "not converged: non-finite step")
    if not converged:
        log.warning("the full-horizon smoother %s", status)
    if res is None:
        x_out, var = _fill(initial.x), initial.var
    else:
        x_out, var = res.x_smooth, res.var_smooth
    bounds = bound_violations(problem, bundle, x_out)
    if any(bounds.values()):
        log.warning("smoothed trajectory outside the NLP's bounds: %s", bounds)
    rec = WindowRecord(0, status, converged, len(steps), elapsed)
    info = {"iterations": len(steps), "steps": steps, "solve_s": elapsed, "status": status,
            **bounds}
    if not converged:
        info["last_iterate"] = (x, ws)      # where the iteration stopped, to resume from
    return Estimate("smoother", bundle.t_nodes.copy(), x_out, var,
                    np.full(bundle.n_stages + 1, status, dtype=object),
                    problem.model.state_names, [rec], info)
