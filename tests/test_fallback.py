"""Nothing fails silently: the fallback chain, its GNSS-alone stage, the exit status, and
evaluate/plot on rows that fell back.

Real failures come from real inputs: a swarm mounted upside down (every axis reversed, which
no attitude explains) and an accelerometer bus that reads 0 for a second. The unit tests of
:func:`mhe.fallback.compose` take real EKF+RTS estimates of a short drive and inject a failure
at the Estimate level (a status, a NaN row, a position moved away), as named in each test.
"""
import copy
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import make_smoothing_spline

from mhe.fallback import GNSS_SPLINE, STATUS_OK, STATUSES, Stage, compose, gap_segments
from mhe.gps_interpolation import (GNSS_Q, calibrate_q, gnss_spline, gnss_trajectory)
from mhe.reconstruct import gps_used_nodes, reconstruct
from mhe.result import to_trajectory
from mhe.synthetic import SyntheticDrive, synthesise
from models import frames
from models.records import GpsFixes
from swarmnav.cli import main
from swarmnav.errors import EXIT_FALLBACK
from swarmnav.io import read_table, read_trajectory, write_drive, write_swarm, write_table
from swarmnav.io.columns import formats
from models import names

SEGMENT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "comma2k19-rav4-seg40"
OUTAGE = (1.5, 1.0)                 # s, the hidden window of the 4-s drives
SPLINE_ATOL_M = 1e-4                # the RTS mean against scipy's smoothing spline
COVER_RMS_MAX = 1.0                 # GNSS spline: RMS normalised error in hidden windows
COVER_RMS_MIN = 0.3                 # ... and not more than ~3x too cautious (real segment)
SIM_COVER_BAND = (0.5, 1.5)         # the same on a simulated drive against the truth
WINDOW_STEP_S = 5.0                 # s between hidden windows
WINDOW_LENGTHS_S = (10.0, 20.0, 30.0)
SIM_WINDOW_STEP_S = 25.0
MOVED_M = 50.0                      # m, a position moved this far is inconsistent


@pytest.fixture(scope="module")
def good():
    return synthesise(SyntheticDrive(duration_s=4.0, n_sensors=3, seed=5))


@pytest.fixture(scope="module")
def upside_down(good):
    """The good drive's sensors, every axis reversed: no attitude can explain the readings."""
    swarm = copy.deepcopy(good.swarm_truth)
    for s in swarm.sensors:
        s.axis = -s.axis
    return swarm


@pytest.fixture(scope="module")
def files(tmp_path_factory, good, upside_down):
    root = tmp_path_factory.mktemp("fallback")
    write_drive(good, root / "drive")
    write_swarm(good.swarm_truth, root / "swarm.json")
    write_swarm(upside_down, root / "upside_down.json")
    dead = copy.deepcopy(good)
    dead.accel[(dead.accel_t >= 1.5) & (dead.accel_t < 2.5)] = 0.0
    write_drive(dead, root / "dead_bus")
    return root


def _reconstruct(capsys, root, drive, swarm, out, *extra):
    code = main(["reconstruct", str(root / drive), "--swarm", str(root / swarm), "--out",
                 str(root / out), "--outage", f"{OUTAGE[0]}:{OUTAGE[1]}", *extra])
    return code, capsys.readouterr()


def _check_file(path) -> np.ndarray:
    """Every value finite, every status in the vocabulary; returns the statuses."""
    table = read_table(path, required=names.TRAJECTORY_COLUMNS, text_columns=("status",))
    status = np.array(table.text["status"], dtype=object)   # read_table refuses nan anywhere
    assert set(status) <= set(STATUSES)
    traj = read_trajectory(path)
    for name in ("sigma_p", "sigma_euler"):
        assert np.all(np.isfinite(getattr(traj, name))) and np.all(getattr(traj, name) > 0)
    return status


def test_a_good_drive_is_all_ok_and_exits_0(files, capsys):
    code, out = _reconstruct(capsys, files, "drive", "swarm.json", "good.csv", "--method", "ekf")
    assert code == 0
    status = _check_file(files / "good.csv")
    assert set(status) == {STATUS_OK}
    assert f"ok {status.size} (of {status.size})" in out.out


