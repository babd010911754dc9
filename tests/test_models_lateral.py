"""The lateral yaw prior (``vehicle_model="lateral"``): the noise drives the lateral
acceleration of ``O_B`` and the yaw rate follows it, so a speed change leaves the lateral
acceleration as it is (where the yaw's random walk keeps the yaw rate instead), and a lateral
jerk builds up the lateral acceleration at the yaw rate ``a_lat / v``; its smoother can start
from the kinematic model's."""
import numpy as np
import pytest

from mhe.problem import NoiseIntensities
from models.vehicle import LATERAL_LAG_S, VehicleConfig, VehicleParameters, vehicle_model

THETA = VehicleParameters().vector()
DT = 0.05                   # s, a stage of the estimator's 20-Hz nodes
LAG_S = LATERAL_LAG_S
V0 = 20.0                   # m/s
HEADING_REG = 1.0 / (1.0 + 1.0 / V0 ** 2)   # v^2 / (v^2 + v_0^2) at 20 m/s (v_0 = 1 m/s)


def _model(vehicle_model_name):
    return vehicle_model(VehicleConfig(n_sensors=1, attitude="kinematic", nonholonomic="hard",
                                       vehicle_model=vehicle_model_name))


def _state(model, **values):
    x = np.zeros(model.nx)
    for k, v in values.items():
        x[model.state_names.index(k)] = v
    return x


def _run(model, x, seconds, w):
    for _ in range(int(round(seconds / DT))):
        x = np.array(model.step(x, w, DT, THETA)).ravel()
    return x


def _lateral(model, x):
    """``a_lat = a_by + w_z v_bx - w_x v_bz`` (m/s^2) and ``v_bx`` of a state."""
    g = {k: x[i] for i, k in enumerate(model.state_names)}
    return g["ay"] + g["wz"] * g["vx"] - g["wx"] * g["vz"], g["vx"]


def test_a_speed_change_keeps_the_lateral_acceleration_not_the_yaw_rate():
    """Braking at 2 m/s^2 for 4 s in a steady turn, no noise: the lateral prior keeps
    ``a_lat`` (the yaw rate rises as the speed falls), the kinematic one keeps the yaw rate
    (``a_lat`` falls with the speed)."""
    a_lat0, seconds, decel = 2.0, 4.0, -2.0
    out = {}
    for name in ("lateral", "kinematic"):
        model = _model(name)
        wz0 = a_lat0 / V0
        # the lateral prior's yaw acceleration at its fixed point: a_lat' = 0 while braking
        alz0 = -wz0 * decel / V0 * HEADING_REG if name == "lateral" else 0.0
        x = _state(model, vx=V0, ax=decel, wz=wz0, alz=alz0)
        x = _run(model, x, seconds, np.zeros(model.nw))
        out[name] = (_lateral(model, x), x[model.state_names.index("wz")])
    (a_lat, v), wz = out["lateral"]
    assert v == pytest.approx(V0 + decel * seconds, rel=1e-9)
    # to first order, what the lag and the regularisation leave: the yaw acceleration trails
    # its target -a_lat a_x / v^2 by tau d/dt of it, and the target is short by v_0^2 / v^2
    t = np.linspace(0.0, seconds, 4001)
    speed = V0 + decel * t
    rate = -2 * LAG_S * decel ** 2 / speed ** 2 + decel / (speed * (speed ** 2 + 1.0))
    expected = a_lat0 * np.exp(np.sum((rate[1:] + rate[:-1]) / 2 * np.diff(t)))
    assert expected < a_lat0 * 0.99                            # the lag's share is measurable
    # the first-order account explains the drop to within a quarter of it (the lag builds up
    # over its first tau, and its second-order terms are left out)
    assert a_lat == pytest.approx(expected, abs=0.25 * (a_lat0 - expected))
    assert wz == pytest.approx(a_lat / v, rel=1e-6)
    (a_lat_k, v_k), wz_k = out["kinematic"]
    assert wz_k == pytest.approx(a_lat0 / V0, rel=1e-9)
    assert a_lat_k == pytest.approx(a_lat0 * v_k / V0, rel=1e-9)


