"""The aiding channels of the estimator (a consumer z gyro and the CAN speed): on short simulated
drives the smoothed errors through an outage are consistent with their sigmas and smaller than
the accelerometer swarm's alone, the aiding states are estimated within their sigmas, the
posterior bound sees them, and without ``aiding`` nothing changes."""
from dataclasses import replace

import numpy as np
import pytest

from mhe.bound import drive_bound, truth_states
from mhe.ekf import ekf_rts
from mhe.initialise import initialise
from mhe.aiding_channels import ODOMETRY_DEAD_BAND_MS, odometer_sigmas
from mhe.problem import ProblemConfig, vehicle_problem
from mhe.reconstruct import outage_mask, smooth_from
from models.records import OdometrySamples, Swarm
from models.sim import SimConfig
from models.sim.simulator import simulate

DURATION_S = 45.0
OUTAGE = (15.0, 25.0)               # s, (start, length)
SEEDS = (1, 2, 3)
AIDED = ("gyro", "odometry")
NORMALISED_RMS = (0.5, 1.5)         # RMS of error / sigma in the outage (e, n, yaw), two-sided
STATE_Z_MAX = 3.0                   # |estimate - truth| / sigma of an aiding state


def _config(seed):
    return SimConfig(scenario="plain", duration_s=DURATION_S, seed=seed, gyro="z",
                     odometry=True)


def _smoothed(drive, swarm, aiding, sim):
    problem = vehicle_problem(drive, swarm, ProblemConfig(aiding=aiding))
    keep = outage_mask(drive.gps.t, [OUTAGE])
    bundle = problem.bundle(drive, keep)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]), keep)
    _, rts = ekf_rts(problem, bundle, x0, p0)
    est = smooth_from(problem, bundle, x0, p0, [("ekf+rts", lambda: rts)])
    truth = truth_states(problem, drive, bundle.t_nodes, sim=sim)[0] if sim else None
    return dict(problem=problem, bundle=bundle, rts=rts, est=est, truth=truth)


@pytest.fixture(scope="module")
def runs():
    out = {}
    for seed in SEEDS:
        cfg = _config(seed)
        drive = simulate(cfg)
        out[seed] = {"drive": drive, "cfg": cfg,
                     **{aid: _smoothed(drive, drive.swarm_truth, aid, cfg)
                        for aid in ((), AIDED)}}
    return out


def _in_outage(t):
    return (t >= OUTAGE[0]) & (t < OUTAGE[0] + OUTAGE[1])


def _max_planimetric(run):
    est, truth = run["est"], run["truth"]
    sn = est.state_names
    i, j = sn.index("e"), sn.index("n")
    sel = _in_outage(est.t)
    return float(np.max(np.hypot(est.x[sel, i] - truth[sel, i], est.x[sel, j] - truth[sel, j])))


def test_aided_smoother_is_consistent_through_the_outage(runs):
    z = []
    for seed in SEEDS:
        run = runs[seed][AIDED]
        est, truth = run["est"], run["truth"]
        assert est.info["status"] == "ok"
        sel = _in_outage(est.t)
        for name in ("e", "n", "yaw"):
            i = est.state_names.index(name)
            z.append((est.x[sel, i] - truth[sel, i]) / np.sqrt(est.var[sel, i]))
    rms = float(np.sqrt(np.mean(np.concatenate(z) ** 2)))
    assert NORMALISED_RMS[0] < rms < NORMALISED_RMS[1], rms


def test_aiding_reduces_the_error_through_the_outage(runs):
    for seed in SEEDS:
        aided, alone = _max_planimetric(runs[seed][AIDED]), _max_planimetric(runs[seed][()])
        assert aided < alone, (seed, aided, alone)


def test_gyro_bias_and_odometer_scale_within_their_sigmas(runs):
    for seed in SEEDS:
        run = runs[seed][AIDED]
        est, truth = run["est"], run["truth"]
        for name in ("bg00", "odo_scale"):
            i = est.state_names.index(name)
            z = (est.x[:, i] - truth[:, i]) / np.sqrt(est.var[:, i])
            assert np.max(np.abs(z)) < STATE_Z_MAX, (seed, name, np.max(np.abs(z)))
        # the gyro's true turn-on bias is far outside the estimate's sigma: it was estimated
        i = est.state_names.index("bg00")
        drive = runs[seed]["drive"]
        b0 = drive.swarm_truth.by_id(drive.gyro.sensor_ids[0]).bias_ms2
        assert abs(b0) > 10 * np.sqrt(est.var[-1, i])


