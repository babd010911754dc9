"""Monte Carlo runs: Table I summary, Markdown and figure, failures recorded and not scored."""
import json

import numpy as np
import pytest

from swarmnav import montecarlo
from swarmnav.cli import main

SMALL = dict(runs=2, duration_s=30.0, outage_s=8.0, sensors=4, methods=("ekf",))


def test_cli_writes_table_json_and_figure(tmp_path, capsys):
    out = tmp_path / "mc"
    assert main(["montecarlo", "--runs", "2", "--duration", "30", "--outage", "8", "--sensors", "4",
                 "--methods", "ekf", "--workers", "2", "--out", str(out)]) == 0
    result = json.loads((out / "montecarlo.json").read_text())
    assert [r["seed"] for r in result["runs"]] == [1, 2]
    row = result["table"]["ekf_rts"]
    assert row["runs_ok"] == 2
    maxima = [r["variants"]["ekf_rts"]["outage"]["planimetric_m"]["max"] for r in result["runs"]]
    assert row["planimetric_m"]["mean"] == pytest.approx(np.mean(maxima), rel=1e-12)
    assert row["planimetric_m"]["std"] == pytest.approx(np.std(maxima, ddof=1), rel=1e-12)
    assert "| ekf_rts | 2/2 |" in (out / "table1.md").read_text()
    assert (out / "outage_error.png").stat().st_size > 10_000
    assert "planimetric" in capsys.readouterr().out


def test_a_failed_realisation_is_recorded_and_left_out():
    config = montecarlo.MonteCarloConfig(**{**SMALL, "accel": "no-such-sensor"})
    failed = montecarlo.run_realisation(config, 0)
    assert failed["status"] == "failed" and "no-such-sensor" in failed["message"]
    good = montecarlo.run_realisation(montecarlo.MonteCarloConfig(**SMALL), 1)
    table = montecarlo.summary([failed, good], ["ekf", "ekf_rts"])
    assert table["ekf"]["runs_ok"] == 1 and table["ekf"]["runs_failed"] == 1
    value = good["variants"]["ekf"]["outage"]["planimetric_m"]["max"]
    assert table["ekf"]["planimetric_m"]["mean"] == value
    assert "no-such-sensor" in montecarlo.markdown(
        {"config": {**montecarlo.asdict(config)}, "outage": [11.0, 8.0], "runs": [failed, good],
         "table": table})


@pytest.mark.parametrize("argv,message", [(["--outage", "40"], "inside"),
                                          (["--methods", "kalman"], "methods"),
                                          (["--workers", "0"], "workers")])
def test_bad_arguments_exit_2(tmp_path, capsys, argv, message):
    assert main(["montecarlo", "--duration", "30", *argv, "--out", str(tmp_path / "x")]) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "x" / "montecarlo.json").exists()


def test_the_bound_is_reported_beside_the_estimates():
    config = montecarlo.MonteCarloConfig(**{**SMALL, "runs": 1, "bound": True,
                                            "bound_samples": 50})
    run = montecarlo.run_realisation(config, 0)
    bound = run["variants"]["bound"]
    assert bound["status"] == "ok", bound.get("message")
    for q in ("planimetric_m", "altimetric_m", "roll_deg", "pitch_deg", "yaw_deg"):
        assert bound["outage"][q]["max"] > 0 and bound["outage"][q]["max_sigma"] > 0
    table = montecarlo.summary([run], config.variants())
    assert config.variants()[-1] == "bound" and table["bound"]["runs_ok"] == 1
    ratio = table["ekf_rts"]["ratio_to_bound"]["planimetric_m"]
    assert ratio == pytest.approx(run["variants"]["ekf_rts"]["outage"]["planimetric_m"]["max"]
                                  / bound["outage"]["planimetric_m"]["max"], rel=1e-12)
    text = montecarlo.markdown({"config": montecarlo.asdict(config), "outage": list(config.outage),
                                "runs": [run], "table": table})
    assert "| bound | 1/1 |" in text and "Ratio estimator / bound" in text
