"""Standstills and the rear wheels' yaw rate in the estimator (mhe.standstill, the
``standstill`` and ``wheels`` aiding channels): the detectors find the simulator's standstill
from the CAN speed and from the swarm's variance and nothing in motion, the standstill channel
pins the velocity where GPS is hidden, and the wheels' yaw rate holds the heading of one IMU
through an outage better than the CAN speed alone."""
from dataclasses import replace

import numpy as np
import pytest

from mhe import standstill as ss
from mhe.bound import drive_bound, truth_states
from mhe.ekf import ekf_rts
from mhe.initialise import initialise
from mhe.aiding_channels import ODOMETRY_DEAD_BAND_MS, WheelAiding, wheel_samples
from mhe.problem import ProblemConfig, vehicle_problem
from mhe.reconstruct import outage_mask, smooth_from
from models.records import OdometrySamples
from models.sim import SimConfig
from models.sim.odometry import OdometrySpec
from models.sim.simulator import simulate

STILL_SPEED_MS = 1e-6        # m/s: the simulator's van stands (exactly 0 up to rounding)
MIN_COVERED = 0.7            # of the true standstill found by a detector
SEEDS = (1, 2, 3)
VELOCITY_GAIN = 0.5          # the standstill channel at least halves the velocity error there
STILL_OUTAGE = (1.0, 10.0)   # s, GPS hidden over the standstill and the drive-off
WHEEL_OUTAGE = (15.0, 25.0)  # s
PLANIMETRIC_GAIN = 0.7       # wheels: the mean of the max planimetric error at most this times


def _drive(seed, duration_s=30.0, **kw):
    cfg = SimConfig(scenario="plain", duration_s=duration_s, seed=seed, odometry=True, **kw)
    return cfg, simulate(cfg)


@pytest.fixture(scope="module")
def drives():
    return {seed: _drive(seed) for seed in SEEDS}


def _true_standstill(drive):
    """The truth's standstill at the start, (0, end) s, and the truth's speed (N,) m/s."""
    speed = np.linalg.norm(drive.truth.v_n, axis=1)
    end = drive.truth.t[np.argmax(speed > STILL_SPEED_MS)]
    return end, speed


def _check_found(drive, intervals):
    end, speed = _true_standstill(drive)
    assert end > 3.0                                        # s: the drive starts standing
    assert len(intervals) == 1, intervals                   # and no standstill in motion
    inside = ss.covered(drive.truth.t, intervals)
    assert np.all(speed[inside] <= STILL_SPEED_MS), speed[inside].max()
    found = np.diff(intervals, axis=1).sum()
    assert found >= MIN_COVERED * end, (found, end)


def test_can_detector_finds_the_standstill_and_nothing_in_motion(drives):
    for seed in SEEDS:
        _, drive = drives[seed]
        odo = drive.odometry
        _check_found(drive, ss.from_can(odo.t, odo.speed, odo.resolution_ms))


def test_variance_detector_finds_the_standstill_and_nothing_in_motion(drives):
    for seed in SEEDS:
        _, drive = drives[seed]
        sigma = np.full(len(drive.sensor_ids),
                        drive.noise_density_ms2_rthz * np.sqrt(drive.accel_rate_hz))
        _check_found(drive, ss.from_variance(drive.accel_t, drive.accel, sigma,
                                             drive.accel_rate_hz))


def test_variance_detector_ignores_one_noisy_sensor(drives):
    _, drive = drives[SEEDS[0]]
    sigma = np.full(len(drive.sensor_ids),
                    drive.noise_density_ms2_rthz * np.sqrt(drive.accel_rate_hz))
    accel = drive.accel.copy()
    rng = np.random.default_rng(4)
    accel[:, 0] += rng.normal(size=len(accel)) * 20 * sigma[0]
    _check_found(drive, ss.from_variance(drive.accel_t, accel, sigma, drive.accel_rate_hz))


def test_variance_detector_finds_nothing_when_the_noise_is_underrated(drives):
    """Vibration above the sigma it is given (an idling engine): no standstill, not a wrong one."""
    _, drive = drives[SEEDS[0]]
    sigma = np.full(len(drive.sensor_ids),
                    drive.noise_density_ms2_rthz * np.sqrt(drive.accel_rate_hz))
    assert len(ss.from_variance(drive.accel_t, drive.accel, sigma / 3, drive.accel_rate_hz)) == 0


def test_can_stops_are_cut_at_their_moving_ends_and_short_ones_dropped():
    cfg = ss.StandstillConfig()
    t = np.arange(0.0, 40.0, 0.1)
    speed = np.full(t.size, 5.0)
    speed[(t >= 10.0) & (t <= 20.0)] = 0.0          # a stop
    speed[(t >= 25.0) & (t <= 27.0)] = 0.0          # too short once its ends are cut
    speed[t >= 35.0] = 0.0                          # standing at the end of the record
    got = ss.from_can(t, speed, None, cfg)
    want = [[10.0 + cfg.edge_s, 20.0 - cfg.edge_s], [35.0 + cfg.edge_s, t[-1]]]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    # a reading within half the resolution of 0 is a zero
    speed[(t >= 10.0) & (t <= 20.0)] = 0.001
    np.testing.assert_allclose(ss.from_can(t, speed, 0.01, cfg), want, rtol=0, atol=1e-9)


def test_standstill_config_refuses_bad_values():
    with pytest.raises(ValueError, match="variance_ratio"):
        ss.StandstillConfig(variance_ratio=0.9)
    with pytest.raises(ValueError, match="edge_s"):
        ss.StandstillConfig(edge_s=-1.0)


