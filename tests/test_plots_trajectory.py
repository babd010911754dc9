"""``swarmnav plot DRIVE --trajectory``: the reconstruction's figures against the truth."""
import numpy as np

from models.records import Trajectory
from models.sim import SimConfig, simulate
from swarmnav.cli import main
from swarmnav.io import write_drive, write_trajectory
from swarmnav.plots.trajectory import FILES


def test_plot_with_a_trajectory_draws_track_and_errors(tmp_path):
    drive = simulate(SimConfig(scenario="plain", duration_s=20.0, n_sensors=3, outages=((8.0, 5.0),), seed=2))
    write_drive(drive, tmp_path / "drive")
    truth = drive.truth
    rng = np.random.default_rng(5)
    n = len(truth.t)
    traj = Trajectory(truth.t, truth.p_n + rng.normal(0, 0.02, (n, 3)), truth.euler,
                      np.linalg.norm(truth.v_n, axis=1), truth.omega_b, np.full((n, 3), 0.02),
                      np.full((n, 3), 1e-3), (truth.t < 8) | (truth.t > 13), np.array(["ok"] * n))
    write_trajectory(traj, tmp_path / "trajectory.csv", drive.origin_deg)
    out = tmp_path / "plots"
    assert main(["plot", str(tmp_path / "drive"), "--trajectory", str(tmp_path / "trajectory.csv"),
                 "--out", str(out)]) == 0
    for name in FILES.values():
        assert (out / name).stat().st_size > 10_000


def test_a_broken_trajectory_writes_no_figure(tmp_path, capsys):
    drive = simulate(SimConfig(scenario="plain", duration_s=10.0, n_sensors=2, seed=2))
    write_drive(drive, tmp_path / "drive")
    (tmp_path / "bad.csv").write_text("t_s,lat_deg\n0,1\n")
    out = tmp_path / "plots"
    assert main(["plot", str(tmp_path / "drive"), "--trajectory", str(tmp_path / "bad.csv"),
                 "--out", str(out)]) == 2
    assert "bad.csv:1" in capsys.readouterr().err
    assert not out.exists()
