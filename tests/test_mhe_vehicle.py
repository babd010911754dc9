"""The vehicle reconstruction on the simulator's drives (an independent model of the van): EKF
and RTS through an outage within their reported uncertainty, the Gauss-Newton smoother against
IPOPT on the same full-horizon NLP, recovery from failed window solves, an outlier GPS fix."""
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

OUTAGE = (30.0, 18.0)          # s, start and length
NEES_RMS_MAX = 1.6             # RMS of error/sigma over the drive (goal 0.7-1.5)
NEES_RMS_MIN = 0.3             # ... and not absurdly conservative
NEES_OUTAGE_MAX = 2.5          # within the 18-s outage alone (fewer, correlated samples)
RTS_OUTAGE_M = 0.2             # m, max planimetric error of RTS through the outage
SMOOTHER_VS_IPOPT_SIGMA = 0.05  # agreement of the two solvers, in posterior sigmas
OUTLIER_M = 30.0               # m, size of the injected bad fix
FALLBACK_ERR_M = 3.0           # m, every window predicted, GPS present
MHE_FAILED_MAX = 3             # windows recovered by prediction (the standstill's flat yaw)
HARD_CONSTRAINT_TOL = 1e-4    # m/s: a pseudo-measurement of sigma PSEUDO_SIGMA (1e-5)


@pytest.fixture(scope="module")
def sim_drive():
    return simulate(SimConfig(scenario="plain", duration_s=60.0, n_sensors=12, seed=1))


@pytest.fixture(scope="module")
def ekf_rec(sim_drive):
    return reconstruct(sim_drive, sim_drive.swarm_truth, "ekf", [OUTAGE])


def _nees(est, drive, mask_outage=False):
    m = metrics.evaluate(to_trajectory(est), drive.truth, [OUTAGE])
    return m["outages"][0] if mask_outage else m["overall"]


def test_rts_through_an_outage_is_within_its_uncertainty(sim_drive, ekf_rec):
    overall = _nees(ekf_rec.smoothed, sim_drive)
    outage = _nees(ekf_rec.smoothed, sim_drive, mask_outage=True)
    for k, v in overall["nees_rms"].items():
        assert NEES_RMS_MIN < v < NEES_RMS_MAX, (k, v)
    for k, v in outage["nees_rms"].items():
        assert v < NEES_OUTAGE_MAX, (k, v)
    assert outage["planimetric_m"]["max"] < RTS_OUTAGE_M


def test_ekf_is_within_its_uncertainty(sim_drive, ekf_rec):
    overall = _nees(ekf_rec.filtered, sim_drive)
    for k, v in overall["nees_rms"].items():
        assert NEES_RMS_MIN < v < NEES_RMS_MAX, (k, v)


def test_gauss_newton_smoother_is_the_full_horizon_nlp_solution():
    """On 1.5 s of a drive (150 stages, 3 sensors) IPOPT on the window NLP with N = K and the
    Gauss-Newton smoother find the same optimum."""
    drive = simulate(SimConfig(scenario="plain", duration_s=8.0, n_sensors=3, seed=4))
    cfg = ProblemConfig(compile=False)
    rec = reconstruct(drive, drive.swarm_truth, "ekf", [], cfg)
    problem, bundle = rec.problem, rec.bundle
    k0, n = 500, 150                              # the drive is moving from ~6 s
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


def _errors(drive, est, name):
    i = est.state_names.index(name)
    truth = drive.truth_states[:est.t.size - 1]
    return est.x[:-1, i] - truth[:, i], np.sqrt(est.var[:-1, i])


