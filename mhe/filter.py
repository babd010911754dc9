"""The sliding-window driver: one MHE step per shift, warm-started, with failure recovery.

Window ``i`` covers stages ``k0 = i * shift .. k0 + N - 1``. After its solve the newest
``shift`` nodes are handed out (the first window hands out all its nodes), the arrival prior is
carried over the ``shift`` dropped stages by the EKF-style update of :mod:`mhe.arrival`,
linearised at the solution (``arrival="second-order"``: by the divided-difference filter of
:mod:`mhe.second_order`, from the prior itself), and the solution, primal and dual, is shifted
to warm-start the next window (the new tail is predicted with zero noise).

The window NLP is solved by IPOPT (``solver="ipopt"``: the built :class:`WindowSolver`, the
Function a C export takes) or by Gauss-Newton (``solver="gauss-newton"``: each iteration one
forward Kalman and one RTS pass over the window about the current iterate,
:mod:`mhe.kalman`; the same optimum where the NLP's bounds are inactive, several times faster).
The variances of the nodes handed out are the marginals of the window's Gauss-Newton
information at its solution, from the same pass (the arrival prior included), and the arrival
update is that pass's forward part over the dropped stages.

A Gauss-Newton window that reaches ``gn_max_iter`` (> 1) with its last step below
``gn_acceptable`` posterior sigmas (default 0.25) is solved to an acceptable level, a success:
its solution is within a fraction of its own uncertainty of the optimum, which the fallback (the
EKF through the window and an inflated prior) is not. Where the heading is weakly observed (a
standstill, a long outage) the iteration wanders along a curved flat valley by a fraction of a
sigma without settling; failing such windows lost the track (docs/defaults.md).

A failed solve (IPOPT status not a success, non-finite numbers, a primal infeasibility above
``FEASIBILITY_TOL``, or Gauss-Newton not converged) is retried once from a cold start (the EKF
through the window). If that fails too, the window's nodes come from the EKF through the window
(a prediction corrected by the window's measurements), the next prior's covariance is inflated
by ``inflate``, and the nodes carry the status ``"recovered: <status>"``. Given a
``reinitialise`` callback (the reconstruction's: a prior from the GPS fixes at the window, the
biases kept), a failed window is first solved once more from that fresh prior. A failed solve
is never used silently.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from mhe.arrival import constraint_jacobian, sqrt_information
from mhe.kalman import StageModel, forward_backward, gauss_newton
from mhe.result import Estimate, WindowRecord
from mhe.second_order import StageValues, dd2_pass
from mhe.stages import Bundle
from mhe.window import IPOPT_SUCCESS, WindowSolver

log = logging.getLogger(__name__)

FEASIBILITY_TOL = 1e-5      # scaled units (shooting defects / x_scale)


SOLVERS = ("ipopt", "gauss-newton")
ARRIVALS = ("linearised", "second-order")
GN_SUCCESS = "Solve_Succeeded"
GN_ACCEPTABLE = "Solved_To_Acceptable_Level"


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
    solver : {"gauss-newton", "ipopt"}
        Gauss-Newton (default: about ten times faster here, see benchmarks/reconstruction.py)
        or IPOPT (honours the bounds exactly; the Function the C export takes).
    gn_max_iter : int, Gauss-Newton iterations per window (a failure when not converged)
    gn_tol : float, Gauss-Newton's convergence threshold: the largest change of a node in units
        of its own posterior sigma (:func:`normalised_step`)
    gn_acceptable : float or None, posterior sigmas: a window whose last step at
        ``gn_max_iter`` (> 1) is below this is solved to an acceptable level (status
        ``"Solved_To_Acceptable_Level"``, a success) rather than failed (None: fail such
        windows, the prediction then stands in; docs/defaults.md has the measurements
        behind the default)
    arrival : {"linearised", "second-order"}
        How the arrival prior is carried over the dropped stages: the Kalman update linearised
        at the window's solution (default), or the second-order divided-difference filter from
        the prior itself (:mod:`mhe.second_order`), which takes no information from a
        linearisation point (docs/real_recordings.md has what each does on weak swarms)
    """

    shift: int = 50
    retry: bool = True
    inflate: float = 4.0
    solver: str = "gauss-newton"
    gn_max_iter: int = 10
    gn_tol: float = 0.02
    gn_acceptable: float | None = 0.25
    arrival: str = "linearised"

    def __post_init__(self):
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {self.solver!r}")
        if self.arrival not in ARRIVALS:
            raise ValueError(f"arrival must be one of {ARRIVALS}, got {self.arrival!r}")


