"""Fast Kalman recursions on the stage model: the EKF, the RTS pass, and the Gauss-Newton
iteration of the full-horizon NLP whose linear solve is that pass.

The stage model is :func:`mhe.window.stage_linearisation` compiled to C
(:func:`models.compiled.build`) with its outputs packed into one vector, so that one call
per stage (the EKF) or one mapped call for every stage of a record (a fixed linearisation)
gives every Jacobian. Stage ``k`` has measurement residuals ``e(x_k, ws_k)`` (normalised) and
the transition ``x_{k+1} = f(x_k, ws_k)``, ``ws_k ~ N(0, I)`` the held process noise
(:mod:`mhe.window`). The update is the one of :mod:`mhe.arrival` (on ``z = [x_k; ws_k]``),
specialised where no measurement depends on ``ws_k`` (every sample at the stage's start, the
default node grid): then the update is on ``x_k`` alone and ``ws_k`` stays ``N(0, I)``::

    S = H P H' + R,  K = P H' S^-1,  m+ = m + K (-(e0 + H (m - x0))),  P+ = P - K H P
    m_{k+1} = f0 + F (m+ - x0) - G ws0,  P_{k+1} = F P+ F' + G G'

The backward (Rauch-Tung-Striebel) pass on ``z_k``::

    C_k = Sigma_k Phi_k' P_{k+1}^-1,   z_k^s = mu_k + C_k (x_{k+1}^s - m_{k+1})
    Sigma_k^s = Sigma_k + C_k (P_{k+1}^s - P_{k+1}) C_k'

About a fixed linearisation this is the exact minimiser of the linearised full-horizon least
squares (arrival cost + noise + measurements with the defects linearised), so iterating it
(relinearising at the smoothed ``(x, ws)``, IRLS weights for the Huber rows) is the
Gauss-Newton method on the full-horizon NLP of :mod:`mhe.window`, and its covariances at the
solution are the marginals of the Gauss-Newton information.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import lapack
from threadpoolctl import ThreadpoolController

from mhe.arrival import PSEUDO_SIGMA
from mhe.stages import Bundle
from models.compiled import build


@dataclass
class Linearisation:
    """Every stage's linearisation, arrays with a leading stage axis (K, ...)."""

    e: np.ndarray       # (K, ne) normalised residuals
    jx: np.ndarray      # (K, ne, nx)
    jw: np.ndarray      # (K, ne, nw)
    ew: np.ndarray      # (K, ne) IRLS weights
    xn: np.ndarray      # (K, nx) f(x_k, ws_k)
    fx: np.ndarray      # (K, nx, nx)
    fw: np.ndarray      # (K, nx, nw)
    packed: np.ndarray = None   # (K, n_packed) the rows these arrays view, when they do
    patterns: tuple = None      # CSR (row pointers, columns) of fx's and fw's nonzeros, or None

    def tail(self, start: int) -> "Linearisation":
        """The stages from ``start`` on (views)."""
        parts = (self.e, self.jx, self.jw, self.ew, self.xn, self.fx, self.fw)
        return Linearisation(*(a[start:] for a in parts),
                             None if self.packed is None else self.packed[start:],
                             self.patterns)

    @functools.cached_property
    def active(self) -> np.ndarray:
        """(K, ne) rows with information."""
        return (self.e != 0) | np.any(self.jx != 0, axis=2) | np.any(self.jw != 0, axis=2)

    @functools.cached_property
    def noise_rows(self) -> np.ndarray:
        """(K,) whether any row depends on the held noise."""
        return np.any(self.jw != 0, axis=(1, 2))


def _csr(sp: ca.Sparsity) -> tuple[np.ndarray, np.ndarray]:
    """Row pointers and column indices (int32) of a sparsity pattern, rows in order."""
    rows, cols = (np.asarray(a) for a in sp.get_triplet())
    order = np.lexsort((cols, rows))
    ptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=sp.size1()))])
    return ptr.astype(np.int32), cols[order].astype(np.int32)


