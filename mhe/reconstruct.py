"""Reconstruction of a drive: set-up, outages, and the three methods (MHE, smoother, EKF+RTS).

``reconstruct(drive, swarm, method, outages)`` returns a :class:`Reconstruction` with the
filtered (MHE or EKF) and, where asked, smoothed (full-horizon NLP or RTS) estimates. By default
there is a node at every accelerometer sample (:func:`mhe.problem.node_grid`); the MHE's window
NLP is solved by IPOPT or Gauss-Newton (:class:`mhe.filter.FilterConfig`), the full-horizon NLP
by Gauss-Newton with Kalman-pass linear solves (:mod:`mhe.smoother`).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from models.records import Drive, Swarm
from mhe.filter import FilterConfig, SlidingWindow, SpecOnly
from mhe.initialise import InitialisationConfig, initialise
from mhe.problem import ProblemConfig, VehicleProblem, vehicle_problem
from mhe.result import Estimate
from mhe.stages import Bundle
from mhe.ekf import stage_model
from mhe.window import WindowSolver, build_window

log = logging.getLogger(__name__)

METHODS = ("mhe", "smoother", "ekf")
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
    method : str;  filtered : Estimate (MHE or EKF);  smoothed : Estimate or None
    problem : VehicleProblem;  bundle : Bundle;  gps_keep : (M,) bool, fixes used
    timing : dict, seconds per phase
    """

    method: str
    filtered: Estimate
    smoothed: Estimate | None
    problem: VehicleProblem
    bundle: Bundle
    gps_keep: np.ndarray
    timing: dict = field(default_factory=dict)

    @property
    def best(self) -> Estimate:
        """The smoothed estimate where there is one, else the filtered."""
        return self.smoothed if self.smoothed is not None else self.filtered


def smooth_from(problem: VehicleProblem, bundle: Bundle, x0, p0, starts, progress=None
                ) -> Estimate:
    """The full-horizon smoother from the first of ``starts`` it converges from.

    A filter pass that went astray (windows recovered by prediction through a long outage, a
    yaw flipped where the estimated speed crossed zero) can be a start the Gauss-Newton
    iteration does not leave; another, independent pass is then tried.

    Parameters
    ----------
    starts : sequence of ``(name, callable() -> Estimate)``, tried in order (each made only
        when needed)

    Returns
    -------
    Estimate
        The first converged solve, else the last one (its status says it did not converge);
        ``info["start"]`` names the start, ``info["failed_starts"]`` lists the others' status.
    """
    from mhe.smoother import smooth_full
    failed = []
    for i, (name, make) in enumerate(starts):
        est = smooth_full(problem, bundle, x0, p0, make(), progress=progress)
        est.info["start"] = name
        est.info["failed_starts"] = list(failed)
        if est.info["status"] == "ok" or i == len(starts) - 1:
            return est
        log.warning("the smoother from the %s pass did not converge (%s); trying the next "
                    "start", name, est.info["status"])
        failed.append((name, est.info["status"]))
    raise ValueError("no start for the smoother")


def reconstruct(drive: Drive, swarm: Swarm, method: str = "mhe", outages=(),
                config: ProblemConfig = ProblemConfig(),
                init: InitialisationConfig = InitialisationConfig(),
                filter_config: FilterConfig | None = None, progress=None) -> Reconstruction:
    """Reconstruct a drive.

    Parameters
    ----------
    drive : Drive, with GPS;  swarm : Swarm (rejected sensors are left out)
    method : {"mhe", "smoother", "ekf"}
        ``mhe``: the sliding-window MHE; ``smoother``: MHE then the full-horizon NLP from it
        (from the EKF+RTS pass where it does not converge from the MHE's, :func:`smooth_from`);
        ``ekf``: the EKF with its RTS smoother.
    outages : sequence of ``(start_s, length_s)``, GPS fixes hidden there
    progress : callable(phase: str, done: int, total: int) or None
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    check_outages(drive, outages)
    problem = vehicle_problem(drive, swarm, config)
    keep = outage_mask(drive.gps.t, outages)
    bundle = problem.bundle(drive, keep)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]), keep, init)
    timing = {}
    names = problem.model.state_names

    def phase(name):
        return None if progress is None else (lambda d, t: progress(name, d, t))

    if method == "ekf":
        from mhe.ekf import ekf_rts
        tic = time.perf_counter()
        filt, smooth = ekf_rts(problem, bundle, x0, p0, progress=phase("ekf"))
        timing["ekf_s"] = time.perf_counter() - tic
        return Reconstruction(method, filt, smooth, problem, bundle, keep, timing)
    fc = filter_config or FilterConfig(shift=problem.config.shift)
    win = (window_solver(problem) if fc.solver == "ipopt"
           else SpecOnly(problem.spec(problem.config.window_stages)))
    tic = time.perf_counter()
    filt = SlidingWindow(win, fc, stage_model(problem)).run(bundle, x0, p0,
                                                             progress=phase("mhe"))
    filt.state_names = names
    timing["mhe_s"] = time.perf_counter() - tic
    smooth = None
    if method == "smoother":
        tic = time.perf_counter()
        from mhe.ekf import ekf_rts
        smooth = smooth_from(problem, bundle, x0, p0, [
            ("mhe", lambda: filt),
            ("ekf+rts", lambda: ekf_rts(problem, bundle, x0, p0, progress=phase("ekf"))[1])],
            progress=phase("smoother"))
        timing["smoother_s"] = time.perf_counter() - tic
    return Reconstruction(method, filt, smooth, problem, bundle, keep, timing)
