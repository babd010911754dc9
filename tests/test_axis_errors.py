"""Each accelerometer's scale error and misalignment as states: eq. (E) of the vehicle model,
its Jacobian, the prior, and the truth the bound compares against."""
import numpy as np
import pytest

from models import names
from models.swarm import axis_tangents
from models.vehicle import VehicleConfig, vehicle_model

ORIGIN = np.array([np.radians(45.4), np.radians(11.9), 12.0])
RNG = np.random.default_rng(11)
POSITIONS = RNG.normal(scale=0.5, size=(3, 4))
AXES = RNG.normal(size=(4, 3))
AXES = (AXES / np.linalg.norm(AXES, axis=1, keepdims=True)).T      # (3, S)
SCALES = np.array([1.0, 0.99, 1.02, 1.0])
FD_STEP = 1e-7


def _moving_state(model):
    x = np.zeros(model.nx)
    for k, v in dict(yaw=0.3, pitch=0.02, roll=-0.01, vx=12.0, ax=0.5, ay=0.2, wz=0.05,
                     alz=0.01, b00=0.01, b03=-0.02).items():
        x[model.index(k)[0]] = v
    return x


def test_tangents_are_orthonormal_to_the_axis():
    t_a, t_b = axis_tangents(AXES.T)
    for a, u, v in zip(AXES.T, t_a, t_b):
        np.testing.assert_allclose([a @ u, a @ v, u @ v], 0.0, atol=1e-12)
        np.testing.assert_allclose([u @ u, v @ v], 1.0, atol=1e-12)


def test_zero_axis_errors_give_the_nominal_readings_and_errors_enter_as_eq_e():
    """At zero errors the readings are the plain model's; a scale error ``k`` multiplies the
    sensor's reading by ``1 + k``, a misalignment ``m_a`` reads along ``axis + m_a t_a``."""
    plain = vehicle_model(VehicleConfig(n_sensors=4))
    model = vehicle_model(VehicleConfig(n_sensors=4, axis_errors=True))
    t_a, t_b = (t.T for t in axis_tangents(AXES.T))
    x = _moving_state(model)
    xp = x[[model.state_names.index(n) for n in plain.state_names]]
    nominal = np.array(plain.accel(xp, ORIGIN, POSITIONS, AXES, SCALES)).ravel()
    np.testing.assert_allclose(
        np.array(model.accel(x, ORIGIN, POSITIONS, AXES, SCALES, t_a, t_b)).ravel(), nominal,
        atol=1e-12)
    x2 = x.copy()
    x2[model.index("ks01")[0]] = 0.02
    x2[model.index("ma02")[0]] = 0.01
    x2[model.index("mb03")[0]] = -0.015
    axes2 = AXES.copy()
    axes2[:, 2] += 0.01 * t_a[:, 2]
    axes2[:, 3] += -0.015 * t_b[:, 3]
    scales2 = SCALES * np.array([1.0, 1.02, 1.0, 1.0])
    expected = np.array(plain.accel(xp, ORIGIN, POSITIONS, axes2, scales2)).ravel()
    np.testing.assert_allclose(
        np.array(model.accel(x2, ORIGIN, POSITIONS, AXES, SCALES, t_a, t_b)).ravel(), expected,
        atol=1e-12)


def test_accel_jacobian_matches_finite_differences_in_the_axis_errors():
    model = vehicle_model(VehicleConfig(n_sensors=4, axis_errors=True))
    t_a, t_b = (t.T for t in axis_tangents(AXES.T))
    x = _moving_state(model)
    cols = model.index(*names.axis_error_names(4))
    jac = np.array(model.accel_jacobian(x, ORIGIN, POSITIONS, AXES, SCALES, t_a, t_b))
    for j in cols:
        hi, lo = x.copy(), x.copy()
        hi[j] += FD_STEP
        lo[j] -= FD_STEP
        fd = (np.array(model.accel(hi, ORIGIN, POSITIONS, AXES, SCALES, t_a, t_b)).ravel()
              - np.array(model.accel(lo, ORIGIN, POSITIONS, AXES, SCALES, t_a, t_b)).ravel()
              ) / (2 * FD_STEP)
        np.testing.assert_allclose(jac[:, j], fd, atol=1e-6)
    assert np.abs(jac[:, cols]).max() > 0.1         # they are seen (gravity along the axes)


def test_axis_errors_are_constants_of_the_dynamics():
    model = vehicle_model(VehicleConfig(n_sensors=4, axis_errors=True))
    x = _moving_state(model)
    idx = model.index(*names.axis_error_names(4))
    x[idx] = RNG.normal(scale=0.01, size=len(idx))
    from models.vehicle import VehicleParameters
    x1 = np.array(model.step(x, np.zeros(model.nw), 0.05, VehicleParameters().vector())).ravel()
    np.testing.assert_array_equal(x1[idx], x[idx])