class StageModel:
    """The compiled, packed stage linearisation of a window spec.

    Parameters
    ----------
    stage_lin : ca.Function
        :func:`mhe.window.stage_linearisation` (inputs ``x, ws, dt, d, theta, sqrt_q, cpar,
        huber_k``).
    pseudo : ca.Function or None
        ``(x) -> (c, jac_c)`` of an equality node constraint (a measurement with
        :data:`mhe.arrival.PSEUDO_SIGMA`).
    compile_ : bool
        Build the packed function as C (cached by content hash).
    """

    def __init__(self, stage_lin: ca.Function, pseudo: ca.Function | None = None,
                 compile_: bool = True):
        self.nx = int(stage_lin.numel_in(0))
        self.nw = int(stage_lin.numel_in(1))
        self.ne = int(stage_lin.size1_out(0))
        self.nd = int(stage_lin.numel_in(3))
        ins = [ca.SX.sym(stage_lin.name_in(i), stage_lin.sparsity_in(i))
               for i in range(stage_lin.n_in())]
        outs = stage_lin(*ins)
        if pseudo is not None:
            c, jc = pseudo(ins[0])
            nc = c.numel()
            outs = [ca.vertcat(outs[0], c / PSEUDO_SIGMA),
                    ca.vertcat(outs[1], jc / PSEUDO_SIGMA),
                    ca.vertcat(outs[2], ca.SX.zeros(nc, self.nw)),
                    ca.vertcat(outs[3], ca.SX.ones(nc)), *outs[4:]]
            self.ne += nc
        self.n_pseudo = self.ne - int(stage_lin.size1_out(0))
        self.symbolic = (ins, outs)     # SX inputs and outputs, what mhe.second_order builds on
        # structural nonzeros of the transition Jacobians (CSR, row-major), what the C pass's
        # sparse products run over
        self.patterns = tuple(_csr(o.sparsity()) for o in outs[5:7])
        const = ca.vertcat(*ins[4:])
        self.n_const = const.numel()
        # each output row-major (the vec of its transpose), so that a stage's block of the
        # packed vector reshapes to C-ordered (ne, nx) etc. without a transposed copy
        packed = ca.vertcat(*(ca.vec(ca.densify(o).T) for o in outs))
        fn = ca.Function("stage_packed", [ins[0], ins[1], ins[2], ins[3], const], [packed])
        self._sizes = [int(np.prod(o.shape)) for o in outs]
        self.library = build(fn) if compile_ else None     # what the C EKF pass calls
        self.fn = ca.external(fn.name(), str(self.library)) if compile_ else fn
        self.work_sizes = (fn.sz_arg(), fn.sz_res(), fn.sz_iw(), fn.sz_w())
        self._mapped = {}

    def const(self, bundle: Bundle) -> np.ndarray:
        """The stage-independent inputs ``[theta; sqrt_q; cpar; huber_k]`` of a bundle."""
        return np.concatenate([bundle.theta, bundle.sqrt_q, bundle.cpar, [bundle.huber_k]])

    @property
    def offsets(self) -> np.ndarray:
        """Start of each output ``e, jx, jw, ew, xn, fx, fw`` in a stage's packed row (and the
        row length last)."""
        return np.concatenate([[0], np.cumsum(self._sizes)])

    def _split(self, v: np.ndarray, k: int) -> Linearisation:
        """Views into the packed rows ``v`` (k, n_packed) (row-major outputs, see __init__)."""
        ne, nx, nw = self.ne, self.nx, self.nw
        o = self.offsets
        e = v[:, o[0]:o[1]]
        jx = v[:, o[1]:o[2]].reshape(k, ne, nx)
        jw = v[:, o[2]:o[3]].reshape(k, ne, nw)
        ew = v[:, o[3]:o[4]]
        xn = v[:, o[4]:o[5]]
        fx = v[:, o[5]:o[6]].reshape(k, nx, nx)
        fw = v[:, o[6]:o[7]].reshape(k, nx, nw)
        return Linearisation(e, jx, jw, ew, xn, fx, fw, v, self.patterns)

    def one(self, x, ws, dt, d, const) -> Linearisation:
        """The linearisation of one stage (arrays with a leading axis of 1), evaluated through
        CasADi's zero-copy buffer interface (the per-call conversions dominate otherwise)."""
        if not hasattr(self, "_buf"):
            self._in = [np.zeros(self.nx), np.zeros(self.nw), np.zeros(1), np.zeros(self.nd),
                        np.zeros(self.n_const)]
            self._out = np.zeros(sum(self._sizes))
            self._buf, self._eval = self.fn.buffer()
            for i, a in enumerate(self._in):
                self._buf.set_arg(i, memoryview(a))
            self._buf.set_res(0, memoryview(self._out))
        self._in[0][:] = x
        self._in[1][:] = ws
        self._in[2][0] = dt
        self._in[3][:] = d
        self._in[4][:] = const
        self._eval()
        return self._split(self._out.copy().reshape(1, -1), 1)

    def all(self, bundle: Bundle, x: np.ndarray, ws: np.ndarray, k0: int = 0,
            n: int | None = None, copy: bool = True) -> Linearisation:
        """Stages ``k0 .. k0+n-1`` of a bundle linearised at ``x`` (n, nx) (the nodes ``k``,
        or n+1 of them: the last is ignored) and ``ws`` (n, nw), in one mapped call (through
        the zero-copy buffer interface: a C-ordered ``(n, m)`` array is CasADi's column-major
        ``(m, n)``). ``copy=False`` returns views into the call's buffer, valid until the next
        call with the same ``n``."""
        n = bundle.n_stages - k0 if n is None else n
        if n not in self._mapped:
            buf, ev = self.fn.map(n).buffer()
            ins = [np.zeros((n, self.nx)), np.zeros((n, self.nw)), np.zeros(n),
                   np.zeros((n, self.nd)), np.zeros((n, self.n_const))]
            out = np.zeros((n, sum(self._sizes)))
            for i, a in enumerate(ins):
                buf.set_arg(i, memoryview(a))
            buf.set_res(0, memoryview(out))
            self._mapped[n] = (buf, ev, ins, out)
        _, ev, ins, out = self._mapped[n]
        ins[0][:] = np.asarray(x, float)[:n]
        ins[1][:] = ws
        ins[2][:] = bundle.dt[k0:k0 + n]
        ins[3][:] = bundle.data[:, k0:k0 + n].T
        ins[4][:] = self.const(bundle)[None, :]
        ev()
        return self._split(out.copy() if copy else out, n)


