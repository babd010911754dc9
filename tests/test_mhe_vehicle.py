"""The vehicle reconstruction on the simulator's drives (an independent model of the van): EKF
and RTS through an outage within their reported uncertainty, the Gauss-Newton smoother against
IPOPT on the same full-horizon NLP, recovery from failed window solves, an outlier GPS fix."""
import dataclasses

import numpy as np
import pytest

from mhe.filter import FilterConfig
from mhe.problem import ProblemConfig
from mhe.reconstruct import reconstruct
from mhe.result import Estimate, to_trajectory
from mhe.smoother import smooth_full
from mhe.synthetic import SyntheticDrive, synthesise
from mhe.window import build_window
from mhe.arrival import sqrt_information
from models.sim import SimConfig, simulate
from swarmnav import metrics

SEEDS = (1, 2, 3, 4, 5, 6)    # the simulated drives each consistency check pools
OUTAGE = (30.0, 18.0)          # s, start and length
STATES = ("e", "n", "u", "roll", "pitch", "yaw")
NEES_RMS_MAX = 1.6             # RMS of error/sigma per state over the drives (goal 0.7-1.5)
NEES_RMS_MIN = 0.6             # ... and not conservative (sigmas 1.7x too wide fail)
NEES_OUTAGE_MAX = 2.0          # within the 18-s outages alone (fewer, correlated samples)
NEES_OUTAGE_MIN = 0.5
NE_MAX = 4.0                   # no single error beyond this many sigmas (short drives)
FALLBACK_NE_RMS_MIN = 0.3      # a predicted fallback may be conservative, not absurdly
RTS_OUTAGE_M = 0.2             # m, max planimetric error of RTS through the outage
SMOOTHER_VS_IPOPT_SIGMA = 0.05  # agreement of the two solvers, in posterior sigmas
OUTLIER_M = 30.0               # m, size of the injected bad fix
OUTLIER_DRAG_SIGMA = 0.5       # how far the bad fix moves the estimate, in its sigmas
MHE_FAILED_MAX = 3             # windows recovered by prediction (the standstill's flat yaw)
MHE_DRIVE_S = 36.0             # s, the MHE's drives (shorter: one MHE pass costs ~2 s)
MHE_OUTAGE = (18.0, 10.0)      # s
HARD_CONSTRAINT_TOL = 1e-4    # m/s: a pseudo-measurement of sigma PSEUDO_SIGMA (1e-5)


@pytest.fixture(scope="module")
def sim_drives():
    return [simulate(SimConfig(scenario="plain", duration_s=60.0, n_sensors=12, seed=seed))
            for seed in SEEDS]


@pytest.fixture(scope="module")
def sim_drive(sim_drives):
    return sim_drives[0]


@pytest.fixture(scope="module")
def ekf_recs(sim_drives):
    return [reconstruct(d, d.swarm_truth, "ekf", [OUTAGE]) for d in sim_drives]


@pytest.fixture(scope="module")
def ekf_rec(ekf_recs):
    return ekf_recs[0]


def _nees(estimates, drives, window=None):
    """RMS of error/sigma per state (:data:`STATES`), pooled over the drives; ``window``
    ``(start_s, length_s)`` keeps only its rows."""
    rows = []
    for est, drive in zip(estimates, drives):
        err = metrics.errors(to_trajectory(est), drive.truth)
        keep = np.ones(err["t"].size, bool) if window is None else (
            (err["t"] >= window[0]) & (err["t"] <= window[0] + window[1]))
        rows.append(err["normalised"][keep])
    rows = np.concatenate(rows)
    return dict(zip(STATES, np.sqrt(np.mean(rows ** 2, axis=0))))


def _within(nees, low, high):
    assert all(low < v < high for v in nees.values()), {k: round(v, 2) for k, v in nees.items()}


def test_rts_through_an_outage_is_within_its_uncertainty(sim_drives, ekf_recs):
    smoothed = [r.smoothed for r in ekf_recs]
    _within(_nees(smoothed, sim_drives), NEES_RMS_MIN, NEES_RMS_MAX)
    _within(_nees(smoothed, sim_drives, OUTAGE), NEES_OUTAGE_MIN, NEES_OUTAGE_MAX)
    for est, drive in zip(smoothed, sim_drives):
        m = metrics.evaluate(to_trajectory(est), drive.truth, [OUTAGE])
        assert m["outages"][0]["planimetric_m"]["max"] < RTS_OUTAGE_M


def test_ekf_is_within_its_uncertainty(sim_drives, ekf_recs):
    _within(_nees([r.filtered for r in ekf_recs], sim_drives), NEES_RMS_MIN, NEES_RMS_MAX)