def _window_starts(n_total: int, n: int, shift: int) -> list[int]:
    starts = list(range(0, n_total - n + 1, shift))
    if starts[-1] != n_total - n:
        starts.append(n_total - n)
    return starts


_PREDICTORS: dict = {}


def _predictor(step: ca.Function, count: int) -> ca.Function:
    """``(x0 (nx), dt (1, count), theta (P, count)) -> nodes (nx, count)``: ``count`` steps of
    ``step`` with zero noise in one call (``mapaccum``; one Python call per stage cost more
    than the steps)."""
    key = (step, count)
    if key not in _PREDICTORS:
        x = ca.SX.sym("x", step.numel_in(0))
        dt = ca.SX.sym("dt")
        theta = ca.SX.sym("theta", step.numel_in(3))
        one = ca.Function("predict_one", [x, dt, theta],
                          [step(x, ca.SX.zeros(step.numel_in(1)), dt, theta)])
        _PREDICTORS[key] = one.mapaccum(f"predict_{count}", count)
    return _PREDICTORS[key]


def _predict(step, nw: int, bundle: Bundle, k0: int, x0: np.ndarray, count: int) -> np.ndarray:
    """Nodes ``(count+1, nx)`` predicted from ``x0`` at node ``k0`` with zero noise."""
    x0 = np.asarray(x0, float)
    if count == 0:
        return x0[None, :]
    theta = np.repeat(np.asarray(bundle.theta, float).reshape(-1, 1), count, axis=1)
    out = np.array(_predictor(step, count)(x0, bundle.dt[None, k0:k0 + count], theta))
    return np.vstack([x0, out.T])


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


@dataclass(frozen=True)
class SpecOnly:
    """A window that is not built (Gauss-Newton needs only the spec and the stage model)."""

    spec: object
    stage_lin: object = None