@dataclass
class Pass:
    """A forward-backward pass.

    Attributes
    ----------
    x_filt, var_filt : (K+1, nx) filtered means and variances (node ``k`` given the stages
        before it and its own measurements; the last node is the prediction)
    x_smooth, var_smooth : (K+1, nx);  ws_smooth : (K, nw) smoothed noise
    nis : (K,) normalised innovation squared;  n_meas : (K,) rows with information
    p_last : (nx, nx) predicted covariance of the last node
    at : ``(m, P)`` of the node asked for with ``cov_at``, or None
    """

    x_filt: np.ndarray
    var_filt: np.ndarray
    x_smooth: np.ndarray | None
    var_smooth: np.ndarray | None
    ws_smooth: np.ndarray | None
    nis: np.ndarray
    n_meas: np.ndarray
    p_last: np.ndarray
    at: tuple | None = None


def _update(lin: Linearisation, j: int, m, p, x_lin, ws_lin):
    """Measurement update and prediction of one stage (module docstring). Returns
    ``(m_post_z, sigma_phi_t, m_next, p_next, nis, n_meas, p_post_x)`` where ``sigma_phi_t =
    Sigma_z Phi'`` (nx+nw, nx) is what the backward pass needs."""
    fx, fw, xn = lin.fx[j], lin.fw[j], lin.xn[j]
    rows = lin.active[j]
    nw = fw.shape[1]
    if not rows.any():
        m_next = xn + fx @ (m - x_lin) - fw @ ws_lin
        fp = fx @ p
        p_next = fp @ fx.T + fw @ fw.T
        return np.concatenate([m, np.zeros(nw)]), np.vstack([fp.T, fw.T]), m_next, p_next, \
            0.0, 0, p
    if lin.noise_rows[j]:
        return _update_aug(lin, j, m, p, x_lin, ws_lin, np.flatnonzero(rows))
    e, jx, r = lin.e[j][rows], lin.jx[j][rows], 1.0 / lin.ew[j][rows]
    innov = -(e + jx @ (m - x_lin))
    pht = p @ jx.T
    s = jx @ pht
    s.flat[::s.shape[0] + 1] += r
    rhs = np.empty((s.shape[0], pht.shape[0] + 1))
    rhs[:, :-1] = pht.T
    rhs[:, -1] = innov
    _, sol, info = lapack.dposv(s, rhs)                 # S^-1 [H P, innov] (Cholesky)
    if info != 0:
        return _update_aug(lin, j, m, p, x_lin, ws_lin, np.flatnonzero(rows))
    m_post = m + pht @ sol[:, -1]
    p_post = p - pht @ sol[:, :-1]
    m_next = xn + fx @ (m_post - x_lin) - fw @ ws_lin
    fp = fx @ p_post
    p_next = fp @ fx.T + fw @ fw.T
    return (np.concatenate([m_post, np.zeros(nw)]), np.vstack([fp.T, fw.T]), m_next, p_next,
            float(innov @ sol[:, -1]), int(rows.sum()), p_post)