def test_an_upside_down_swarm_falls_back_to_gnss_and_exits_3(files, capsys):
    code, out = _reconstruct(capsys, files, "drive", "upside_down.json", "upside.csv",
                             "--method", "ekf")
    assert code == EXIT_FALLBACK
    assert "exit status 3" in out.err
    status = _check_file(files / "upside.csv")
    traj = read_trajectory(files / "upside.csv")
    gap = (traj.t > OUTAGE[0]) & (traj.t < OUTAGE[0] + OUTAGE[1])
    assert set(status[gap]) == {GNSS_SPLINE}
    values, counts = np.unique(status.astype(str), return_counts=True)
    for v, c in zip(values, counts):                 # the summary counts the rows per status
        assert f"{v} {c}" in out.out


@pytest.fixture(scope="module")
def dead_run(files):
    """``reconstruct --method smoother`` of the drive whose bus reads 0 for a second."""
    import contextlib
    import io
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["reconstruct", str(files / "dead_bus"), "--swarm", str(files / "swarm.json"),
                     "--out", str(files / "dead.csv"), "--outage", f"{OUTAGE[0]}:{OUTAGE[1]}",
                     "--method", "smoother", "--filtered-out", str(files / "dead_f.csv")])
    return code, out.getvalue(), err.getvalue()


def test_the_smoother_chain_on_a_dead_accelerometer_bus(files, dead_run):
    """Accelerometers reading 0 for a second: the smoother does not converge; its rows come
    from further down the chain, one estimate per gap, and the filtered file is complete."""
    code, out, err = dead_run
    assert code == EXIT_FALLBACK and "exit status 3" in err
    status = _check_file(files / "dead.csv")
    assert STATUS_OK not in set(status)
    assert len(set(status)) >= 2                       # more than one stage gave rows
    assert "smoother:" in out and "not converged" in out
    traj = read_trajectory(files / "dead.csv")
    gap = (traj.t > OUTAGE[0]) & (traj.t < OUTAGE[0] + OUTAGE[1])
    assert len(set(status[gap])) == 1
    assert _check_file(files / "dead_f.csv").size == status.size


def test_evaluate_and_plot_show_the_fallback_rows(files, dead_run, capsys, good):
    traj = read_trajectory(files / "dead.csv")
    status = np.asarray(traj.status, dtype=str)
    code = main(["evaluate", str(files / "dead.csv"), "--truth", str(files / "dead_bus"),
                 "--out", str(files / "m.json"), "--outage", f"{OUTAGE[0]}:{OUTAGE[1]}"])
    printed = capsys.readouterr().out
    assert code == 0 and "by status:" in printed
    doc = json.loads((files / "m.json").read_text())
    inside = (traj.t >= good.truth.t[0]) & (traj.t <= good.truth.t[-1])
    assert doc["overall"]["fallback_rows"] == int(np.sum(status[inside] != STATUS_OK))
    assert set(doc["by_status"]) == set(status[inside])
    window = (traj.t >= OUTAGE[0]) & (traj.t <= OUTAGE[0] + OUTAGE[1])
    assert doc["outages"][0]["rows_by_status"] == {
        s: int(np.sum(status[window] == s)) for s in set(status[window])}
    from swarmnav.plots.trajectory import errors_figure, track_figure
    for fig, rows in ((track_figure(traj, good.truth, [OUTAGE]), status),
                      (errors_figure(traj, good.truth, [OUTAGE]), status[inside])):
        labels = [t.get_text() for ax in fig.axes if ax.get_legend() is not None
                  for t in ax.get_legend().get_texts()]
        for s in set(rows) - {STATUS_OK}:
            assert f"fell back: {s} ({int(np.sum(rows == s))} rows)" in labels


