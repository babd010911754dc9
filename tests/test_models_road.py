"""The road vehicle model (``vehicle_model="road"``): its equations against closed forms
computed independently with numpy (a circular arc, a standstill, the bank's design rule), its
Jacobians against finite differences, and the option's validation."""
import numpy as np
import pytest

from models import names
from models.vehicle import (SUPERELEVATION_MAX, TIGHT_CURVE_RADIUS_M, VehicleConfig,
                            VehicleParameters, road_coefficients, vehicle_model)

THETA = VehicleParameters().vector()
DT = 0.05                   # s, a stage of the estimator's 20-Hz nodes
ARC_S = 20.0                # s driven on the arc
ATOL_POS = 1e-6             # m, RK4 at 50 ms on a 300-m radius
ATOL_ANGLE = 1e-9           # rad
ATOL_RATE = 1e-9            # rad/s
SLOW_MODE_RTOL = 0.02       # the fast poles' residue after 120 s and the linearisation
ATOL_RATE_SLOW = 1e-6       # rad/s, the yaw rate left on the slow mode
FD_STEP = 1e-6              # relative finite-difference step
FD_RTOL = 1e-5              # Jacobian against central differences, relative to its scale


def _model(**kw):
    kw.setdefault("n_sensors", 2)
    return vehicle_model(VehicleConfig(vehicle_model="road", **kw))


def _state(model, **values):
    x = np.zeros(model.nx)
    for k, v in values.items():
        x[model.state_names.index(k)] = v
    return x


def _run(model, x, seconds, w=None):
    w = np.zeros(model.nw) if w is None else w
    for _ in range(int(round(seconds / DT))):
        x = np.array(model.step(x, w, DT, THETA)).ravel()
    return x


def test_road_states_follow_the_suspension_states_and_the_heave_and_the_option_is_checked():
    model = _model()
    sn = model.state_names
    first = sn.index(names.ROAD_MODEL_STATE[0])
    assert sn[first:first + len(names.ROAD_MODEL_STATE)] == names.ROAD_MODEL_STATE
    assert sn[first - 1] == names.HEAVE_STATE[-1] and sn[first + 5] == "b00"
    assert sn[first - 1 - len(names.ROAD_STATE):first - 1] == names.ROAD_STATE
    assert "w_kappa_s" in model.noise_names
    assert names.ROAD_MODEL_STATE[0] not in vehicle_model(VehicleConfig()).state_names
    with pytest.raises(ValueError, match="vehicle_model"):
        VehicleConfig(vehicle_model="clothoid")


@pytest.mark.parametrize("radius", [300.0, -150.0])
def test_a_constant_curvature_arc_is_a_circle_at_yaw_rate_v_kappa(radius):
    """On a level arc (no suspension, hard lateral line, no noise) the model drives the circle:
    the yaw rate stays ``v kappa``, the heading turns by ``v t kappa`` and the position is the
    circle's, computed here in closed form."""
    model = _model(attitude="kinematic", nonholonomic="hard")
    v, kappa, yaw0 = 15.0, 1.0 / radius, 0.4
    x0 = _state(model, yaw=yaw0, vx=v, wz=v * kappa, road_yaw=yaw0, kappa=kappa, e=3.0, n=-2.0)
    x = _run(model, x0, ARC_S)
    get = dict(zip(model.state_names, x))
    turn = v * ARC_S * kappa
    e = 3.0 + radius * (np.sin(yaw0 + turn) - np.sin(yaw0))
    n = -2.0 - radius * (np.cos(yaw0 + turn) - np.cos(yaw0))
    np.testing.assert_allclose([get["e"], get["n"]], [e, n], atol=ATOL_POS)
    np.testing.assert_allclose([get["yaw"], get["road_yaw"]], yaw0 + turn, atol=ATOL_ANGLE)
    np.testing.assert_allclose(get["wz"], v * kappa, atol=ATOL_RATE)
    np.testing.assert_allclose([get["d"], get["alz"]], 0.0, atol=ATOL_POS)
    np.testing.assert_allclose(get["s"], v * ARC_S, atol=ATOL_POS)


