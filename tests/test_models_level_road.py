"""The level-road priors of a single triad: the road's bank and grade revert to zero, critically
damped at their own frequencies (``road'' = w - w^2 road - 2 w road'``), so with no noise an
initial angle decays as ``(1 + w t) exp(-w t)``; a co-located swarm gets both, a spread one
neither."""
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


def test_one_imu_gets_the_level_road_priors_and_a_spread_swarm_does_not():
    from mhe.problem import ProblemConfig, vehicle_problem
    from mhe.synthetic import SyntheticDrive, synthesise
    from models.records import Swarm
    drive = synthesise(SyntheticDrive(duration_s=2.0, n_sensors=3, seed=1))
    triad = Swarm([replace(s, position_m=np.zeros(3)) for s in drive.swarm_truth.sensors])
    config = ProblemConfig(compile=False, co_located_bank_hz=0.04, co_located_grade_hz=0.03)
    par = vehicle_problem(drive, triad, config).config.parameters
    assert (par.bank_reversion_hz, par.grade_reversion_hz) == (0.04, 0.03)
    par = vehicle_problem(drive, drive.swarm_truth, config).config.parameters
    assert (par.bank_reversion_hz, par.grade_reversion_hz) == (0.0, 0.0)
    own = replace(config, parameters=replace(config.parameters, grade_reversion_hz=0.1))
    assert vehicle_problem(drive, triad, own).config.parameters.grade_reversion_hz == 0.1
