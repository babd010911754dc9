"""The shared real segment end to end, as a user runs it: import, reconstruct through two hidden
10-s GNSS windows with the importer's nominal swarm, and beat what needs no sensor (the
interpolating cubic spline through the fixes kept) against the held-back fixes."""
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from mhe.problem import AXIS_ERROR_AVERAGE_HZ, ProblemConfig
from swarmnav.cli import main
from swarmnav.io import read_drive, read_trajectory

SEGMENT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / \
    "comma2k19-rav4-seg40"
WINDOWS = ((15.0, 10.0), (40.0, 10.0))


def horizontal_max(t, p, t_ref, p_ref) -> float:
    est = np.column_stack([np.interp(t_ref, t, p[:, i]) for i in range(2)])
    return float(np.max(np.linalg.norm(est - p_ref[:, :2], axis=1)))


@pytest.mark.skipif(not SEGMENT.parent.parent.is_dir(), reason="no ../shared beside the repo")
@pytest.mark.parametrize("extra", [[], ["--axis-errors", "none"]], ids=["default", "no-axis-errors"])
def test_real_segment_smoothed_through_hidden_windows_beats_the_spline(tmp_path, extra):
    """By default the importer's nominal swarm gets each sensor's scale error and misalignment
    as states, on their 10-Hz nodes; also without them."""
    assert SEGMENT.is_dir(), f"{SEGMENT} is missing from ../shared"
    drive_dir, out = tmp_path / "c2k", tmp_path / "t.csv"
    assert main(["import", "comma2k19", str(SEGMENT), "--out", str(drive_dir)]) == 0
    args = ["reconstruct", str(drive_dir), "--swarm", str(drive_dir / "nominal_swarm.json"),
            "--method", "smoother", "--out", str(out), *extra]
    for start, length in WINDOWS:
        args += ["--outage", f"{start:g}:{length:g}"]
    assert main(args) == 0                                  # every row converged
    traj = read_trajectory(out)
    assert np.all(traj.status == "ok")
    assert np.all(np.isfinite(traj.p_n)) and np.all(np.isfinite(traj.sigma_p))
    drive = read_drive(drive_dir)
    rate = ProblemConfig.accel_average_hz if extra else AXIS_ERROR_AVERAGE_HZ
    block = round(drive.accel_rate_hz / rate)               # the rows are the nodes
    assert np.median(np.diff(traj.t)) == pytest.approx(block / drive.accel_rate_hz, rel=0.02)
    assert not np.any(drive.antenna_b)                      # the fixes are of O_B here
    gps = drive.gps
    held = np.zeros(len(gps), bool)
    for start, length in WINDOWS:
        held |= (gps.t >= start) & (gps.t < start + length)
    spline = CubicSpline(gps.t[~held], gps.p_n[~held])
    ours, theirs = [], []
    for start, length in WINDOWS:
        sel = (gps.t >= start) & (gps.t < start + length)
        ours.append(horizontal_max(traj.t, traj.p_n, gps.t[sel], gps.p_n[sel]))
        theirs.append(horizontal_max(gps.t[sel], spline(gps.t[sel]), gps.t[sel], gps.p_n[sel]))
    assert np.mean(ours) < np.mean(theirs), (ours, theirs)