def test_gauss_newton_smoother_is_the_full_horizon_nlp_solution():
    """On 1.5 s of a drive (3 sensors) IPOPT on the window NLP with N = K and the
    Gauss-Newton smoother find the same optimum."""
    drive = simulate(SimConfig(scenario="plain", duration_s=8.0, n_sensors=3, seed=4))
    cfg = ProblemConfig(compile=False)
    rec = reconstruct(drive, drive.swarm_truth, "ekf", [], cfg)
    problem, bundle = rec.problem, rec.bundle
    k0 = int(np.searchsorted(bundle.t_nodes, 5.0))   # the drive is moving from ~6 s
    n = int(round(1.5 / np.median(bundle.dt)))
    sub = _sub_bundle(bundle, k0, n)
    x0 = rec.filtered.x[k0]
    p0 = np.diag(np.maximum(rec.filtered.var[k0], 1e-12)) * 4.0
    init = Estimate("ekf", sub.t_nodes, rec.smoothed.x[k0:k0 + n + 1],
                    rec.smoothed.var[k0:k0 + n + 1], np.full(n + 1, "ok", dtype=object),
                    problem.model.state_names)
    gn = smooth_full(problem, sub, x0, p0, init)
    assert gn.success, gn.info
    win = build_window(problem.spec(n, max_iter=200))
    sp = win.spec
    args = sub.window(0, n)
    args.update(x_prior=x0, prior_sqrt_info=sqrt_information(p0, np.asarray(sp.x_scale)),
                z0=win.pack(init.x, np.zeros((n, sp.nw))), lam_x0=np.zeros(sp.nz),
                lam_g0=np.zeros(sp.ng))
    out, stats = win.solve(**args)
    assert stats["return_status"] == "Solve_Succeeded"
    x_ip, _ = win.unpack(np.array(out["z"]).ravel())
    err = np.abs(x_ip - gn.x) / np.sqrt(gn.var)
    print("max difference in sigmas", err.max(), "GN iterations", gn.info["iterations"])
    assert err.max() < SMOOTHER_VS_IPOPT_SIGMA, err.max()


def _sub_bundle(bundle, k0, n):
    from dataclasses import replace
    return replace(bundle, t_nodes=bundle.t_nodes[k0:k0 + n + 1],
                   data=bundle.data[:, k0:k0 + n], counts=bundle.counts[:, k0:k0 + n])


@pytest.fixture(scope="module")
def drive():
    return synthesise(SyntheticDrive(duration_s=4.0, n_sensors=3, seed=2))


def _normalised(drive, est):
    """error/sigma (N, 6) of :data:`STATES` at the nodes of a synthetic drive's estimate."""
    idx = [est.state_names.index(name) for name in STATES]
    t = est.t[:-1]
    truth = np.column_stack([np.interp(t, drive.accel_t, drive.truth_states[:, i]) for i in idx])
    return (est.x[:-1, idx] - truth) / np.sqrt(est.var[:-1, idx])


def _rms(z):
    return float(np.sqrt(np.mean(z ** 2)))


@pytest.mark.parametrize("solver", ["ipopt", "gauss-newton"])
def test_injected_solver_failure_is_recovered_and_recorded(drive, solver):
    """An iteration limit of 1 fails every window: each is retried, then predicted, and its
    nodes say so; the estimate stays finite and its sigmas cover its errors."""
    cfg = ProblemConfig(window_stages=20, shift=10, max_iter=1, compile=False)
    fc = FilterConfig(shift=10, inflate=1.0, solver=solver, gn_max_iter=1)
    rec = reconstruct(drive, drive.swarm_truth, "mhe", config=cfg, filter_config=fc)
    est = rec.filtered
    assert all(not w.success and w.recovered == "prediction" for w in est.windows)
    assert all(s.startswith("recovered: ") for s in est.status)
    assert np.all(np.isfinite(est.x))
    z = _normalised(drive, est)
    assert np.abs(z).max() < NE_MAX and FALLBACK_NE_RMS_MIN < _rms(z) < NEES_RMS_MAX, (
        np.abs(z).max(), _rms(z))


def test_gauss_newton_mhe_is_within_its_uncertainty():
    """The MHE (1-s windows, half shifts, Gauss-Newton) through an outage, over the seeds."""
    drives = [simulate(SimConfig(scenario="plain", duration_s=MHE_DRIVE_S, n_sensors=12,
                                 seed=seed)) for seed in SEEDS]
    recs = [reconstruct(d, d.swarm_truth, "mhe", [MHE_OUTAGE]) for d in drives]
    _within(_nees([r.filtered for r in recs], drives), NEES_RMS_MIN, NEES_RMS_MAX)
    for rec in recs:
        assert sum(not w.success for w in rec.filtered.windows) <= MHE_FAILED_MAX