def _update_aug(lin, j, m, p, x_lin, ws_lin, rows):
    """The update on ``z = [x_k; ws_k]`` (some sample depends on the held noise)."""
    nx = m.size
    nw = lin.fw.shape[2]
    e, r = lin.e[j][rows], 1.0 / lin.ew[j][rows]
    jac = np.hstack([lin.jx[j][rows], lin.jw[j][rows]])
    z_lin = np.concatenate([x_lin, ws_lin])
    m_z = np.concatenate([m, np.zeros(nw)])
    p_z = np.zeros((nx + nw, nx + nw))
    p_z[:nx, :nx] = p
    p_z[nx:, nx:] = np.eye(nw)
    innov = -(e + jac @ (m_z - z_lin))
    pj = p_z @ jac.T
    s = jac @ pj + np.diag(r)
    try:
        gain = np.linalg.solve(s, pj.T).T
        nis = float(innov @ np.linalg.solve(s, innov))
    except np.linalg.LinAlgError:
        gain = np.linalg.lstsq(s, pj.T, rcond=None)[0].T
        nis = float("nan")
    mu = m_z + gain @ innov
    sigma = p_z - gain @ pj.T
    sigma = 0.5 * (sigma + sigma.T)
    phi = np.hstack([lin.fx[j], lin.fw[j]])
    m_next = lin.xn[j] + phi @ (mu - z_lin)
    sp = sigma @ phi.T
    p_next = phi @ sp
    return mu, sp, m_next, p_next, nis, rows.size, sigma[:nx, :nx]


