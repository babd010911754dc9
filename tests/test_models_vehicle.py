"""The vehicle model: Jacobians, exact cases, steady states of the suspension, configuration."""
import numpy as np
import pytest

from models import names
from models.vehicle import VehicleConfig, VehicleParameters, noise_names, vehicle_model

FD_STEP = 1e-6
ATOL_JAC = 1e-5
ATOL_CIRCLE_M = 1e-6        # RK4 at 100 Hz on a 10-s circle
THETA = VehicleParameters().vector()
ORIGIN = np.array([np.radians(45.4), np.radians(11.9), 12.0])


def state(model, **values):
    x = np.zeros(model.nx)
    for k, v in values.items():
        x[model.index(k)[0]] = v
    return x


def propagate(model, x, seconds, dt=0.01, w=None):
    w = np.zeros(model.nw) if w is None else w
    for _ in range(int(round(seconds / dt))):
        x = np.array(model.step(x, w, dt, THETA)).ravel()
    return x


def finite_difference(fun, x0):
    y0 = np.asarray(fun(x0)).ravel()
    jac = np.zeros((y0.size, x0.size))
    for j in range(x0.size):
        hi, lo = x0.copy(), x0.copy()
        hi[j] += FD_STEP
        lo[j] -= FD_STEP
        jac[:, j] = (np.asarray(fun(hi)).ravel() - np.asarray(fun(lo)).ravel()) / (2 * FD_STEP)
    return jac


@pytest.mark.parametrize("config", [VehicleConfig(n_sensors=3),
                                    VehicleConfig(n_sensors=2, nonholonomic="hard", attitude="kinematic")])
def test_jacobians_match_finite_differences(config):
    model = vehicle_model(config)
    rng = np.random.default_rng(21)
    x = rng.normal(size=model.nx) * 0.1
    x[model.index("vx")[0]] = 12.0
    w = rng.normal(size=model.nw) * 0.1
    jx, jw = model.step_jacobian(x, w, 0.01, THETA)
    np.testing.assert_allclose(np.array(jx), finite_difference(
        lambda z: model.step(z, w, 0.01, THETA), x), atol=ATOL_JAC)
    np.testing.assert_allclose(np.array(jw), finite_difference(
        lambda z: model.step(x, z, 0.01, THETA), w), atol=ATOL_JAC)
    s = config.n_sensors
    pos, axes, scale = rng.normal(size=(3, s)), rng.normal(size=(3, s)), np.ones(s)
    np.testing.assert_allclose(np.array(model.accel_jacobian(x, ORIGIN, pos, axes, scale)),
                               finite_difference(lambda z: model.accel(z, ORIGIN, pos, axes, scale), x),
                               atol=ATOL_JAC)
    antenna = np.array([0.5, 0.1, 1.9])
    np.testing.assert_allclose(np.array(model.gps_jacobian(x, antenna)),
                               finite_difference(lambda z: model.gps(z, antenna), x), atol=ATOL_JAC)


def test_constant_turn_is_a_circle():
    """Kinematic model, constant speed and yaw rate: the exact solution is a circle."""
    model = vehicle_model(VehicleConfig(n_sensors=0, nonholonomic="hard", attitude="kinematic"))
    v, wz, t_end = 15.0, 0.2, 10.0
    x = propagate(model, state(model, vx=v, wz=wz), t_end)
    radius = v / wz
    expected = [radius * np.sin(wz * t_end), radius * (1 - np.cos(wz * t_end)), 0.0]
    np.testing.assert_allclose(x[model.index("e", "n", "u")], expected, atol=ATOL_CIRCLE_M)
    assert abs(x[model.index("yaw")[0]] - wz * t_end) < 1e-12
    assert abs(x[model.index("s")[0]] - v * t_end) < 1e-9


def test_pitch_sign_convention_in_the_kinematics():
    """Positive pitch is nose-down: moving forward, height decreases (u' = -v sin(pitch))."""
    model = vehicle_model(VehicleConfig(n_sensors=0, attitude="kinematic", nonholonomic="hard"))
    x = propagate(model, state(model, vx=10.0, pitch=0.05), 1.0)
    assert abs(x[model.index("u")[0]] - (-10.0 * np.sin(0.05))) < 1e-9


def test_suspension_steady_roll_and_pitch_follow_load_transfer():
    params = VehicleParameters()
    model = vehicle_model(VehicleConfig(n_sensors=0, attitude="suspension"))
    # steady left turn: a_lat = v wz > 0 -> roll -> k_r a_lat (left side up)
    x = propagate(model, state(model, vx=15.0, wz=0.1), 8.0)
    assert abs(x[model.index("roll")[0]] - params.roll_gradient * 1.5) < 2e-4
    # steady braking at -3 m/s^2 with zero jerk: pitch -> +k_p * 3 (nose down)
    x = propagate(model, state(model, vx=25.0, ax=-3.0), 5.0)
    assert abs(x[model.index("pitch")[0]] - params.pitch_gradient * 3.0) < 5e-5


