"""The aiding sensors' measurement models (models.aiding, models.vehicle): a gyro axis and the
odometer against independent numpy computations, their Jacobians against finite differences."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from models import aiding, names
from models.sim import SimConfig
from models.sim.gyros import rate_readings
from models.sim.odometry import wheel_speeds
from models.sim.simulator import simulate_motion
from models.vehicle import VehicleConfig, VehicleParameters, vehicle_model

EARTH_RATE_RADS = 7.292115e-5      # rad/s, WGS84
ATOL_RATE = 1e-12                  # rad/s, two computations of the same rate
ATOL_SPEED = 1e-12                 # m/s
FD_STEP = 1e-6                     # central-difference step (scaled per state)
RTOL_JAC = 1e-6                    # finite differences against the analytic Jacobian
ORIGIN_DEG = (45.4064, 11.8768, 12.0)


def _gyro_numpy(euler, omega_b, lat_deg, axes, bias, scale):
    """Eq. (G) written independently: the rotation from scipy, the Earth rate by hand."""
    lat = np.radians(lat_deg)
    earth_n = EARTH_RATE_RADS * np.array([0.0, np.cos(lat), np.sin(lat)])
    mat_nb = Rotation.from_euler("ZYX", euler).as_matrix()          # yaw, pitch, roll
    w_ib = omega_b + np.einsum("nji,j->ni", mat_nb, earth_n)          # + mat_bn Omega_n
    return (w_ib @ axes.T) * scale + bias


@pytest.fixture(scope="module")
def model():
    return vehicle_model(VehicleConfig(n_sensors=2, n_gyros=3, odometer=True,
                                       gps_error_tau_s=30.0))


def _random_state(model, rng):
    x = rng.normal(size=model.nx) * 0.1
    sn = model.state_names
    x[sn.index("vx")] = 12.0
    x[sn.index("yaw")] = 1.2
    x[sn.index("odo_scale")] = 1.013
    return x


def _axes(rng, g):
    a = rng.normal(size=(g, 3))
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def test_gyro_readings_match_an_independent_computation():
    rng = np.random.default_rng(3)
    n, g = 50, 4
    euler = rng.uniform(-0.5, 0.5, size=(n, 3)) * [6, 1, 1]
    omega = rng.normal(size=(n, 3)) * 0.2
    axes, bias, scale = _axes(rng, g), rng.normal(size=g) * 0.01, 1 + rng.normal(size=g) * 0.01
    got = aiding.gyro_readings_np(euler, omega, ORIGIN_DEG, axes, bias, scale)
    want = _gyro_numpy(euler, omega, ORIGIN_DEG[0], axes, bias, scale)
    np.testing.assert_allclose(got, want, rtol=0, atol=ATOL_RATE)
    flat = aiding.gyro_readings_np(euler, omega, ORIGIN_DEG, axes, bias, scale,
                                   earth_rotation=False)
    np.testing.assert_allclose(flat, omega @ axes.T * scale + bias, rtol=0, atol=ATOL_RATE)


def test_gyro_model_matches_the_simulators_inertial_rate():
    """The estimator's eq. (G) from the Euler angles and the rate relative to ENU against the
    simulator's readings from its own inertial rate."""
    motion = simulate_motion(SimConfig(scenario="plain", duration_s=20.0, seed=2))
    ev = motion.evaluate(np.linspace(0.0, 20.0, 200), specific_force=False)
    rng = np.random.default_rng(4)
    axes, bias, scale = _axes(rng, 3), rng.normal(size=3) * 0.01, 1 + rng.normal(size=3) * 0.01
    got = aiding.gyro_readings_np(ev["euler"], ev["omega_b"], motion.origin_deg, axes, bias,
                                  scale)
    np.testing.assert_allclose(got, rate_readings(ev["omega_ib_b"], axes, bias, scale), rtol=0,
                               atol=ATOL_RATE)


