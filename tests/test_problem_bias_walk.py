"""The estimator's accelerometer bias random walk comes from the drive's sensor class."""
from dataclasses import replace

import numpy as np
import pytest

from mhe.problem import NoiseIntensities, ProblemConfig, vehicle_problem
from mhe.reconstruct import outage_mask
from models import names
from models.vehicle import noise_names
from models.sim.sensors import ACCEL_PRESETS
from models.sim.simulator import SimConfig, simulate

DEFAULT_WALK = 1e-5     # m/s^2/sqrt(s), the estimator's figure without a class


@pytest.fixture(scope="module")
def drive():
    return simulate(SimConfig(scenario="plain", duration_s=20.0, n_sensors=3, accel="mpu6050",
                              gps="rtk", seed=5, reference=None))


def bias_walks(drive, config=ProblemConfig(compile=False)) -> np.ndarray:
    """The process-noise intensities (S,) of the accelerometer biases in the drive's bundle."""
    problem = vehicle_problem(drive, drive.swarm_truth, config)
    bundle = problem.bundle(drive, outage_mask(drive.gps.t, ()))
    inputs = noise_names(problem.vehicle)
    return bundle.sqrt_q[[inputs.index(f"w_{b}")
                          for b in names.bias_names(problem.vehicle.n_sensors)]]


def test_the_drive_class_sets_the_bias_walk(drive):
    assert drive.bias_walk_ms2_rts == ACCEL_PRESETS["mpu6050"].bias_walk_ms2_rts
    np.testing.assert_array_equal(bias_walks(drive), drive.bias_walk_ms2_rts)


def test_a_stated_bias_walk_wins_and_none_falls_back(drive):
    stated = ProblemConfig(compile=False, noise=NoiseIntensities(bias_walk=3e-6))
    np.testing.assert_array_equal(bias_walks(drive, stated), 3e-6)
    np.testing.assert_array_equal(bias_walks(replace(drive, bias_walk_ms2_rts=None)),
                                  DEFAULT_WALK)
