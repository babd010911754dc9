"""GNSS velocity: the channel's model against numpy, the simulator's Doppler velocity against
the true antenna velocity, the channel in a reconstruction, and the bad input."""
import numpy as np
import pytest

from mhe.gnss_velocity import velocity_channel
from mhe.problem import ProblemConfig, vehicle_problem
from mhe.reconstruct import reconstruct
from mhe.result import to_trajectory
from models import frames, names
from models.sim import SimConfig, simulate
from swarmnav import metrics
from swarmnav.cli import main
from swarmnav.io.drive import write_drive
from swarmnav.io.swarm_json import write_swarm

DOPPLER_RMS = (0.045, 0.055)    # m/s, the simulator's white 0.05 m/s per axis, 3600 samples
OUTAGE = (60.0, 20.0)
OUTAGE_MAX_M = 0.5              # m, the smoothed max through the 20-s outage (RTK, 12 sensors)


@pytest.fixture(scope="module")
def drive():
    return simulate(SimConfig(scenario="plain", duration_s=120.0, gps_velocity=True, seed=3))


def test_channel_is_the_antenna_velocity_of_a_rotating_body():
    rng = np.random.default_rng(1)
    sn = names.KINEMATIC_STATE
    x = rng.normal(size=len(sn))
    ant, tau = np.array([0.4, -0.2, 1.9]), 0.03
    got = np.array(velocity_channel(sn)(x, ant, tau)).ravel()

    def get(group):
        return x[[sn.index(n) for n in group]]
    yaw, pitch, roll = get(names.EULER)
    v_b = get(names.VELOCITY) + tau * get(names.ACCELERATION)
    w = get(names.RATE) + tau * get(names.ANGULAR_ACCELERATION)
    want = frames.mat_nb_np(yaw, pitch, roll) @ (v_b + np.cross(w, ant))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def test_simulated_doppler_velocity_is_the_antenna_velocity_plus_white_noise(drive):
    truth = drive.truth
    t = drive.gps.t
    v = np.column_stack([np.interp(t, truth.t, truth.v_n[:, k]) for k in range(3)])
    w = np.column_stack([np.interp(t, truth.t, truth.omega_b[:, k]) for k in range(3)])
    e = np.column_stack([np.interp(t, truth.t, truth.euler[:, k]) for k in range(3)])
    lever = np.array([frames.mat_nb_np(*ek) @ np.cross(wk, drive.antenna_b)
                      for ek, wk in zip(e, w)])
    rms = np.sqrt(np.mean((drive.gps.v_n - v - lever) ** 2, axis=0))
    assert np.all((DOPPLER_RMS[0] < rms) & (rms < DOPPLER_RMS[1])), rms


def test_reconstruction_with_the_velocities(drive):
    cfg = ProblemConfig(gnss_velocity=True)
    problem = vehicle_problem(drive, drive.swarm_truth, cfg)
    assert [c.name for c in problem.channels()][-1] == "gnss_velocity"
    assert not vehicle_problem(drive, drive.swarm_truth).gnss_velocity    # off by default
    rec = reconstruct(drive, drive.swarm_truth, "smoother", [OUTAGE], cfg, filtered=False)
    assert rec.smoothed.info["status"] == "ok"
    m = metrics.evaluate(to_trajectory(rec.smoothed), drive.truth, [OUTAGE])["outages"][0]
    assert m["planimetric_m"]["max"] < OUTAGE_MAX_M


def test_asking_for_velocities_a_file_lacks_is_refused(tmp_path, capsys):
    plain = simulate(SimConfig(scenario="plain", duration_s=10.0, n_sensors=3, seed=1))
    write_drive(plain, tmp_path / "d")
    write_swarm(plain.swarm_truth, tmp_path / "swarm.json")
    code = main(["reconstruct", str(tmp_path / "d"), "--swarm", str(tmp_path / "swarm.json"),
                 "--out", str(tmp_path / "t.csv"), "--gnss-velocity"])
    err = capsys.readouterr().err
    assert code == 2 and "gps.csv" in err and "ve_ms" in err and "Traceback" not in err
    assert not (tmp_path / "t.csv").exists()