class SlidingWindow:
    """Run a window over a bundle (configured once; :meth:`run` per record).

    Parameters
    ----------
    win : WindowSolver or SpecOnly
        The built window (its spec gives the window length, the scaling and the stage model);
        with ``solver="gauss-newton"`` a :class:`SpecOnly` and a ``stage_model`` will do.
    config : FilterConfig
    stage_model : StageModel or None
        The compiled stage linearisation (default: built from ``win.stage_lin``).
    """

    def __init__(self, win: WindowSolver, config: FilterConfig = FilterConfig(),
                 stage_model: StageModel | None = None):
        if not 1 <= config.shift <= win.spec.n_stages:
            raise ValueError(f"shift must be in 1..{win.spec.n_stages} (the window's stages), "
                             f"got {config.shift}")
        self.win = win
        self.config = config
        sp = win.spec
        if config.solver == "ipopt" and not isinstance(win, WindowSolver):
            raise ValueError("solver='ipopt' needs a built WindowSolver")
        if stage_model is None:
            pseudo = (constraint_jacobian(sp.node_constraint)
                      if sp.nc and sp.equality_constraint else None)
            stage_model = StageModel(win.stage_lin, pseudo)
        self.model = stage_model
        self.values = StageValues(stage_model) if config.arrival == "second-order" else None

    # --- one window --------------------------------------------------------------------------
    def _ipopt(self, bundle, k0, args, m, warm):
        """IPOPT on one window: ``(ok, status, iterations, x_nodes, ws, z, lam_x, lam_g)``."""
        win, sp, cfg = self.win, self.win.spec, self.config
        n = sp.n_stages
        tries = [("warm", *warm)] if warm is not None else []
        if cfg.retry or not tries:
            tries.append(("cold", None, np.zeros(sp.nz), np.zeros(sp.ng)))
        status, iters = "not solved", 0
        inputs = {k: v for k, v in args.items() if not k.startswith("_")}
        for attempt, (_, zz, lx, lg) in enumerate(tries):
            if zz is None:          # cold start: the EKF through the window
                cold_x = forward_backward(self.model, bundle, m, args["_p"], k0=k0, n=n,
                                          smooth=False).x_filt
                zz = win.pack(cold_x, np.zeros((n, sp.nw)))
            try:
                out, st = win.solve(**inputs, z0=zz, lam_x0=lx, lam_g0=lg)
            except RuntimeError as err:     # e.g. a non-finite evaluation
                status = f"evaluation failed ({str(err).splitlines()[-1][:60]})"
                continue
            status = str(st.get("return_status", "unknown")) or "unknown"
            iters += int(st.get("iter_count", 0))
            zsol = np.array(out["z"]).ravel()
            infeas = float(np.array(out["status"])[1, 0])
            if (status in IPOPT_SUCCESS and np.all(np.isfinite(zsol)) and np.isfinite(infeas)
                    and infeas < FEASIBILITY_TOL):
                x_nodes, ws = win.unpack(zsol)
                return (True, status, iters, attempt, x_nodes, ws, zsol,
                        np.array(out["lam_x"]).ravel(), np.array(out["lam_g"]).ravel())
        return False, status, iters, len(tries) - 1, None, None, None, None, None

    def _gauss_newton(self, bundle, k0, m, p, guess):
        """Gauss-Newton on one window from ``guess = (x (n+1, nx), ws (n, nw))`` or from the
        EKF through the window: ``(ok, status, iterations, attempt, x_nodes, ws, pass)``."""
        cfg, sp = self.config, self.win.spec
        n, scale = sp.n_stages, np.asarray(sp.x_scale)
        starts = [guess] if guess is not None else []
        if cfg.retry or not starts:
            starts.append(None)
        iters, status = 0, "not solved"
        for attempt, start in enumerate(starts):
            if start is None:
                x = forward_backward(self.model, bundle, m, p, k0=k0, n=n, smooth=False).x_filt
                ws = np.zeros((n, sp.nw))
            else:
                x, ws = start
            ok, steps, res, x, ws = gauss_newton(self.model, bundle, m, p, x, ws, scale,
                                                 cfg.gn_tol, cfg.gn_max_iter, k0=k0, n=n,
                                                 cov_at=self._shift,
                                                 acceptable=cfg.gn_acceptable)
            iters += len(steps)
            if ok:
                return (True, GN_SUCCESS if steps[-1] < cfg.gn_tol else GN_ACCEPTABLE, iters,
                        attempt, x, ws, res)
            status = (f"not converged (step {steps[-1]:.2g})" if steps and np.isfinite(steps[-1])
                      else "non-finite step")
        return False, status, iters, len(starts) - 1, None, None, None

    def _solve(self, bundle, k0, m, p, warm, guess, shift):
        """One window by the configured solver from the prior ``(m, p)``: ``(ok, status,
        iterations, attempt, x_nodes, ws, pass, z, lam_x, lam_g)`` (the last three IPOPT's)."""
        n = self.win.spec.n_stages
        if self.config.solver == "ipopt":
            args = bundle.window(k0, n)
            args.update(x_prior=m, prior_sqrt_info=sqrt_information(
                p, np.asarray(self.win.spec.x_scale)), _p=p)
            ok, st, iters, attempt, x_nodes, ws, zsol, lx, lg = self._ipopt(
                bundle, k0, args, m, warm)
            res = (forward_backward(self.model, bundle, m, p, x_nodes, ws, k0=k0, n=n,
                                    cov_at=shift) if ok else None)
            return ok, st, iters, attempt, x_nodes, ws, res, zsol, lx, lg
        ok, st, iters, attempt, x_nodes, ws, res = self._gauss_newton(bundle, k0, m, p, guess)
        return ok, st, iters, attempt, x_nodes, ws, res, None, None, None

    def run(self, bundle: Bundle, x0: np.ndarray, p0: np.ndarray, progress=None,
            reinitialise=None) -> Estimate:
        """Filter a whole bundle.

        Parameters
        ----------
        bundle : Bundle
            Its stage data must match the window's channels.
        x0 : (nx,) prior mean of the first node;  p0 : (nx, nx) its covariance
        progress : callable(done_stages, total_stages) or None
        reinitialise : callable(k0, m, p, x_nodes) -> (m, p) or None, optional
            A fresh prior for the window at node ``k0`` whose solve failed (``x_nodes`` None)
            or whose solution ``x_nodes`` (n+1, nx) has lost the track (e.g. after an outage,
            against the GPS fixes there), or None; the window is then solved once more from it
            and, where that succeeds, the new solution is taken (status ``"recovered:
            re-initialised"``); else the first outcome stands.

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
        x_out = np.full((total + 1, nx), np.nan)
        var_out = np.full((total + 1, nx), np.nan)
        status = np.full(total + 1, "ok", dtype=object)
        records = []
        m, p = np.asarray(x0, float), np.asarray(p0, float)
        warm = guess = None
        starts = _window_starts(total, n, cfg.shift)
        t_solve = 0.0
        for i, k0 in enumerate(starts):
            s_next = (starts[i + 1] - k0) if i + 1 < len(starts) else n
            shift = min(s_next, n)
            self._shift = shift
            tic = time.perf_counter()
            ok, st, iters, attempt, x_nodes, ws, res, zsol, lx, lg = self._solve(
                bundle, k0, m, p, warm, guess, shift)
            reinit = None
            if reinitialise is not None:
                reinit = reinitialise(k0, m, p, x_nodes if ok else None)
            if reinit is not None:
                log.warning("window at t=%.2f s %s; solving it again from a prior "
                            "re-initialised from GPS", bundle.t_nodes[k0],
                            f"failed ({st})" if not ok else "lost the track")
                first = (ok, st, x_nodes, ws, res, zsol, lx, lg)
                again = self._solve(bundle, k0, *reinit, None, None, shift)
                iters += again[2]
                if again[0]:
                    m, p = reinit
                    ok, st, _, _, x_nodes, ws, res, zsol, lx, lg = again
                    attempt += 1
                else:
                    reinit = None
                    ok, st, x_nodes, ws, res, zsol, lx, lg = first
                    st = st if ok else f"{st}; re-initialised: {again[1]}"
            elapsed = time.perf_counter() - tic
            t_solve += elapsed
            # nodes not handed out yet: all of the first window, then the newest ones
            rep_nodes = range(0, n + 1) if i == 0 else range(n + 1 - (k0 - starts[i - 1]), n + 1)
            recovered = None
            if ok:
                variances = res.var_smooth
                if reinit is not None:
                    recovered = "re-initialised"
                elif attempt > 0:
                    recovered = "retry"
                m, p = (res.at if self.values is None else
                        dd2_pass(self.values, bundle, m, p, k0, shift))
                if i + 1 < len(starts):
                    nxt = starts[i + 1] - k0
                    tail = _predict(sp.step, sp.nw, bundle, k0 + n, x_nodes[-1], nxt)[1:]
                    x_w = np.vstack([x_nodes[nxt:], tail])
                    ws_w = np.vstack([ws[nxt:], np.zeros((nxt, sp.nw))])
                    guess = (x_w, ws_w)
                    if cfg.solver == "ipopt":
                        vp, vm = win.huber_parts(zsol)
                        pad = np.zeros((nxt, sp.nv))
                        z0 = win.pack(x_w, ws_w, np.vstack([vp[nxt:], pad]),
                                      np.vstack([vm[nxt:], pad]))
                        warm = (z0, *_shift_duals(win, lx, lg, nxt))
                rec_status = "recovered: re-initialised" if reinit is not None else "ok"
            else:
                log.warning("window at t=%.2f s failed (%s); using the prediction",
                            bundle.t_nodes[k0], st)
                ekf = forward_backward(self.model, bundle, m, p, k0=k0, n=n, smooth=False,
                                       cov_at=shift)
                x_nodes, variances = ekf.x_filt, ekf.var_filt
                recovered = "prediction"
                m, p = ekf.at[0], ekf.at[1] * cfg.inflate
                warm = guess = None
                rec_status = f"recovered: {st}"
            for j in rep_nodes:
                x_out[k0 + j] = x_nodes[j]
                var_out[k0 + j] = variances[j]
                status[k0 + j] = rec_status
            records.append(WindowRecord(k0, st, ok, iters, elapsed, recovered))
            if progress is not None:
                progress(min(k0 + n, total), total)
        info = dict(windows=len(records), failed=sum(not r.success for r in records),
                    iterations_mean=float(np.mean([r.iterations for r in records])),
                    iterations_max=int(max(r.iterations for r in records)),
                    solve_s=t_solve, duration_s=float(bundle.t_nodes[-1] - bundle.t_nodes[0]),
                    window_stages=n, shift=cfg.shift, solver=cfg.solver)
        return Estimate("mhe", bundle.t_nodes.copy(), x_out, var_out, status,
                        tuple(), records, info)
