"""The fallback chain: every row of a reconstruction from the best estimate that holds there.

A chain is a list of stages in order of preference, the requested method first (e.g. the
smoother, then the EKF+RTS pass, then the filtered MHE); GNSS alone
(:func:`mhe.gps_interpolation.gnss_spline`) closes every chain and holds everywhere. A stage's
row is usable where it is

1. converged: its own status says so (the smoother converged; the MHE window that gave the row
   was solved, not recovered by prediction);
2. finite: position, attitude, speed, rates and their sigmas, sigmas >= 0;
3. consistent with GNSS alone: the squared distance between the stage's antenna position and
   attitude and those of the GNSS spline (:func:`mhe.gps_interpolation.gnss_trajectory`: the
   track's direction, roll and pitch at their prior), normalised by both their variances, is
   below :data:`CONSISTENCY_CHI2` (the chi-square quantile of 6 degrees of freedom at
   :data:`CONSISTENCY_P`). The spline's sigmas cover its own error, so an estimate that leaves
   them by that much is wrong by more than it claims (a smoother 2 km off in a 15-s gap, a
   roll 30 degrees off, which moves ``O_B`` from the antenna the fixes see). An attitude wrong
   by less than the GNSS prior cannot be told from GNSS alone: a stage's own sigmas are its
   own.

Inside a GNSS gap (:data:`~mhe.gps_interpolation.GAP_S` or more without a used fix, the
drive's ends included) a stage covers the whole gap or none of it, so no gap mixes estimates;
elsewhere each row takes the first usable stage. Each row's status is :data:`STATUS_OK` when
it comes from the first stage, else the name of its stage (:data:`STATUSES`); stages are made
only when a row still needs them.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.special import chdtri

from models import frames
from models.records import Trajectory
from mhe.gps_interpolation import GAP_S, GnssTrack, gnss_trajectory

log = logging.getLogger(__name__)

STATUS_OK = "ok"
GNSS_SPLINE = "gps_spline"
GNSS_EXTRAPOLATED = "gps_extrapolated"
STATUSES = (STATUS_OK, "rts", "mhe", "ekf", GNSS_SPLINE, GNSS_EXTRAPOLATED)
CONSISTENCY_P = 1e-6
CONSISTENCY_CHI2 = float(chdtri(6, CONSISTENCY_P))       # antenna e, n, u; yaw, pitch, roll
_FIELDS = ("p_n", "euler", "speed", "omega_b", "sigma_p", "sigma_euler")


@dataclass
class Stage:
    """One estimate of a chain.

    Attributes
    ----------
    name : str, the status its rows carry when it is not the first stage
    make : callable() -> (Trajectory, (N,) bool converged), called only when needed; an
        ``ArithmeticError`` or ``numpy.linalg.LinAlgError`` it raises makes the stage unusable
    """

    name: str
    make: Callable[[], tuple]


def gap_segments(t: np.ndarray, t_fix: np.ndarray, gap_s: float = GAP_S) -> np.ndarray:
    """(N,) int: the GNSS gap each time lies in (-1 outside gaps). A gap is an open stretch of
    at least ``gap_s`` without a fix, or the time before the first fix or after the last."""
    seg = np.full(t.size, -1)
    if t_fix.size == 0:
        seg[:] = 0
        return seg
    edges = np.concatenate([[-np.inf], t_fix, [np.inf]])
    j = np.searchsorted(edges, t, side="right") - 1        # t in [edges[j], edges[j+1])
    length = edges[j + 1] - edges[j]
    inside = (length >= gap_s) & (t > edges[j])
    seg[inside] = j[inside]
    return seg


def finite_rows(traj: Trajectory) -> np.ndarray:
    """(N,) bool: rows whose every value and sigma is finite (sigmas >= 0)."""
    ok = np.ones(len(traj.t), bool)
    for name in _FIELDS:
        v = np.asarray(getattr(traj, name), float).reshape(len(traj.t), -1)
        ok &= np.all(np.isfinite(v), axis=1)
    return ok & np.all(traj.sigma_p >= 0, axis=1) & np.all(traj.sigma_euler >= 0, axis=1)


def consistency(traj: Trajectory, gnss: GnssTrack, gnss_traj: Trajectory, antenna_b
                ) -> np.ndarray:
    """(N,) normalised squared distance of an estimate from GNSS alone (antenna e, n, u; yaw,
    pitch, roll)."""
    lever = np.einsum("nij,j->ni", frames.mat_nb_np(*traj.euler.T), np.asarray(antenna_b, float))
    d = traj.p_n + lever - gnss.p
    da = (traj.euler - gnss_traj.euler + np.pi) % (2 * np.pi) - np.pi
    return (np.sum(d ** 2 / (traj.sigma_p ** 2 + gnss.sigma_p ** 2), axis=1)
            + np.sum(da ** 2 / (traj.sigma_euler ** 2 + gnss_traj.sigma_euler ** 2), axis=1))


def compose(stages: list[Stage], gnss: GnssTrack, antenna_b, t_fix: np.ndarray,
            gps_used: np.ndarray) -> tuple[Trajectory, dict]:
    """Each row from the first stage usable there, else from GNSS alone.

    Parameters
    ----------
    stages : list of Stage, in order of preference; their trajectories at ``gnss.t``
    gnss : GnssTrack at the rows' times;  antenna_b : (3,) m, antenna in body FLU
    t_fix : (M,) s, the fixes used (for the gaps);  gps_used : (N,) bool, the rows' flag

    Returns
    -------
    (Trajectory, dict)
        The composed rows, ``status`` per row (module notes), finite everywhere; and per stage
        the rows it gave and why it was not taken elsewhere: ``{name: {"rows", "not_converged",
        "non_finite", "inconsistent", "whole_gap", "error"}}`` (counts over the rows still open
        when the stage was tried).
    """
    n = gnss.t.size
    seg = gap_segments(gnss.t, np.asarray(t_fix, float))
    gnss_status = np.where(gnss.extrapolated, GNSS_EXTRAPOLATED, GNSS_SPLINE).astype(object)
    g_traj = gnss_trajectory(gnss, antenna_b, gnss_status)
    out = {k: np.array(getattr(g_traj, k), float, copy=True) for k in _FIELDS}
    status = g_traj.status.copy()
    todo = np.ones(n, bool)
    info = {}
    for i, stage in enumerate(stages):
        if not todo.any():
            break
        name = STATUS_OK if i == 0 else stage.name
        row = {"rows": 0, "not_converged": 0, "non_finite": 0, "inconsistent": 0,
               "whole_gap": 0}
        try:
            traj, converged = stage.make()
        except (ArithmeticError, np.linalg.LinAlgError) as err:
            row["error"] = f"{type(err).__name__}: {err}"
            info[stage.name] = row
            log.warning("fallback stage %s failed: %s", stage.name, row["error"])
            continue
        converged = np.asarray(converged, bool)
        finite = finite_rows(traj)
        consistent = np.zeros(n, bool)
        if finite.any():
            consistent[finite] = consistency(_rows(traj, finite), _track_rows(gnss, finite),
                                             _rows(g_traj, finite), antenna_b) < CONSISTENCY_CHI2
        usable = converged & finite & consistent
        row["not_converged"] = int(np.sum(todo & ~converged))
        row["non_finite"] = int(np.sum(todo & converged & ~finite))
        row["inconsistent"] = int(np.sum(todo & converged & finite & ~consistent))
        for g in np.unique(seg[todo & (seg >= 0)]):
            rows = seg == g
            if not usable[rows].all():
                row["whole_gap"] += int(np.sum(usable[rows] & todo[rows]))
                usable[rows] = False
        take = todo & usable
        for k in _FIELDS:
            out[k][take] = np.asarray(getattr(traj, k), float)[take]
        status[take] = name
        todo &= ~take
        row["rows"] = int(take.sum())
        info[stage.name] = row
    info["gnss"] = {"rows": int(todo.sum())}
    composed = Trajectory(gnss.t.copy(), out["p_n"], out["euler"], out["speed"],
                          out["omega_b"], out["sigma_p"], out["sigma_euler"],
                          np.asarray(gps_used, bool).copy(), status)
    return composed, info


def _rows(traj: Trajectory, mask: np.ndarray) -> Trajectory:
    return Trajectory(*(np.asarray(getattr(traj, k))[mask] for k in
                        ("t", "p_n", "euler", "speed", "omega_b", "sigma_p", "sigma_euler",
                         "gps_used", "status")))


def _track_rows(track: GnssTrack, mask: np.ndarray) -> GnssTrack:
    return GnssTrack(*(getattr(track, k)[mask] for k in
                       ("t", "p", "v", "sigma_p", "sigma_v", "extrapolated")))


def count_status(status) -> dict:
    """``{status: rows}`` in the order of :data:`STATUSES`, then any other status."""
    values, counts = np.unique(np.asarray(status, dtype=str), return_counts=True)
    found = dict(zip(values.tolist(), counts.tolist()))
    order = [s for s in STATUSES if s in found] + sorted(set(found) - set(STATUSES))
    return {s: int(found[s]) for s in order}
