"""The level-road priors of a swarm with weak lever arms: the road's bank and grade revert to
zero, critically damped at their own frequencies (``road'' = w - w^2 road - 2 w road'``), so
with no noise an initial angle decays as ``(1 + w t) exp(-w t)``; one IMU gets both, twelve
spread low-noise axes neither. The lever arms' angular-acceleration noise has a closed form
for three orthogonal pairs of sensors."""
from dataclasses import replace

import numpy as np
import pytest

from models.vehicle import VehicleConfig, VehicleParameters, vehicle_model

DT = 0.05                   # s


def _decay(params: VehicleParameters, name: str, angle0: float, seconds: float) -> float:
    model = vehicle_model(VehicleConfig(n_sensors=1))
    x = np.zeros(model.nx)
    x[model.state_names.index(name)] = angle0
    theta = params.vector()
    for _ in range(int(round(seconds / DT))):
        x = np.array(model.step(x, np.zeros(model.nw), DT, theta)).ravel()
    return float(x[model.state_names.index(name)])


@pytest.mark.parametrize("name, field", [("road_roll", "bank_reversion_hz"),
                                         ("road_pitch", "grade_reversion_hz")])
def test_a_road_angle_reverts_as_a_critically_damped_mode(name, field):
    hz, t, angle0 = 0.05, 20.0, 0.04
    w = 2 * np.pi * hz
    reverting = replace(VehicleParameters(), **{field: hz})
    assert _decay(reverting, name, angle0, t) == pytest.approx(
        angle0 * (1 + w * t) * np.exp(-w * t), rel=1e-4)
    other = "road_pitch" if name == "road_roll" else "road_roll"
    assert _decay(reverting, other, angle0, t) == pytest.approx(angle0, rel=1e-9)
    assert _decay(VehicleParameters(), name, angle0, t) == pytest.approx(angle0, rel=1e-9)


def test_lever_arm_sigma_of_three_pairs_is_the_closed_form():
    """Pairs at +-L along x (axis y), y (axis z), z (axis x): each pair reads one common
    acceleration and one angular acceleration, ``alpha = (f1 - f2) / (2 L)``, so the
    angular acceleration's noise density is ``sigma / (L sqrt 2)``."""
    from mhe.problem import lever_arm_sigma
    length, sigma = 0.5, 0.004
    e = np.eye(3)
    positions = np.array([length * e[0], -length * e[0], length * e[1], -length * e[1],
                          length * e[2], -length * e[2]])
    axes = np.array([e[1], e[1], e[2], e[2], e[0], e[0]])
    assert lever_arm_sigma(positions, axes, np.full(6, sigma)) == pytest.approx(
        sigma / (length * np.sqrt(2)), rel=1e-9)
    assert lever_arm_sigma(np.zeros((6, 3)), axes, np.full(6, sigma)) == np.inf  # one IMU
    on_a_line = np.outer(np.arange(6.0), [1.0, 0.2, 0.0])
    assert lever_arm_sigma(on_a_line, axes, np.full(6, sigma)) == np.inf


def test_weak_lever_arms_get_the_level_road_priors_and_strong_ones_do_not():
    from mhe.problem import ProblemConfig, vehicle_problem
    from mhe.synthetic import SyntheticDrive, synthesise
    from models.records import Swarm
    drive = synthesise(SyntheticDrive(duration_s=2.0, n_sensors=12, seed=1))
    triad = Swarm([replace(s, position_m=np.zeros(3)) for s in drive.swarm_truth.sensors[:3]])
    config = ProblemConfig(compile=False, level_road_bank_hz=0.04, level_road_grade_hz=0.03)
    par = vehicle_problem(drive, triad, config).config.parameters
    assert (par.bank_reversion_hz, par.grade_reversion_hz) == (0.04, 0.03)
    par = vehicle_problem(drive, drive.swarm_truth, config).config.parameters
    assert (par.bank_reversion_hz, par.grade_reversion_hz) == (0.0, 0.0)
    noisy = replace(config, accel_sigma_ms2=0.05)       # 5e-3 m/s^2/sqrt(Hz) at 100 Hz
    assert vehicle_problem(drive, drive.swarm_truth, noisy).config.parameters.grade_reversion_hz == 0.03
    own = replace(config, parameters=replace(config.parameters, grade_reversion_hz=0.1))
    assert vehicle_problem(drive, triad, own).config.parameters.grade_reversion_hz == 0.1