@pytest.fixture(scope="module")
def triad_drive():
    from models.sim import SimConfig, simulate
    return simulate(SimConfig(scenario="plain", duration_s=20.0, accel="mpu6050", seed=3,
                              placement="triad"))


def test_prior_and_truth_of_the_axis_errors(triad_drive):
    """The prior has the configured sigmas about zero; the truth is the simulator's drawn
    scale errors and the drawn axes' components along the nominal tangents."""
    from mhe.bound import axis_error_truth
    from mhe.initialise import initialise
    from mhe.problem import ProblemConfig, vehicle_problem
    from models.records import Swarm
    from dataclasses import replace
    drive = triad_drive
    nominal = Swarm([replace(s, axis=np.round(s.axis), scale=1.0, bias_ms2=0.0)
                     for s in drive.swarm_truth.sensors])
    sigma = (0.01, np.radians(1.0))
    problem = vehicle_problem(drive, nominal, ProblemConfig(axis_error_sigma=sigma))
    x0, p0 = initialise(problem, drive, float(drive.gps.t[0]))
    idx = problem.model.index(*names.axis_error_names(3))
    np.testing.assert_array_equal(x0[idx], 0.0)
    np.testing.assert_allclose(np.sqrt(np.diag(p0)[idx]),
                               np.repeat([sigma[0], sigma[1], sigma[1]], 3))
    # the bias and the errors are correlated a priori: what the calibration fitted, the bias
    # plus the gravity the errors put into the reading, keeps the calibration's sigma
    b_idx = problem.model.index(*names.bias_names(3))
    load = problem.gravity_loadings()
    for i in range(3):
        row = np.zeros(problem.model.nx)
        row[b_idx[i]] = 1.0
        row[np.array(idx).reshape(3, 3)[:, i]] = load[i]
        np.testing.assert_allclose(np.sqrt(row @ p0 @ row), problem.bias_sigma[i], rtol=1e-9)
    np.testing.assert_allclose(np.sqrt(np.diag(p0)[b_idx]), problem.bias_prior_sigma())
    assert np.all(problem.bias_prior_sigma() > problem.bias_sigma)
    truth = axis_error_truth(problem, drive)
    true = drive.swarm_truth.sensors
    np.testing.assert_allclose(truth[:3], [s.scale - 1 for s in true], rtol=1e-12)
    t_a, t_b = problem.tangents()
    for i, s in enumerate(true):
        # the drawn axis is the nominal one tilted in the tangent plane (first order)
        recon = np.round(s.axis) + truth[3 + i] * t_a[i] + truth[6 + i] * t_b[i]
        np.testing.assert_allclose(recon / np.linalg.norm(recon), s.axis, atol=1e-4)
    assert np.all(np.abs(truth[3:]) < 5 * sigma[1])


@pytest.mark.skipif(__import__("shutil").which("gcc") is None
                    or __import__("shutil").which("make") is None, reason="needs gcc and make")
