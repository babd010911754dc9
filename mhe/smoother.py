"""The full-horizon smoother (the seed's smoothing phase): one NLP over every stage of the drive,
initialised from the MHE pass, so that GPS on both sides of an outage pins the trajectory
through it.

The NLP is the window NLP of :mod:`mhe.window` with ``N = K`` stages (left as MX with ``map``
so that its size grows linearly with the drive) and the initial prior as its arrival cost. Its
covariances are the marginals of the Gauss-Newton information at the solution, computed by the
RTS recursion about the solution (:func:`mhe.ekf.forward_backward` with a fixed linearisation):
for the linearised problem the two are the same quantity, and the recursion costs ``O(K)``
where a sparse inverse of the whole KKT matrix would not.
"""
from __future__ import annotations

import logging
import time

import numpy as np

from mhe.arrival import sqrt_information
from mhe.ekf import _pseudo, _stage_lin, forward_backward
from mhe.result import Estimate, WindowRecord
from mhe.stages import Bundle
from mhe.window import IPOPT_SUCCESS, build_window

log = logging.getLogger(__name__)

SMOOTHER_MAX_ITER = 100
_BUILT: dict = {}


def smoother_solver(problem, n_stages: int):
    """The full-horizon NLP of ``n_stages`` (built once per size and problem structure)."""
    key = (problem.vehicle, problem.accel_slots, problem.gps_slots, n_stages)
    if key not in _BUILT:
        spec = problem.spec(n_stages, n_report=1, max_iter=SMOOTHER_MAX_ITER, name="smoother")
        from dataclasses import replace
        spec = replace(spec, expand=False, with_covariance=False)
        tic = time.perf_counter()
        _BUILT[key] = build_window(spec)
        log.debug("built the %d-stage smoother in %.1f s", n_stages, time.perf_counter() - tic)
    return _BUILT[key]


def _fill(x: np.ndarray) -> np.ndarray:
    """Fill NaN rows (nodes a failed MHE window left empty) by linear interpolation."""
    x = x.copy()
    bad = ~np.all(np.isfinite(x), axis=1)
    if bad.any() and (~bad).any():
        idx = np.arange(len(x))
        for j in range(x.shape[1]):
            x[bad, j] = np.interp(idx[bad], idx[~bad], x[~bad, j])
    return x


def smooth_full(problem, bundle: Bundle, x0, p0, initial: Estimate, progress=None) -> Estimate:
    """Solve the full-horizon NLP from an initial estimate (the MHE pass).

    Returns an Estimate with ``method="smoother"``; ``status`` is "ok" at every node when IPOPT
    succeeded, else ``"failed: <status>"`` (the estimate is then the initial one).
    """
    k_total = bundle.n_stages
    win = smoother_solver(problem, k_total)
    sp = win.spec
    guess = _fill(initial.x)
    ws0 = np.zeros((k_total, sp.nw))
    args = bundle.window(0, k_total)
    args.update(x_prior=np.asarray(x0, float), prior_sqrt_info=sqrt_information(p0, sp.x_scale),
                z0=win.pack(guess, ws0), lam_x0=np.zeros(sp.nz), lam_g0=np.zeros(sp.ng))
    tic = time.perf_counter()
    out, stats = win.solve(**args)
    elapsed = time.perf_counter() - tic
    status = str(stats.get("return_status", "unknown"))
    z = np.array(out["z"]).ravel()
    infeas = float(np.array(out["status"])[1, 0])
    ok = status in IPOPT_SUCCESS and np.all(np.isfinite(z)) and infeas < 1e-5
    if progress is not None:
        progress(1, 2)
    if ok:
        x_nodes, ws = win.unpack(z)
    else:
        log.warning("the full-horizon smoother failed (%s); keeping the MHE estimate", status)
        x_nodes, ws = guess, ws0
    _, _, _, var, _ = forward_backward(_stage_lin(problem), bundle, x0, p0, _pseudo(problem),
                                       x_lin=x_nodes, ws_lin=ws)
    if progress is not None:
        progress(2, 2)
    node_status = np.full(k_total + 1, "ok" if ok else f"failed: {status}", dtype=object)
    rec = WindowRecord(0, status, ok, int(stats.get("iter_count", 0)), elapsed)
    return Estimate("smoother", bundle.t_nodes.copy(), x_nodes, var, node_status,
                    problem.model.state_names, [rec],
                    {"iterations": rec.iterations, "solve_s": elapsed, "status": status})