def test_without_aiding_the_aiding_files_change_nothing(runs):
    """The default path on a drive with gyro.csv and odometry.csv is bit-identical to the same
    drive without them."""
    drive = runs[SEEDS[0]]["drive"]
    with_files = runs[SEEDS[0]][()]
    bare = _smoothed(replace(drive, gyro=None, odometry=None), drive.swarm_truth, (), None)
    assert with_files["problem"].model.state_names == bare["problem"].model.state_names
    assert with_files["problem"].key == bare["problem"].key
    for field in ("data", "counts", "cpar", "sqrt_q", "x_lb", "x_ub"):
        assert np.array_equal(getattr(with_files["bundle"], field),
                              getattr(bare["bundle"], field)), field
    for key in ("rts", "est"):
        assert np.array_equal(with_files[key].x, bare[key].x)
        assert np.array_equal(with_files[key].var, bare[key].var)


def test_posterior_bound_with_aiding_is_tighter(runs):
    run = runs[SEEDS[0]]
    sig = {}
    for aid in ((), AIDED):
        _, info = drive_bound(run[aid]["problem"], run["drive"], [OUTAGE], sim=run["cfg"],
                              n_samples=0)
        sig[aid] = info["outages"][0]["planimetric_m"]["max_sigma"]
        if aid:
            assert info["source"]["gyro_bias"].endswith("random walk")
    assert sig[AIDED] < sig[()]


def test_each_odometer_sample_sits_at_its_own_delayed_time(runs):
    run = runs[SEEDS[0]]
    drive, problem, bundle = run["drive"], run[AIDED]["problem"], run[AIDED]["bundle"]
    delay = drive.swarm_truth.odometry["delay_s"]
    assert problem.odometer.delay_s == delay
    s = problem.odometer.slots
    tau, y, sw = bundle.data[-3 * s:].reshape(3, s, -1)       # per slot (the channel's layout)
    k0 = bundle.n_stages // 2
    k = k0 + int(np.argmax(sw[0, k0:] > 0))                     # a stage with a sample
    assert sw[0, k] > 0 and tau[0, k] > 0
    for i in np.flatnonzero(sw[:, k] > 0):
        t_sample = bundle.t_nodes[k] + tau[i, k]
        j = int(np.argmin(np.abs(drive.odometry.t - delay - t_sample)))
        assert abs(drive.odometry.t[j] - delay - t_sample) < 1e-9
        assert y[i, k] == drive.odometry.speed[j]


def test_bad_aiding_input_is_refused(runs):
    drive = runs[SEEDS[0]]["drive"]
    swarm = drive.swarm_truth
    with pytest.raises(ValueError, match="gyro.csv"):
        vehicle_problem(replace(drive, gyro=None), swarm, ProblemConfig(aiding=("gyro",)))
    with pytest.raises(ValueError, match="odometry.csv"):
        vehicle_problem(replace(drive, odometry=None), swarm,
                        ProblemConfig(aiding=("odometry",)))
    with pytest.raises(ValueError, match="gyro entries"):
        vehicle_problem(drive, Swarm(swarm.of_kind("accel").sensors),
                        ProblemConfig(aiding=("gyro",)))
    renamed = Swarm(swarm.of_kind("accel").sensors
                    + [replace(s, id="g_other") for s in swarm.of_kind("gyro").sensors])
    with pytest.raises(ValueError, match="g_other"):
        vehicle_problem(drive, renamed, ProblemConfig(aiding=("gyro",)))
    with pytest.raises(ValueError, match="aiding"):
        ProblemConfig(aiding=("compass",))


def test_odometer_zero_readings_near_motion_get_the_dead_band():
    t = np.arange(0.0, 10.0, 0.1)
    speed = np.where(t < 5.0, 0.0, 0.5)              # a standstill, then moving off
    sigma = 0.02
    out = odometer_sigmas(OdometrySamples(t=t, speed=speed, rate_hz=10.0), sigma)
    edge = (t < 5.0) & (t > 4.05)
    assert np.all(out[edge] == ODOMETRY_DEAD_BAND_MS / np.sqrt(3.0))
    assert np.all(out[t < 3.95] == sigma)            # the standstill pins the speed
    assert np.all(out[t >= 5.0] == sigma)
