"""Reconstruction of a drive: set-up, outages, and the three methods (MHE, smoother, EKF+RTS).

``reconstruct(drive, swarm, method, outages)`` returns a :class:`Reconstruction` with the
filtered (MHE or EKF) and, where asked, smoothed (full-horizon NLP or RTS) estimates, and the
trajectories a user gets: each row from the best estimate that holds there, down the fallback
chain of the method (:data:`CHAINS`, :mod:`mhe.fallback`) to GNSS alone. By default the
accelerometer samples are averaged to nodes at 20 Hz (:attr:`mhe.problem.ProblemConfig.
accel_average_hz`, :func:`mhe.problem.node_grid`); the MHE's window
NLP is solved by IPOPT or Gauss-Newton (:class:`mhe.filter.FilterConfig`), the full-horizon NLP
by Gauss-Newton with Kalman-pass linear solves (:mod:`mhe.smoother`).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np

from models.records import Drive, Swarm, Trajectory
from mhe.fallback import Stage, compose
from mhe.filter import FilterConfig, SlidingWindow, SpecOnly
from mhe.gps_interpolation import GAP_S, GNSS_Q, calibrate_q, gnss_spline
from mhe.initialise import InitialisationConfig, aiding_prior, initialise
from mhe.problem import ProblemConfig, VehicleProblem, vehicle_problem
from mhe.result import Estimate, to_trajectory
from mhe.stages import Bundle, stage_index
from mhe.ekf import stage_model
from mhe.window import WindowSolver, build_window

log = logging.getLogger(__name__)

METHODS = ("mhe", "smoother", "ekf")
# per method, the stages of its output and of its filtered output, in order of preference
# (the first gives the rows whose status is "ok"; GNSS alone closes every chain)
CHAINS = {"smoother": (("smoother", "rts", "mhe"), ("mhe", "ekf")),
          "mhe": (("mhe", "ekf"), ("mhe", "ekf")),
          "ekf": (("rts", "ekf"), ("ekf",))}
MAX_CALIBRATION_GAP_S = 30.0   # s, longest gap the GNSS spline's intensity is calibrated for
_WINDOWS: dict = {}


def window_solver(problem: VehicleProblem, n_stages: int | None = None,
                  max_iter=None) -> WindowSolver:
    """The built window of a problem (cached by structure: built once per process)."""
    n = problem.config.window_stages if n_stages is None else n_stages
    key = (problem.key, n, problem.config.max_iter if max_iter is None else max_iter)
    if key not in _WINDOWS:
        tic = time.perf_counter()
        _WINDOWS[key] = build_window(problem.spec(n, max_iter=max_iter))
        log.info("built the %d-stage window in %.2f s", n, time.perf_counter() - tic)
    return _WINDOWS[key]


def outage_mask(t: np.ndarray, outages) -> np.ndarray:
    """``True`` for the fixes kept: outside every ``(start_s, length_s)`` window."""
    keep = np.ones(t.size, bool)
    for start, length in outages:
        keep &= ~((t >= start) & (t < start + length))
    return keep


def check_outages(drive: Drive, outages) -> None:
    """ValueError for an outage that is not inside the drive."""
    t0, t1 = float(drive.accel_t[0]), float(drive.accel_t[-1])
    for start, length in outages:
        if length <= 0:
            raise ValueError(f"outage {start}:{length}: the length must be positive")
        if start < t0 or start + length > t1:
            raise ValueError(f"outage {start}:{length} s is not inside the drive "
                             f"({t0:.1f} .. {t1:.1f} s)")


@dataclass
class Reconstruction:
    """What a reconstruction produced.

    Attributes
    ----------
    method : str;  filtered : Estimate (MHE or EKF) or None (a smoother asked without it)
    smoothed : Estimate or None
    problem : VehicleProblem;  bundle : Bundle;  gps_keep : (M,) bool, fixes used
    timing : dict, seconds per phase
    output : Trajectory, the method's rows down its fallback chain (statuses
        :data:`mhe.fallback.STATUSES`), finite everywhere
    filtered_output : Trajectory or None, the same for the filter (MHE or EKF)
    fallback : dict, ``{"output": ..., "filtered_output": ...}``: per stage what
        :func:`mhe.fallback.compose` reports, and ``gnss_q`` (m^2/s^3), the GNSS spline's
        intensity
    """

    method: str
    filtered: Estimate
    smoothed: Estimate | None
    problem: VehicleProblem
    bundle: Bundle
    gps_keep: np.ndarray
    timing: dict = field(default_factory=dict)
    output: Trajectory | None = None
    filtered_output: Trajectory | None = None
    fallback: dict = field(default_factory=dict)

    @property
    def best(self) -> Estimate:
        """The smoothed estimate where there is one, else the filtered."""
        return self.smoothed if self.smoothed is not None else self.filtered


REINIT_NIS = 100.0      # a fix this many squared sigmas from a failed window's prior: track lost
REINIT_YAW_SIGMA_RAD = 0.1   # ... or a prior this unsure of the heading (inflated by failures)
REINIT_FIX_STRIDE = 2        # every other fix of a window checks whether it lost the track


def gps_reinitialiser(problem: VehicleProblem, drive: Drive, bundle: Bundle, keep: np.ndarray,
                      init: InitialisationConfig):
    """The sliding window's ``reinitialise`` callback: for a failed window whose prior has
    lost the track (the first GPS fix in it contradicts the prior's antenna position by a
    normalised innovation above :data:`REINIT_NIS`, or the prior's heading sigma, inflated by
    failed windows, is above :data:`REINIT_YAW_SIGMA_RAD` while the fixes there know it
    better), a fresh prior from those fixes (:func:`mhe.initialise.initialise`) with the biases
    and GPS-error states kept from the old one; the same for a window that converged but misses
    its own fixes by a median normalised squared residual above it (a wrong local minimum
    whose Huber loss set the GPS aside); None otherwise (no fix there, or a prior that agrees
    with them)."""
    t_fix, p_fix = drive.gps.t[keep], drive.gps.p_n[keep]
    sig_h, sig_v = drive.gps.sigma_h[keep], drive.gps.sigma_v[keep]
    names = problem.model.state_names
    ipos = problem.model.index("e", "n", "u")
    iyaw = problem.model.index("yaw")[0]
    antenna = np.asarray(drive.antenna_b, float)
    aiding = set(aiding_prior(problem)[0])
    kept = [i for i, k in enumerate(names) if k[0] == "b" and k[1:].isdigit()
            or k.startswith("gps_") or i in aiding]

    def lost(k0, x_nodes) -> bool:
        """The window's solution misses its own fixes (median of their normalised squared
        residuals above REINIT_NIS): a wrong local minimum whose Huber loss set the GPS
        aside."""
        t0, t1 = bundle.t_nodes[k0], bundle.t_nodes[min(k0 + len(x_nodes) - 1,
                                                        bundle.t_nodes.size - 1)]
        sel = np.flatnonzero((t_fix >= t0) & (t_fix <= t1))[::REINIT_FIX_STRIDE]
        if sel.size == 0:
            return False
        k = np.clip(stage_index(bundle.t_nodes, t_fix[sel]) - k0, 0, len(x_nodes) - 1)
        ant = problem.antenna_at(x_nodes[k], t_fix[sel] - bundle.t_nodes[k0 + k], antenna)
        r = (p_fix[sel] - ant) / np.column_stack([sig_h[sel], sig_h[sel], sig_v[sel]])
        return float(np.median(np.sum(r ** 2, axis=1))) > REINIT_NIS

    def reinitialise(k0, m, p, x_nodes=None):
        t = float(bundle.t_nodes[k0])
        j = int(np.searchsorted(t_fix, t - 1e-9))
        if j >= t_fix.size or t_fix[j] > t + init.fit_s:
            return None
        if x_nodes is not None:
            return fresh(t, m, p) if lost(k0, x_nodes) else None
        d = p_fix[j] - problem.antenna_at(m[None, :], [t_fix[j] - t], antenna)[0]
        # the antenna's position from the prior, against the fix (its sigma: the position's,
        # roughly)
        s = p[np.ix_(ipos, ipos)] + np.diag([sig_h[j], sig_h[j], sig_v[j]]) ** 2
        contradicted = float(d @ np.linalg.solve(s, d)) > REINIT_NIS
        if not contradicted and p[iyaw, iyaw] < REINIT_YAW_SIGMA_RAD ** 2:
            return None
        x1, p1 = fresh(t, m, p)
        if not contradicted and p1[iyaw, iyaw] >= p[iyaw, iyaw]:
            return None             # the fixes know the heading no better (a standstill)
        return x1, p1

    def fresh(t, m, p):
        x1, p1 = initialise(problem, drive, t, keep, init)
        x1[kept] = m[kept]
        p1[np.ix_(kept, kept)] = p[np.ix_(kept, kept)]
        return x1, p1

    return reinitialise


GIVE_UP = (4, 1.0)      # a start is set aside when its 4th step is still > 1 sigma
RESUME_MAX_ITER = 60    # iterations of the start resumed, for iterations that converge
                        # linearly (steps x0.6-0.9 an iteration; the accelerometers' axis
                        # errors on the shared segment: 0.11-0.17 sigma after 24)


def smooth_from(problem: VehicleProblem, bundle: Bundle, x0, p0, starts, progress=None
                ) -> Estimate:
    """The full-horizon smoother from the first of ``starts`` it converges from quickly, else
    from the most advanced of them, iterated on to the limit.

    A filter pass that went astray (windows recovered by prediction through a long outage, a
    yaw flipped where the estimated speed crossed zero) can be a start the Gauss-Newton
    iteration does not leave, or leaves slowly; another, independent pass is then tried. Each
    start is set aside after :data:`GIVE_UP` (iterations, step in sigmas): from a usable start
    the step is below 0.3 sigma by the third iteration (Table I runs: steps of 400-1500,
    1-100, under 0.3, converged). Where no start converged that quickly, the iteration goes on
    from where the one with the smallest last step stopped, up to
    :data:`RESUME_MAX_ITER` more iterations (a one-IMU drive through a 120-s
    outage: the MHE's start at 1.5 sigma after 4 iterations, converging slowly along the
    weakly seen yaw, where the RTS start still moved by hundreds of sigmas after 12).

    Parameters
    ----------
    starts : sequence of ``(name, callable() -> Estimate)``, tried in order (each made only
        when needed)

    Returns
    -------
    Estimate
        The first converged solve, else the resumed one (its status says whether it
        converged); ``info["start"]`` names the start (``"... resumed"`` where it was iterated
        on), ``info["failed_starts"]`` lists the others' status, ``info["steps"]`` all the
        steps from that start.
    """
    from mhe.smoother import smooth_full
    failed, set_aside = [], []
    for name, make in starts:
        est = smooth_full(problem, bundle, x0, p0, make(), progress=progress, give_up=GIVE_UP)
        est.info["start"] = name
        est.info["failed_starts"] = list(failed)
        if est.info["status"] == "ok":
            return est
        log.warning("the smoother from the %s pass did not converge quickly (%s)", name,
                    est.info["status"])
        failed.append((name, est.info["status"]))
        set_aside.append((name, est))
    if not set_aside:
        raise ValueError("no start for the smoother")

    def last_step(item):
        steps = item[1].info.get("steps") or [np.inf]
        return steps[-1] if np.isfinite(steps[-1]) else np.inf

    name, best = min(set_aside, key=last_step)
    resume = best.info.get("last_iterate")
    for _, e in set_aside:      # the iterates are for resuming here, not for the caller
        e.info.pop("last_iterate", None)
    if resume is None:
        return best
    x, ws = resume
    log.info("iterating on from the %s pass (step %.3g)", name, last_step((name, best)))
    start = replace(best, x=x)
    est = smooth_full(problem, bundle, x0, p0, start, progress=progress, ws0=ws,
                      max_iter=RESUME_MAX_ITER)
    est.info.pop("last_iterate", None)
    est.info["start"] = f"{name} resumed"
    est.info["failed_starts"] = [f for f in failed if f[0] != name]
    est.info["steps"] = list(best.info["steps"]) + list(est.info["steps"])
    est.info["iterations"] = len(est.info["steps"])
    if est.info["status"] != "ok":
        est.info["status"] = (f"not converged: step {est.info['steps'][-1]:.3g} after "
                              f"{est.info['iterations']} iterations")
        est.status[:] = est.info["status"]
    return est


def reconstruct(drive: Drive, swarm: Swarm, method: str = "mhe", outages=(),
                config: ProblemConfig = ProblemConfig(),
                init: InitialisationConfig = InitialisationConfig(),
                filter_config: FilterConfig | None = None, progress=None,
                filtered: bool = True) -> Reconstruction:
    """Reconstruct a drive.

    Parameters
    ----------
    drive : Drive, with GPS;  swarm : Swarm (rejected sensors are left out)
    method : {"mhe", "smoother", "ekf"}
        ``mhe``: the sliding-window MHE; ``smoother``: the full-horizon NLP from the EKF+RTS
        pass (one Kalman pass), or from the MHE's where it does not converge quickly from that
        (with the lateral yaw prior, then from the kinematic model's smoother: the same
        states), else from the most advanced of them without the early give-up
        (:func:`smooth_from`); ``ekf``: the EKF with its RTS smoother.
    outages : sequence of ``(start_s, length_s)``, GPS fixes hidden there
    filter_config : FilterConfig or None, the MHE's driver (default: the problem's shift); its
        arrival update is always ``config.arrival``'s
    progress : callable(phase: str, done: int, total: int) or None
    filtered : bool, with ``smoother``: also the filtered estimate (the MHE) and its output;
        without it the MHE runs only where the smoother needs it as a start, and
        ``filtered`` / ``filtered_output`` are None where it did not

    Returns
    -------
    Reconstruction
        The estimates, and ``output`` / ``filtered_output`` down the method's fallback chains
        (the EKF+RTS pass is run where a chain needs it).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    check_outages(drive, outages)
    keep = outage_mask(drive.gps.t, outages)
    problem = vehicle_problem(drive, swarm, config, keep)
    bundle = problem.bundle(drive, keep)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]), keep, init)
    timing = {}
    names = problem.model.state_names

    def phase(name):
        return None if progress is None else (lambda d, t: progress(name, d, t))

    from mhe.ekf import ekf_rts
    passes = {}

    def ekf_pass() -> tuple[Estimate, Estimate]:
        """The EKF and its RTS pass, run once and only where needed."""
        if "ekf" not in passes:
            tic = time.perf_counter()
            passes["ekf"], passes["rts"] = ekf_rts(problem, bundle, x0, p0,
                                                   progress=phase("ekf"))
            timing["ekf_s"] = time.perf_counter() - tic
        return passes["ekf"], passes["rts"]

    def mhe_pass() -> Estimate:
        """The sliding-window MHE, run once and only where needed."""
        if "mhe" not in passes:
            fc = replace(filter_config or FilterConfig(shift=problem.config.shift),
                         arrival=problem.config.arrival)     # the problem's
            n = min(problem.config.window_stages, bundle.n_stages)   # a record shorter than
            if n < problem.config.window_stages:                     # a window is one window
                log.info("the record has %d stages: one MHE window of them", n)
                fc = replace(fc, shift=min(fc.shift, n))
            win = window_solver(problem, n) if fc.solver == "ipopt" else SpecOnly(problem.spec(n))
            tic = time.perf_counter()
            est = SlidingWindow(win, fc, stage_model(problem)).run(
                bundle, x0, p0, progress=phase("mhe"),
                reinitialise=gps_reinitialiser(problem, drive, bundle, keep, init))
            est.state_names = names
            passes["mhe"] = est
            timing["mhe_s"] = time.perf_counter() - tic
        return passes["mhe"]

    def kinematic_pass() -> Estimate:
        """The kinematic model's smoother: the lateral prior's states are its states, so where
        neither of its own passes is a start it converges from, this one is tried."""
        kp = vehicle_problem(drive, swarm, replace(problem.config, vehicle_model="kinematic"))
        kb = kp.bundle(drive, keep)
        kx0, kp0 = initialise(kp, drive, float(kb.t_nodes[0]), keep, init)
        return smooth_from(kp, kb, kx0, kp0, [("ekf+rts", lambda: ekf_rts(kp, kb, kx0, kp0)[1])])

    filt = smooth = None
    if method == "ekf":
        filt, smooth = ekf_pass()
    elif method == "mhe":
        filt = mhe_pass()
    else:
        tic = time.perf_counter()
        # the RTS pass first (the cheap one), the MHE's where it is slow to converge from it
        # (then, for the lateral yaw prior, the kinematic model's smoother), and the most
        # advanced of them iterated on where none is quick
        starts = [("ekf+rts", lambda: ekf_pass()[1]), ("mhe", mhe_pass)]
        if problem.config.vehicle_model == "lateral":
            starts.append(("kinematic smoother", kinematic_pass))
        smooth = smooth_from(problem, bundle, x0, p0, starts, progress=phase("smoother"))
        timing["smoother_s"] = (time.perf_counter() - tic - timing.get("ekf_s", 0.0)
                                - timing.get("mhe_s", 0.0))
        filt = mhe_pass() if filtered else passes.get("mhe")
    rec = Reconstruction(method, filt, smooth, problem, bundle, keep, timing)
    tic = time.perf_counter()
    before = timing.get("ekf_s", 0.0) + timing.get("mhe_s", 0.0)
    estimates = {"smoother": lambda: smooth, "mhe": mhe_pass,
                 "ekf": lambda: ekf_pass()[0], "rts": lambda: ekf_pass()[1]}
    chains = CHAINS[method] if filt is not None else CHAINS[method][:1]
    rec.output, rec.filtered_output, rec.fallback = with_fallbacks(
        drive, bundle, keep, chains, estimates)
    timing["fallback_s"] = (time.perf_counter() - tic
                            - (timing.get("ekf_s", 0.0) + timing.get("mhe_s", 0.0) - before))
    return rec