@pytest.mark.parametrize("solver", ["ipopt", "gauss-newton"])
def test_injected_solver_failure_is_recovered_and_recorded(drive, solver):
    """An iteration limit of 1 fails every window: each is retried, then predicted, and its
    nodes say so; the estimate stays finite and near the truth."""
    cfg = ProblemConfig(window_stages=20, shift=10, max_iter=1, compile=False)
    fc = FilterConfig(shift=10, inflate=1.0, solver=solver, gn_max_iter=1)
    rec = reconstruct(drive, drive.swarm_truth, "mhe", config=cfg, filter_config=fc)
    est = rec.filtered
    assert all(not w.success and w.recovered == "prediction" for w in est.windows)
    assert all(s.startswith("recovered: ") for s in est.status)
    assert np.all(np.isfinite(est.x))
    de, _ = _errors(drive, est, "e")
    assert np.abs(de).max() < FALLBACK_ERR_M


def test_gauss_newton_mhe_is_within_its_uncertainty(sim_drive):
    """The MHE (1-s windows, half shifts, Gauss-Newton) through the outage of the 60-s drive."""
    rec = reconstruct(sim_drive, sim_drive.swarm_truth, "mhe", [OUTAGE])
    overall = _nees(rec.filtered, sim_drive)
    for k, v in overall["nees_rms"].items():
        assert NEES_RMS_MIN < v < NEES_RMS_MAX, (k, v)
    assert sum(not w.success for w in rec.filtered.windows) <= MHE_FAILED_MAX


def test_an_outlier_gps_fix_does_not_drag_the_estimate():
    bad = synthesise(SyntheticDrive(duration_s=8.0, n_sensors=3, seed=2))
    k = int(np.argmin(np.abs(bad.gps.t - 4.0)))
    bad.gps.p_n[k, 0] += OUTLIER_M
    rec = reconstruct(bad, bad.swarm_truth, "ekf")
    de, _ = _errors(bad, rec.smoothed, "e")
    near = np.abs(rec.smoothed.t[:-1] - 4.0) < 0.5
    # Huber weighting in the update: far below the outlier's size
    assert np.abs(de[near]).max() < 0.05 * OUTLIER_M


def test_hard_nonholonomic_holds_and_stays_within_its_uncertainty(sim_drive):
    """The hard mode holds the lateral velocity at the slip equilibrium (the body's heave stays
    a mode of its own): the smoothed v_by follows it and the errors match the sigmas."""
    rec = reconstruct(sim_drive, sim_drive.swarm_truth, "ekf", [OUTAGE],
                      ProblemConfig(nonholonomic="hard"))
    est = rec.smoothed
    nh = rec.problem.model.nonholonomic
    lateral = np.array([float(nh(x)[0]) for x in est.x])          # v_by - v_eq
    assert np.max(np.abs(lateral)) < HARD_CONSTRAINT_TOL
    assert np.max(np.abs(est.x[:, est.state_names.index("vy")])) > 10 * HARD_CONSTRAINT_TOL
    outage = _nees(est, sim_drive, mask_outage=True)
    for k, v in _nees(est, sim_drive)["nees_rms"].items():
        assert NEES_RMS_MIN < v < NEES_RMS_MAX, (k, v)
    assert outage["planimetric_m"]["max"] < RTS_OUTAGE_M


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
    de, sd = _errors(drive, est, "e")
    assert np.all(np.abs(de) < 4 * sd)


def test_smoother_gives_up_early_on_a_start_only_where_another_follows(monkeypatch):
    """Every start but the last gets the early give-up (mhe.reconstruct.GIVE_UP); the last
    is iterated to the full limit, and its result is returned even when not converged."""
    from mhe import reconstruct, smoother
    seen = []

    def fake(problem, bundle, x0, p0, initial, progress=None, give_up=None):
        seen.append((initial, give_up))
        return type("E", (), {"info": {"status": "not converged: step 9 after 4 iterations"}})()

    monkeypatch.setattr(smoother, "smooth_full", fake)
    est = reconstruct.smooth_from(None, None, None, None,
                                  [("mhe", lambda: "a"), ("ekf+rts", lambda: "b")])
    assert seen == [("a", reconstruct.GIVE_UP), ("b", None)]
    assert est.info["start"] == "ekf+rts"
    assert est.info["failed_starts"] == [("mhe", "not converged: step 9 after 4 iterations")]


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