def _solve_right(a: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``a P^-1`` for a symmetric ``P`` (Cholesky; LU or a pseudo-inverse when it is not
    numerically positive definite)."""
    _, x, info = lapack.dposv(p, a.T)
    if info == 0:
        return x.T
    try:
        return np.linalg.solve(p, a.T).T
    except np.linalg.LinAlgError:
        return a @ np.linalg.pinv(p)


LIN_BLOCK = 2000    # stages linearised per mapped call (bounds the memory of a long record)


@functools.lru_cache(maxsize=None)
def _blas() -> ThreadpoolController:
    """The process's BLAS thread pools, found once (the search costs milliseconds)."""
    return ThreadpoolController()


def forward_backward(*args, **kwargs) -> Pass:
    """:func:`_forward_backward` with BLAS on one thread: the matrices are small (tens of
    states), and two OpenBLAS pools (numpy's and scipy's) spinning on two cores made each
    small solve ten to a hundred times slower."""
    with _blas().limit(limits=1):
        res = _forward_backward_c(*args, **kwargs)
        return res if res is not None else _forward_backward(*args, **kwargs)


def _forward_backward_c(model: StageModel, bundle: Bundle, x0, p0, x_lin=None, ws_lin=None,
                        smooth: bool = True, progress=None, k0: int = 0,
                        n: int | None = None, cov_at: int | None = None,
                        smooth_cov: bool = True) -> Pass | None:
    """The pass in C (:mod:`mhe.kalman_c`): about a fixed linearisation, or the EKF
    (``x_lin=None``: the compiled stage function called from C at each prediction); None where
    it does not apply (a stage whose measurements depend on the held noise, no compiler, a
    matrix that is not numerically positive definite): the numpy recursion then runs."""
    from mhe import kalman_c
    if not kalman_c.available() or (x_lin is None and model.library is None):
        return None
    k_total = bundle.n_stages - k0 if n is None else n
    nx, nw = model.nx, model.nw
    m = np.array(x0, float)
    p = np.array(p0, float)
    out = dict(x_filt=np.empty((k_total + 1, nx)), var_filt=np.empty((k_total + 1, nx)),
               nis=np.empty(k_total), n_meas=np.empty(k_total, np.int32),
               m_at=np.empty(nx), p_at=np.empty((nx, nx)))
    stores = ([np.empty((k_total, nx)), np.empty((k_total, nx, nx)),
               np.empty((k_total, nx, nx)), np.empty((k_total, nx)),
               np.empty((k_total, nx, nx))] if smooth else None)
    fw_all = np.empty((k_total, nx, nw)) if smooth else None
    at = (m.copy(), p.copy()) if cov_at == 0 else None
    report = None if progress is None else (
        lambda done: progress(done, 2 * k_total if smooth else k_total))
    forward = _fixed_forward_c if x_lin is not None else _ekf_forward_c
    if not forward(model, bundle, x_lin, ws_lin, k0, k_total, m, p, cov_at, out, stores,
                   fw_all, report):
        return None
    if cov_at is not None and 1 <= cov_at <= k_total:
        at = (out["m_at"].copy(), out["p_at"].copy())
    xf, vf = out["x_filt"], out["var_filt"]
    xf[k_total], vf[k_total] = m, np.diag(p)
    n_meas = out["n_meas"].astype(int)
    if not smooth:
        return Pass(xf, vf, None, None, None, out["nis"], n_meas, p, at)
    xs, vs = np.empty((k_total + 1, nx)), np.empty((k_total + 1, nx))
    wss = np.empty((k_total, nw))
    x_last, p_last = m.copy(), p.copy()
    back = dict(x_s=xs, var_s=vs, ws_s=wss)
    if not smooth_cov:
        vs[:] = np.nan
    if kalman_c.backward(fw_all, stores, m, p, back, smooth_cov) != 0:
        return None
    xs[k_total], vs[k_total] = x_last, np.diag(p_last)
    if progress is not None:
        progress(2 * k_total, 2 * k_total)
    return Pass(xf, vf, xs, vs, wss, out["nis"], n_meas, p_last, at)


def _fixed_forward_c(model, bundle, x_lin, ws_lin, k0, k_total, m, p, cov_at, out, stores,
                     fw_all, report) -> bool:
    """The C forward pass about ``(x_lin, ws_lin)``, linearised in blocks of ``LIN_BLOCK``
    stages (one mapped call each); False where it does not apply."""
    from mhe import kalman_c
    for k in range(0, k_total, LIN_BLOCK):
        nb = min(LIN_BLOCK, k_total - k)
        if nb < LIN_BLOCK < k_total:
            # the short last block: the full-size mapped call over the last LIN_BLOCK stages
            # and its tail rows (mapping a new size costs more than the extra stages)
            s = k_total - LIN_BLOCK
            lin = model.all(bundle, x_lin[s:k_total], ws_lin[s:k_total], k0 + s, LIN_BLOCK,
                            copy=False).tail(k - s)
        else:
            lin = model.all(bundle, x_lin[k:k + nb], ws_lin[k:k + nb], k0 + k, nb, copy=False)
        if lin.noise_rows.any():
            return False
        if kalman_c.forward(lin, x_lin[k:k + nb], ws_lin[k:k + nb], m, p, cov_at, out,
                            stores, k) != 0:
            return False
        if fw_all is not None:
            fw_all[k:k + nb] = lin.fw
        if report is not None:
            report(k + nb)
    return True


def _ekf_forward_c(model, bundle, x_lin, ws_lin, k0, k_total, m, p, cov_at, out, stores,
                   fw_all, report) -> bool:
    """The EKF's C forward pass (:func:`mhe.kalman_c.ekf_forward`: each stage linearised at
    the filter's own prediction by the compiled stage function, called from C), in blocks of
    ``LIN_BLOCK`` stages for the progress; False where it does not apply."""
    from mhe import kalman_c
    for s in range(0, k_total, LIN_BLOCK):
        nb = min(LIN_BLOCK, k_total - s)
        part = {key: out[key][s:s + nb] for key in ("x_filt", "var_filt", "nis", "n_meas")}
        part.update(m_at=out["m_at"], p_at=out["p_at"])
        if kalman_c.ekf_forward(model, bundle, k0 + s, nb, m, p,
                                None if cov_at is None else cov_at - s, part,
                                None if stores is None else [a[s:s + nb] for a in stores],
                                None if fw_all is None else fw_all[s:s + nb]) != 0:
            return False
        if report is not None:
            report(s + nb)
    return True


def _forward_backward(model: StageModel, bundle: Bundle, x0, p0, x_lin=None, ws_lin=None,
                      smooth: bool = True, progress=None, k0: int = 0, n: int | None = None,
                      cov_at: int | None = None, smooth_cov: bool = True) -> Pass:
    """EKF forward pass (``x_lin=None``: each stage linearised at the filter's own prediction
    with zero noise) or the forward pass about the fixed linearisation ``(x_lin (n+1, nx),
    ws_lin (n, nw))``, then (``smooth``) the RTS pass.

    Parameters
    ----------
    model : StageModel;  bundle : Bundle
    x0 : (nx,), p0 : (nx, nx), the prior of node ``k0``
    k0, n : the stages ``k0 .. k0+n-1`` of the bundle (default all)
    cov_at : int or None, also return the predicted mean and covariance of node ``k0+cov_at``
        (``Pass.m_at``, ``Pass.p_at``: the arrival prior of a window shifted by ``cov_at``)
    smooth_cov : bool, compute the smoothed variances (the C pass skips them otherwise, NaN;
        a Gauss-Newton iteration before the last needs only the means)
    """
    k_total = bundle.n_stages - k0 if n is None else n
    m, p = np.asarray(x0, float).copy(), np.asarray(p0, float).copy()
    nx, nw = model.nx, model.nw
    const = model.const(bundle)
    zero_w = np.zeros(nw)
    xf = np.empty((k_total + 1, nx))
    vf = np.empty((k_total + 1, nx))
    keep = smooth
    mus = np.empty((k_total, nx + nw)) if keep else None
    sps = np.empty((k_total, nx + nw, nx)) if keep else None
    m_nexts = np.empty((k_total, nx)) if keep else None
    p_nexts = np.empty((k_total, nx, nx)) if keep else None
    p_posts = np.empty((k_total, nx, nx)) if keep else None
    at = (m.copy(), p.copy()) if cov_at == 0 else None
    nis = np.empty(k_total)
    n_meas = np.empty(k_total, int)
    every = max(1, k_total // 50)
    lin, lin_k0 = None, 0
    for k in range(k_total):
        kb = k0 + k
        if x_lin is None:
            one = model.one(m, zero_w, bundle.dt[kb], bundle.data[:, kb], const)
            mu, sp, mn, pn, ni, nm, pp = _update(one, 0, m, p, m, zero_w)
        else:
            if lin is None or k >= lin_k0 + LIN_BLOCK:
                lin_k0 = k
                nb = min(LIN_BLOCK, k_total - k)
                lin = model.all(bundle, x_lin[k:k + nb], ws_lin[k:k + nb], kb, nb)
            j = k - lin_k0
            mu, sp, mn, pn, ni, nm, pp = _update(lin, j, m, p, x_lin[k], ws_lin[k])
        xf[k] = mu[:nx]
        vf[k] = np.diag(pp)
        if keep:
            mus[k], sps[k], m_nexts[k], p_nexts[k], p_posts[k] = mu, sp, mn, pn, pp
        nis[k], n_meas[k] = ni, nm
        m, p = mn, 0.5 * (pn + pn.T)
        if cov_at is not None and k + 1 == cov_at:
            at = (m.copy(), p.copy())
        if progress is not None and (k % every == 0 or k == k_total - 1):
            progress(k + 1, 2 * k_total if smooth else k_total)
    xf[k_total] = m
    vf[k_total] = np.diag(p)
    if not smooth:
        return Pass(xf, vf, None, None, None, nis, n_meas, p, at)
    xs = np.empty((k_total + 1, nx))
    vs = np.empty((k_total + 1, nx))
    wss = np.empty((k_total, nw))
    x_s, p_s = m, p
    xs[k_total], vs[k_total] = x_s, np.diag(p_s)
    for k in range(k_total - 1, -1, -1):
        gain = _solve_right(sps[k], p_nexts[k])                  # C_k = Sigma Phi' P+^-1
        z_s = mus[k] + gain @ (x_s - m_nexts[k])
        cx = gain[:nx]
        p_new = p_posts[k] + cx @ (p_s - p_nexts[k]) @ cx.T      # Sigma_x + C (P^s - P+) C'
        x_s, p_s = z_s[:nx], 0.5 * (p_new + p_new.T)
        xs[k], vs[k], wss[k] = x_s, np.diag(p_s), z_s[nx:]
        if progress is not None and (k % every == 0 or k == 0):
            progress(2 * k_total - k, 2 * k_total)
    return Pass(xf, vf, xs, vs, wss, nis, n_meas, p, at)


MIN_DAMPING = 0.125


def normalised_step(res, x: np.ndarray, scale: np.ndarray, x_new=None) -> float:
    """The largest change ``|x_new - x| / sigma`` of any state at any node (``x_new`` default
    ``res.x_smooth``), ``sigma`` the posterior standard deviation of the pass ``res`` (floored
    at 1e-6 of the state's typical size): a flat direction (the yaw at a standstill) has a
    large sigma and may keep moving a little without that being a lack of convergence."""
    sig = np.sqrt(np.maximum(res.var_smooth, (1e-6 * scale) ** 2))
    x_new = res.x_smooth if x_new is None else x_new
    return float(np.max(np.abs(x_new - x) / sig))


def damped(alpha: float, step: float, previous: float) -> float:
    """The Gauss-Newton step fraction: halved (down to ``MIN_DAMPING``) whenever a step grew
    (a flat direction, e.g. the yaw at a standstill, makes the full step cycle), else kept."""
    return max(alpha / 2, MIN_DAMPING) if step > previous else alpha


BOUND_MARGIN = 1e-6     # relative slack of the filtered-variance lower bound (rounding)


def lower_step(res, x: np.ndarray, scale: np.ndarray) -> float:
    """A lower bound of :func:`normalised_step` from the pass's filtered variances: a node's
    smoothed variance is at most its filtered one (the RTS recursion only adds information),
    so the change in filtered sigmas is at most the change in smoothed sigmas. It needs no
    smoothed covariances, the dearer half of the backward pass."""
    sig = np.sqrt(np.maximum(res.var_filt, (1e-6 * scale) ** 2))
    return float(np.max(np.abs(res.x_smooth - x) / sig))


def gauss_newton(model: StageModel, bundle: Bundle, m, p, x, ws, scale, tol: float,
                 max_iter: int, k0: int = 0, n: int | None = None, cov_at: int | None = None,
                 progress=None, acceptable: float | None = None, skip_first_cov: bool = True,
                 give_up: tuple[int, float] | None = None):
    """Gauss-Newton on the least squares of stages ``k0 .. k0+n-1`` (prior ``m``, ``p`` on the
    first node) from ``x`` (n+1, nx), ``ws`` (n, nw): each iteration one forward and one RTS
    pass about the iterate, the step damped by :func:`damped`, converged when the step is below
    ``tol`` in posterior sigmas (:func:`normalised_step`; the full step is then taken).

    The first iteration's pass skips the smoothed covariances when the lower bound
    :func:`lower_step` already shows that it has not converged (it has no previous step to
    damp against); should the second step need the first one's exact size (to decide whether
    it grew), that pass is repeated with them. The iterates, the decisions and the result are
    those of the plain iteration; only ``steps[0]`` may be the lower bound.

    ``acceptable`` (posterior sigmas, or None): when ``max_iter`` (> 1) is reached with the
    last step below it, the last pass is accepted (reported as converged, ``steps[-1] >= tol``
    tells it apart). A flat direction (the yaw at a standstill, seen only through the GPS lever
    arm: a curved valley) makes the iteration wander by a fraction of a sigma without settling;
    such a window is solved to that fraction, not failed. ``skip_first_cov=False`` computes
    every pass's covariances (the same iteration, slower).

    ``give_up`` ``(iterations, step)`` or None: stop, not converged, when the step after that
    many iterations is still above ``step`` sigmas (a start the iteration is slow to leave,
    where another start is at hand).

    Returns
    -------
    (converged, steps, res, x, ws) : the last :class:`Pass` (None when not converged), the
    final nodes and noise
    """
    steps, alpha = [], 1.0
    first_point = None          # (x, ws) of a first iteration whose step is a lower bound
    for it in range(max_iter):
        skip = skip_first_cov and it == 0 and it + 1 < max_iter
        res = forward_backward(model, bundle, m, p, x, ws, k0=k0, n=n, cov_at=cov_at,
                               smooth_cov=not skip)
        if not (np.all(np.isfinite(res.x_smooth)) and np.all(np.isfinite(res.ws_smooth))):
            steps.append(float("nan"))
            return False, steps, None, x, ws
        if skip:
            step = lower_step(res, x, scale)
            if step >= tol * (1 + BOUND_MARGIN):
                first_point = (x, ws)
            else:               # may have converged: the exact step
                res = forward_backward(model, bundle, m, p, x, ws, k0=k0, n=n, cov_at=cov_at)
                step = normalised_step(res, x, scale)
        else:
            step = normalised_step(res, x, scale)
        steps.append(step)
        if progress is not None:
            progress(it + 1, max_iter)
        if step < tol:
            return True, steps, res, res.x_smooth, res.ws_smooth
        if it == 1 and first_point is not None and step > steps[0]:
            # did the step grow? the first step's exact size decides
            x1, ws1 = first_point
            r1 = forward_backward(model, bundle, m, p, x1, ws1, k0=k0, n=n, cov_at=cov_at)
            steps[0] = normalised_step(r1, x1, scale)
        if (it + 1 == max_iter and acceptable is not None and len(steps) > 1
                and step < acceptable):
            return True, steps, res, res.x_smooth, res.ws_smooth
        if give_up is not None and it + 1 == give_up[0] and step > give_up[1]:
            return False, steps, None, x, ws
        alpha = damped(alpha, step, steps[-2] if len(steps) > 1 else np.inf)
        x = x + alpha * (res.x_smooth - x)
        ws = ws + alpha * (res.ws_smooth - ws)
    return False, steps, None, x, ws