def _stages(good, broken_first):
    """Chains over the real EKF+RTS estimates of the good drive; the first stage broken as
    ``broken_first`` says (an injection at the Estimate level)."""
    rec = reconstruct(good, good.swarm_truth, "ekf", [OUTAGE])
    fixes = good.gps.slice(rec.gps_keep)
    used = gps_used_nodes(rec.bundle.t_nodes, fixes.t)
    first = copy.deepcopy(rec.smoothed)
    broken_first(first)
    stages = [Stage("smoother", lambda: (to_trajectory(first, used), first.converged)),
              Stage("rts", lambda: (to_trajectory(rec.smoothed, used), rec.smoothed.converged))]
    return stages, gnss_spline(fixes, rec.bundle.t_nodes), fixes.t, used


def test_compose_takes_nothing_from_a_stage_that_did_not_converge(good):
    def not_converged(est):                          # injected: the status of a failed solve
        est.status[:] = "not converged: injected"
    stages, gnss, t_fix, used = _stages(good, not_converged)
    traj, info = compose(stages, gnss, good.antenna_b, t_fix, used)
    assert set(traj.status) == {"rts"}
    assert info["smoother"]["not_converged"] == len(traj.t)


def test_a_nan_row_in_a_gap_gives_the_whole_gap_to_the_next_stage(good):
    def nan_rows(est):                               # injected: one NaN node in the gap, one out
        est.x[np.searchsorted(est.t, OUTAGE[0] + 0.5)] = np.nan
        est.x[np.searchsorted(est.t, 3.5)] = np.nan
    stages, gnss, t_fix, used = _stages(good, nan_rows)
    traj, info = compose(stages, gnss, good.antenna_b, t_fix, used)
    seg = gap_segments(traj.t, t_fix)
    gap = seg == seg[np.searchsorted(traj.t, OUTAGE[0] + 0.5)]
    assert set(traj.status[gap]) == {"rts"}
    outside = ~gap & (traj.status != STATUS_OK)
    assert np.flatnonzero(outside).tolist() == [np.searchsorted(traj.t, 3.5)]
    assert info["smoother"]["non_finite"] == 2
    assert np.all(np.isfinite(traj.p_n))


def test_a_position_far_from_gnss_is_inconsistent(good):
    def moved(est):                                  # injected: the gap moved 50 m east
        rows = (est.t > OUTAGE[0]) & (est.t < OUTAGE[0] + OUTAGE[1])
        est.x[rows, est.state_names.index("e")] += MOVED_M
    stages, gnss, t_fix, used = _stages(good, moved)
    traj, info = compose(stages, gnss, good.antenna_b, t_fix, used)
    moved_rows = (traj.t > OUTAGE[0]) & (traj.t < OUTAGE[0] + OUTAGE[1])
    seg = gap_segments(traj.t, t_fix)
    gap = seg == seg[np.flatnonzero(moved_rows)[0]]      # the moved rows and the gap's edges
    assert set(traj.status[gap]) == {"rts"} and set(traj.status[~gap]) == {STATUS_OK}
    assert info["smoother"]["inconsistent"] == int(moved_rows.sum())


def test_trajectory_writer_refuses_nan_and_the_reader_takes_old_nan_sigmas(tmp_path, good):
    rec = reconstruct(good, good.swarm_truth, "ekf", [OUTAGE])
    traj = copy.deepcopy(rec.output)
    traj.sigma_p[3, 1] = np.nan
    from swarmnav.io import write_trajectory
    with pytest.raises(ValueError, match="sigma_n_m"):
        write_trajectory(traj, tmp_path / "t.csv", good.origin_deg)
    assert not (tmp_path / "t.csv").exists()
    cols = {c: np.zeros(len(traj.t)) for c in names.TRAJECTORY_COLUMNS if c != "status"}
    cols["t_s"] = traj.t
    cols["sigma_e_m"][:] = np.nan                  # as an earlier version wrote it
    write_table(tmp_path / "old.csv", names.TRAJECTORY_COLUMNS, {**cols, "status": cols["t_s"]},
                formats(names.TRAJECTORY_COLUMNS), text={"status": ["ok"] * len(traj.t)})
    assert np.all(np.isnan(read_trajectory(tmp_path / "old.csv").sigma_p[:, 0]))


