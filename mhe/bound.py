"""The posterior Cramer-Rao bound of a drive's trajectory: the full-horizon NLP's Gauss-Newton
information linearised about the *true* trajectory.

The smoother (:mod:`mhe.smoother`) reports the marginals of the Gauss-Newton information at its
own solution. Evaluated at the truth instead, the same information (arrival prior, process
noise, every accelerometer sample and GPS fix, the hard nonholonomic pseudo-measurements) is
the Bayesian information of the linearised problem, and its inverse bounds the covariance of
any estimator that uses the same model and data (the posterior Cramer-Rao bound, PCRB).
Huber weights are switched off (a Gaussian likelihood), and the soft nonholonomic and bias
*bounds* carry no information.

The pass (:func:`posterior_bound`) is a Kalman forward pass on the linearised error
``dx_{k+1} = F_k dx_k + G_k dws_k`` (``dws_k ~ N(0, I)``), measurement rows ``J_k dx_k`` with
unit noise, prior ``p0`` on the first node, that also carries the cross-covariance of the
current node with the last *anchor* node (every ``step`` nodes). At the next anchor ``a'`` the
joint law of ``(x_a, x_a')`` given the data before ``a'`` gives the backward conditional::

    x_a | x_a', data  ~  N(A x_a', Sigma),   A = X' P^-1,   Sigma = Q - A X     (FFBS)

(``P = Cov(x_a')``, ``X = Cov(x_a', x_a)``, ``Q = Cov(x_a)``, all given the data before
``a'``; the data after ``a'`` add nothing about ``x_a`` once ``x_a'`` is known). The backward
recursion ``P^s_a = A P^s_a' A' + Sigma`` from the last node gives the smoothed covariances at
the anchors (the bound's marginal sigmas), and drawing ``x_a = A x_a' + chol(Sigma) eps``
samples the Gaussian smoothing posterior (forward-filter backward-sampling), from which the
bound of the Table I figures follows: the expected maximum planimetric, altimetric and attitude
error during an outage of an efficient estimator.

:func:`truth_states` maps a simulated drive's truth into the estimator's state vector by the
model's state names (:mod:`models.names`).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, replace

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.linalg import cho_factor, cho_solve, lapack
from threadpoolctl import threadpool_limits

from models import frames, names
from models.records import Drive

log = logging.getLogger(__name__)

NO_HUBER = 1e12            # Huber threshold that makes every GPS row quadratic (Gaussian)
SAMPLE_STEP_S = 0.1        # default spacing of the anchor nodes
LIN_BLOCK = 2000           # stages linearised per mapped call
JITTER = 1e-18             # relative diagonal loading of a semi-definite conditional covariance


@dataclass
class Bound:
    """The posterior Cramer-Rao bound at the anchor nodes.

    Attributes
    ----------
    t : (M,) s, anchor node times;  nodes : (M,) int, their node indices
    var : (M, nx) marginal variances of the bound (physical units, rad^2 for angles)
    state_names : tuple of str
    samples : dict or None, ``name -> (n_samples, M)`` posterior error samples of the
        position and Euler states (m, rad)
    """

    t: np.ndarray
    nodes: np.ndarray
    var: np.ndarray
    state_names: tuple
    samples: dict | None = None

    def sigma(self, name: str) -> np.ndarray:
        """Standard deviation of one state at the anchors, (M,)."""
        return np.sqrt(np.maximum(self.var[:, self.state_names.index(name)], 0.0))

    def planimetric_sigma(self) -> np.ndarray:
        """``sqrt(var_e + var_n)`` (M,) m, the RMS horizontal error of an efficient estimator."""
        i, j = names.index(self.state_names, "e", "n")
        return np.sqrt(np.maximum(self.var[:, i] + self.var[:, j], 0.0))


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _road_model_truth(x, sn, t, motion, fallback, put, source) -> None:
    """The road model's states (:data:`models.names.ROAD_MODEL_STATE`) of the truth, in place:
    with the simulator's ``motion`` its road's heading, curvature and slope at the foot point
    and the driver's offset; else from ``fallback`` (an estimate), else the path's own course
    and curvature with no offset (a recorded track's motion has no road of its own)."""
    if motion is not None and "road" in motion.info:
        info, tg = motion.info, motion.grid_t
        road = info["road"]
        at = np.interp(t, tg, np.asarray(info["s"], float))
        d = (np.interp(t, tg, info["lateral_offset"]) if "lateral_offset" in info
             else np.zeros(t.size))
        kap_s = np.gradient(road.curvature, road.s)
        curved = np.abs(road.curvature) > 1e-4
        gain = (float(np.median(road.superelevation[curved] / road.curvature[curved]))
                if curved.any() else 0.0)
        put(names.ROAD_MODEL_STATE, np.column_stack([
            np.interp(at, road.s, road.heading), np.interp(at, road.s, road.curvature),
            np.interp(at, road.s, kap_s), d, np.full(t.size, gain)]))
        source["road_model"] = "simulator road (heading, curvature) and driver (offset)"
        return
    if fallback is not None:
        put(names.ROAD_MODEL_STATE, np.column_stack([
            np.interp(t, fallback.t, fallback.column(n)) for n in names.ROAD_MODEL_STATE]))
        source["road_model"] = f"estimate ({fallback.method})"
        return
    e = x[:, names.block(sn, names.EULER)]
    mat = frames.mat_nb_np(e[:, 0], e[:, 1], e[:, 2])
    v_n = np.einsum("nij,nj->ni", mat, x[:, names.block(sn, names.VELOCITY)])
    course = np.unwrap(np.arctan2(v_n[:, 1], v_n[:, 0]))
    speed = np.maximum(np.hypot(v_n[:, 0], v_n[:, 1]), 1.0)
    kap = np.gradient(course, t) / speed
    put(names.ROAD_MODEL_STATE, np.column_stack([course, kap, np.gradient(kap, t) / speed,
                                                 np.zeros(t.size), np.zeros(t.size)]))
    source["road_model"] = "the path's course and curvature, no offset"


def truth_states(problem, drive: Drive, t_nodes: np.ndarray, sim=None, fallback=None
                 ) -> tuple[np.ndarray, dict]:
    """The true trajectory in the estimator's state vector (by state name).

    Parameters
    ----------
    problem : VehicleProblem
    drive : Drive with ``truth`` and ``swarm_truth`` (a simulated drive)
    t_nodes : (K+1,) s, the node times
    sim : models.sim.SimConfig or None, the configuration the drive was simulated from. With it
        the truth is exact: the continuous motion's own derivatives (``v_b, a_b, omega_b,
        alpha_b``), the road's bank and grade and their rates, the body's heave, the bias random
        walk and the Gauss-Markov part of the GPS errors regenerated from the simulator's
        seeded streams.
        Without it: positions, Euler angles, velocity and rate from ``drive.truth`` and their
        derivatives by cubic splines; biases the turn-on biases of ``swarm_truth``; road and GPS
        error states from ``fallback`` or zero.
    fallback : Estimate or None, where states not in the truth come from (a smoother solution)

    Returns
    -------
    x : (K+1, nx) the true states;  source : dict, state group -> where it came from
    """
    sn = problem.model.state_names
    t = np.asarray(t_nodes, float)
    x = np.zeros((t.size, len(sn)))
    source = {}

    def put(group, values):
        for k, name in enumerate(group):
            if name in sn:
                x[:, sn.index(name)] = values[:, k]

    if drive.truth is None or drive.swarm_truth is None:
        raise ValueError("the drive has no truth (truth_states needs a simulated drive)")
    s_ids = list(problem.sensor_ids)
    b0 = np.array([drive.swarm_truth.by_id(i).bias_ms2 for i in s_ids])
    if sim is not None:
        from models.sim import simulate_motion
        from models.sim import gps as gps_sim
        motion = simulate_motion(sim)
        ev = motion.evaluate(t, specific_force=False)
        put(names.POSITION, ev["p_n"])
        put(names.EULER, ev["euler"])
        put(names.VELOCITY, ev["v_b"])
        put(names.ACCELERATION, ev["a_b"])
        put(names.RATE, ev["omega_b"])
        put(names.ANGULAR_ACCELERATION, ev["alpha_b"])
        source["kinematic"] = "simulator motion (exact derivatives)"
        info = motion.info
        rr = -np.arctan(info["superelevation"])
        rp = -np.arctan(info["grade"])
        g = motion.grid_t
        road = np.column_stack([np.interp(t, g, rr), np.interp(t, g, rp),
                                np.interp(t, g, np.gradient(rr, g)),
                                np.interp(t, g, np.gradient(rp, g))])
        put(names.ROAD_STATE, road)
        source["road"] = "simulator road (bank, grade)"
        if "body" in info:              # a recorded track has no suspension of its own
            put(names.HEAVE_STATE, np.interp(t, g, info["body"].heave)[:, None])
            source["heave"] = "simulator body heave"
        else:
            source["heave"] = "zero"
        rng = sim.rngs()
        spec = sim.accel_spec
        n_acc = drive.accel_t.size
        ta = drive.accel_t
        dt = np.diff(ta, prepend=ta[0])
        walk = np.cumsum(rng["noise"].normal(size=(n_acc, len(drive.sensor_ids)))
                         * np.sqrt(dt)[:, None], axis=0) * spec.bias_walk_ms2_rts
        walk -= walk[np.argmin(np.abs(ta))]
        cols = [drive.sensor_ids.index(i) for i in s_ids]
        bias = b0[None, :] + np.column_stack([np.interp(t, ta, walk[:, c]) for c in cols])
        put(names.bias_names(len(s_ids)), bias)
        source["bias"] = "turn-on bias + the simulator's random walk"
        gspec = sim.gps_spec
        if gspec is not None and names.GPS_ERROR_STATE[0] in sn:
            n_gps = int(round(float(motion.info["duration_s"]) * sim.gps_rate_hz))
            tg = np.arange(n_gps) / sim.gps_rate_hz
            gm = gps_sim.gauss_markov(n_gps, 1.0 / sim.gps_rate_hz,
                                      [gspec.gm_h_m, gspec.gm_h_m, gspec.gm_v_m], gspec.tau_s,
                                      rng["gps"])
            put(names.GPS_ERROR_STATE, np.column_stack([np.interp(t, tg, gm[:, i])
                                                        for i in range(3)]))
            source["gps_error"] = "the simulator's Gauss-Markov GPS error"
    else:
        tr = drive.truth
        euler = np.unwrap(tr.euler, axis=0)
        sp = CubicSpline(tr.t, tr.p_n, axis=0)
        se = CubicSpline(tr.t, euler, axis=0)
        e = se(t)
        put(names.POSITION, sp(t))
        put(names.EULER, e)
        mat = frames.mat_nb_np(e[:, 0], e[:, 1], e[:, 2])
        v_n = CubicSpline(tr.t, tr.v_n, axis=0)
        v_b = np.einsum("nji,nj->ni", mat, v_n(t))
        omega = CubicSpline(tr.t, tr.omega_b, axis=0)
        w = omega(t)
        a_b = np.einsum("nji,nj->ni", mat, v_n(t, 1)) - np.cross(w, v_b)
        put(names.VELOCITY, v_b)
        put(names.ACCELERATION, a_b)
        put(names.RATE, w)
        put(names.ANGULAR_ACCELERATION, omega(t, 1))
        source["kinematic"] = "drive.truth (spline derivatives)"
        put(names.bias_names(len(s_ids)), np.repeat(b0[None, :], t.size, axis=0))
        source["bias"] = "turn-on bias (swarm_truth)"
        for group, key in ((names.ROAD_STATE, "road"), (names.HEAVE_STATE, "heave"),
                           (names.GPS_ERROR_STATE, "gps_error")):
            if group[0] not in sn:
                continue
            if fallback is not None:
                est = np.column_stack([np.interp(t, fallback.t, fallback.column(n))
                                       for n in group])
                put(group, est)
                source[key] = f"estimate ({fallback.method})"
            else:
                source[key] = "zero"
    _aiding_truth(problem, drive, t, sim, put, source)
    if problem.vehicle.axis_errors:
        put(names.axis_error_names(len(s_ids)),
            np.repeat(axis_error_truth(problem, drive)[None, :], t.size, axis=0))
        source["axis_errors"] = "swarm_truth against the problem's nominal scales and axes"
    if names.ROAD_MODEL_STATE[0] in sn:
        _road_model_truth(x, sn, t, motion if sim is not None else None, fallback, put, source)
    if "s" in sn:                     # arclength: s' = vx from the first node
        vx = x[:, sn.index("vx")]
        x[:, sn.index("s")] = np.concatenate([[0.0], np.cumsum(0.5 * (vx[1:] + vx[:-1])
                                                               * np.diff(t))])
    return x, source


def axis_error_truth(problem, drive: Drive) -> np.ndarray:
    """The true axis-error states (3S,) of a simulated drive: each sensor's scale error
    ``s_true / s - 1`` against the problem's scale, then its axis' departures along the
    problem's tangents (:meth:`mhe.problem.VehicleProblem.tangents`), rad."""
    true = [drive.swarm_truth.by_id(i) for i in problem.sensor_ids]
    t_a, t_b = problem.tangents()
    d_axis = np.array([c.axis for c in true]) - problem.axes
    return np.concatenate([np.array([c.scale for c in true]) / problem.scales - 1,
                           np.sum(d_axis * t_a, axis=1), np.sum(d_axis * t_b, axis=1)])


def _aiding_truth(problem, drive: Drive, t: np.ndarray, sim, put, source: dict) -> None:
    """The true aiding states: each gyro's turn-on bias from ``swarm_truth`` (plus the
    simulator's bias random walk, regenerated from its seeded stream, with ``sim``) and the
    odometer's scale."""
    if problem.gyro is not None:
        ids = list(problem.gyro.ids)
        b0 = np.array([drive.swarm_truth.by_id(i).bias_ms2 for i in ids])
        bias = np.repeat(b0[None, :], t.size, axis=0)
        source["gyro_bias"] = "turn-on bias (swarm_truth)"
        if sim is not None and sim.gyro is not None:
            tg = drive.gyro.t
            dt = np.diff(tg, prepend=tg[0])
            walk = np.cumsum(sim.rngs()["gyro_noise"].normal(size=(tg.size,
                                                                   len(drive.gyro.sensor_ids)))
                             * np.sqrt(dt)[:, None], axis=0) * sim.gyro_spec.bias_walk_rads_rts
            walk -= walk[np.argmin(np.abs(tg))]
            cols = [drive.gyro.sensor_ids.index(i) for i in ids]
            bias = bias + np.column_stack([np.interp(t, tg, walk[:, c]) for c in cols])
            source["gyro_bias"] = "turn-on bias + the simulator's random walk"
        put(names.gyro_bias_names(len(ids)), bias)
    if problem.odometer is not None:
        odo = drive.swarm_truth.odometry
        scale = float(odo["scale"]) if odo and "scale" in odo else 1.0
        put(names.ODOMETER_STATE, np.full((t.size, 1), scale))
        source["odometer"] = "swarm_truth" if odo else "nominal (1)"


def process_noise(model, bundle, x: np.ndarray, block: int = 2000) -> np.ndarray:
    """The held process noise (K, nw) that best explains each defect of a trajectory ``x``
    (K+1, nx): one Gauss-Newton step ``ws = G^+ (x_{k+1} - f(x_k, 0))`` per stage (the truth
    does not follow the model exactly, so a defect remains)."""
    k_total = bundle.n_stages
    ws = np.zeros((k_total, model.nw))
    for k in range(0, k_total, block):
        nb = min(block, k_total - k)
        lin = model.all(bundle, x[k:k + nb], ws[k:k + nb], k, nb)
        defect = x[k + 1:k + nb + 1] - lin.xn
        ws[k:k + nb] = np.einsum("kij,kj->ki", np.linalg.pinv(lin.fw), defect)
    return ws


def _solve_right(a, p):
    """``a P^-1`` for a symmetric positive (semi-)definite ``P``."""
    try:
        return cho_solve(cho_factor(p), a.T).T
    except np.linalg.LinAlgError:
        return a @ np.linalg.pinv(p)


def _sqrt_psd(s):
    """A square root ``L`` (``L L' = S``) of a symmetric positive semi-definite matrix."""
    s = 0.5 * (s + s.T)
    try:
        return np.linalg.cholesky(s + JITTER * np.trace(s) * np.eye(s.shape[0]))
    except np.linalg.LinAlgError:
        val, vec = np.linalg.eigh(s)
        return vec * np.sqrt(np.clip(val, 0.0, None))


def posterior_bound(model, bundle, x_true: np.ndarray, p0: np.ndarray,
                    ws_true: np.ndarray | None = None, step: int | None = None,
                    n_samples: int = 0, seed: int = 0, sample_states=names.POSITION + names.EULER,
                    state_names: tuple | None = None, progress=None,
                    n_stages: int | None = None) -> Bound:
    """The posterior Cramer-Rao bound about a true trajectory (module docstring).

    Parameters
    ----------
    model : mhe.kalman.StageModel, the compiled stage model (:func:`mhe.ekf.stage_model`)
    bundle : Bundle, the drive's stage data (its Huber threshold is switched off here)
    x_true : (K+1, nx) the true states (:func:`truth_states`)
    p0 : (nx, nx) the prior covariance of the first node (:func:`mhe.initialise.initialise`)
    ws_true : (K, nw) or None, the noise to linearise at (default zero; see
        :func:`process_noise`)
    step : int or None, nodes between anchors (default: :data:`SAMPLE_STEP_S` of nodes; 1
        gives every node)
    n_samples : int, posterior error samples to draw (0: none)
    seed : int, of the sampling
    sample_states : tuple of str, the states whose samples are kept
    state_names : tuple of str or None, the model's state names (needed for ``n_samples``)
    progress : callable(done, total) or None
    n_stages : int or None, the data of the first ``n_stages`` stages only (default all): the
        bound given the drive up to node ``n_stages`` (``x_true`` still covers every node)

    Returns
    -------
    Bound
    """
    k_total = bundle.n_stages
    nx, nw = model.nx, model.nw
    x_true = np.asarray(x_true, float)
    if x_true.shape != (k_total + 1, nx):
        raise ValueError(f"x_true must be ({k_total + 1}, {nx}), got {x_true.shape}")
    p0 = np.asarray(p0, float)
    if p0.shape != (nx, nx):
        raise ValueError(f"p0 must be ({nx}, {nx}), got {p0.shape}")
    ws = np.zeros((k_total, nw)) if ws_true is None else np.asarray(ws_true, float)
    if step is None:
        step = max(1, int(round(SAMPLE_STEP_S / float(np.median(bundle.dt)))))
    if step < 1:
        raise ValueError(f"step must be at least 1, got {step}")
    if n_samples and state_names is None:
        raise ValueError("state_names is needed to keep samples")
    stop = k_total if n_stages is None else int(n_stages)
    if not 1 <= stop <= k_total:
        raise ValueError(f"n_stages must be in 1 .. {k_total}, got {n_stages}")
    # one BLAS thread: the matrices are small, and spinning pools make each op far slower
    with threadpool_limits(limits=1):
        return _pass(model, bundle, x_true, p0, ws, step, n_samples, seed, sample_states,
                     state_names, progress, stop)


def _linearise(model, bundle, x, ws, k, block):
    """The linearisation of stages ``k .. k+n-1`` (``n = min(block, K - k)``) and the offset of
    stage ``k`` in it: the last, shorter block is taken as the record's last ``block`` stages
    so that one mapped function serves the whole record (building a map costs a second)."""
    k_total = bundle.n_stages
    if k_total <= block:
        return model.all(bundle, x[:k_total], ws[:k_total], 0, k_total), k
    k0 = min(k, k_total - block)
    return model.all(bundle, x[k0:k0 + block], ws[k0:k0 + block], k0, block), k - k0


def _pass(model, bundle, x_true, p0, ws, step, n_samples, seed, sample_states, state_names,
          progress, k_total) -> Bound:
    nx, nw = model.nx, model.nw
    gauss = replace(bundle, huber_k=NO_HUBER)
    anchors = list(range(0, k_total, step)) + [k_total]
    next_anchor = 1
    p0 = 0.5 * (p0 + p0.T)
    px = np.hstack([p0, p0])            # [P | X]: Cov(x_k), Cov(x_k, x_a)
    q = p0.copy()                       # Cov(x_a)
    cond_a, cond_s = [], []
    block = LIN_BLOCK
    every = max(1, k_total // 50)
    k = 0
    while k < k_total:
        lin, off = _linearise(model, gauss, x_true, ws, k, block)
        n_here = min(lin.fx.shape[0] - off, k_total - k)
        sl = slice(off, off + n_here)
        fw_b = np.ascontiguousarray(lin.fw[sl])
        fx_b, jx_b = np.ascontiguousarray(lin.fx[sl]), np.ascontiguousarray(lin.jx[sl])
        gg = np.matmul(fw_b, fw_b.transpose(0, 2, 1))      # G G' (BLAS wants C order)
        for i in range(n_here):
            j = off + i
            rows = lin.active[j]
            fx = fx_b[i]
            if rows.any() and lin.noise_rows[j]:
                # measurements that depend on the held noise: update z = [x_k; ws_k]
                jac = np.hstack([lin.jx[j][rows], lin.jw[j][rows]])
                pz = np.zeros((nx + nw, 2 * nx + nw))
                pz[:nx, :nx] = px[:, :nx]
                pz[nx:, nx:nx + nw] = np.eye(nw)
                pz[:nx, nx + nw:] = px[:, nx:]               # [P_z | X_z]
                hp = jac @ pz
                s = hp[:, :nx + nw] @ jac.T
                s.flat[::s.shape[0] + 1] += 1.0 / lin.ew[j][rows]
                _, sol, info = lapack.dposv(s, hp)
                if info != 0:
                    sol = np.linalg.lstsq(s, hp, rcond=None)[0]
                q = q - hp[:, nx + nw:].T @ sol[:, nx + nw:]
                pz = pz - hp[:, :nx + nw].T @ sol
                phi = np.hstack([fx, lin.fw[j]])
                fp = phi @ pz
                px = np.hstack([fp[:, :nx + nw] @ phi.T, fp[:, nx + nw:]])
            else:
                if rows.any():
                    jx = jx_b[i][rows]
                    hp = jx @ px                            # J [P | X]
                    s = hp[:, :nx] @ jx.T
                    s.flat[::s.shape[0] + 1] += 1.0 / lin.ew[j][rows]
                    _, sol, info = lapack.dposv(s, hp)      # S^-1 J [P | X]
                    if info != 0:
                        sol = np.linalg.lstsq(s, hp, rcond=None)[0]
                    q = q - hp[:, nx:].T @ sol[:, nx:]
                    px = px - hp[:, :nx].T @ sol            # [P - P J' S^-1 J P | ...]
                fp = fx @ px                                # [F P | F X]
                px = np.hstack([fp[:, :nx] @ fx.T + gg[i], fp[:, nx:]])
            px[:, :nx] = 0.5 * (px[:, :nx] + px[:, :nx].T)
            kk = k + i
            if kk + 1 == anchors[next_anchor]:
                p, xc = px[:, :nx], px[:, nx:]
                a = _solve_right(xc.T, p)                   # A = X' P^-1
                sig = q - a @ xc
                cond_a.append(a)
                cond_s.append(0.5 * (sig + sig.T))
                q = p.copy()
                px = np.hstack([p, p])
                next_anchor += 1
            if progress is not None and (kk % every == 0 or kk == k_total - 1):
                progress(kk + 1, k_total)
        k += n_here
    p = px[:, :nx]
    # backward: smoothed covariances at the anchors, and samples
    m = len(anchors)
    var = np.empty((m, nx))
    ps = p
    var[-1] = np.diag(ps)
    keep = [state_names.index(n) for n in sample_states] if n_samples else []
    samples = None
    if n_samples:
        rng = np.random.default_rng(seed)
        draw = _sqrt_psd(ps) @ rng.normal(size=(nx, n_samples))
        samples = {n: np.empty((n_samples, m)) for n in sample_states}
        for n, i in zip(sample_states, keep):
            samples[n][:, -1] = draw[i]
    for i in range(m - 2, -1, -1):
        a, sig = cond_a[i], cond_s[i]
        ps = a @ ps @ a.T + sig
        ps = 0.5 * (ps + ps.T)
        var[i] = np.diag(ps)
        if n_samples:
            draw = a @ draw + _sqrt_psd(sig) @ rng.normal(size=(nx, n_samples))
            for n, ii in zip(sample_states, keep):
                samples[n][:, i] = draw[ii]
    nodes = np.array(anchors)
    return Bound(bundle.t_nodes[nodes].copy(), nodes, var,
                 tuple(state_names) if state_names is not None else (), samples)


def outage_figures(bound: Bound, outage: tuple[float, float]) -> dict:
    """The bound of the Table I figures during an outage ``(start_s, length_s)``.

    Returns
    -------
    dict
        Per quantity (``planimetric_m, altimetric_m, roll_deg, pitch_deg, yaw_deg``):
        ``max_sigma`` (the largest marginal sigma, for planimetric ``sqrt(var_e + var_n)``) and,
        where the bound has samples, ``expected_max`` and ``std_max`` (mean and standard
        deviation over posterior samples of the maximum error during the outage: what an
        efficient estimator's Table I row would read).
    """
    start, length = outage
    sel = (bound.t >= start) & (bound.t <= start + length)
    if not sel.any():
        raise ValueError(f"no anchor node inside the outage {start:g}+{length:g} s")
    out = {}
    sig = {"planimetric_m": bound.planimetric_sigma(), "altimetric_m": bound.sigma("u"),
           "roll_deg": np.degrees(bound.sigma("roll")),
           "pitch_deg": np.degrees(bound.sigma("pitch")),
           "yaw_deg": np.degrees(bound.sigma("yaw"))}
    err = None
    if bound.samples:
        s = bound.samples
        err = {"planimetric_m": np.hypot(s["e"], s["n"]), "altimetric_m": np.abs(s["u"]),
               "roll_deg": np.degrees(np.abs(s["roll"])),
               "pitch_deg": np.degrees(np.abs(s["pitch"])),
               "yaw_deg": np.degrees(np.abs(s["yaw"]))}
    for q, v in sig.items():
        row = {"max_sigma": float(v[sel].max())}
        if err is not None:
            mx = err[q][:, sel].max(axis=1)
            row["expected_max"] = float(mx.mean())
            row["std_max"] = float(mx.std(ddof=1)) if mx.size > 1 else 0.0
        out[q] = row
    return out


def drive_bound(problem, drive: Drive, outages=(), sim=None, fallback=None,
                n_samples: int = 200, seed: int = 0, step: int | None = None,
                noise_at_truth: bool = False, progress=None) -> tuple[Bound, dict]:
    """The bound of a simulated drive through its outages: set-up, truth, pass.

    Parameters
    ----------
    problem : VehicleProblem;  drive : Drive (simulated);  outages : ``(start_s, length_s)``
    sim, fallback : see :func:`truth_states`
    n_samples, seed, step : see :func:`posterior_bound`
    noise_at_truth : bool, linearise at the noise that explains the truth's defects
        (:func:`process_noise`) instead of zero

    Returns
    -------
    (Bound, info) : ``info`` has ``source`` (where each state group came from) and, per outage,
    :func:`outage_figures`
    """
    from mhe.ekf import stage_model
    from mhe.initialise import initialise
    from mhe.reconstruct import check_outages, outage_mask
    check_outages(drive, outages)
    keep = outage_mask(drive.gps.t, outages)
    bundle = problem.bundle(drive, keep)
    _, p0 = initialise(problem, drive, float(bundle.t_nodes[0]), keep)
    x, source = truth_states(problem, drive, bundle.t_nodes, sim=sim, fallback=fallback)
    model = stage_model(problem)
    ws = process_noise(model, bundle, x) if noise_at_truth else None
    bound = posterior_bound(model, bundle, x, p0, ws, step=step, n_samples=n_samples, seed=seed,
                            state_names=problem.model.state_names, progress=progress)
    info = {"source": source, "outages": [outage_figures(bound, o) for o in outages]}
    return bound, info


def causal_bound(problem, drive: Drive, outages=(), sim=None, fallback=None,
                 n_samples: int = 200, seed: int = 0) -> tuple[Bound, dict]:
    """The filtering bound of a simulated drive: the Kalman forward pass about the truth.

    What the posterior bound is to the smoother, the forward pass's covariances at the truth
    (the same linearised model and data, Huber off) are to any causal estimator (the EKF, the
    MHE's filtered estimate): node ``k`` given the stages up to ``k`` only.

    Its floor under the Table I figure, the mean max planimetric error in an outage, comes from
    the posterior of the whole outage given the data up to the outage's end (the posterior pass
    stopped there, ``n_samples`` draws). Every causal estimate in the outage is a function of
    those data, and the max of the horizontal error norms is symmetric and quasi-convex in the
    joint error, so by Anderson's lemma no such estimate's mean max error lies below the
    posterior draws' (in the linearised, Gaussian problem).

    The same pass, started from the estimators' own initial prior (``x0`` of
    :func:`mhe.initialise.initialise`), is the Kalman filter linearised about the truth: the
    best causal estimate of the linearised problem, which is what the EKF would give with a
    perfect linearisation and the most any re-linearising filter (the MHE) can gain over it.

    Returns
    -------
    (Bound, info) : the filtering bound at every node (no samples); ``info["outages"]`` has,
    per outage, :func:`outage_figures` and for the planimetric error ``expected_max_lower``
    (m, the floor above; ``sqrt(2 / pi) * max_sigma``, the floor from the marginals alone, when
    ``n_samples`` is 0) and ``marginal_floor`` (m, that ``sqrt(2 / pi) * max_sigma``);
    ``info["filtered"]`` is the filter about the truth (an ``Estimate``, method ``"ekf"``)
    """
    from mhe.ekf import stage_model
    from mhe.initialise import initialise
    from mhe.kalman import forward_backward
    from mhe.reconstruct import check_outages, outage_mask
    from mhe.result import Estimate
    check_outages(drive, outages)
    keep = outage_mask(drive.gps.t, outages)
    bundle = replace(problem.bundle(drive, keep), huber_k=NO_HUBER)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]), keep)
    x, source = truth_states(problem, drive, bundle.t_nodes, sim=sim, fallback=fallback)
    model = stage_model(problem)
    res = forward_backward(model, bundle, x0, p0, x, np.zeros((bundle.n_stages, model.nw)),
                           smooth=False)
    nodes = np.arange(bundle.n_stages + 1)
    bound = Bound(bundle.t_nodes.copy(), nodes, res.var_filt, problem.model.state_names)
    filtered = Estimate("ekf", bundle.t_nodes.copy(), res.x_filt, res.var_filt,
                        np.full(nodes.size, "ok", dtype=object), problem.model.state_names,
                        info={"linearised_at": "truth"})
    figures = []
    for o in outages:
        f = outage_figures(bound, o)
        plan = f["planimetric_m"]
        plan["marginal_floor"] = float(np.sqrt(2 / np.pi) * plan["max_sigma"])
        plan["expected_max_lower"] = plan["marginal_floor"]
        if n_samples:
            end = int(np.searchsorted(bundle.t_nodes, o[0] + o[1], side="right")) - 1
            upto = posterior_bound(model, bundle, x, p0, n_stages=max(end, 1),
                                   n_samples=n_samples, seed=seed,
                                   state_names=problem.model.state_names)
            plan["expected_max_lower"] = outage_figures(upto, o)["planimetric_m"][
                "expected_max"]
        figures.append(f)
    return bound, {"source": source, "outages": figures, "filtered": filtered}