def gps_used_nodes(t_nodes: np.ndarray, t_fix: np.ndarray) -> np.ndarray:
    """(K+1,) bool: nodes whose stage holds a used fix (``trajectory.csv``'s ``gps_used``)."""
    used = np.zeros(t_nodes.size, bool)
    k = stage_index(t_nodes, t_fix)
    used[k[k >= 0]] = True
    return used


def with_fallbacks(drive: Drive, bundle: Bundle, keep: np.ndarray, chains, estimates: dict
                   ) -> tuple[Trajectory, Trajectory, dict]:
    """The output and filtered output of a method down its chains (:func:`mhe.fallback.compose`).

    Parameters
    ----------
    chains : (output stages, filtered stages), names of ``estimates`` (without the second, the
        filtered output is None)
    estimates : dict of name -> callable() -> Estimate, each called only when needed

    Returns
    -------
    (output, filtered_output, info)
    """
    fixes = drive.gps.slice(keep)
    t = bundle.t_nodes
    used = gps_used_nodes(t, fixes.t)
    gaps = np.diff(np.concatenate([[t[0]], fixes.t, [t[-1]]]))
    longest = float(np.max(gaps)) if gaps.size else 0.0
    q, windows = (calibrate_q(fixes, min(longest, MAX_CALIBRATION_GAP_S))
                  if longest >= GAP_S else (GNSS_Q, 0))
    gnss = gnss_spline(fixes, t, q)

    def stage(name):
        def make():
            est = estimates[name]()
            return to_trajectory(est, used), est.converged
        return Stage(name, make)

    info = {"gnss_q": q, "gnss_q_windows": windows}
    out = [None, None]
    for i, (key, chain) in enumerate(zip(("output", "filtered_output"), chains)):
        out[i], info[key] = compose([stage(n) for n in chain], gnss, drive.antenna_b, fixes.t,
                                    used)
    return out[0], out[1], info
