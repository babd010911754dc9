"""Joint (errors-in-variables) calibration: the pieces that are finished and checked.

The spline of the motion against closed-form polynomials, and the NLP's hand-assembled sparse
Jacobian (the Gauss-Newton Hessian IPOPT gets is built from it) against finite differences.
The structured solver against IPOPT, and the formulation end to end against the truth.
"""
import dataclasses

import numpy as np

from calibration import CalibrationConfig, calibrate_known_motion
from calibration.joint import JointConfig, calibrate_joint_detailed, reference_noise
from calibration.motion import REFERENCE_GRADES
from calibration.joint_nlp import JointData, JointProblem
from calibration.joint_spline import UniformSpline
from calibration.parameters import SensorParameters
from calibration.uncertainty import normalised_errors
from models.sim.reference import ReferenceSpec
from models.sim.simulator import SimConfig, simulate
from test_calibration_factory import SynthConfig, synthetic_drive

POLY_TOL = 1e-9          # a cubic is reproduced exactly by a cubic spline (units of the data)
JAC_REL_TOL = 1e-5       # finite-difference step 1e-6 on O(1) residuals


def test_spline_reproduces_a_cubic_and_its_derivatives():
    spline = UniformSpline.covering(0.0, 2.0, 0.1)
    t = np.linspace(0.0, 2.0, 301)
    x = 1.0 - 2.0 * t + 0.5 * t ** 2 + 0.3 * t ** 3
    coef = spline.fit(t, x[:, None], smoothing=0.0)
    np.testing.assert_allclose(spline.evaluate(coef, t)[:, 0], x, atol=POLY_TOL)
    np.testing.assert_allclose(spline.evaluate(coef, t, 1)[:, 0], -2.0 + t + 0.9 * t ** 2,
                               atol=1e-7)
    np.testing.assert_allclose(spline.evaluate(coef, t, 2)[:, 0], 1.0 + 1.8 * t, atol=1e-6)


def test_spline_refuses_times_outside_its_domain():
    spline = UniformSpline.covering(0.0, 1.0, 0.1)
    try:
        spline.basis([1.5])
    except ValueError as err:
        assert "domain" in str(err)
    else:
        raise AssertionError("a time outside the domain was accepted")


def test_sparse_jacobian_matches_finite_differences():
    n, s = 30, 2
    rng = np.random.default_rng(0)
    data = JointData(n + 4, np.arange(n), rng.normal(size=(n, 12)),
                     rng.normal(size=(n, 3)) * 1e-2, rng.normal(size=(n, s)), np.ones((n, s)),
                     np.zeros(n, int), np.arange(n), rng.normal(size=(n, 4)),
                     rng.normal(size=(n, 3)), rng.normal(size=(n, 3)), 3.0, 2.0)
    centres = [SensorParameters(rng.normal(size=3), rng.normal(size=3)) for _ in range(s)]
    prob = JointProblem(data, centres, 1, threads=1)
    x = rng.normal(size=prob.n_x) * 0.3
    x[-1] = 0.01
    r, jac = prob.residual_jacobian(x)
    eps = 1e-6
    num = np.empty(jac.shape)
    for c in range(prob.n_x):
        xp = x.copy()
        xp[c] += eps
        num[:, c] = (prob.residual_jacobian(xp)[0] - r) / eps
    err = np.abs(jac.toarray() - num).max()
    assert err < JAC_REL_TOL * np.abs(num).max(), err


# --- the solver and the formulation end to end -------------------------------------------------

NE_RMS_MAX = 1.6          # RMS of (error / sigma) over all parameters and sensors
NE_RMS_MIN = 0.5
NE_MAX = 5.0
TACTICAL_RATIO = 1.1      # joint position RMSE at most this times known-motion's (tactical)
NOISY_RATIO = 0.5         # and at most this with a 5x noisier gyro
NOISY_GYRO = 5.0
AGREE_SIGMAS = 0.05       # structured solve vs IPOPT, in reported sigmas
AGREE_OBJ_REL = 1e-7


