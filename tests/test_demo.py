"""The README's main-job command runs end to end on the built-in default (shortened drives)."""
import json

from swarmnav.cli import main


def test_demo_runs_and_writes_every_step(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--calibration-duration", "120", "--duration", "60",
                 "--outage", "20:20", "--sensors", "6"]) == 0
    printed = capsys.readouterr().out
    for command in ("simulate", "calibrate", "reconstruct", "evaluate", "plot"):
        assert f"$ swarmnav {command}" in printed
    swarm = json.loads((out / "swarm.json").read_text())
    assert len(swarm["sensors"]) == 6
    assert (out / "survey_drive" / "drive.json").exists()
    for name in ("metrics.json", "metrics_mhe.json"):
        metrics = json.loads((out / name).read_text())
        assert len(metrics["outages"]) == 1 and metrics["outages"][0]["length_s"] > 19
    assert "trajectory_errors.png" in [p.name for p in (out / "plots").glob("*.png")]


def test_demo_refuses_a_used_folder_without_overwrite(tmp_path, capsys):
    (tmp_path / "old.txt").write_text("keep me")
    assert main(["demo", "--out", str(tmp_path)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (tmp_path / "old.txt").read_text() == "keep me"


def test_demo_checks_its_outage_before_any_step(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--outage", "500:60"]) == 2
    assert "inside the 180-s survey drive" in capsys.readouterr().err
    assert not out.exists()