def test_a_heading_offset_returns_to_the_road():
    """A heading off the road's by 10 mrad on a straight: after the driver's fast poles have
    died out (120 s) only the slow mode is left, on which the offset angle returns the lateral
    offset it drove to the line, ``v delta = -lambda_slow d`` (numpy's roots of the linearised
    law), and the yaw rate is gone."""
    model = _model(attitude="kinematic", nonholonomic="hard")
    v, off = 20.0, 0.01
    x = _run(model, _state(model, yaw=off, vx=v), 120.0)
    get = dict(zip(model.state_names, x))
    c0, c1, c2, c3 = road_coefficients(v ** 2)
    slow = -np.max(np.roots([1.0, c3, c2, c1, c0 * v]).real)
    assert get["d"] > 0
    np.testing.assert_allclose(v * (get["yaw"] - get["road_yaw"]), -slow * get["d"],
                               rtol=SLOW_MODE_RTOL)
    assert abs(get["wz"]) < ATOL_RATE_SLOW


def test_standstill_does_not_move_the_road():
    """At rest the curvature's random walk in the arclength has no effect (``g(0) = 0``) and
    nothing drifts without noise."""
    model = _model()
    x0 = _state(model, kappa=1e-3, dkappa=1e-5, d=0.4, bank_gain=12.0, road_yaw=0.3, yaw=0.3,
                road_roll=-12.0 * 1e-3, roll=-12.0 * 1e-3)
    _, jac_w = model.step_jacobian(x0, np.zeros(model.nw), DT, THETA)
    col = model.noise_names.index("w_kappa_s")
    assert np.all(np.array(jac_w)[:, col] == 0.0)
    x = _run(model, x0, 5.0)
    road = model.index(*names.ROAD_MODEL_STATE)
    np.testing.assert_allclose(x[road], x0[road], atol=1e-12)


def test_the_bank_is_held_at_the_design_rule():
    """With the suspension the road's bank reverts to ``-K kappa``: started level on a
    left arc of gain ``K`` it settles there (the rule ``e = K kappa``, roll ``-atan(e)`` to
    first order)."""
    model = _model()
    v, kappa, gain = 15.0, 1.0 / 400.0, 14.0
    x0 = _state(model, vx=v, wz=v * kappa, kappa=kappa, bank_gain=gain)
    x = _run(model, x0, 30.0)
    get = dict(zip(model.state_names, x))
    np.testing.assert_allclose(get["road_roll"], -gain * kappa, rtol=1e-3)


def _capped_rule(gain, kappa):
    """The design rule's bank, ``-e_max sat(K kappa / e_max)`` with ``sat(z) = z / (1 +
    z^8)^(1/8)``, in numpy."""
    z = gain * kappa / SUPERELEVATION_MAX
    return -SUPERELEVATION_MAX * z / (1 + z ** 8) ** 0.125


@pytest.mark.parametrize("kappa", [2e-3, 1.0 / 70.0, 1.0 / 25.0])
def test_a_bank_on_the_rule_stays_on_it_when_the_curvature_slope_moves(kappa):
    """On the rule (bank ``b(kappa)``, its rate ``b'``) the bank's acceleration is the rule's own
    second derivative along the curvature, whatever noise drives the curvature slope: the tie
    adds nothing of its own. Below the cap (a plain road's curve), where it starts to bind, and
    in a hairpin far past it. ``b'`` and ``b''`` by central differences (Richardson-extrapolated)
    of the numpy rule along ``kappa(t)``, whose two derivatives are read off the same ode
    (``kappa' = u kappa_s``, ``kappa_s'``)."""
    model = _model()
    v, ax, kappa_s, gain, h = 20.0, 0.5, 3e-5, 4.5, 1e-3
    ix = {n: model.state_names.index(n) for n in ("kappa", "dkappa", "road_roll_rate")}
    for w_kappa in (0.0, 1e-4, -3e-4):
        w = np.zeros(model.nw)
        w[model.noise_names.index("w_kappa_s")] = w_kappa
        x = _state(model, vx=v, ax=ax, wz=v * kappa, kappa=kappa, dkappa=kappa_s, bank_gain=gain)
        xd = np.array(model.ode(x, w, THETA)).ravel()
        kappa_dot = xd[ix["kappa"]]
        kappa_acc = ax * kappa_s + kappa_dot / kappa_s * xd[ix["dkappa"]]    # (u kappa_s)'

        def rule(t):
            return _capped_rule(gain, kappa + kappa_dot * t + kappa_acc * t ** 2 / 2)

        def rate(step):
            return (rule(step) - rule(-step)) / (2 * step)

        def acc(step):
            return (rule(step) - 2 * rule(0.0) + rule(-step)) / step ** 2
        x[model.state_names.index("road_roll")] = rule(0.0)
        x[ix["road_roll_rate"]] = (4 * rate(h / 2) - rate(h)) / 3     # Richardson: O(h^4)
        xd = np.array(model.ode(x, w, THETA)).ravel()
        want = (4 * acc(h / 2) - acc(h)) / 3
        np.testing.assert_allclose(xd[ix["road_roll_rate"]], want, rtol=1e-5, atol=1e-9)