def test_soft_nonholonomic_lateral_velocity_decays():
    model = vehicle_model(VehicleConfig(n_sensors=0, nonholonomic="soft", attitude="kinematic"))
    x = propagate(model, state(model, vx=10.0, vy=0.3, vz=-0.1), 5.0)
    assert np.all(np.abs(np.array(model.nonholonomic(x)).ravel()) < 1e-3)


def test_bias_states_and_noise_inputs_are_named_in_order():
    config = VehicleConfig(n_sensors=4)
    model = vehicle_model(config)
    assert model.state_names == names.state_names(4, suspension=True)
    assert model.state_names[-4:] == ("b00", "b01", "b02", "b03")
    assert noise_names(config)[-1] == "w_b03" and model.nw == 12
    assert vehicle_model(config) is model          # built once per configuration


def test_bias_enters_the_accelerometer_reading():
    model = vehicle_model(VehicleConfig(n_sensors=2))
    x = state(model, b01=0.02)
    axes = np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]])
    xi = np.array(model.accel(x, ORIGIN, np.zeros((3, 2)), axes, np.ones(2))).ravel()
    assert abs((xi[1] - xi[0]) - 0.02) < 1e-12
    assert 9.80 < xi[0] < 9.81                       # at rest: +g along an up-pointing axis


@pytest.mark.parametrize("kwargs,match", [({"n_sensors": -1}, "n_sensors"),
                                          ({"nonholonomic": "sticky"}, "nonholonomic"),
                                          ({"attitude": "magic"}, "attitude")])
def test_bad_configuration_is_named(kwargs, match):
    with pytest.raises(ValueError, match=match):
        VehicleConfig(**kwargs)


def test_side_slip_equilibrium_in_a_steady_turn():
    """Soft lateral mode with a slip gradient: v_by settles at -k v_bx a_lat (outwards)."""
    k = 1.2e-3
    model = vehicle_model(VehicleConfig(n_sensors=0, attitude="kinematic", slip_gradient=k))
    x = propagate(model, state(model, vx=15.0, wz=0.2), 20.0)
    a_lat = x[model.index("wz")[0]] * x[model.index("vx")[0]] + x[model.index("ay")[0]]
    assert abs(x[model.index("vy")[0]] - (-k * 15.0 * a_lat)) < 1e-6
    assert x[model.index("vy")[0]] < 0                   # a left turn: the rear slides right


def test_gps_error_states_decay_and_enter_the_fix():
    tau = 30.0
    model = vehicle_model(VehicleConfig(n_sensors=2, gps_error_tau_s=tau))
    assert model.state_names[-3:] == names.GPS_ERROR_STATE
    assert model.noise_names[-3:] == ("w_gps_e", "w_gps_n", "w_gps_u")
    x = state(model, gps_e=0.02, gps_u=-0.01)
    fix = np.array(model.gps(x, np.zeros(3))).ravel()
    np.testing.assert_allclose(fix, [0.02, 0.0, -0.01], atol=1e-15)
    later = propagate(model, x, 3.0)
    np.testing.assert_allclose(later[model.index("gps_e", "gps_u")],
                               np.array([0.02, -0.01]) * np.exp(-3.0 / tau), rtol=1e-9)
    with pytest.raises(ValueError, match="gps_error_tau_s"):
        VehicleConfig(gps_error_tau_s=0.0)


def _heave_variance(parameters: VehicleParameters, seconds: float, dt: float = 0.02):
    """The heave's variance after ``seconds`` at rest under the vertical jerk's white noise of
    unit intensity, propagated through the model's own discrete Jacobians."""
    model = vehicle_model(VehicleConfig(n_sensors=0))
    theta = parameters.vector()
    x, w = np.zeros(model.nx), np.zeros(model.nw)
    jac_x, jac_w = (np.array(j) for j in model.step_jacobian(x, w, dt, theta))
    b = jac_w[:, [model.noise_names.index("w_jz")]]
    p = np.zeros((model.nx, model.nx))
    for _ in range(int(round(seconds / dt))):
        p = jac_x @ p @ jac_x.T + b @ b.T / dt          # the noise held over the step
    return p[model.index("heave")[0], model.index("heave")[0]]


def test_the_heave_is_bounded_by_its_third_pole_and_walks_without_it():
    """(H): poles (lambda + p_h)(lambda^2 + 2 z w lambda + w^2), so the heave of a unit white
    jerk is stationary at ``a2 / (2 a0 (a1 a2 - a0))`` (the third-order system's variance);
    with ``p_h = 0`` it is the integral of the velocity mode, a random walk."""
    par = VehicleParameters()
    wh, zh, ph = (2 * np.pi * par.heave_frequency_hz, par.heave_damping,
                  2 * np.pi * par.heave_reversion_hz)
    a2, a1, a0 = 2 * zh * wh + ph, wh ** 2 + 2 * zh * wh * ph, wh ** 2 * ph
    stationary = a2 / (2 * a0 * (a1 * a2 - a0))
    assert _heave_variance(par, 120.0) == pytest.approx(stationary, rel=0.02)
    walk = VehicleParameters(heave_reversion_hz=0.0)
    short, long = _heave_variance(walk, 60.0), _heave_variance(walk, 120.0)
    assert long == pytest.approx(2 * short, rel=0.05)          # grows linearly in time
    assert long > 20 * stationary
