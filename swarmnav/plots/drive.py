"""Figures of one drive: planimetry, altimetry, speed, and the sensors' placement in the van.

``planimetry`` and ``altimetry`` follow the seed's Figs. 2 and 3 (the route seen from above,
and its height against the distance travelled). The *track* drawn is the truth of a simulated
drive and/or the reference of a real one; GPS fixes are the antenna's, so in altimetry they sit
above ``O_B`` by the antenna's height. GPS outages are the gaps between fixes that
:func:`swarmnav.io.summarize_drive` reports (longer than 2.5 fix periods).
"""
from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from models.records import Drive, NavTrack, Swarm
from models.sim.placement import VAN_BOX
from models.sim.suspension import VanParameters
from swarmnav.io import summarize_drive
from swarmnav.plots import style

log = logging.getLogger(__name__)

FILES = {"planimetry": "planimetry.png", "altimetry": "altimetry.png", "speed": "speed.png",
         "placement": "sensor_placement.png"}
ARROW_M = 0.45            # length of a sensor's axis arrow in the placement view
BODY_AXIS_M = 1.0         # length of the body axes drawn at O_B
# truth drawn thin on top of a wider reference line, so both stay visible where they coincide
LINE = {"truth": dict(lw=1.0, zorder=4), "reference": dict(lw=2.4, zorder=3)}
SPEED_BASELINE_S = 1.0    # GPS speed from positions differenced over about this long


def tracks(drive: Drive) -> list[tuple[str, NavTrack]]:
    """The navigation tracks a drive has, as ``(role, track)``: truth first, then reference."""
    return [(name, tr) for name, tr in (("truth", drive.truth), ("reference", drive.reference))
            if tr is not None and len(tr)]


def outages(drive: Drive) -> list[tuple[float, float]]:
    """GPS outage windows ``(start_s, end_s)`` of the drive (empty without GPS)."""
    gps = summarize_drive(drive)["gps"]
    return [] if gps is None else [(o["start_s"], o["end_s"]) for o in gps["outages"]]


def arclength(p_n) -> np.ndarray:
    """Horizontal distance travelled (N,) m along points (N, 3) m."""
    p = np.asarray(p_n, float)
    return np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1])))])


def _in_windows(t, windows):
    mask = np.zeros(len(t), bool)
    for a, b in windows:
        mask |= (t >= a) & (t <= b)
    return mask


