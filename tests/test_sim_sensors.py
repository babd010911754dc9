"""Sensor simulation: noise statistics, saturation, quantisation, GPS, reference, placement."""
import dataclasses
import json

import numpy as np
import pytest

from models import swarm as swarm_model
from models.records import NavTrack, SensorCalibration, Swarm
from models.sim import (ACCEL_PRESETS, GPS_PRESETS, AccelSpec, GpsSpec, SimConfig, VAN_BOX,
                        simulate, simulate_motion, truth_track, white_noise_std)
from models.sim import gps as gps_sim
from models.sim.simulator import jittered_readings

SEED = 11
DURATION_S = 60.0
STD_REL_TOL = 0.03            # white-noise std within 3 % (>= 6000 samples per sensor)
JITTER_REL_TOL = 0.01         # Taylor step to the jittered instant vs exact evaluation, as a
                              # fraction of the white noise's std
LEVER_TOL_M = 1e-9


def _clean(drive, motion, t=None):
    """Noise-free readings of the drive's true sensors at the time stamps."""
    t = drive.accel_t if t is None else t
    _, terms = truth_track(motion, t)
    st = drive.swarm_truth
    return swarm_model.readings_np(terms["f_o"], terms["m"], st.positions(), st.axes(),
                                   st.biases(), st.scales())


def _quiet(spec: AccelSpec, **kw) -> AccelSpec:
    base = dict(bias_walk_ms2_rts=0.0, lsb_ms2=0.0, jitter_sigma_s=0.0, range_ms2=1e3)
    return dataclasses.replace(spec, **{**base, **kw})


@pytest.mark.parametrize("preset", sorted(ACCEL_PRESETS))
def test_white_noise_has_the_datasheet_density(preset):
    spec = _quiet(ACCEL_PRESETS[preset])
    cfg = SimConfig(scenario="plain", duration_s=DURATION_S, accel=spec, seed=SEED,
                    reference=None, gps=None)
    drive = simulate(cfg)
    residual = drive.accel - _clean(drive, simulate_motion(cfg))
    expected = white_noise_std(spec.densities(len(drive.sensor_ids)), cfg.accel_rate_hz)
    assert np.all(np.abs(residual.std(axis=0) / expected - 1) < STD_REL_TOL)
    assert np.abs(residual.mean(axis=0)).max() < 4 * expected.max() / np.sqrt(len(residual))
    # ADXL355 at 100 Hz: 25 ug/sqrt(Hz) * 10 sqrt(Hz) = 2.45e-3 m/s^2
    if preset == "adxl355":
        assert expected[0] == pytest.approx(25e-6 * 9.80665 * 10)


def test_bias_instability_is_a_random_walk_from_the_turn_on_bias():
    spec = _quiet(ACCEL_PRESETS["mpu6050"], bias_walk_ms2_rts=1e-3,
                  noise_density_ms2_rthz=1e-9)
    cfg = SimConfig(scenario="plain", duration_s=DURATION_S, n_sensors=40, accel=spec,
                    seed=SEED, reference=None, gps=None)
    drive = simulate(cfg)
    drift = drive.accel - _clean(drive, simulate_motion(cfg))
    assert np.abs(drift[0]).max() < 1e-4                         # b(0) is the turn-on bias
    # Var(b(T) - b(0)) = rate^2 T over 40 sensors
    std_end = drift[-1].std()
    assert std_end == pytest.approx(1e-3 * np.sqrt(DURATION_S), rel=0.35)


def test_saturation_and_quantisation_are_applied():
    spec = dataclasses.replace(ACCEL_PRESETS["adxl345"], range_ms2=5.0)
    drive = simulate(SimConfig(scenario="plain", duration_s=30.0, accel=spec, seed=SEED,
                               reference=None))
    a = drive.accel
    assert np.abs(a).max() <= 5.0 + spec.lsb_ms2 / 2
    assert (np.abs(a) > 5.0 - spec.lsb_ms2).mean() > 0.05          # gravity saturates some
    steps = a / spec.lsb_ms2
    assert np.abs(steps - np.round(steps)).max() < 1e-6
    assert drive.range_ms2 == 5.0