def test_a_lateral_jerk_builds_the_lateral_acceleration_at_its_rate():
    """A constant lateral jerk ``j`` (the yaw noise input) for 2 s from a straight at constant
    speed: ``a_lat`` grows as ``j t`` (less the lag's ``j tau``), the yaw rate is ``a_lat / v``."""
    model = _model("lateral")
    j, seconds = 0.5, 2.0
    w = np.zeros(model.nw)
    w[model.noise_names.index("w_alz")] = j
    x = _run(model, _state(model, vx=V0), seconds, w)
    a_lat, v = _lateral(model, x)
    assert v == pytest.approx(V0, rel=1e-12)
    expected = j * HEADING_REG * (seconds - LAG_S * (1 - np.exp(-seconds / LAG_S)))
    assert a_lat == pytest.approx(expected, rel=0.01)
    assert x[model.state_names.index("wz")] == pytest.approx(a_lat / V0, rel=1e-6)


def test_the_lateral_prior_takes_its_own_noise_intensity():
    nz = NoiseIntensities(alpha_z=0.03, lateral_jerk=0.45)
    lateral = VehicleConfig(n_sensors=1, vehicle_model="lateral")
    kinematic = VehicleConfig(n_sensors=1)
    i = vehicle_model(lateral).noise_names.index("w_alz")
    assert nz.vector(lateral)[i] == 0.45
    assert nz.vector(kinematic)[i] == 0.03


def test_the_lateral_smoother_can_start_from_the_kinematic_one(monkeypatch):
    """Its states are the kinematic model's, so the kinematic smoother is its third start,
    after its own EKF+RTS and MHE passes; the start it gives has the lateral problem's layout."""
    from mhe import reconstruct as rc
    from mhe.problem import ProblemConfig
    from mhe.synthetic import SyntheticDrive, synthesise
    drive = synthesise(SyntheticDrive(duration_s=4.0, n_sensors=3, seed=2))
    seen, real = {}, rc.smooth_from

    def spy(problem, bundle, x0, p0, starts, progress=None):
        seen[problem.config.vehicle_model] = [name for name, _ in starts]
        if problem.config.vehicle_model == "lateral":
            start = dict(starts)["kinematic smoother"]()
            assert start.state_names == problem.model.state_names
            assert start.x.shape == (bundle.n_stages + 1, problem.model.nx)
        return real(problem, bundle, x0, p0, starts, progress)

    monkeypatch.setattr(rc, "smooth_from", spy)
    rec = rc.reconstruct(drive, drive.swarm_truth, "smoother", filtered=False,
                         config=ProblemConfig(vehicle_model="lateral", compile=False))
    assert seen == {"lateral": ["ekf+rts", "mhe", "kinematic smoother"],
                    "kinematic": ["ekf+rts"]}
    assert rec.smoothed.info["status"] == "ok"


def test_auto_takes_the_lateral_prior_for_weak_lever_arms_without_aiding_only():
    from dataclasses import replace
    from mhe.problem import ProblemConfig, auto_vehicle_model, vehicle_problem
    from mhe.synthetic import SyntheticDrive, synthesise
    from models.records import Swarm
    assert auto_vehicle_model(True) == "lateral"
    assert auto_vehicle_model(True, ("gyro",)) == "kinematic"
    assert auto_vehicle_model(False) == "kinematic"
    drive = synthesise(SyntheticDrive(duration_s=2.0, n_sensors=12, seed=1))
    triad = Swarm([replace(s, position_m=np.zeros(3)) for s in drive.swarm_truth.sensors[:3]])
    config = ProblemConfig(compile=False)
    assert config.vehicle_model == "auto"
    assert vehicle_problem(drive, triad, config).config.vehicle_model == "lateral"
    assert vehicle_problem(drive, drive.swarm_truth, config).config.vehicle_model == "kinematic"
    kept = vehicle_problem(drive, triad, replace(config, vehicle_model="kinematic"))
    assert kept.config.vehicle_model == "kinematic"
    with pytest.raises(ValueError, match="vehicle_model"):
        ProblemConfig(vehicle_model="bicycle")