def _masked_runs(mask):
    """(start, stop) index pairs of the runs of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    return list(zip(edges[::2], edges[1::2]))


def planimetry_figure(drive: Drive, title: str | None = None):
    """East/north of the tracks and the GPS fixes, outages highlighted. Returns a Figure."""
    fig, ax = style.new_figure()
    trs = tracks(drive)
    windows = outages(drive)
    pts = [tr.p_n for _, tr in trs] + ([drive.gps.p_n] if drive.gps is not None else [])
    allp = np.concatenate(pts) if pts else np.zeros((1, 3))
    extent = float(np.max(np.ptp(allp[:, :2], axis=0)))
    k, unit = style.metres_or_km(extent)
    for name, tr in trs:
        ax.plot(tr.p_n[:, 0] * k, tr.p_n[:, 1] * k, color=style.COLORS[name], label=name,
                **LINE[name])
    if drive.gps is not None and len(drive.gps):
        g = drive.gps.p_n
        ax.plot(g[:, 0] * k, g[:, 1] * k, ".", color=style.COLORS["gps"], ms=3.0,
                label=f"GPS fixes ({len(g)})", zorder=2)
    labelled = False
    for a, b in windows:
        if trs:
            tr = trs[0][1]
            run = (tr.t >= a) & (tr.t <= b)
            if run.any():
                ax.plot(tr.p_n[run, 0] * k, tr.p_n[run, 1] * k, color=style.COLORS["outage"],
                        lw=5, alpha=0.6, solid_capstyle="round", zorder=1,
                        label=None if labelled else "GPS outage")
                labelled = True
        elif drive.gps is not None:
            i = np.searchsorted(drive.gps.t, a)
            seg = drive.gps.p_n[max(i - 1, 0):i + 1]
            ax.plot(seg[:, 0] * k, seg[:, 1] * k, "--", color=style.COLORS["outage"], lw=2,
                    label=None if labelled else "GPS outage")
            labelled = True
    start = trs[0][1].p_n[0] if trs else allp[0]
    end = trs[0][1].p_n[-1] if trs else allp[-1]
    ax.plot(start[0] * k, start[1] * k, "^", color="#444444", ms=8, label="start", zorder=5)
    ax.plot(end[0] * k, end[1] * k, "s", color="#444444", ms=7, label="end", zorder=5)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"east [{unit}]")
    ax.set_ylabel(f"north [{unit}]")
    ax.set_title(title or "Planimetry (ENU about the drive's origin)")
    ax.legend(loc="best", fontsize=8, framealpha=0.9)
    return fig


def altimetry_figure(drive: Drive, title: str | None = None):
    """Height (ENU up) against the distance travelled; outages shaded. Returns a Figure."""
    fig, ax = style.new_figure(style.FIGSIZE_WIDE)
    trs = tracks(drive)
    windows = outages(drive)
    if trs:
        base_t, base_s = trs[0][1].t, arclength(trs[0][1].p_n)
    elif drive.gps is not None:
        base_t, base_s = drive.gps.t, arclength(drive.gps.p_n)
    else:
        base_t, base_s = np.array([0.0]), np.array([0.0])
    k, unit = style.metres_or_km(float(base_s[-1]))

    def dist(t):
        return np.interp(t, base_t, base_s) * k

    for name, tr in trs:
        ax.plot(dist(tr.t), tr.p_n[:, 2], color=style.COLORS[name], label=name, **LINE[name])
    if drive.gps is not None and len(drive.gps):
        ax.plot(dist(drive.gps.t), drive.gps.p_n[:, 2], ".", color=style.COLORS["gps"], ms=3.0,
                label="GPS fixes (antenna)", zorder=2)
    style.shade_windows(ax, [(dist(a), dist(b)) for a, b in windows])
    ax.set_xlabel(f"distance travelled [{unit}]")
    ax.set_ylabel("height, ENU up [m]")
    ax.set_title(title or "Altimetry")
    ax.legend(loc="best", fontsize=8, framealpha=0.9)
    return fig


def _gps_speed(gps):
    """Speed (m/s) at the fixes: the velocity columns if present, else the positions
    differenced over about :data:`SPEED_BASELINE_S` (NaN across outages)."""
    if gps.v_n is not None:
        return gps.t, np.linalg.norm(gps.v_n[:, :2], axis=1), "GPS velocity"
    period = float(np.median(np.diff(gps.t))) if len(gps) > 1 else 1.0
    lag = max(1, int(round(SPEED_BASELINE_S / period)))
    if len(gps) <= lag:
        return gps.t[:0], gps.t[:0], None
    dt = gps.t[lag:] - gps.t[:-lag]
    step = np.hypot(*(gps.p_n[lag:, :2] - gps.p_n[:-lag, :2]).T) / dt
    step[dt > (lag + 1.5) * period] = np.nan
    label = f"GPS fixes, differenced over {lag * period:.3g} s"
    return 0.5 * (gps.t[lag:] + gps.t[:-lag]), step, label


def speed_figure(drive: Drive, title: str | None = None):
    """Horizontal speed against time; outages shaded. Returns a Figure."""
    fig, ax = style.new_figure(style.FIGSIZE_WIDE)
    for name, tr in tracks(drive):
        ax.plot(tr.t, np.linalg.norm(tr.v_n[:, :2], axis=1), color=style.COLORS[name],
                label=name, **LINE[name])
    if drive.gps is not None and len(drive.gps):
        t, v, label = _gps_speed(drive.gps)
        if label:
            ax.plot(t, v, ".", color=style.COLORS["gps"], ms=2.5, label=label, zorder=2)
    style.shade_windows(ax, outages(drive))
    ax.set_xlabel("time [s]")
    ax.set_ylabel("horizontal speed [m/s]")
    ax.secondary_yaxis("right", functions=(lambda v: v * 3.6, lambda v: v / 3.6)).set_ylabel(
        "[km/h]")
    ax.set_title(title or "Speed")
    ax.legend(loc="best", fontsize=8, framealpha=0.9)
    return fig


def _van_outline(van: VanParameters):
    """Line segments (K, 2, 3) m of a panel-van body in body FLU from the rear-axle centre:
    a side profile (cargo box, windscreen, bonnet) extruded across the width, and the wheels."""
    half_w = max(abs(VAN_BOX[1][0]), abs(VAN_BOX[1][1])) + 0.1
    rear, roof = VAN_BOX[0][0] - 0.1, VAN_BOX[2][1] + 0.2
    floor = -0.05
    front_axle = van.wheelbase_m
    profile = np.array([[rear, floor], [rear, roof], [front_axle - 0.3, roof],
                        [front_axle + 0.5, 1.1], [front_axle + 1.0, 0.85],
                        [front_axle + 1.0, floor], [rear, floor]])
    segs = []
    for y in (-half_w, half_w):
        for a, b in zip(profile[:-1], profile[1:]):
            segs.append([[a[0], y, a[1]], [b[0], y, b[1]]])
    for x, z in profile[:-1]:
        segs.append([[x, -half_w, z], [x, half_w, z]])
    ang = np.linspace(0, 2 * np.pi, 25)
    r = van.axle_height_m
    for x0 in (0.0, front_axle):
        for y0 in (-van.track_m / 2, van.track_m / 2):
            ring = np.stack([x0 + r * np.cos(ang), np.full_like(ang, y0), r * np.sin(ang)], -1)
            segs += [[a, b] for a, b in zip(ring[:-1], ring[1:])]
    return np.array(segs)


def placement_figure(swarm: Swarm, title: str | None = None, van: VanParameters | None = None):
    """3-D view of the sensors (points) and their sensing axes (arrows) in the van body, body
    FLU axes from the rear-axle centre. Returns a Figure."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    van = van or VanParameters()
    fig, ax = style.new_figure((8.0, 6.0), projection="3d")
    ax.add_collection3d(Line3DCollection(_van_outline(van), colors=style.COLORS["body"],
                                         linewidths=0.8, alpha=0.7))
    p, b = swarm.positions(), swarm.axes()
    ok = np.array([s.status == "ok" for s in swarm.sensors])
    ax.scatter(p[ok, 0], p[ok, 1], p[ok, 2], color=style.COLORS["sensor"], s=30,
               depthshade=False, label=f"sensor ({ok.sum()})", edgecolor="k", linewidth=0.4)
    if (~ok).any():
        ax.scatter(p[~ok, 0], p[~ok, 1], p[~ok, 2], color="red", marker="x", s=40,
                   label=f"rejected ({(~ok).sum()})")
    ax.quiver(p[:, 0], p[:, 1], p[:, 2], b[:, 0], b[:, 1], b[:, 2], length=ARROW_M,
              color=style.COLORS["estimate"], linewidth=1.0, arrow_length_ratio=0.25,
              label="sensing axis")
    if len(p) <= 16:
        for sid, q in zip(swarm.ids, p):
            ax.text(q[0], q[1], q[2] + 0.08, sid, fontsize=6, color="#333333")
    # body axes at O_B (the rear-axle centre)
    for k, name in enumerate(("x", "y", "z")):
        d = np.eye(3)[k] * BODY_AXIS_M
        ax.quiver(0, 0, 0, *d, color="#222222", linewidth=1.2, arrow_length_ratio=0.12)
        ax.text(*(d * 1.1), name, color="#222222", fontsize=9)
    ax.scatter([0], [0], [0], color="#222222", s=12, label="O_B (rear-axle centre)")
    lo = np.minimum(_van_outline(van).reshape(-1, 3).min(0), p.min(0) - ARROW_M)
    hi = np.maximum(_van_outline(van).reshape(-1, 3).max(0), p.max(0) + ARROW_M)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect(hi - lo)
    ax.view_init(elev=22, azim=-125)
    ax.set_xlabel("x forward [m]")
    ax.set_ylabel("y left [m]")
    ax.set_zlabel("z up [m]")
    ax.set_title(title or "Sensor placement (body FLU, origin at the rear-axle centre)")
    ax.legend(loc="upper left", fontsize=8)
    return fig


def plot_drive(drive: Drive, out_dir, swarm: Swarm | None = None, swarm_title: str | None = None,
               progress=None) -> list[Path]:
    """Write the drive's PNG figures into ``out_dir`` (created if missing).

    Parameters
    ----------
    drive : Drive
    out_dir : str or Path
    swarm : Swarm, optional
        Placement to draw; default the drive's ``swarm_truth``; no placement figure without one.
    swarm_title : str, optional
    progress : callable(done, total), optional

    Returns
    -------
    list of Path
        The files written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    swarm = swarm if swarm is not None else drive.swarm_truth
    jobs = [("planimetry", lambda: planimetry_figure(drive)),
            ("altimetry", lambda: altimetry_figure(drive)),
            ("speed", lambda: speed_figure(drive))]
    if swarm is not None and swarm.sensors:
        jobs.append(("placement", lambda: placement_figure(swarm, swarm_title)))
    written = []
    for k, (name, make) in enumerate(jobs):
        written.append(style.save(make(), out / FILES[name]))
        log.debug("wrote %s", written[-1])
        if progress is not None:
            progress(k + 1, len(jobs))
    return written