def test_jittered_instants_match_exact_evaluation():
    spec = dataclasses.replace(ACCEL_PRESETS["mpu6050"], jitter_sigma_s=1e-4)
    cfg = SimConfig(scenario="calibration", duration_s=30.0, accel=spec, seed=SEED)
    motion = simulate_motion(cfg)
    drive = simulate(cfg)
    t = drive.accel_t
    clean = _clean(drive, motion)
    jitter = np.random.default_rng(0).normal(0.0, 1e-4, size=clean.shape)
    fast = jittered_readings(t, clean, jitter)
    sensor = 3
    exact = _clean(drive, motion, t + jitter[:, sensor])[:, sensor]
    inner = slice(1, -1)
    error = np.abs(fast[inner, sensor] - exact[inner]).max()
    effect = np.abs(exact[inner] - clean[inner, sensor]).max()
    assert error < JITTER_REL_TOL * white_noise_std(spec.noise_density_ms2_rthz, 100.0)
    assert error < 0.05 * effect


def test_gps_outages_rate_and_lever_arm():
    exact = GpsSpec("exact", 0.0, 0.0, 0.0, 0.0, 10.0)
    cfg = SimConfig(scenario="plain", duration_s=120.0, gps=exact, seed=SEED,
                    outages=((20.0, 10.0), (50.0, 5.0)), outage_period_s=None, reference=None)
    drive = simulate(cfg)
    t = drive.gps.t
    assert not np.any(((t >= 20) & (t < 30)) | ((t >= 50) & (t < 55)))
    assert len(t) == 1200 - 100 - 50
    assert np.allclose(np.diff(t)[np.diff(t) < 1], 0.1)
    motion = simulate_motion(cfg)
    ev = motion.evaluate(t, specific_force=False)
    antenna = ev["p_n"] + ev["mat_nb"] @ np.array(cfg.antenna_b)
    assert np.abs(drive.gps.p_n - antenna).max() < LEVER_TOL_M
    periodic = gps_sim.outage_windows(((30.0, 20.0),), 60.0, 200.0)
    assert periodic == [(30.0, 50.0), (90.0, 110.0), (150.0, 170.0)]


def test_gps_errors_are_gauss_markov_plus_white():
    rng = np.random.default_rng(SEED)
    dt, tau, sigma = 0.1, 30.0, 0.02
    x = gps_sim.gauss_markov(400_000, dt, [sigma], tau, rng)[:, 0]
    assert x.std() == pytest.approx(sigma, rel=0.1)
    lag = int(tau / dt)
    rho = np.corrcoef(x[:-lag], x[lag:])[0, 1]
    assert rho == pytest.approx(np.exp(-1), abs=0.1)
    spec = GPS_PRESETS["rtk"]
    assert spec.sigma_h == pytest.approx(0.02, rel=0.05)
    assert spec.sigma_v == pytest.approx(0.03, rel=0.05)
    drive = simulate(SimConfig(scenario="plain", duration_s=30.0, seed=SEED, reference=None))
    assert np.all(drive.gps.sigma_h == spec.sigma_h) and np.all(drive.gps.sigma_v == spec.sigma_v)


def test_reference_has_tactical_errors():
    drive = simulate(SimConfig(scenario="mountain", duration_s=120.0, seed=SEED))
    ref, tru = drive.reference, drive.truth
    assert np.allclose(ref.t, tru.t)
    dp = np.linalg.norm(ref.p_n - tru.p_n, axis=1)
    assert 0.001 < np.sqrt(np.mean(dp ** 2)) < 0.15
    datt = np.degrees(np.angle(np.exp(1j * (ref.euler - tru.euler))))
    assert np.abs(datt[:, 1:]).max() < 0.05 and np.abs(datt[:, 0]).max() < 0.1
    gyro = ref.omega_b - tru.omega_b
    assert np.degrees(gyro.std(axis=0)).max() < 0.05 and gyro.std() > 0
    assert np.all(np.abs(tru.euler[:, 0]) <= np.pi)


def test_same_seed_same_drive_other_seed_other_drive():
    cfg = SimConfig(scenario="plain", duration_s=30.0, seed=SEED, outages=((10.0, 5.0),))
    a, b = simulate(cfg), simulate(cfg)
    for x, y in ((a.accel, b.accel), (a.gps.p_n, b.gps.p_n), (a.truth.p_n, b.truth.p_n),
                 (a.reference.euler, b.reference.euler), (a.swarm_truth.positions(),
                                                          b.swarm_truth.positions())):
        assert np.array_equal(x, y)
    c = simulate(dataclasses.replace(cfg, seed=SEED + 1))
    assert not np.allclose(a.accel, c.accel)
    assert not np.allclose(a.truth.p_n, c.truth.p_n)
    # more sensors: the road and the GPS errors stay the same
    d = simulate(dataclasses.replace(cfg, n_sensors=4))
    assert np.array_equal(a.truth.p_n, d.truth.p_n) and np.array_equal(a.gps.p_n, d.gps.p_n)