def test_vehicle_gyro_and_odometer_at_an_offset(model):
    rng = np.random.default_rng(5)
    sn = model.state_names
    x = _random_state(model, rng)
    axes = _axes(rng, 3)
    scale = 1 + rng.normal(size=3) * 0.01
    origin = np.array([np.radians(ORIGIN_DEG[0]), np.radians(ORIGIN_DEG[1]), ORIGIN_DEG[2]])
    tau = 0.004
    euler = x[names.block(sn, names.EULER)]
    omega = x[names.block(sn, names.RATE)] + tau * x[names.block(sn, names.ANGULAR_ACCELERATION)]
    bias = x[names.block(sn, names.gyro_bias_names(3))]
    want = _gyro_numpy(euler[None, :], omega[None, :], ORIGIN_DEG[0], axes, bias, scale)[0]
    got = np.array(model.gyro(x, origin, axes.T, scale, tau)).ravel()
    np.testing.assert_allclose(got, want, rtol=0, atol=ATOL_RATE)
    k, vx, ax = x[sn.index("odo_scale")], x[sn.index("vx")], x[sn.index("ax")]
    assert abs(float(model.odometer(x, tau)) - k * (vx + tau * ax)) < ATOL_SPEED


def _fd_jacobian(fn, x, scale):
    cols = []
    for i in range(x.size):
        h = FD_STEP * scale[i]
        xp, xm = x.copy(), x.copy()
        xp[i] += h
        xm[i] -= h
        cols.append((np.asarray(fn(xp)).ravel() - np.asarray(fn(xm)).ravel()) / (2 * h))
    return np.column_stack(cols)


def test_jacobians_against_finite_differences(model):
    rng = np.random.default_rng(6)
    x = _random_state(model, rng)
    axes, scale = _axes(rng, 3), 1 + rng.normal(size=3) * 0.01
    origin = np.array([np.radians(ORIGIN_DEG[0]), np.radians(ORIGIN_DEG[1]), ORIGIN_DEG[2]])
    tau = 0.007
    step = np.maximum(np.abs(x), 1.0)
    fd = _fd_jacobian(lambda z: model.gyro(z, origin, axes.T, scale, tau), x, step)
    jac = np.array(model.gyro_jacobian(x, origin, axes.T, scale, tau))
    np.testing.assert_allclose(jac, fd, rtol=RTOL_JAC, atol=RTOL_JAC * np.abs(jac).max())
    fd = _fd_jacobian(lambda z: model.odometer(z, tau), x, step)
    jac = np.array(model.odometer_jacobian(x, tau))
    np.testing.assert_allclose(jac, fd, rtol=RTOL_JAC, atol=RTOL_JAC * np.abs(jac).max())


def test_aiding_states_follow_the_accelerometer_biases(model):
    sn = model.state_names
    base = names.state_names(2, True, True)
    assert sn == base[:-3] + ("bg00", "bg01", "bg02", "odo_scale") + base[-3:]
    assert names.state_names(2, True, True, n_gyros=0, odometer=False) == base
    assert model.noise_names[-6:-3] == ("w_bg00", "w_bg01", "w_bg02")


def test_gyro_bias_walks_and_odometer_scale_holds(model):
    """Over a step the gyro biases move by their noise input only, the scale not at all."""
    rng = np.random.default_rng(7)
    x = _random_state(model, rng)
    w = np.zeros(model.nw)
    iw = model.noise_names.index("w_bg01")
    w[iw] = 2e-4
    dt = 0.01
    x1 = np.array(model.step(x, w, dt, VehicleParameters().vector())).ravel()
    sn = model.state_names
    for name, moved in (("bg00", 0.0), ("bg01", 2e-4 * dt), ("bg02", 0.0), ("odo_scale", 0.0)):
        i = sn.index(name)
        assert abs(x1[i] - x[i] - moved) < 1e-15


