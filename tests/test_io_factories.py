"""Synthetic records for the file-format tests (built with numpy, explicit seeds).

The accelerometer readings are gravity projected on random axes plus vehicle-like noise, in
m/s^2, so they pass the g-units rule exactly as a real swarm does.
"""
from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from models.records import Drive, GpsFixes, NavTrack, SensorCalibration, Swarm, Trajectory

ORIGIN_DEG = (45.4064, 11.8768, 12.0)
GRAVITY_MS2 = 9.80665


def random_axes(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) unit vectors uniform on the sphere."""
    axes = rng.normal(size=(n, 3))
    return axes / np.linalg.norm(axes, axis=1, keepdims=True)


def make_swarm(rng: np.random.Generator, n: int = 12, uncertain: bool = True) -> Swarm:
    """A swarm in a van-sized box; with ``uncertain`` the std/crb fields and one rejection."""
    axes = random_axes(rng, n)
    sensors = []
    for i in range(n):
        s = SensorCalibration(id=f"a{i:02d}", position_m=rng.uniform([-0.5, -0.9, 0.2],
                                                                     [3.0, 0.9, 1.8]),
                              axis=axes[i], bias_ms2=float(rng.normal(0, 0.05)),
                              scale=float(1 + rng.normal(0, 0.01)))
        if uncertain:
            s.std = {"position_m": rng.uniform(1e-3, 5e-3, 3), "axis_rad": rng.uniform(1e-5, 1e-4, 2),
                     "bias_ms2": float(rng.uniform(1e-5, 1e-4)), "scale": float(rng.uniform(1e-5, 1e-4))}
            s.crb = {k: v * 0.8 for k, v in s.std.items()}
            s.validation_rms_ms2 = float(rng.uniform(1e-3, 3e-3))
        sensors.append(s)
    if uncertain:
        sensors[-1].status, sensors[-1].reason = "rejected", "validation residual 12 sigma"
    return Swarm(sensors)


def make_navtrack(rng: np.random.Generator, t: np.ndarray) -> NavTrack:
    """A wandering track: kilometre-scale positions, angles over the full yaw range."""
    n = len(t)
    p = np.cumsum(rng.normal(0, 1.0, (n, 3)), axis=0) + rng.uniform(-2000, 2000, 3)
    euler = np.column_stack([rng.uniform(-np.pi, np.pi, n), rng.uniform(-0.1, 0.1, n),
                             rng.uniform(-0.1, 0.1, n)])
    return NavTrack(t=t.copy(), p_n=p, euler=euler, v_n=rng.normal(0, 10, (n, 3)),
                    omega_b=rng.normal(0, 0.2, (n, 3)),
                    f_b=rng.normal(0, 1, (n, 3)) + [0, 0, GRAVITY_MS2])


def make_gps(rng: np.random.Generator, t: np.ndarray, velocity: bool = False) -> GpsFixes:
    n = len(t)
    return GpsFixes(t=t.copy(), p_n=rng.uniform(-3000, 3000, (n, 3)) * [1, 1, 0.02],
                    sigma_h=rng.uniform(0.01, 3, n), sigma_v=rng.uniform(0.02, 5, n),
                    v_n=rng.normal(0, 10, (n, 3)) if velocity else None)


def make_accel(rng: np.random.Generator, n: int, axes: np.ndarray) -> np.ndarray:
    """(n, S) m/s^2: gravity along each axis (a vehicle tilting a little) plus dynamics."""
    tilt = rng.normal(0, 0.03, (n, 2))
    g_dir = np.column_stack([tilt, np.ones(n)])
    g_dir /= np.linalg.norm(g_dir, axis=1, keepdims=True)
    return GRAVITY_MS2 * g_dir @ axes.T + rng.normal(0, 0.5, (n, len(axes)))


def make_drive(seed: int = 0, sensors: int = 12, duration_s: float = 20.0, rate_hz: float = 100.0,
               outage=(8.0, 12.0), full: bool = True) -> Drive:
    """A drive with every part (``full``) or only the accelerometers and GPS."""
    rng = np.random.default_rng(seed)
    swarm = make_swarm(rng, sensors)
    t = np.arange(int(duration_s * rate_hz)) / rate_hz + 100.0
    tg = np.round(np.arange(t[0], t[-1], 0.1), 6)
    tg = tg[(tg < t[0] + outage[0]) | (tg > t[0] + outage[1])] if outage else tg
    drive = Drive(origin_deg=ORIGIN_DEG, sensor_ids=swarm.ids, accel_t=t,
                  accel=make_accel(rng, len(t), swarm.axes()), accel_rate_hz=rate_hz,
                  antenna_b=np.array([0.3, 0.0, 1.9]), epoch_gpst="2025-07-08T19:34:21.854",
                  noise_density_ms2_rthz=2.45e-4, range_ms2=19.6, bias_walk_ms2_rts=2e-5,
                  gps=make_gps(rng, tg, velocity=full))
    if full:
        drive.reference = make_navtrack(rng, t[::2])
        drive.truth = make_navtrack(rng, t)
        drive.swarm_truth = make_swarm(rng, sensors, uncertain=False)
        for s, sid in zip(drive.swarm_truth.sensors, swarm.ids):
            s.id = sid
    return drive


def make_trajectory(rng: np.random.Generator, n: int = 500) -> Trajectory:
    t = np.arange(n) * 0.1
    status = np.array(["ok"] * n, dtype=object)
    status[n // 3:n // 2] = "window 3 solve failed, recovered, restarted"
    status[n // 2] = 'odd "quoted", text'
    sigma_p = rng.uniform(0.01, 2, (n, 3))
    return Trajectory(t=t, p_n=rng.uniform(-5000, 5000, (n, 3)) * [1, 1, 0.05],
                      euler=np.column_stack([rng.uniform(-np.pi, np.pi, n),
                                             rng.uniform(-0.2, 0.2, (n, 2))]),
                      speed=rng.uniform(0, 30, n), omega_b=rng.normal(0, 0.1, (n, 3)),
                      sigma_p=sigma_p, sigma_euler=rng.uniform(1e-4, 1e-2, (n, 3)),
                      gps_used=rng.uniform(size=n) > 0.3, status=status)


CUT_FILES = ("accel.csv", "gps.csv", "gyro.csv", "odometry.csv")


def cut_drive(src, dst, t_from: float, length: float, gps_length: float | None = None) -> None:
    """A drive folder ``dst`` with the rows of each of :data:`CUT_FILES` that ``src`` has in
    ``[t_from, t_from + length]`` s (``gps.csv``'s in ``[t_from, t_from + gps_length]``), the
    headers and ``drive.json`` as they are."""
    src, dst = Path(src), Path(dst)
    dst.mkdir()
    shutil.copy(src / "drive.json", dst / "drive.json")
    for name in CUT_FILES:
        if not (src / name).exists():
            continue
        span = gps_length if name == "gps.csv" and gps_length is not None else length
        lines = (src / name).read_text().splitlines()
        head = [ln for ln in lines if ln.startswith("#") or ln.startswith("t_s")]
        rows = [ln for ln in lines[len(head):]
                if t_from - 1e-9 <= float(ln.split(",")[0]) <= t_from + span + 1e-9]
        (dst / name).write_text("\n".join(head + rows) + "\n")


def program_error(proc, name: str, line: int | None = None, column: str | None = None) -> str:
    """The one-line message of an exported program (``mhe_run``) that refused bad input (exit
    2), after checking that it names the file ``name``, its ``line`` and ``column`` (where
    given)."""
    assert proc.returncode == 2, proc.stderr
    msg = proc.stderr.strip()
    assert "\n" not in msg and msg.startswith("mhe_run: error: ") and name in msg, msg
    if line is not None:
        assert f"{name}:{line}:" in msg, msg
    if column is not None:
        assert f"column '{column}'" in msg, msg
    return msg


def test_factory_accel_is_gravity_scale():
    """The factory's readings are m/s^2: the most vertical axis sees most of gravity."""
    drive = make_drive(seed=3)
    assert np.median(np.abs(drive.accel), axis=0).max() > 0.5 * GRAVITY_MS2