def test_the_rule_caps_the_bank_and_the_slope_loosens_in_tight_curves():
    """A hairpin far tighter than ``R_min`` is banked at ``e_max``, not at ``K kappa``; the
    curvature slope's noise grows as ``1 + (kappa R_t)^2`` (x42 at a 20-m radius)."""
    model = _model()
    v, gain = 10.0, 4.5
    x = _run(model, _state(model, vx=v, wz=v / 20.0, kappa=1 / 20.0, bank_gain=gain), 30.0)
    get = dict(zip(model.state_names, x))
    np.testing.assert_allclose(get["road_roll"], -SUPERELEVATION_MAX, rtol=1e-3)
    w = np.zeros(model.nw)
    w[model.noise_names.index("w_kappa_s")] = 1e-4
    slope = {}
    for radius in (np.inf, 20.0):
        xd = model.ode(_state(model, vx=v, kappa=1 / radius, bank_gain=gain), w, THETA)
        slope[radius] = float(np.array(xd).ravel()[model.state_names.index("dkappa")])
    np.testing.assert_allclose(slope[20.0] / slope[np.inf],
                               1 + (TIGHT_CURVE_RADIUS_M / 20.0) ** 2, rtol=1e-12)


def test_a_level_road_swarm_keeps_its_bank_prior():
    """With ``bank_reversion_hz > 0`` (weak lever arms) the road model's bank reverts to a
    level road, not to ``-K kappa``: started at the rule's bank on the same arc it decays as
    the critically damped ``(1 + w t) exp(-w t)``."""
    from dataclasses import replace
    model = _model()
    hz, t = 0.05, 20.0
    theta = replace(VehicleParameters(), bank_reversion_hz=hz).vector()
    v, kappa, gain = 15.0, 1.0 / 400.0, 14.0
    x = _state(model, vx=v, wz=v * kappa, kappa=kappa, bank_gain=gain, road_roll=-gain * kappa)
    for _ in range(int(round(t / DT))):
        x = np.array(model.step(x, np.zeros(model.nw), DT, theta)).ravel()
    w = 2 * np.pi * hz
    get = dict(zip(model.state_names, x))
    np.testing.assert_allclose(get["road_roll"], -gain * kappa * (1 + w * t) * np.exp(-w * t),
                               rtol=1e-4)


def test_feedback_gains_place_the_poles():
    """The linearised offset dynamics ``d^(4) + c3 d^(3) + c2 d'' + c1 d' + c0 v d`` have the
    documented characteristic polynomial ``(lambda + p0)(lambda + w_l)^3`` (numpy's ``poly``
    of those roots), with ``c0 v`` scaled by ``v^3 / (v^2 + v1^2)^(3/2)``."""
    from models.vehicle import LANE_KEEPING_HZ, OFFSET_REVERSION_S, OFFSET_SPEED_MS
    v = 25.0
    c0, c1, c2, c3 = road_coefficients(v ** 2)
    wl, p0 = 2 * np.pi * LANE_KEEPING_HZ, 1 / OFFSET_REVERSION_S
    ratio = v ** 3 / (v ** 2 + OFFSET_SPEED_MS ** 2) ** 1.5
    np.testing.assert_allclose([1.0, c3, c2, c1, c0 * v / ratio],
                               np.poly([-p0, -wl, -wl, -wl]), rtol=1e-12)
    assert road_coefficients(0.0)[0] == 0.0          # no offset feedback at a standstill


