"""The truth motion is exactly consistent, and its signs follow the conventions."""
import numpy as np
import pytest
from scipy.integrate import cumulative_simpson

from models.sim import SimConfig, simulate_motion, truth_track

SEED = 3
POSITION_TOL_M = 0.1          # integrated velocity vs position after 600 s ("the decimetre")
FD_STEP_S = 1e-4              # central differences
FD_REL_TOL = 1e-4             # relative to the signal's range
SPECIFIC_FORCE_TOL_MS2 = 1e-9 # two computations of f_b (this module vs models.swarm)


@pytest.fixture(scope="module")
def plain600():
    return simulate_motion(SimConfig(scenario="plain", duration_s=600.0, seed=SEED))


@pytest.fixture(scope="module", params=["plain", "mountain", "calibration"])
def motion(request):
    return simulate_motion(SimConfig(scenario=request.param, duration_s=90.0, seed=SEED))


def test_integrated_velocity_reproduces_position_after_ten_minutes(plain600):
    t = np.arange(0.0, 600.0 + 1e-9, 0.01)                       # 100 Hz
    ev = plain600.evaluate(t, specific_force=False)
    p_int = ev["p_n"][0] + cumulative_simpson(ev["v_n"], x=t, axis=0, initial=0.0)
    err = np.linalg.norm(p_int - ev["p_n"], axis=1)
    assert err.max() < POSITION_TOL_M
    assert np.linalg.norm(ev["p_n"][-1] - ev["p_n"][0]) > 5000.0  # it did drive 10 minutes
    # and the body-axis velocity rotated back gives the same
    v_back = np.einsum("nij,nj->ni", ev["mat_nb"], ev["v_b"])
    assert np.abs(v_back - ev["v_n"]).max() < 1e-9


def _central(motion, t, key):
    plus = motion.evaluate(t + FD_STEP_S, specific_force=False)[key]
    minus = motion.evaluate(t - FD_STEP_S, specific_force=False)[key]
    return (plus - minus) / (2 * FD_STEP_S)


@pytest.mark.parametrize("value,derivative", [("p_n", "v_n"), ("v_n", "a_n"),
                                              ("euler", "euler_rate"),
                                              ("euler_rate", "euler_acc"),
                                              ("omega_b", "alpha_b"), ("v_b", "a_b")])
def test_derivatives_match_finite_differences(motion, value, derivative):
    t = np.linspace(6.0, 88.0, 4001)
    ev = motion.evaluate(t, specific_force=False)
    fd = _central(motion, t, value)
    scale = np.abs(ev[derivative]).max(axis=0) + 1e-6
    assert np.all(np.abs(fd - ev[derivative]).max(axis=0) / scale < FD_REL_TOL)


def test_omega_is_the_rate_of_the_rotation_matrix(motion):
    t = np.linspace(6.0, 88.0, 2001)
    ev = motion.evaluate(t, specific_force=False)
    r_dot = _central(motion, t, "mat_nb")
    w = np.einsum("nji,njk->nik", ev["mat_nb"], r_dot)            # mat_bn d/dt mat_nb = [w x]
    vee = np.stack([w[:, 2, 1], w[:, 0, 2], w[:, 1, 0]], axis=1)
    scale = np.abs(ev["omega_b"]).max(axis=0)
    assert np.all(np.abs(vee - ev["omega_b"]).max(axis=0) / scale < FD_REL_TOL)
    assert np.abs(w + np.transpose(w, (0, 2, 1))).max() < 1e-6    # skew


@pytest.mark.parametrize("earth_rotation", [True, False])
def test_specific_force_agrees_with_the_swarm_model(earth_rotation):
    m = simulate_motion(SimConfig(scenario="mountain", duration_s=60.0, seed=SEED,
                                  earth_rotation=earth_rotation))
    t = np.arange(0.0, 60.0, 0.05)
    track, terms = truth_track(m, t)
    f_b = m.evaluate(t)["f_b"]
    assert np.abs(track.f_b - f_b).max() < SPECIFIC_FORCE_TOL_MS2
    # at standstill the specific force is gravity alone (pointing up, ~9.806 m/s^2)
    still = t < 4.0
    assert np.allclose(np.linalg.norm(f_b[still], axis=1), 9.8063, atol=2e-3)


def test_sign_conventions():
    m = simulate_motion(SimConfig(scenario="calibration", duration_s=300.0, seed=SEED))
    g = m.grid_t
    t = np.arange(10.0, 300.0, 0.01)
    ev = m.evaluate(t, specific_force=False)
    at = {k: np.interp(t, g, m.info[k]) for k in ("a_lat", "a")}
    body_roll = np.interp(t, g, m.info["body"].roll)
    body_pitch = np.interp(t, g, m.info["body"].pitch)
    left = at["a_lat"] > 2.0
    right = at["a_lat"] < -2.0
    assert left.sum() > 100 and right.sum() > 100
    assert np.all(ev["omega_b"][left, 2] > 0) and np.all(ev["omega_b"][right, 2] < 0)
    # load transfer: turning left the body leans out to the right, its left side up
    assert np.median(body_roll[left]) > np.radians(0.5)
    assert np.median(body_roll[right]) < -np.radians(0.5)
    # side slip: the rear axle's velocity points outwards of the turn
    assert np.median(ev["v_b"][left, 1]) < 0 < np.median(ev["v_b"][right, 1])
    # braking pitches the nose down: positive pitch
    braking = at["a"] < -3.0
    assert braking.sum() > 50 and np.median(body_pitch[braking]) > np.radians(0.3)
    # the nonholonomic constraint holds only approximately
    assert 0 < np.abs(ev["v_b"][:, 1:]).max() < 0.5


def test_uphill_is_negative_pitch():
    m = simulate_motion(SimConfig(scenario="mountain", duration_s=300.0, seed=SEED))
    t = np.arange(10.0, 300.0, 0.1)
    ev = m.evaluate(t, specific_force=False)
    climb = ev["v_n"][:, 2] / np.maximum(np.linalg.norm(ev["v_n"][:, :2], axis=1), 1e-3)
    up, down = climb > 0.03, climb < -0.03
    assert up.sum() > 100 and down.sum() > 100
    assert np.all(ev["euler"][up, 1] < 0) and np.all(ev["euler"][down, 1] > 0)
    # along the road: yaw follows the course within the slip angle
    course = np.arctan2(ev["v_n"][:, 1], ev["v_n"][:, 0])
    moving = np.linalg.norm(ev["v_n"], axis=1) > 1.0
    diff = np.angle(np.exp(1j * (ev["euler"][moving, 0] - course[moving])))
    assert np.abs(diff).max() < np.radians(0.5)