def test_gauss_newton_mhe_is_within_its_uncertainty_after_a_lost_track(sim_drives):
    """Seed 3's drive, whose window after the outage lost the track with a node at every
    sample (error/sigma RMS 14.1 in roll, 7.5 in yaw): within its uncertainty on the
    averaged nodes' 5-s windows."""
    drive = sim_drives[SEEDS.index(3)]
    rec = reconstruct(drive, drive.swarm_truth, "mhe", [OUTAGE])
    _within(_nees([rec.filtered], [drive]), NEES_RMS_MIN, NEES_RMS_MAX)


def test_an_outlier_gps_fix_does_not_drag_the_estimate():
    """A 30-m bad fix moves the smoothed track by a fraction of its sigma (Huber weighting in
    the update), against the same drive without it."""
    clean = synthesise(SyntheticDrive(duration_s=8.0, n_sensors=3, seed=2))
    bad = synthesise(SyntheticDrive(duration_s=8.0, n_sensors=3, seed=2))
    k = int(np.argmin(np.abs(bad.gps.t - 4.0)))
    bad.gps.p_n[k, 0] += OUTLIER_M
    est = reconstruct(bad, bad.swarm_truth, "ekf").smoothed
    ref = reconstruct(clean, clean.swarm_truth, "ekf").smoothed
    near = np.abs(est.t[:-1] - 4.0) < 0.5
    drag = np.abs(_normalised(bad, est) - _normalised(clean, ref))[near]
    assert drag.max() < OUTLIER_DRAG_SIGMA, drag.max()
    assert np.abs(_normalised(bad, est)[near, :3]).max() < NE_MAX      # e, n, u: the fix's


def test_hard_nonholonomic_holds_and_stays_within_its_uncertainty(sim_drives):
    """The hard mode holds the lateral velocity at the slip equilibrium (the body's heave stays
    a mode of its own): the smoothed v_by follows it and the errors match the sigmas."""
    recs = [reconstruct(d, d.swarm_truth, "ekf", [OUTAGE], ProblemConfig(nonholonomic="hard"))
            for d in sim_drives]
    for rec, drive in zip(recs, sim_drives):
        est = rec.smoothed
        nh = rec.problem.model.nonholonomic
        lateral = np.array([float(nh(x)[0]) for x in est.x])          # v_by - v_eq
        assert np.max(np.abs(lateral)) < HARD_CONSTRAINT_TOL
        assert np.max(np.abs(est.x[:, est.state_names.index("vy")])) > 10 * HARD_CONSTRAINT_TOL
        m = metrics.evaluate(to_trajectory(est), drive.truth, [OUTAGE])
        assert m["outages"][0]["planimetric_m"]["max"] < RTS_OUTAGE_M
    smoothed = [r.smoothed for r in recs]
    _within(_nees(smoothed, sim_drives), NEES_RMS_MIN, NEES_RMS_MAX)
    _within(_nees(smoothed, sim_drives, OUTAGE), NEES_OUTAGE_MIN, NEES_OUTAGE_MAX)


def test_smoother_tries_the_next_start_when_the_first_does_not_converge(drive):
    """An injected start the iteration cannot use (every node NaN, as a filter pass that lost
    the track): the smoother says so and converges from the EKF+RTS pass instead."""
    import dataclasses
    from mhe.ekf import ekf_rts
    from mhe.initialise import initialise
    from mhe.problem import vehicle_problem
    from mhe.reconstruct import smooth_from
    problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig(compile=False))
    bundle = problem.bundle(drive)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]))
    _, rts = ekf_rts(problem, bundle, x0, p0)
    lost = dataclasses.replace(rts, x=np.full_like(rts.x, np.nan))
    est = smooth_from(problem, bundle, x0, p0, [("lost", lambda: lost), ("ekf+rts", lambda: rts)])
    assert est.info["status"] == "ok" and est.info["start"] == "ekf+rts"
    assert [name for name, _ in est.info["failed_starts"]] == ["lost"]
    z = _normalised(drive, est)
    assert np.abs(z).max() < NE_MAX and NEES_RMS_MIN < _rms(z) < NEES_RMS_MAX, (
        np.abs(z).max(), _rms(z))


@dataclasses.dataclass
class _Solve:
    """What the policy tests' stand-in for ``smooth_full`` returns."""
    x: object
    info: dict
    status: np.ndarray = dataclasses.field(default_factory=lambda: np.array(["?"], object))