def test_pseudo_measurements_cover_the_intervals():
    t = ss.pseudo_times([[0.0, 1.0], [5.0, 5.25]], 10.0)
    np.testing.assert_allclose(t, np.r_[np.linspace(0.0, 1.0, 11), 5.0, 5.125, 5.25])


def _smoothed(drive, aiding, outage, cfg):
    problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig(aiding=aiding))
    keep = outage_mask(drive.gps.t, [outage])
    bundle = problem.bundle(drive, keep)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]), keep)
    _, rts = ekf_rts(problem, bundle, x0, p0)
    est = smooth_from(problem, bundle, x0, p0, [("ekf+rts", lambda: rts)])
    assert est.info["status"] == "ok"
    return problem, est, truth_states(problem, drive, bundle.t_nodes, sim=cfg)[0]


@pytest.mark.parametrize("source", ["can", "variance"])
def test_standstill_channel_reduces_the_velocity_error_there(source):
    cfg, drive = _drive(1, duration_s=20.0)
    base = ("odometry",) if source == "can" else ()
    if source == "variance":
        drive = replace(drive, odometry=None)
    end, _ = _true_standstill(drive)
    err = {}
    for aiding in (base, base + ("standstill",)):
        problem, est, truth = _smoothed(drive, aiding, STILL_OUTAGE, cfg)
        sel = est.t < end
        iv = [est.state_names.index(n) for n in ("vx", "vy", "vz")]
        err[aiding] = float(np.sqrt(np.mean((est.x[sel][:, iv] - truth[sel][:, iv]) ** 2)))
    assert problem.standstill.source == source and len(problem.standstill.intervals) == 1
    assert err[base + ("standstill",)] < VELOCITY_GAIN * err[base], err


def test_without_standstill_or_wheels_the_problem_is_as_before(drives):
    _, drive = drives[SEEDS[0]]
    problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig(aiding=("odometry",)))
    assert problem.standstill is None and problem.wheels is None
    assert [c.name for c in problem.channels()] == ["swarm", "gps", "odometry"]
    plain = vehicle_problem(drive, drive.swarm_truth)
    assert [c.name for c in plain.channels()] == ["swarm", "gps"]


def test_wheels_need_odometry():
    with pytest.raises(ValueError, match="'wheels' needs 'odometry'"):
        ProblemConfig(aiding=("wheels",))


def test_wheel_samples_in_the_dead_band_have_no_weight():
    t = np.arange(4) * 0.02
    wheels = np.array([[5.0, 5.1, 5.0, 5.1], [0.0, 0.25, 0.0, 0.3], [0.0, 0.0, 0.0, 0.0],
                       [1.0, 1.2, 1.0, 1.2]])
    odo = OdometrySamples(t=t, speed=wheels[:, :2].mean(axis=1), rate_hz=50.0, wheels=wheels,
                          track_m=1.6)
    s = wheel_samples(odo, 0.04, WheelAiding(1.6, 0.02, 1))
    assert np.array_equal(s.sw[:, 0] > 0, np.all(wheels[:, :2] >= ODOMETRY_DEAD_BAND_MS, axis=1))
    np.testing.assert_allclose(s.y[[0, 3], 0], [0.1 / 1.6, 0.2 / 1.6])
    np.testing.assert_allclose(s.t, t - 0.04)


def test_wheels_reduce_the_yaw_error_of_one_imu_through_an_outage():
    """One IMU (no lever arms: the yaw rate is weakly observed) with the CAN speed, with and
    without the rear wheels' yaw rate; seeds 1-3, 45-s plain drives, 25-s outage."""
    yaw, plan = {}, {}
    for seed in SEEDS:
        cfg = SimConfig(scenario="plain", duration_s=45.0, seed=seed, placement="triad",
                        odometry=OdometrySpec(wheels=True))
        drive = simulate(cfg)
        for aiding in (("odometry",), ("odometry", "wheels")):
            _, est, truth = _smoothed(drive, aiding, WHEEL_OUTAGE, cfg)
            sn = est.state_names
            sel = (est.t >= WHEEL_OUTAGE[0]) & (est.t < sum(WHEEL_OUTAGE))
            i, e, n = sn.index("yaw"), sn.index("e"), sn.index("n")
            yaw[seed, aiding] = float(np.sqrt(np.mean((est.x[sel, i] - truth[sel, i]) ** 2)))
            plan[seed, aiding] = float(np.max(np.hypot(est.x[sel, e] - truth[sel, e],
                                                       est.x[sel, n] - truth[sel, n])))
    for seed in SEEDS:
        assert yaw[seed, ("odometry", "wheels")] < yaw[seed, ("odometry",)], (seed, yaw)
    mean = {a: np.mean([plan[s, a] for s in SEEDS]) for a in (("odometry",),
                                                             ("odometry", "wheels"))}
    assert mean[("odometry", "wheels")] < PLANIMETRIC_GAIN * mean[("odometry",)], mean


def test_posterior_bound_sees_the_standstill_and_the_wheels():
    """One IMU through an outage over the drive-off: each channel tightens the bound."""
    cfg = SimConfig(scenario="plain", duration_s=30.0, seed=1, placement="triad",
                    odometry=OdometrySpec(wheels=True))
    drive = simulate(cfg)
    sig = {}
    for aiding in (("odometry",), ("odometry", "standstill"), ("odometry", "wheels")):
        problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig(aiding=aiding))
        _, info = drive_bound(problem, drive, [(1.0, 20.0)], sim=cfg, n_samples=0)
        sig[aiding] = info["outages"][0]["planimetric_m"]["max_sigma"]
    assert sig[("odometry", "standstill")] < sig[("odometry",)], sig
    assert sig[("odometry", "wheels")] < sig[("odometry",)], sig