def _drive(seed, duration_s=120.0, n_sensors=4, gyro_factor=1.0):
    spec = ReferenceSpec("tactical")
    spec = dataclasses.replace(spec, name="noisy-gyro",
                               gyro_density_rads_rthz=gyro_factor * spec.gyro_density_rads_rthz)
    drive = simulate(SimConfig(scenario="calibration", duration_s=duration_s,
                               n_sensors=n_sensors, seed=seed, reference=spec))
    return drive, JointConfig(gyro_density_rads_rthz=spec.gyro_density_rads_rthz)


def test_reference_noise_comes_from_the_joint_config_else_the_reference_grade():
    nav, tac = REFERENCE_GRADES["navigation"], REFERENCE_GRADES["tactical"]
    g, a, src = reference_noise(JointConfig(), nav)
    assert (g, a, src) == (nav.gyro_density_rads_rthz, nav.accel_density_ms2_rthz, "motion")
    g, a, src = reference_noise(JointConfig(accel_density_ms2_rthz=1e-3), nav)
    assert (g, a, src) == (nav.gyro_density_rads_rthz, 1e-3, "motion+config")
    g, a, src = reference_noise(JointConfig(), None)           # an "exact" reference
    assert (g, a, src) == (tac.gyro_density_rads_rthz, tac.accel_density_ms2_rthz,
                           "tactical default")


def _errors(result, drive):
    ne, pos = [], []
    for s in result.usable():
        t = drive.swarm_truth.by_id(s.id)
        pa = SensorParameters(s.position, s.axis, s.scale, s.bias)
        ne.append(normalised_errors(pa, t.position_m, t.axis, t.bias_ms2, t.scale, s.std))
        pos.append(s.position - t.position_m)
    return np.array(ne), float(np.sqrt(np.mean(np.square(pos))))


def test_structured_solve_is_the_nlp_optimum_ipopt_agrees():
    drive, jc = _drive(5, duration_s=60.0, n_sensors=3)
    res, _ = calibrate_joint_detailed(drive, joint=dataclasses.replace(jc, polish=True))
    assert res.success, res.message
    pol = res.stats["polish"]
    assert pol["success"], pol["status"]
    # IPOPT from the structured solution finds nothing better and moves nowhere
    assert pol["objective"] > res.stats["objective"] * (1 - AGREE_OBJ_REL) - 1e-6
    sig = np.concatenate([np.r_[s.std["position_m"], s.std["axis_rad"], s.std["scale"],
                                s.std["bias_ms2"]] for s in res.usable()])
    assert np.all(pol["theta_change"] < AGREE_SIGMAS * sig), pol["theta_change"] / sig


def test_joint_within_sigmas_and_not_worse_than_known_on_a_tactical_reference():
    ne_all = []
    for seed in (41, 42):
        drive, jc = _drive(seed)
        known = calibrate_known_motion(drive)
        joint, motion = calibrate_joint_detailed(drive, joint=jc)
        assert joint.success, joint.message
        assert joint.formulation == "joint" and len(joint.usable()) == 4
        ne, rmse_joint = _errors(joint, drive)
        _, rmse_known = _errors(known, drive)
        assert rmse_joint <= TACTICAL_RATIO * rmse_known, (rmse_joint, rmse_known)
        ne_all.append(ne)
    ne_all = np.concatenate(ne_all)
    rms = float(np.sqrt(np.mean(ne_all ** 2)))
    assert NE_RMS_MIN < rms < NE_RMS_MAX, rms
    assert np.max(np.abs(ne_all)) < NE_MAX


def test_bad_solver_name_is_refused():
    try:
        JointConfig(solver="newton")
    except ValueError as err:
        assert "solver" in str(err)
    else:
        raise AssertionError("an unknown solver was accepted")



OFFSET_TRUE_S = 0.125
OFFSET_TOL_S = 5e-4        # the joint's offset against the truth, s (known-motion's sigma ~4e-4)


def test_joint_refines_the_time_offset():
    drive = synthetic_drive(SynthConfig(duration_s=30.0, n_sensors=4, seed=3,
                                        time_offset_s=OFFSET_TRUE_S, gyro_noise_rads=2e-3))
    res, _ = calibrate_joint_detailed(drive, CalibrationConfig(offset_tolerance_s=1e-5))
    assert res.success, res.message
    steps = res.stats["offset_steps_s"]
    assert len(steps) >= 1
    assert abs(res.time_offset_s - OFFSET_TRUE_S) < OFFSET_TOL_S, res.time_offset_s