def test_the_c_export_carries_the_axis_errors(tmp_path):
    """The structured C export of a problem with axis-error states gives the Python
    Gauss-Newton MHE's states to 1e-8 posterior sigmas (the prior of the axis errors baked in
    with the other optional states'; a 90-s triad drive failed every window before it was)."""
    import json
    import subprocess
    from mhe.ekf import stage_model
    from mhe.export.build import build
    from mhe.export.vehicle import export_vehicle
    from mhe.filter import FilterConfig, SlidingWindow, SpecOnly
    from mhe.initialise import initialise
    from mhe.problem import ProblemConfig, vehicle_problem
    from models.sim import SimConfig, simulate
    from swarmnav.io import read_drive, write_drive
    n_stages, shift = 10, 5
    write_drive(simulate(SimConfig(scenario="plain", duration_s=12, accel="mpu6050",
                                   placement="triad", seed=2)), tmp_path / "drive")
    drive = read_drive(tmp_path / "drive")
    problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig(
        compile=False, window_stages=n_stages, shift=shift, axis_error_sigma=(0.01, 0.02)))
    ex = export_vehicle(problem, problem.bundle(drive), tmp_path / "c", n_stages, shift, "gn",
                        drive=drive)
    program = build(ex.generated).program
    bundle = problem.bundle(drive)
    x0, p0 = initialise(problem, drive, float(bundle.t_nodes[0]))
    est = SlidingWindow(SpecOnly(problem.spec(n_stages)),
                        FilterConfig(shift=shift, solver="gauss-newton"),
                        stage_model(problem)).run(bundle, x0, p0)
    o = json.loads((tmp_path / "drive" / "drive.json").read_text())["origin"]
    proc = subprocess.run([str(program), str(tmp_path / "drive"), str(tmp_path / "t.csv"),
                           "--origin", f"{o['lat_deg']!r},{o['lon_deg']!r},{o['alt_m']!r}",
                           "--states", str(tmp_path / "s.csv")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert f"{est.info['windows']} windows (0 retried, 0 predicted)" in proc.stdout
    a = np.loadtxt(tmp_path / "s.csv", delimiter=",", skiprows=1, ndmin=2)
    nx = problem.model.nx
    err = np.abs(a[:, 1:1 + nx] - est.x) / np.sqrt(est.var)
    assert err.max() < 1e-8, err.max()


def test_axis_error_nodes_keep_the_windows_in_seconds():
    from mhe.problem import AXIS_ERROR_AVERAGE_HZ, ProblemConfig, axis_error_nodes
    c = axis_error_nodes(ProblemConfig(axis_error_sigma=(0.01, 0.02)))
    f = AXIS_ERROR_AVERAGE_HZ / ProblemConfig.accel_average_hz
    assert c.accel_average_hz == AXIS_ERROR_AVERAGE_HZ
    assert (c.window_stages, c.shift) == (round(ProblemConfig.window_stages * f),
                                          round(ProblemConfig.shift * f))
    assert axis_error_nodes(ProblemConfig()) == ProblemConfig()   # no axis-error states
    for fixed in (ProblemConfig(node_rate_hz=50.0, axis_error_sigma=(0.01, 0.02)),
                  ProblemConfig(accel_average_hz=None, axis_error_sigma=(0.01, 0.02))):
        assert axis_error_nodes(fixed) == fixed             # no averaged nodes to move


def test_cli_puts_the_axis_errors_on_their_nodes_unless_asked_otherwise():
    from mhe.problem import AXIS_ERROR_AVERAGE_HZ, ProblemConfig
    from swarmnav.commands.reconstruct import node_grid_config
    from swarmnav.errors import UsageError
    on = ProblemConfig(axis_error_sigma=(0.01, 0.02))
    assert node_grid_config(on, None, None, True).accel_average_hz == AXIS_ERROR_AVERAGE_HZ
    assert node_grid_config(on, 40, 8, True).window_stages == 40          # stages as asked
    asked = ProblemConfig(axis_error_sigma=(0.01, 0.02), accel_average_hz=25.0)
    assert node_grid_config(asked, None, None, False) == asked
    assert node_grid_config(ProblemConfig(), None, None, True) == ProblemConfig()
    with pytest.raises(UsageError, match="need 1 <= shift <= window"):
        node_grid_config(on, 10, 20, True)


def _scale_z_rms(rate_hz, seeds):
    """RMS normalised error of every axis-error state of the Kalman filter about the truth,
    180 s of GNSS, two triads of the MPU6050 class with exact scales and axes."""
    import sys
    from pathlib import Path
    # appended, after the standard library's modules (benchmarks/ has an io.py)
    sys.path.append(str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from axis_error_bias import run_one
    z = np.concatenate([run_one(seed, rate_hz, "mpu6050", 180.0)["z"] for seed in seeds])
    return float(np.sqrt(np.mean(z ** 2)))


def test_vibration_does_not_bias_the_scale_states_on_their_nodes():
    """Where nothing is to be learnt the states stay within their sigmas on the 10-Hz nodes;
    on 20-Hz ones the wheel hop pushes the scales up by several sigmas (the reason for the
    grid, :func:`mhe.problem.axis_error_nodes`)."""
    from mhe.problem import AXIS_ERROR_AVERAGE_HZ
    assert _scale_z_rms(AXIS_ERROR_AVERAGE_HZ, (1, 2)) < 2.0
    assert _scale_z_rms(20.0, (1,)) > 2.5


def test_axis_errors_auto_is_on_for_a_nominal_placement_without_aiding():
    from swarmnav.commands.reconstruct import CONSUMER_CLASS, parse_axis_errors
    from swarmnav.errors import UsageError
    consumer = parse_axis_errors(CONSUMER_CLASS)
    assert parse_axis_errors("auto", nominal=True) == consumer
    assert parse_axis_errors("auto", nominal=True, aided=True) is None
    assert parse_axis_errors("auto", nominal=False) is None
    assert parse_axis_errors("none", nominal=True) is None
    assert parse_axis_errors("0.02,2", nominal=False, aided=True) == pytest.approx(
        (0.02, np.radians(2.0)))
    with pytest.raises(UsageError, match="expected a sensor class"):
        parse_axis_errors("sometimes", nominal=True)