def _fake_solves(monkeypatch, last_steps):
    """``smooth_full`` replaced by a record of its calls ``(start nodes, give_up, ws0)``: the
    start ``s`` stops unconverged after the steps ``last_steps[s]``; a resumed one converges."""
    from mhe import reconstruct, smoother
    seen = []

    def fake(problem, bundle, x0, p0, initial, progress=None, give_up=None, ws0=None,
             max_iter=None):
        x = initial.x if isinstance(initial, _Solve) else initial
        seen.append((x, give_up, ws0))
        if ws0 is not None:
            assert max_iter == reconstruct.RESUME_MAX_ITER     # the resumed start's budget
            return _Solve(x, {"status": "ok", "steps": [0.05], "iterations": 1})
        steps = last_steps[x]
        return _Solve(x, {"status": f"not converged: step {steps[-1]} after {len(steps)} "
                                    "iterations", "steps": steps, "iterations": len(steps),
                          "last_iterate": (f"x after {x}", f"ws after {x}")})

    monkeypatch.setattr(smoother, "smooth_full", fake)
    return seen


def test_smoother_sets_starts_aside_and_iterates_on_from_the_most_advanced(monkeypatch):
    """Every start gets the early give-up (mhe.reconstruct.GIVE_UP); where none converged, the
    one whose last step was smallest is iterated on from where it stopped, without it."""
    from mhe import reconstruct
    seen = _fake_solves(monkeypatch, {"a": [900.0, 600.0, 550.0, 607.0],
                                      "b": [1000.0, 30.0, 2.6, 1.5]})
    est = reconstruct.smooth_from(None, None, None, None,
                                  [("ekf+rts", lambda: "a"), ("mhe", lambda: "b")])
    assert seen == [("a", reconstruct.GIVE_UP, None), ("b", reconstruct.GIVE_UP, None),
                    ("x after b", None, "ws after b")]
    assert est.info["status"] == "ok" and est.info["start"] == "mhe resumed"
    assert est.info["steps"] == [1000.0, 30.0, 2.6, 1.5, 0.05]
    assert est.info["failed_starts"] == [
        ("ekf+rts", "not converged: step 607.0 after 4 iterations")]


def test_smoother_resumes_the_first_start_where_it_is_the_more_advanced(monkeypatch):
    from mhe import reconstruct
    seen = _fake_solves(monkeypatch, {"a": [900.0, 20.0, 4.0, 1.2],
                                      "b": [1000.0, 300.0, float("nan")]})
    est = reconstruct.smooth_from(None, None, None, None,
                                  [("ekf+rts", lambda: "a"), ("mhe", lambda: "b")])
    assert seen[-1] == ("x after a", None, "ws after a")
    assert est.info["start"] == "ekf+rts resumed"


def test_gps_reinitialiser_acts_only_on_a_prior_the_fixes_contradict(sim_drive, ekf_rec):
    """The callback gives a fresh prior (position at the fix, biases kept) when the fix is many
    sigmas from the failed window's prior, and None when it agrees."""
    from mhe.initialise import InitialisationConfig, initialise
    from mhe.problem import vehicle_problem
    from mhe.reconstruct import REINIT_NIS, REINIT_YAW_SIGMA_RAD, gps_reinitialiser
    problem = vehicle_problem(sim_drive, sim_drive.swarm_truth, ProblemConfig(compile=False))
    keep = np.ones(len(sim_drive.gps), bool)
    bundle = problem.bundle(sim_drive, keep)
    k0 = int(np.searchsorted(bundle.t_nodes, 20.0))
    m, p = initialise(problem, sim_drive, float(bundle.t_nodes[k0]), keep)
    reinit = gps_reinitialiser(problem, sim_drive, bundle, keep, InitialisationConfig())
    assert reinit(k0, m, p) is None
    lost = m.copy()
    ie = problem.model.index("e")[0]
    lost[ie] += 10 * np.sqrt(REINIT_NIS * p[ie, ie])
    ib = problem.model.index("b00")[0]
    lost[ib] += 1e-3
    fresh = reinit(k0, lost, p)
    assert fresh is not None
    x1, p1 = fresh
    assert abs(x1[ie] - m[ie]) < 3 * np.sqrt(p1[ie, ie])
    assert x1[ib] == lost[ib] and p1[ib, ib] == p[ib, ib]
    iy = problem.model.index("yaw")[0]
    unsure = p.copy()
    unsure[iy, iy] = (2 * REINIT_YAW_SIGMA_RAD) ** 2        # heading lost after failed windows
    fresh = reinit(k0, m, unsure)
    assert fresh is not None and fresh[1][iy, iy] < p[iy, iy] * 10
    # a converged window: kept where it fits its fixes, re-initialised where it misses them
    nodes = ekf_rec.smoothed.x[k0:k0 + 101]
    assert reinit(k0, m, p, nodes) is None
    astray = nodes.copy()
    astray[:, ie] += 100.0
    assert reinit(k0, m, p, astray) is not None
