"""The sliding-window driver: one MHE step per shift, warm-started, with failure recovery.

Window ``i`` covers stages ``k0 = i * shift .. k0 + N - 1``. After its solve the newest
``shift`` nodes are handed out (the first window hands out all its nodes), the arrival prior is
carried over the ``shift`` dropped stages by the EKF-style update of :mod:`mhe.arrival`,
linearised at the solution, and the solution, primal and dual, is shifted to warm-start the
next window (the new tail is predicted with zero noise).

A failed solve (IPOPT status not a success, non-finite numbers, or a primal infeasibility above
``FEASIBILITY_TOL``) is retried once from a cold start (the prediction of the prior). If that
fails too, the window's nodes come from the EKF through the window (a prediction corrected by
the window's measurements), the next prior's covariance is inflated by ``inflate``, and the
nodes carry the status ``"recovered: <IPOPT status>"``. A failed solve is never used silently.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import numpy as np

from mhe.arrival import constraint_jacobian, sqrt_information, stage_update
from mhe.result import Estimate, WindowRecord
from mhe.stages import Bundle
from mhe.window import IPOPT_SUCCESS, WindowSolver

log = logging.getLogger(__name__)

FEASIBILITY_TOL = 1e-5      # scaled units (shooting defects / x_scale)


@dataclass(frozen=True)
class FilterConfig:
    """Options of the sliding-window driver.

    Parameters
    ----------
    shift : int
        Stages the window moves per solve (>= 1, <= the window's stages).
    retry : bool
        Retry a failed solve once from a cold start before falling back to the prediction.
    inflate : float
        Factor on the arrival covariance after a window was recovered by prediction.
    """

    shift: int = 5
    retry: bool = True
    inflate: float = 4.0


def _window_starts(n_total: int, n: int, shift: int) -> list[int]:
    starts = list(range(0, n_total - n + 1, shift))
    if starts[-1] != n_total - n:
        starts.append(n_total - n)
    return starts


def _predict(win: WindowSolver, bundle: Bundle, k0: int, x0: np.ndarray,
             count: int | None = None) -> np.ndarray:
    """Nodes ``(count+1, nx)`` (default ``N+1``) predicted from ``x0`` at node ``k0`` with zero
    noise."""
    sp = win.spec
    xs = [np.asarray(x0, float)]
    for k in range(k0, k0 + (sp.n_stages if count is None else count)):
        xs.append(np.array(sp.step(xs[-1], np.zeros(sp.nw), bundle.dt[k], bundle.theta)).ravel())
    return np.vstack(xs)


def _shift_duals(win: WindowSolver, lam_x: np.ndarray, lam_g: np.ndarray, s: int):
    sp = win.spec
    n, nzs, nx, nc = sp.n_stages, sp.nz_stage, sp.nx, sp.nc
    lx_body = lam_x[:n * nzs].reshape(n, nzs)
    lx_nodes = np.vstack([lx_body[:, :nx], lam_x[n * nzs:]])
    lx_body = np.vstack([lx_body[s:], np.zeros((s, nzs))])
    lx_nodes = np.vstack([lx_nodes[s:], np.zeros((s, nx))])
    lx_body[:, :nx] = lx_nodes[:-1]
    new_lx = np.concatenate([lx_body.ravel(), lx_nodes[-1]])
    lg_body = lam_g[:n * (nx + nc)].reshape(n, nx + nc)
    lg_def = np.vstack([lg_body[s:, :nx], np.zeros((s, nx))])
    lg_c = np.vstack([lg_body[:, nx:], lam_g[n * (nx + nc):].reshape(1, nc)])
    lg_c = np.vstack([lg_c[s:], np.zeros((s, nc))])
    new_lg = np.concatenate([np.hstack([lg_def, lg_c[:-1]]).ravel(), lg_c[-1]])
    return new_lx, new_lg


class SlidingWindow:
    """Run a built window over a bundle (configured once; :meth:`run` per record).

    Parameters
    ----------
    win : WindowSolver
    config : FilterConfig
    """

    def __init__(self, win: WindowSolver, config: FilterConfig = FilterConfig()):
        if not 1 <= config.shift <= win.spec.n_stages:
            raise ValueError(f"shift must be in 1..{win.spec.n_stages} (the window's stages), "
                             f"got {config.shift}")
        if win.spec.n_report < config.shift:
            raise ValueError(f"the window reports covariances of {win.spec.n_report} nodes; "
                             f"a shift of {config.shift} needs at least that many")
        self.win = win
        self.config = config
        sp = win.spec
        self._pseudo = (constraint_jacobian(sp.node_constraint)
                        if sp.nc and sp.equality_constraint else None)

    def _ekf_through(self, bundle, k0, n, m, p, x_lin=None, ws_lin=None):
        """EKF over stages ``k0..k0+n-1``: nodes ``(n+1, nx)``, variances, covariances, and
        the per-stage updates. Linearised at ``x_lin/ws_lin`` when given, else iterated about
        its own estimate."""
        sp = self.win.spec
        xs, covs, ups = [m], [p], []
        for j, k in enumerate(range(k0, k0 + n)):
            if x_lin is None:
                xl, wl, it = m, np.zeros(sp.nw), True
            else:
                xl, wl, it = x_lin[j], ws_lin[j], False
            up = stage_update(self.win.stage_lin, m, p, xl, wl, *bundle.stage_args(k),
                              pseudo=self._pseudo, relinearise=it)
            ups.append(up)
            m, p = up.m_next, up.p_next
            xs.append(m)
            covs.append(p)
        return np.vstack(xs), np.array(covs), ups

    def run(self, bundle: Bundle, x0: np.ndarray, p0: np.ndarray, progress=None) -> Estimate:
        """Filter a whole bundle.

        Parameters
        ----------
        bundle : Bundle
            Its stage data must match the window's channels.
        x0 : (nx,) prior mean of the first node;  p0 : (nx, nx) its covariance
        progress : callable(done_stages, total_stages) or None

        Returns
        -------
        Estimate
            ``method="mhe"``; ``windows`` records every solve.
        """
        win, sp, cfg = self.win, self.win.spec, self.config
        n, nx = sp.n_stages, sp.nx
        total = bundle.n_stages
        if total < n:
            raise ValueError(f"the record has {total} stages, fewer than the window's {n}")
        if bundle.data.shape[0] != sp.n_data:
            raise ValueError(f"bundle data has {bundle.data.shape[0]} rows, the window expects "
                             f"{sp.n_data}")
        scale = np.asarray(sp.x_scale)
        x_out = np.full((total + 1, nx), np.nan)
        var_out = np.full((total + 1, nx), np.nan)
        status = np.full(total + 1, "ok", dtype=object)
        records = []
        m, p = np.asarray(x0, float), np.asarray(p0, float)
        z0 = lam_x = lam_g = None
        starts = _window_starts(total, n, cfg.shift)
        t_solve = 0.0
        for i, k0 in enumerate(starts):
            s_next = (starts[i + 1] - k0) if i + 1 < len(starts) else n
            args = bundle.window(k0, n)
            args.update(x_prior=m, prior_sqrt_info=sqrt_information(p, scale))
            cold = win.pack(_predict(win, bundle, k0, m), np.zeros((n, sp.nw)))
            tries = [("warm", z0, lam_x, lam_g)] if z0 is not None else []
            if cfg.retry or not tries:
                tries.append(("cold", cold, np.zeros(sp.nz), np.zeros(sp.ng)))
            ok, ipopt_status, iters, out = False, "not solved", 0, None
            tic = time.perf_counter()
            for attempt, (kind, zz, lx, lg) in enumerate(tries):
                try:
                    out, st = win.solve(**args, z0=zz, lam_x0=lx, lam_g0=lg)
                except RuntimeError as err:     # e.g. the covariance of a non-finite point
                    ipopt_status = f"evaluation failed ({str(err).splitlines()[-1][:60]})"
                    continue
                ipopt_status = str(st.get("return_status", "unknown"))
                ipopt_status = ipopt_status if ipopt_status else "unknown"
                iters += int(st.get("iter_count", 0))
                zsol = np.array(out["z"]).ravel()
                infeas = float(np.array(out["status"])[1, 0])
                cov = np.array(out["cov"])
                ok = (ipopt_status in IPOPT_SUCCESS and np.all(np.isfinite(zsol))
                      and np.isfinite(infeas) and infeas < FEASIBILITY_TOL
                      and np.all(np.isfinite(cov)))
                if ok:
                    break
            elapsed = time.perf_counter() - tic
            t_solve += elapsed
            # nodes not handed out yet: all of the first window, then the newest ones
            rep_nodes = range(0, n + 1) if i == 0 else range(n + 1 - (k0 - starts[i - 1]), n + 1)
            shift = min(s_next, n)
            recovered = None
            if ok:
                x_nodes, ws = win.unpack(zsol)
                cov = cov.reshape(nx, sp.n_report, nx).transpose(1, 0, 2)  # (n_report, nx, nx)
                count = n if i == 0 else shift
                _, covs, ups = self._ekf_through(bundle, k0, count, m, p, x_nodes, ws)
                variances = np.full((n + 1, nx), np.nan)
                variances[:count + 1] = [np.diag(c) for c in covs]
                for j in range(sp.n_report):
                    variances[n + 1 - sp.n_report + j] = np.diag(cov[j])
                if attempt > 0 and len(tries) > 1:
                    recovered = "retry"
                m, p = ups[shift - 1].m_next, ups[shift - 1].p_next
                if i + 1 < len(starts):
                    tail = _predict(win, bundle, k0 + n, x_nodes[-1], shift)[1:]
                    vp, vm = win.huber_parts(zsol)
                    pad = np.zeros((shift, sp.nv))
                    z0 = win.pack(np.vstack([x_nodes[shift:], tail]),
                                  np.vstack([ws[shift:], np.zeros((shift, sp.nw))]),
                                  np.vstack([vp[shift:], pad]), np.vstack([vm[shift:], pad]))
                    lam_x, lam_g = _shift_duals(win, np.array(out["lam_x"]).ravel(),
                                                np.array(out["lam_g"]).ravel(), shift)
                rec_status = "ok"
            else:
                log.warning("window at t=%.2f s failed (%s); using the prediction",
                            bundle.t_nodes[k0], ipopt_status)
                x_nodes, covs, ups = self._ekf_through(bundle, k0, n, m, p)
                variances = np.array([np.diag(c) for c in covs])
                recovered = "prediction"
                m = ups[shift - 1].m_next
                p = ups[shift - 1].p_next * cfg.inflate
                z0 = lam_x = lam_g = None
                rec_status = f"recovered: {ipopt_status}"
            for j in rep_nodes:
                x_out[k0 + j] = x_nodes[j]
                var_out[k0 + j] = variances[j]
                status[k0 + j] = rec_status
            records.append(WindowRecord(k0, ipopt_status, ok, iters, elapsed, recovered))
            if progress is not None:
                progress(min(k0 + n, total), total)
        info = dict(windows=len(records), failed=sum(not r.success for r in records),
                    iterations_mean=float(np.mean([r.iterations for r in records])),
                    iterations_max=int(max(r.iterations for r in records)),
                    solve_s=t_solve, duration_s=float(bundle.t_nodes[-1] - bundle.t_nodes[0]),
                    window_stages=n, shift=cfg.shift)
        return Estimate("mhe", bundle.t_nodes.copy(), x_out, var_out, status,
                        tuple(), records, info)