def test_the_gnss_spline_is_scipys_cubic_smoothing_spline():
    rng = np.random.default_rng(7)
    t = np.unique(np.round(rng.uniform(0, 30, 200), 3))
    t = t[(t < 10) | (t > 18)]
    p = np.column_stack([20 * np.sin(t / 3), 5 * t + np.cos(t), 0.1 * t]) \
        + rng.normal(0, 0.5, (t.size, 3))
    sig = np.full(t.size, 0.5)
    q = 2.0
    tq = np.linspace(t[0], t[-1], 777)
    track = gnss_spline(GpsFixes(t, p, sig, sig), tq, q)
    for axis in range(3):
        ref = make_smoothing_spline(t, p[:, axis], w=1 / sig ** 2, lam=1 / q)
        np.testing.assert_allclose(track.p[:, axis], ref(tq), rtol=0, atol=SPLINE_ATOL_M)


def _rms(z):
    return float(np.sqrt(np.mean(np.concatenate(z) ** 2)))


@pytest.mark.skipif(not SEGMENT.is_dir(), reason=f"the comma2k19 segment is not at {SEGMENT}")
def test_gnss_spline_sigmas_cover_the_real_segment():
    """Hidden windows of 10-30 s: normalised horizontal errors against the held-back fixes
    (their own sigma added) and against the poses (O_B, the antenna offset is 0). The poses
    are compared on the fixes' clock, at the lag of the fixes' stamps behind them that the
    importer reports: the fixes' sigmas, measured against the poses about their mean offset,
    carry their scatter, not that 83-ms lag (1.5 m along the track)."""
    from swarmnav.importers.comma2k19 import import_segment
    result = import_segment(SEGMENT)
    drive, lag = result.drive, result.report["fix_boot_lag_s"]
    g, ref = drive.gps, drive.reference
    for length in WINDOW_LENGTHS_S:
        z_fix, z_ref = [], []
        for s in np.arange(g.t[0] + 3.0, g.t[-1] - length - 3.0, WINDOW_STEP_S):
            hidden = (g.t >= s) & (g.t < s + length)
            kept = g.slice(~hidden)
            track = gnss_spline(kept, g.t[hidden], GNSS_Q)
            sig = np.sqrt(track.sigma_p[:, :2] ** 2 + g.sigma_h[hidden, None] ** 2)
            z_fix.append(((g.p_n[hidden, :2] - track.p[:, :2]) / sig).ravel())
            m = (ref.t >= s) & (ref.t < s + length)
            o_b = gnss_trajectory(gnss_spline(kept, ref.t[m] + lag, GNSS_Q), drive.antenna_b)
            z_ref.append(((ref.p_n[m, :2] - o_b.p_n[:, :2]) / o_b.sigma_p[:, :2]).ravel())
        for z in (z_fix, z_ref):
            assert COVER_RMS_MIN <= _rms(z) <= COVER_RMS_MAX, (length, _rms(z))


def test_gnss_spline_sigmas_cover_a_simulated_drive():
    """A mountain road (more motion than the highway the default was set on): the intensity
    calibrated from the drive's own fixes, as the reconstruction does, covers the truth."""
    from models.sim import SimConfig, simulate
    drive = simulate(SimConfig(scenario="mountain", duration_s=150.0, n_sensors=2, seed=3))
    g, truth = drive.gps, drive.truth
    antenna = truth.p_n + np.einsum("nij,j->ni", frames.mat_nb_np(*truth.euler.T),
                                    drive.antenna_b)
    for length in WINDOW_LENGTHS_S:
        z = []
        for s in np.arange(5.0, g.t[-1] - length - 5.0, SIM_WINDOW_STEP_S):
            kept = g.slice(~((g.t >= s) & (g.t < s + length)))
            q, _ = calibrate_q(kept, length)
            m = (truth.t >= s) & (truth.t < s + length)
            track = gnss_spline(kept, truth.t[m], q)
            z.append(((antenna[m, :2] - track.p[:, :2]) / track.sigma_p[:, :2]).ravel())
        assert SIM_COVER_BAND[0] <= _rms(z) <= SIM_COVER_BAND[1], (length, _rms(z))