def test_step_jacobians_match_finite_differences():
    model = _model()
    rng = np.random.default_rng(7)
    x = _state(model, vx=12.0, vy=0.02, ax=0.3, ay=0.1, yaw=0.7, road_yaw=0.69, wz=0.02,
               alz=0.003, kappa=1.5e-3, dkappa=2e-6, d=0.8, bank_gain=10.0, road_roll=-0.015,
               road_roll_rate=0.001, pitch=0.01, roll=-0.01)
    x = x + rng.normal(scale=1e-4, size=model.nx) * (np.abs(x) > 0)
    w = rng.normal(size=model.nw) * 0.1
    jx, jw = (np.array(j) for j in model.step_jacobian(x, w, DT, THETA))
    for jac, arg, n in ((jx, x, model.nx), (jw, w, model.nw)):
        fd = np.zeros_like(jac)
        for i in range(n):
            h = FD_STEP * max(1.0, abs(arg[i]))
            up, dn = arg.copy(), arg.copy()
            up[i] += h
            dn[i] -= h
            f = (lambda a: model.step(a, w, DT, THETA)) if arg is x else (
                lambda a: model.step(x, a, DT, THETA))
            fd[:, i] = (np.array(f(up)).ravel() - np.array(f(dn)).ravel()) / (2 * h)
        scale = np.maximum(np.abs(jac).max(axis=1, keepdims=True), 1e-12)
        np.testing.assert_allclose(jac / scale, fd / scale, atol=FD_RTOL)


SEEDS = (1, 2, 3)           # the simulated drives the consistency check pools
OUTAGE = (30.0, 18.0)       # s, start and length
NEES_RMS_MAX = 1.5          # RMS of error/sigma per state, pooled (the sigmas not too small)
NEES_RMS_MIN = 0.3          # ... and not absurdly conservative
NE_MAX = 4.0                # no single error beyond this many sigmas
OUTAGE_PLANIMETRIC_M = 0.2  # m, max planimetric error through the 18-s outage


def test_road_model_smoother_is_within_its_uncertainty():
    """Short plain drives with the simulator's driver (lane keeping, lane changes: motion the
    road model does not generate exactly), an 18-s outage, the road model's smoother: its
    errors against the truth are of the size of its own sigmas. Statistical (seeded drives):
    a model that is wrong about the motion fails it."""
    from mhe.problem import ProblemConfig
    from mhe.reconstruct import reconstruct
    from mhe.result import to_trajectory
    from models.sim import SimConfig, simulate
    from swarmnav import metrics
    config = ProblemConfig(vehicle_model="road", compile=False)
    pooled, worst = [], []
    for seed in SEEDS:
        drive = simulate(SimConfig(scenario="plain", duration_s=60.0, n_sensors=12, seed=seed))
        est = reconstruct(drive, drive.swarm_truth, "smoother", [OUTAGE], config=config,
                          filtered=False).smoothed
        assert np.all(est.status == "ok")
        traj = to_trajectory(est)
        pooled.append(metrics.errors(traj, drive.truth)["normalised"])
        worst.append(metrics.evaluate(traj, drive.truth, [OUTAGE])
                     ["outages"][0]["planimetric_m"]["max"])
    ne = np.concatenate(pooled)
    rms = np.sqrt(np.mean(ne ** 2, axis=0))
    assert np.all((rms > NEES_RMS_MIN) & (rms < NEES_RMS_MAX)), rms
    assert np.abs(ne).max() < NE_MAX
    assert max(worst) < OUTAGE_PLANIMETRIC_M, worst


def test_bad_vehicle_model_option_exits_2(tmp_path, capsys):
    from mhe.problem import ProblemConfig
    from mhe.synthetic import SyntheticDrive, synthesise
    from swarmnav.cli import main
    from swarmnav.io import write_drive, write_swarm
    drive = synthesise(SyntheticDrive(duration_s=2.0, n_sensors=3, seed=5))
    write_drive(drive, tmp_path / "drive")
    write_swarm(drive.swarm_truth, tmp_path / "swarm.json")
    with pytest.raises(SystemExit) as exit_:
        main(["reconstruct", str(tmp_path / "drive"), "--swarm", str(tmp_path / "swarm.json"),
              "--out", str(tmp_path / "t.csv"), "--vehicle-model", "clothoid"])
    assert exit_.value.code == 2
    assert "--vehicle-model" in capsys.readouterr().err
    assert not (tmp_path / "t.csv").exists()
    with pytest.raises(ValueError, match="vehicle_model"):
        ProblemConfig(vehicle_model="clothoid")
