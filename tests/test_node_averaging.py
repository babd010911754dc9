"""The averaged node grid: block means of the accelerometer samples at their mean times, a GPS
fix between nodes modelled by the noise-free step, and what the front door skips with them."""
import numpy as np
import pytest

from mhe.bound import truth_states
from mhe.problem import ProblemConfig, vehicle_problem
from mhe.reconstruct import reconstruct
from mhe.stages import ChannelSamples, block_means
from models.sim import SimConfig, simulate

RESIDUAL_RMS = (0.85, 1.15)     # normalised accelerometer residuals at the truth: white noise
GPS_STEP_M = 4e-3               # m, the noise-free step to a fix against the true antenna
#                                 (measured 2 mm; an RTK fix's sigma is 2 cm)


@pytest.fixture(scope="module")
def sim():
    cfg = SimConfig(scenario="plain", duration_s=40.0, n_sensors=12, seed=5)
    return cfg, simulate(cfg)


def test_block_means_against_a_direct_computation():
    rng = np.random.default_rng(3)
    t = np.arange(23) * 0.01
    y = rng.normal(size=(23, 2))
    sw = np.full((23, 2), 2.0)
    sw[7, 1] = 0.0                                  # a missing value has no weight
    out = block_means(ChannelSamples(t, y, sw), 5)
    assert out.t.size == 4                          # the partial last block is dropped
    np.testing.assert_allclose(out.t, [t[i:i + 5].mean() for i in range(0, 20, 5)])
    np.testing.assert_allclose(out.y[:, 0], [y[i:i + 5, 0].mean() for i in range(0, 20, 5)])
    np.testing.assert_allclose(out.y[1, 1], np.mean(np.delete(y[5:10, 1], 2)))
    # the mean of m samples of sigma 1/2: sigma 1/(2 sqrt(m))
    np.testing.assert_allclose(out.sw[:, 0], 2.0 * np.sqrt(5))
    np.testing.assert_allclose(out.sw[1, 1], 2.0 * np.sqrt(4))
    assert block_means(ChannelSamples(t, y, sw), 1).y is not None


def test_block_means_against_the_model_at_each_sample_are_white_noise(sim):
    """Each node's block mean against the mean of the model at the true state of each of its
    samples: the residuals are the sensors' noise at the averaged sigma (the block's sample
    times, values and weights are the ones the model is fed)."""
    cfg, drive = sim
    problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig())
    n, s = problem.accel_block, len(problem.sensor_ids)
    assert n == 5 and problem.accel_slots == 1
    bundle = problem.bundle(drive)
    m = (drive.accel_t.size // n) * n
    x, _ = truth_states(problem, drive, np.append(drive.accel_t[:m], drive.accel_t[m - 1] + 0.01),
                        sim=cfg)
    fn, c = problem.channels()[0].fn, bundle.cpar[:3 + 7 * s]
    pred = np.array(fn.map(m)(x[:m].T, np.tile(c[:, None], (1, m)))).T.reshape(-1, n, s)
    k = np.searchsorted(bundle.t_nodes, drive.accel_t[:m].reshape(-1, n).mean(axis=1))
    ok = (k < bundle.n_stages) & np.isclose(bundle.t_nodes[np.minimum(k, bundle.n_stages)],
                                            drive.accel_t[:m].reshape(-1, n).mean(axis=1))
    y, sw = bundle.data[1:1 + s, k[ok]].T, bundle.data[1 + s:1 + 2 * s, k[ok]].T
    e = sw * (y - pred.mean(axis=1)[ok])
    rms = np.sqrt(np.mean(e ** 2, axis=0))
    assert np.all((RESIDUAL_RMS[0] < rms) & (rms < RESIDUAL_RMS[1])), rms


def test_a_fix_between_nodes_is_the_noise_free_step_there(sim):
    cfg, drive = sim
    problem = vehicle_problem(drive, drive.swarm_truth, ProblemConfig())
    t_nodes = problem.node_grid(drive, drive.gps.t)
    assert problem.channels()[1].own_offset
    x, _ = truth_states(problem, drive, t_nodes, sim=cfg)
    t_fix = drive.gps.t[(drive.gps.t > t_nodes[0]) & (drive.gps.t < t_nodes[-1])]
    k = np.searchsorted(t_nodes, t_fix, side="right") - 1
    tau = t_fix - t_nodes[k]
    assert tau.max() > 0.02                          # the fixes fall between the nodes
    ant = problem.antenna_at(x[k], tau, drive.antenna_b)
    x_fix, _ = truth_states(problem, drive, t_fix, sim=cfg)
    ref = np.array(problem.model.gps.map(t_fix.size)(x_fix.T, drive.antenna_b)).T
    assert np.max(np.linalg.norm(ant - ref, axis=1)) < GPS_STEP_M


def test_the_smoother_runs_the_mhe_only_when_asked(sim):
    _, drive = sim
    lean = reconstruct(drive, drive.swarm_truth, "smoother", [(15.0, 10.0)], filtered=False)
    assert lean.smoothed.info["start"] == "ekf+rts" and "mhe_s" not in lean.timing
    assert lean.filtered is None and lean.filtered_output is None
    assert np.all(np.isfinite(lean.output.p_n))
    full = reconstruct(drive, drive.swarm_truth, "smoother", [(15.0, 10.0)])
    assert full.filtered.method == "mhe" and full.filtered_output is not None
    np.testing.assert_array_equal(full.output.p_n, lean.output.p_n)
