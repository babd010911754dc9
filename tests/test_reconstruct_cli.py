"""``swarmnav reconstruct`` / ``evaluate``: bad input gives one clear line and exit 2."""
import json

import numpy as np

import pytest

from mhe.reconstruct import outage_mask
from mhe.road_grade import grade_sigma
from mhe.synthetic import SyntheticDrive, synthesise
from swarmnav import metrics
from swarmnav.cli import main
from swarmnav.io import read_drive, read_trajectory, write_drive, write_swarm

NE_MAX = 4.0                # |error| / sigma at any row of the outage, any state


@pytest.fixture(scope="module")
def drive_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("recon")
    drive = synthesise(SyntheticDrive(duration_s=4.0, n_sensors=3, seed=5))
    write_drive(drive, root / "drive")
    write_swarm(drive.swarm_truth, root / "swarm.json")
    return root


def _run(capsys, *argv):
    code = main(["reconstruct", *map(str, argv)])
    return code, capsys.readouterr().err


def test_outage_beyond_the_drive_is_refused(drive_dir, capsys):
    code, err = _run(capsys, drive_dir / "drive", "--swarm", drive_dir / "swarm.json",
                     "--out", drive_dir / "t.csv", "--outage", "3:100")
    assert code == 2 and "not inside the drive" in err


def test_malformed_outage_is_refused(drive_dir, capsys):
    code, err = _run(capsys, drive_dir / "drive", "--swarm", drive_dir / "swarm.json",
                     "--out", drive_dir / "t.csv", "--outage", "abc")
    assert code == 2 and "START:LEN" in err


def test_swarm_not_matching_the_drive_is_refused(drive_dir, capsys):
    doc = json.loads((drive_dir / "swarm.json").read_text())
    doc["sensors"][0]["id"] = "zz99"
    bad = drive_dir / "bad_swarm.json"
    bad.write_text(json.dumps(doc))
    code, err = _run(capsys, drive_dir / "drive", "--swarm", bad, "--out", drive_dir / "t.csv")
    assert code == 2 and "zz99" in err


def test_drive_without_gps_is_refused(drive_dir, capsys, tmp_path):
    import shutil
    copy = tmp_path / "nogps"
    shutil.copytree(drive_dir / "drive", copy)
    (copy / "gps.csv").unlink()
    code, err = _run(capsys, copy, "--swarm", drive_dir / "swarm.json", "--out", tmp_path / "t.csv")
    assert code == 2 and "gps.csv" in err
    assert not (tmp_path / "t.csv").exists()


def test_reconstruct_then_evaluate_writes_the_trajectory_and_metrics(drive_dir, capsys):
    """The happy path: EKF+RTS through an outage of the 4-s drive, then the metrics."""
    out = drive_dir / "ok.csv"
    code = main(["reconstruct", str(drive_dir / "drive"), "--swarm", str(drive_dir / "swarm.json"),
                 "--out", str(out), "--method", "ekf", "--outage", "1.5:1"])
    assert code == 0 and out.exists()
    # three sensors leave the angular acceleration unobserved: auto's choice is named
    # the grade within the spread the climb of the fixes outside the outage gives
    fixes = read_drive(drive_dir / "drive").gps
    spread = grade_sigma(fixes.slice(outage_mask(fixes.t, [(1.5, 1.0)])))
    assert (f"vehicle model: lateral (auto); level road: bank 0.05 Hz, grade 0.05 Hz within "
            f"{1e3 * spread:.1f} mrad (weak lever arms)") in capsys.readouterr().out
    code = main(["evaluate", str(out), "--truth", str(drive_dir / "drive"), "--out",
                 str(drive_dir / "metrics.json"), "--outage", "1.5:1"])
    assert code == 0
    doc = json.loads((drive_dir / "metrics.json").read_text())
    assert doc["format"] == "swarmnav.metrics/1"
    err = metrics.errors(read_trajectory(out), read_drive(drive_dir / "drive").truth)
    inside = (err["t"] >= 1.5) & (err["t"] <= 2.5)
    z = err["normalised"][inside]
    assert np.abs(z).max() < NE_MAX, np.abs(z).max(axis=0)     # the sigmas cover the errors
    rms = dict(zip(("e", "n", "u", "roll", "pitch", "yaw"), np.sqrt(np.mean(z ** 2, axis=0))))
    assert doc["outages"][0]["nees_rms"] == pytest.approx(rms, rel=1e-12)


def test_the_second_order_arrival_runs_the_mhe_and_is_named(drive_dir, capsys):
    """``--arrival second-order`` on the 4-s drive: the MHE writes finite rows, and the summary
    names the arrival update it took (the default names none)."""
    out = drive_dir / "so.csv"
    code = main(["reconstruct", str(drive_dir / "drive"), "--swarm", str(drive_dir / "swarm.json"),
                 "--out", str(out), "--method", "mhe", "--outage", "1.5:1",
                 "--arrival", "second-order"])
    assert code in (0, 3) and "second-order arrival" in capsys.readouterr().out
    traj = read_trajectory(out)
    assert np.all(np.isfinite(traj.p_n)) and np.all(np.isfinite(traj.sigma_p))
    with pytest.raises(SystemExit) as exc:      # argparse's choices exit by themselves
        _run(capsys, drive_dir / "drive", "--swarm", drive_dir / "swarm.json",
             "--out", drive_dir / "t.csv", "--arrival", "unscented")
    assert exc.value.code == 2 and "--arrival" in capsys.readouterr().err
    assert not (drive_dir / "t.csv").exists()


def test_bad_node_rate_is_refused(drive_dir, capsys):
    code, err = _run(capsys, drive_dir / "drive", "--swarm", drive_dir / "swarm.json",
                     "--out", drive_dir / "t.csv", "--node-rate", "-5")
    assert code == 2 and "--node-rate" in err


def test_bad_accel_average_is_refused(drive_dir, capsys):
    code, err = _run(capsys, drive_dir / "drive", "--swarm", drive_dir / "swarm.json",
                     "--out", drive_dir / "t.csv", "--accel-average", "-20")
    assert code == 2 and "--accel-average" in err
    assert not (drive_dir / "t.csv").exists()


def test_summary_counts_gaps_of_the_file_and_the_given_outages_alike():
    from swarmnav.commands.reconstruct import gps_gaps
    t = np.concatenate([np.arange(0.0, 10.0, 0.1), np.arange(25.0, 30.0, 0.1)])
    gaps = gps_gaps(t, 0.0, 32.0)
    assert [(round(a, 1), round(b, 1)) for a, b in gaps] == [(9.9, 15.1), (29.9, 2.1)]
    assert gps_gaps(np.arange(0.0, 10.05, 0.1), 0.0, 10.0) == []


def test_reconstruct_imports_no_calibration_until_it_aligns():
    """The command line builds the invoked command's parser alone, and the alignment imports
    the calibration package only where it runs: a calibrated swarm's reconstruction never
    pays for it (seconds of scipy.signal's import)."""
    import subprocess
    import sys
    code = ("import sys; from swarmnav.cli import build_parser; import swarmnav.alignment; "
            "build_parser('reconstruct'); print('calibration' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stdout + out.stderr