def test_random_placement_and_swarm_truth():
    drive = simulate(SimConfig(scenario="plain", duration_s=10.0, n_sensors=30, seed=SEED,
                               reference=None))
    st = drive.swarm_truth
    assert drive.sensor_ids == [f"a{i:02d}" for i in range(30)] == st.ids
    pos = st.positions()
    for k, (lo, hi) in enumerate(VAN_BOX):
        assert np.all((pos[:, k] >= lo) & (pos[:, k] <= hi))
    assert np.allclose(np.linalg.norm(st.axes(), axis=1), 1.0)
    spec = ACCEL_PRESETS["adxl355"]
    assert 0.3 * spec.bias_sigma_ms2 < st.biases().std() < 2 * spec.bias_sigma_ms2


def test_placement_from_a_swarm_applies_misalignment():
    rng = np.random.default_rng(SEED)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    nominal = Swarm([SensorCalibration(id=f"s{i}", position_m=np.array([1.0, 0.0, 0.5]),
                                       axis=a) for i, a in enumerate(axes)])
    spec = ACCEL_PRESETS["mpu6050"]
    drive = simulate(SimConfig(scenario="plain", duration_s=5.0, placement=nominal,
                               accel="mpu6050", seed=SEED, reference=None, gps=None))
    st = drive.swarm_truth
    assert st.ids == nominal.ids and np.allclose(st.positions(), nominal.positions())
    angle = np.arccos(np.clip(np.sum(st.axes() * axes, axis=1), -1, 1))
    # two tangent components of N(0, sigma): E[angle^2] = 2 sigma^2
    assert np.sqrt(np.mean(angle ** 2)) == pytest.approx(np.sqrt(2) * spec.misalignment_sigma_rad,
                                                         rel=0.15)


def test_accel_spec_from_dict_and_file(tmp_path):
    spec = AccelSpec.from_dict({"base": "adxl355", "noise_density_ms2_rthz": 1e-4})
    assert spec.noise_density_ms2_rthz == 1e-4 and spec.range_ms2 == ACCEL_PRESETS["adxl355"].range_ms2
    with pytest.raises(ValueError, match="unknown accelerometer spec key"):
        AccelSpec.from_dict({"base": "adxl355", "noise": 1.0})
    with pytest.raises(ValueError, match="misses"):
        AccelSpec.from_dict({"name": "x", "noise_density_ms2_rthz": 1e-4})
    with pytest.raises(ValueError, match="noise_density_ms2_rthz"):
        AccelSpec.from_dict({"base": "adxl355", "noise_density_ms2_rthz": -1.0})
    path = tmp_path / "spec.json"
    path.write_text(json.dumps(dataclasses.asdict(ACCEL_PRESETS["mpu6050"])))
    assert AccelSpec.from_file(path) == ACCEL_PRESETS["mpu6050"]
    toml = tmp_path / "spec.toml"
    toml.write_text('base = "adxl345"\nrange_ms2 = 19.6\n')
    assert AccelSpec.from_file(toml).range_ms2 == 19.6


@pytest.mark.parametrize("kwargs,match", [
    (dict(accel="adxl999"), "unknown accelerometer preset"),
    (dict(gps="rtx"), "unknown GPS preset"),
    (dict(duration_s=0.0), "duration_s must be a positive"),
    (dict(duration_s=100.0, outages=((90.0, 20.0),)), "beyond the drive"),
    (dict(outages=((-1.0, 20.0),)), "start must be >= 0"),
    (dict(outages=((10.0, 20.0),), outage_period_s=15.0), "must exceed the outage length"),
    (dict(scenario="highway"), "scenario must be one of"),
    (dict(n_sensors=0), "n_sensors"),
    (dict(scenario="recorded"), "needs SimConfig.recorded"),
    (dict(accel_rate_hz=5000.0), "exceeds"),
])
def test_bad_configurations_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SimConfig(**kwargs)


