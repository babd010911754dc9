"""The vehicle reconstruction on short drives of the vehicle model itself: through an outage
within the reported uncertainty, recovery from failed solves, an outlier GPS fix."""
import numpy as np
import pytest

from mhe.filter import FilterConfig
from mhe.problem import ProblemConfig
from mhe.reconstruct import reconstruct
from mhe.synthetic import SyntheticDrive, synthesise

SMALL = ProblemConfig(window_stages=4, shift=2)
NEES_MAX = 4.0          # RMS of error/sigma allowed on a single short drive (goal 0.7-1.5)
OUTAGE_ERR_M = 0.5      # m, planimetric, RTS through a 2-s outage of the model's own drive
OUTLIER_M = 30.0        # m, size of the injected bad fix
FALLBACK_ERR_M = 3.0    # m, every window predicted (inflated arrival each time), GPS present


@pytest.fixture(scope="module")
def drive():
    return synthesise(SyntheticDrive(duration_s=8.0, n_sensors=4, seed=2))


def _errors(drive, est, name):
    sn = est.state_names
    truth = drive.truth_states[::10][:est.t.size]
    i = sn.index(name)
    return est.x[:, i] - truth[:, i], np.sqrt(est.var[:, i])


def test_ekf_rts_through_an_outage_within_its_uncertainty(drive):
    rec = reconstruct(drive, drive.swarm_truth, "ekf", outages=[(3.0, 2.0)], config=SMALL)
    est = rec.smoothed
    de, se = _errors(drive, est, "e")
    dn, sn_ = _errors(drive, est, "n")
    out = (est.t >= 3.0) & (est.t <= 5.0)
    assert np.hypot(de, dn)[out].max() < OUTAGE_ERR_M
    for k in ("e", "n", "u", "yaw"):   # pitch: see the report (initial pitch/acceleration)
        err, sig = _errors(drive, est, k)
        assert np.sqrt(np.mean((err / sig) ** 2)) < NEES_MAX, k


def test_injected_solver_failure_is_recovered_and_recorded(drive):
    """An iteration limit of 1 fails every window: each is retried, then predicted, and its
    nodes say so; the estimate stays finite and near the truth."""
    cfg = ProblemConfig(window_stages=4, shift=2, max_iter=1)
    rec = reconstruct(drive, drive.swarm_truth, "mhe", config=cfg)
    est = rec.filtered
    assert all(not w.success and w.recovered == "prediction" for w in est.windows)
    assert all(s.startswith("recovered: ") for s in est.status)
    assert np.all(np.isfinite(est.x))
    de, _ = _errors(drive, est, "e")
    assert np.abs(de).max() < FALLBACK_ERR_M


def test_an_outlier_gps_fix_does_not_drag_the_estimate(drive):
    bad = synthesise(SyntheticDrive(duration_s=8.0, n_sensors=4, seed=2))
    k = int(np.argmin(np.abs(bad.gps.t - 4.0)))
    bad.gps.p_n[k, 0] += OUTLIER_M
    rec = reconstruct(bad, bad.swarm_truth, "ekf", config=SMALL)
    de, _ = _errors(bad, rec.smoothed, "e")
    near = np.abs(rec.smoothed.t - 4.0) < 0.5
    # Huber weighting in the update: far below the outlier's size
    assert np.abs(de[near]).max() < 0.05 * OUTLIER_M
