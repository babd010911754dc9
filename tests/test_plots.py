"""``swarmnav plot``: a small hand-built drive becomes non-empty, labelled PNG figures."""
import numpy as np
import pytest
from matplotlib.image import imread

from models.records import Drive, GpsFixes, NavTrack, SensorCalibration, Swarm
from swarmnav.cli import main
from swarmnav.io import write_drive, write_swarm
from swarmnav.plots.drive import (FILES, altimetry_figure, outages, placement_figure,
                                  planimetry_figure, speed_figure)

RADIUS_M = 200.0           # the test drive goes round a circle ...
SPEED_MS = 10.0            # ... at constant speed, climbing a 2 % grade
GRADE = 0.02
DURATION_S = 60.0
OUTAGE_S = (20.0, 35.0)    # no fixes in this window
MIN_PNG_BYTES = 5000       # bytes; an axes with labels alone is already more, so also:
MIN_DISTINCT_COLOURS = 8   # the data colours, grid and anti-aliasing of a drawn figure


def circle_track(t):
    w = SPEED_MS / RADIUS_M
    yaw = w * t + np.pi / 2
    p = np.stack([RADIUS_M * (np.cos(w * t) - 1), RADIUS_M * np.sin(w * t),
                  GRADE * SPEED_MS * t], -1)
    v = np.stack([-SPEED_MS * np.sin(w * t), SPEED_MS * np.cos(w * t),
                  np.full_like(t, GRADE * SPEED_MS)], -1)
    euler = np.stack([yaw, np.full_like(t, -GRADE), np.zeros_like(t)], -1)
    omega = np.tile([0.0, 0.0, w], (len(t), 1))
    f = np.tile([0.0, SPEED_MS * w, 9.81], (len(t), 1))
    return NavTrack(t=t, p_n=p, euler=euler, v_n=v, omega_b=omega, f_b=f)


def small_drive(with_swarm=True) -> Drive:
    rng = np.random.default_rng(7)
    t_acc = np.arange(0.0, DURATION_S, 0.01)
    truth = circle_track(np.arange(0.0, DURATION_S, 0.1))
    t_gps = np.arange(0.0, DURATION_S, 0.1)
    t_gps = t_gps[(t_gps < OUTAGE_S[0]) | (t_gps > OUTAGE_S[1])]
    fixes = circle_track(t_gps)
    gps = GpsFixes(t=t_gps, p_n=fixes.p_n + rng.normal(0, 0.5, fixes.p_n.shape),
                   sigma_h=np.full(len(t_gps), 0.5), sigma_v=np.full(len(t_gps), 1.0))
    ids = ["a00", "a01", "a02", "a03"]
    axes = rng.normal(size=(4, 3))
    swarm = Swarm([SensorCalibration(id=i, position_m=rng.uniform([-1, -0.9, 0.1], [3.4, 0.9, 1.9]),
                                     axis=a / np.linalg.norm(a)) for i, a in zip(ids, axes)])
    accel = 9.81 * np.abs(axes[:, 2] / np.linalg.norm(axes, axis=1)) + rng.normal(
        0, 0.01, (len(t_acc), 4))
    return Drive(origin_deg=(45.4064, 11.8768, 12.0), sensor_ids=ids, accel_t=t_acc,
                 accel=accel, accel_rate_hz=100.0, gps=gps, reference=truth, truth=truth,
                 swarm_truth=swarm if with_swarm else None)


def assert_drawn_png(path):
    assert path.is_file() and path.stat().st_size > MIN_PNG_BYTES
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rgb = (imread(path)[..., :3] * 255).astype(np.uint32)
    packed = (rgb[..., 0] << 16) | (rgb[..., 1] << 8) | rgb[..., 2]
    assert len(np.unique(packed)) >= MIN_DISTINCT_COLOURS


def test_plot_command_writes_all_figures(tmp_path, capsys):
    drive_dir = write_drive(small_drive(), tmp_path / "drive")
    assert main(["plot", str(drive_dir)]) == 0
    out = capsys.readouterr().out
    for name in FILES.values():
        assert_drawn_png(drive_dir / "plots" / name)
        assert name in out


def test_plot_with_out_dir_and_swarm_option(tmp_path):
    drive_dir = write_drive(small_drive(with_swarm=False), tmp_path / "drive")
    assert main(["plot", str(drive_dir), "--out", str(tmp_path / "figs")]) == 0
    written = sorted(p.name for p in (tmp_path / "figs").iterdir())
    assert written == sorted([FILES["planimetry"], FILES["altimetry"], FILES["speed"]])
    write_swarm(small_drive().swarm_truth, tmp_path / "swarm.json")
    assert main(["plot", str(drive_dir), "--out", str(tmp_path / "figs"),
                 "--swarm", str(tmp_path / "swarm.json")]) == 0
    assert_drawn_png(tmp_path / "figs" / FILES["placement"])


def test_plot_of_a_missing_drive_is_one_line_error(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "nowhere")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_figures_are_labelled_and_mark_the_outage():
    drive = small_drive()
    windows = outages(drive)
    assert len(windows) == 1
    assert windows[0][0] == pytest.approx(OUTAGE_S[0], abs=0.11)
    assert windows[0][1] == pytest.approx(OUTAGE_S[1], abs=0.11)
    plan = planimetry_figure(drive).axes[0]
    assert plan.get_xlabel() == "east [m]" and plan.get_ylabel() == "north [m]"
    labels = [line.get_label() for line in plan.get_lines()]
    assert {"truth", "reference", "GPS outage", "start", "end"} <= set(labels)
    alti = altimetry_figure(drive).axes[0]
    assert "distance" in alti.get_xlabel() and "[m]" in alti.get_ylabel()
    # the climb of the test drive: 2 % of 600 m
    truth_line = next(line for line in alti.get_lines() if line.get_label() == "truth")
    assert truth_line.get_ydata()[-1] == pytest.approx(GRADE * SPEED_MS * (DURATION_S - 0.1))
    assert truth_line.get_xdata()[-1] == pytest.approx(SPEED_MS * (DURATION_S - 0.1), rel=1e-3)
    speed = speed_figure(drive).axes[0]
    assert speed.get_ylabel() == "horizontal speed [m/s]"
    gps_speed = next(line for line in speed.get_lines() if line.get_label().startswith("GPS"))
    assert np.nanmedian(gps_speed.get_ydata()) == pytest.approx(SPEED_MS, rel=0.05)
    place = placement_figure(drive.swarm_truth).axes[0]
    assert place.get_zlabel() == "z up [m]"
