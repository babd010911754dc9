"""The README's main-job command runs end to end on the built-in default (shortened drives)."""
import json

from swarmnav.cli import main


def test_demo_runs_and_writes_every_step(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--calibration-duration", "120", "--duration", "60",
                 "--outage", "20:20", "--sensors", "6"]) == 0
    printed = capsys.readouterr().out
    assert "$ swarmnav simulate" in printed and "$ swarmnav calibrate" in printed
    swarm = json.loads((out / "swarm.json").read_text())
    assert len(swarm["sensors"]) == 6
    assert (out / "survey_drive" / "drive.json").exists()
    assert sorted(p.name for p in (out / "drive_plots").glob("*.png"))


def test_demo_refuses_a_used_folder_without_overwrite(tmp_path, capsys):
    (tmp_path / "old.txt").write_text("keep me")
    assert main(["demo", "--out", str(tmp_path)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (tmp_path / "old.txt").read_text() == "keep me"