def test_odometer_sigma_adds_the_quantisation_variance():
    """``res^2/12`` is the variance that rounding to a resolution adds (checked empirically)."""
    rng = np.random.default_rng(8)
    res, noise = 0.05, 0.02
    true = rng.uniform(0, 30, size=200_000)
    read = np.round((true + rng.normal(size=true.size) * noise) / res) * res
    measured = np.std(read - true)
    assert abs(aiding.odometer_sigma(noise, res) - measured) < 2e-4      # m/s
    assert aiding.odometer_sigma(noise, None) == noise


def test_odometer_times_shift_by_the_delay():
    np.testing.assert_allclose(aiding.odometer_times([1.0, 2.0], 0.04), [0.96, 1.96])


# --- standstill (Z) and the rear wheels' yaw rate (W) ----------------------------------------
def _state_value(model, x, name, tau):
    """A state's value ``tau`` s on, to first order, by name (the derivative's state by hand)."""
    rate_of = {"vx": "ax", "vy": "ay", "vz": "az", "wx": "alx", "wy": "aly", "wz": "alz"}
    sn = model.state_names
    return x[sn.index(name)] + tau * x[sn.index(rate_of[name])]


def test_standstill_and_wheel_models_at_an_offset(model):
    rng = np.random.default_rng(9)
    x = _random_state(model, rng)
    tau = 0.013
    fns = aiding.state_aiding_functions(model.state_names)
    want = [_state_value(model, x, n, tau) for n in ("vx", "vy", "vz", "wx", "wy", "wz")]
    np.testing.assert_allclose(np.array(fns["standstill"](x, tau)).ravel(), want, rtol=0,
                               atol=ATOL_SPEED)
    k = x[model.state_names.index("odo_scale")]
    assert abs(float(fns["wheels"](x, tau)) - k * _state_value(model, x, "wz", tau)) < ATOL_RATE


def test_standstill_without_an_odometer_has_no_wheel_model():
    sn = vehicle_model(VehicleConfig(n_sensors=2)).state_names
    assert set(aiding.state_aiding_functions(sn)) == {"standstill", "standstill_jacobian"}


def test_standstill_and_wheel_jacobians_against_finite_differences(model):
    rng = np.random.default_rng(10)
    x = _random_state(model, rng)
    tau = 0.009
    step = np.maximum(np.abs(x), 1.0)
    fns = aiding.state_aiding_functions(model.state_names)
    for key in ("standstill", "wheels"):
        fd = _fd_jacobian(lambda z: fns[key](z, tau), x, step)
        jac = np.array(fns[key + "_jacobian"](x, tau))
        np.testing.assert_allclose(jac, fd, rtol=RTOL_JAC, atol=RTOL_JAC * np.abs(jac).max())


def test_wheel_yaw_rate_matches_the_simulators_wheels():
    """(v_rr - v_rl) / B from the simulator's own wheel speeds is the body's yaw rate."""
    motion = simulate_motion(SimConfig(scenario="plain", duration_s=20.0, seed=2))
    ev = motion.evaluate(np.linspace(0.0, 20.0, 200), specific_force=False)
    track, base = 1.7, 3.3                                   # m
    wheels = wheel_speeds(ev["v_b"], ev["omega_b"], track, base)
    np.testing.assert_allclose(aiding.wheel_yaw_rate_np(wheels) / track, ev["omega_b"][:, 2],
                               rtol=0, atol=ATOL_RATE)
    assert np.ptp(ev["omega_b"][:, 2]) > 1e-3                # rad/s: the drive turns


def test_wheel_yaw_rate_sigma_is_two_wheels_over_the_track():
    """Empirically: two independently noisy, rounded wheels, differenced, over the track."""
    rng = np.random.default_rng(11)
    res, noise, track = 0.01, 0.03, 1.6
    true = rng.uniform(5, 25, size=(200_000, 4))
    read = np.round((true + rng.normal(size=true.shape) * noise) / res) * res
    err = (aiding.wheel_yaw_rate_np(read) - aiding.wheel_yaw_rate_np(true)) / track
    assert abs(aiding.wheel_yaw_rate_sigma(noise, res, track) - np.std(err)) < 2e-4   # rad/s
