"""Each sensor's own noise density: measured by the calibration (eq. (B3), its standard
deviation eq. (B5)), written to swarm.json, and used by the reconstruction's weights.

The ADXL345 preset's z-axis chips (every third sensor) are noisier than its x/y ones; with its
3.9-mg steps the white noise in the readings is the density with the quantisation's
``lsb^2 / 12`` per sample beside it, and that is the truth the estimates are held to.
"""
import json

import numpy as np
import pytest

from calibration import calibrate
from mhe.problem import ProblemConfig, vehicle_problem
from models.records import SensorCalibration, Swarm
from models.sim import SimConfig, simulate
from models.sim.sensors import ACCEL_PRESETS
from swarmnav.errors import InputError
from swarmnav.io import read_swarm, write_swarm

DENSITY_SIGMAS = 4.0        # estimate against the truth, in the estimate's own std (eq. (B5))
MAX_REL_STD = 0.03          # eq. (B5) on this drive (1.0-2.8 % here): a test that can tell
#                             a z chip (+43 %) from an x/y one
Z_OVER_XY = 1.3             # the z chips' density over the x/y chips' (truth: 1.43)
WRITTEN_REL_STD = 0.1       # docs/formats.md: a density is written below this standard deviation
WEIGHT_RTOL = 1e-12
N_SENSORS = 6
RATE_HZ = 100.0


def _true_density(spec, n):
    """(S,) m/s^2/sqrt(Hz): the preset's density with the quantisation's white noise."""
    return np.sqrt(spec.densities(n) ** 2 + spec.lsb_ms2 ** 2 / 12.0 / RATE_HZ)


@pytest.fixture(scope="module")
def adxl345():
    drive = simulate(SimConfig(scenario="calibration", duration_s=120.0, n_sensors=N_SENSORS,
                               accel="adxl345", seed=2))
    return drive, calibrate(drive, mode="auto")


def test_calibration_measures_each_sensors_noise_density(adxl345, tmp_path):
    drive, res = adxl345
    assert res.success and len(res.usable()) == N_SENSORS
    write_swarm(res.to_swarm(), tmp_path / "swarm.json")
    written = read_swarm(tmp_path / "swarm.json")
    est = np.array([s.noise_density for s in written.sensors])
    rel = np.array([s.noise_density_rel_std for s in res.sensors])
    truth = _true_density(ACCEL_PRESETS["adxl345"], N_SENSORS)
    assert np.all(rel < MAX_REL_STD), rel
    assert np.all(np.abs(est / truth - 1) < DENSITY_SIGMAS * rel), (est / truth, rel)
    z = np.arange(N_SENSORS) % 3 == 2
    assert est[z].min() > Z_OVER_XY * est[~z].max()


def test_a_density_the_reference_swamps_is_left_out():
    # a 25-ug/sqrt(Hz) chip beside a tactical reference's 50-ug/sqrt(Hz) accelerometers and
    # its gyro's noise times the lever arms: what is written is measured, the rest left out
    drive = simulate(SimConfig(scenario="calibration", duration_s=120.0, n_sensors=N_SENSORS,
                               seed=1))
    res = calibrate(drive, mode="known")
    truth = _true_density(ACCEL_PRESETS["adxl355"], N_SENSORS)
    kept = [k for k, s in enumerate(res.sensors) if s.noise_density_ms2_rthz is not None]
    assert len(kept) < N_SENSORS
    assert max(s.noise_density_rel_std for s in res.sensors) > WRITTEN_REL_STD
    for k in kept:
        s = res.sensors[k]
        assert s.noise_density_rel_std <= WRITTEN_REL_STD
        assert abs(s.noise_density_ms2_rthz / truth[k] - 1) < DENSITY_SIGMAS * \
            s.noise_density_rel_std
    assert _written_ids(res) == [res.sensors[k].id for k in kept]


def _written_ids(res):
    """The ids whose density swarm.json would carry."""
    return [s.id for s in res.to_swarm().sensors if s.noise_density is not None]


def _survey(swarm_truth):
    return simulate(SimConfig(scenario="plain", duration_s=5.0, accel="adxl345", seed=4,
                              placement=swarm_truth, same_sensors=True))


def test_reconstruction_weighs_each_sensor_by_its_own_density(adxl345):
    drive, res = adxl345
    swarm = res.to_swarm()
    swarm.sensors[0].noise_density = None          # one without: the drive's class
    survey = _survey(drive.swarm_truth)
    problem = vehicle_problem(survey, swarm)
    sig = problem.accel_sigma(survey)
    want = np.array([s.noise_density or survey.noise_density_ms2_rthz for s in swarm.sensors])
    np.testing.assert_allclose(sig, want * np.sqrt(survey.accel_rate_hz), rtol=WEIGHT_RTOL)
    # the swarm channel's weights, per sensor column, in every stage holding a sample
    bundle = problem.bundle(survey)
    sa, ns = problem.accel_slots, len(swarm.sensors)
    w = bundle.data[sa + sa * ns:sa + 2 * sa * ns].reshape(sa, ns, -1)[0]
    used = w.any(axis=0)
    # a node's sample is the mean of accel_block samples: its sigma is theirs over sqrt(n)
    want_w = np.sqrt(problem.accel_block) / sig[:, None]
    np.testing.assert_allclose(w[:, used], np.broadcast_to(want_w, w[:, used].shape),
                               rtol=WEIGHT_RTOL)
    z = np.arange(ns) % 3 == 2
    assert (1 / sig[z]).max() < (1 / sig[1:][~z[1:]]).min()     # the z chips weigh less
    # a configured sigma still overrides every sensor's
    fixed = vehicle_problem(survey, swarm, ProblemConfig(accel_sigma_ms2=0.01))
    np.testing.assert_array_equal(fixed.accel_sigma(survey), np.full(ns, 0.01))


def test_swarm_json_carries_the_density_and_refuses_a_bad_one(tmp_path):
    path = tmp_path / "swarm.json"
    sw = Swarm([SensorCalibration("a00", np.zeros(3), np.array([1.0, 0, 0]),
                                  noise_density=3e-4),
                SensorCalibration("a01", np.ones(3), np.array([0, 1.0, 0]))])
    write_swarm(sw, path)
    back = read_swarm(path)
    assert back.sensors[0].noise_density == 3e-4 and back.sensors[1].noise_density is None
    doc = json.loads(path.read_text())
    assert "noise_density_ms2_rthz" not in doc["sensors"][1]
    doc["sensors"][0]["noise_density_ms2_rthz"] = -1.0
    path.write_text(json.dumps(doc, indent=1))
    with pytest.raises(InputError) as err:
        read_swarm(path)
    assert "noise_density_ms2_rthz" in str(err.value) and err.value.line is not None