def _synthetic_track(duration=40.0, rate=20.0):
    """A van circling at 10 m/s on a 200 m radius, climbing 1 %, rolled 1 deg."""
    t = 1000.0 + np.arange(0.0, duration, 1 / rate)              # not starting at 0
    r, v = 200.0, 10.0
    ang = v * (t - t[0]) / r
    p = np.stack([r * np.sin(ang), r * (1 - np.cos(ang)), 0.01 * v * (t - t[0])], axis=1)
    yaw = np.angle(np.exp(1j * ang))                             # wrapped
    euler = np.stack([yaw, np.full_like(t, -0.01), np.full_like(t, np.radians(1.0))], axis=1)
    zeros = np.zeros_like(p)
    return NavTrack(t=t, p_n=p, euler=euler, v_n=zeros, omega_b=zeros, f_b=zeros)


def test_recorded_track_becomes_the_motion():
    track = _synthetic_track()
    origin = (37.4, -122.1, 30.0)
    cfg = SimConfig(scenario="recorded", duration_s=600.0, recorded=(track, origin), seed=SEED)
    drive = simulate(cfg)
    assert drive.origin_deg == origin
    assert drive.duration_s == pytest.approx(40.0 - 0.05, abs=0.02)   # cut to the track
    tru = drive.truth
    ref_p = np.interp(tru.t, track.t - track.t[0], track.p_n[:, 0])
    assert np.abs(tru.p_n[:, 0] - ref_p).max() < 0.05
    speed = np.linalg.norm(tru.v_n, axis=1)
    assert np.abs(speed[20:-20] - 10.0 * np.sqrt(1 + 1e-4)).max() < 0.01
    assert np.abs(tru.omega_b[20:-20, 2] * np.cos(np.radians(1.0)) - 0.05).max() < 1e-3
    assert drive.accel.shape == (len(tru.t), 12)


@pytest.mark.parametrize("vehicle_model", ["kinematic", "road"])
def test_recorded_motion_states_its_road_and_takes_a_bound(vehicle_model):
    """The recorded motion's road, as the road scenarios state theirs: the grade from the
    track's climb, the bank from its roll; the bound about the truth then runs on it, with the
    road model's reference line the track's own path (a recorded track has no road design)."""
    from mhe.bound import drive_bound
    from mhe.problem import ProblemConfig, vehicle_problem
    from models.sim import simulate_motion
    track = _synthetic_track(duration=12.0)
    cfg = SimConfig(scenario="recorded", duration_s=12.0, recorded=(track, (37.4, -122.1, 30.0)),
                    seed=SEED, n_sensors=6, reference=None)
    info = simulate_motion(cfg).info
    inner = slice(len(info["grade"]) // 10, -len(info["grade"]) // 10)
    np.testing.assert_allclose(info["grade"][inner], 0.01, atol=1e-4)
    np.testing.assert_allclose(info["superelevation"][inner], -np.tan(np.radians(1.0)),
                               atol=1e-6)
    drive = simulate(cfg)
    problem = vehicle_problem(drive, drive.swarm_truth,
                              ProblemConfig(compile=False, vehicle_model=vehicle_model))
    est, binfo = drive_bound(problem, drive, [(4.0, 4.0)], sim=cfg, n_samples=5, seed=1)
    assert binfo["source"]["road"] == "simulator road (bank, grade)"
    if vehicle_model == "road":
        assert binfo["source"]["road_model"] == "the path's course and curvature, no offset"
    assert np.all(np.isfinite(est.var)) and np.all(est.var > 0)


def test_same_sensors_keeps_the_true_parameters_of_an_earlier_drive():
    from models.sim import SimConfig, simulate
    first = simulate(SimConfig(scenario="plain", duration_s=20.0, n_sensors=4, seed=3))
    again = simulate(SimConfig(scenario="plain", duration_s=20.0, seed=4,
                               placement=first.swarm_truth, same_sensors=True))
    nominal = simulate(SimConfig(scenario="plain", duration_s=20.0, seed=4,
                                 placement=first.swarm_truth))
    for a, b in ((first.swarm_truth, again.swarm_truth),):
        np.testing.assert_array_equal(a.positions(), b.positions())
        np.testing.assert_allclose(a.axes(), b.axes(), rtol=0, atol=1e-15)   # re-normalised
        np.testing.assert_array_equal(a.biases(), b.biases())
        np.testing.assert_array_equal(a.scales(), b.scales())
    assert not np.array_equal(nominal.swarm_truth.biases(), first.swarm_truth.biases())
    with pytest.raises(ValueError, match="same_sensors"):
        SimConfig(same_sensors=True)
