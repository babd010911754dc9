"""Figures of a calibration: estimates against the amount of data (the seed's Fig. 5),
validation residuals per sensor, and the placement with uncertainty ellipses."""
from __future__ import annotations

import dataclasses

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from calibration import CalibrationConfig, CalibrationResult, DataHistory, estimates_vs_data
from models.records import Drive, Swarm
from swarmnav.plots.style import COLORS, FIGSIZE_WIDE, new_figure, save

ELLIPSE_SIGMAS = 3.0          # ellipses drawn at 3 sigma
ELLIPSE_MAGNIFY = 20.0        # and magnified, so millimetres show on a metre-scale van


def history_figure(history: DataHistory, truth: Swarm | None = None) -> Figure:
    """Estimates minus truth (or minus the final estimate) against the data used, with +-1 sigma
    bands: one panel per parameter, every sensor overlaid."""
    fig = Figure(figsize=(11, 7), layout="constrained")
    panels = [("px", "position", 0, 1e3, "mm"), ("py", "position", 1, 1e3, "mm"),
              ("pz", "position", 2, 1e3, "mm"), ("axis angle 1", "axis_angle", 0, 1e3, "mrad"),
              ("bias", "bias", None, 1e3, "mm/s^2"), ("scale", "scale", None, 1e6, "ppm")]
    t = history.duration_s
    ref_label = "truth" if truth is not None else "final estimate"
    for k, (title, key, comp, mult, unit) in enumerate(panels):
        ax = fig.add_subplot(2, 3, k + 1)
        ax.grid(True, color="#dddddd", linewidth=0.6)
        value = getattr(history, key)
        sd = getattr(history, {"position": "position_std", "axis_angle": "axis_std",
                               "bias": "bias_std", "scale": "scale_std"}[key])
        if comp is not None:
            value, sd = value[..., comp], sd[..., comp]
        for j, sid in enumerate(history.ids):
            if truth is not None and key != "axis_angle":
                tr = truth.by_id(sid)
                ref = {"position": tr.position_m[comp] if comp is not None else 0.0,
                       "bias": tr.bias_ms2, "scale": tr.scale}[key]
            else:
                ref = value[-1, j] if key != "axis_angle" else 0.0
            err = (value[:, j] - ref) * mult
            line, = ax.plot(t, err, linewidth=0.9)
            ax.fill_between(t, err - sd[:, j] * mult, err + sd[:, j] * mult,
                            color=line.get_color(), alpha=0.12, linewidth=0)
        ax.axhline(0.0, color=COLORS["truth"], linewidth=0.8, linestyle="--")
        ax.set_title(f"{title} - {ref_label if key != 'axis_angle' else 'final axis'}")
        ax.set_xlabel("identification data used (s)")
        ax.set_ylabel(unit)
    fig.suptitle("Estimates against the amount of data (+-1 sigma bands)")
    return fig


def validation_figure(result: CalibrationResult) -> Figure:
    """Validation residual RMS per sensor beside the class noise; rejected sensors marked."""
    fig, ax = new_figure(FIGSIZE_WIDE)
    ids = result.ids
    x = np.arange(len(ids))
    val = [s.validation_rms_ms2 if (s.ok and s.validation_rms_ms2 is not None) else 0.0
           for s in result.sensors]
    res = [s.residual_rms_ms2 if (s.ok and s.residual_rms_ms2 is not None) else 0.0
           for s in result.sensors]
    ax.bar(x - 0.2, res, 0.4, color=COLORS["reference"], label="identification residual")
    ax.bar(x + 0.2, val, 0.4, color=COLORS["estimate"], label="validation residual")
    noise = [s.noise_std_ms2 for s in result.sensors if s.noise_std_ms2]
    if noise:
        ax.axhline(noise[0], color=COLORS["truth"], linestyle="--", label="sensor class noise")
    for i, s in enumerate(result.sensors):
        if not s.ok:
            ax.text(i, 0, "rejected", rotation=90, ha="center", va="bottom", fontsize=8)
    ax.set_xticks(x, ids, rotation=45)
    ax.set_yscale("symlog", linthresh=1e-4)
    ax.set_ylabel("RMS (m/s^2)")
    ax.set_title("Residuals per sensor")
    ax.legend(loc="upper left")
    return fig


def placement_figure(result: CalibrationResult, truth: Swarm | None = None) -> Figure:
    """Top (x-y) and side (x-z) views of the estimated positions with 3-sigma ellipses
    (magnified), axes as arrows, truth as crosses."""
    fig = Figure(figsize=FIGSIZE_WIDE, layout="constrained")
    for k, (a, b, name) in enumerate([(0, 1, "top view (x-y)"), (0, 2, "side view (x-z)")]):
        ax = fig.add_subplot(1, 2, k + 1)
        ax.grid(True, color="#dddddd", linewidth=0.6)
        for s in result.usable():
            p = s.position
            sd = s.std["position_m"] if s.std else np.zeros(3)
            ax.add_patch(Ellipse((p[a], p[b]), 2 * ELLIPSE_SIGMAS * ELLIPSE_MAGNIFY * sd[a],
                                 2 * ELLIPSE_SIGMAS * ELLIPSE_MAGNIFY * sd[b],
                                 facecolor=COLORS["estimate"], alpha=0.25,
                                 edgecolor=COLORS["estimate"]))
            ax.plot(p[a], p[b], "o", color=COLORS["estimate"], markersize=3)
            ax.annotate("", (p[a] + 0.25 * s.axis[a], p[b] + 0.25 * s.axis[b]), (p[a], p[b]),
                        arrowprops={"arrowstyle": "->", "color": COLORS["sensor"]})
            ax.annotate(s.id, (p[a], p[b]), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")
            if truth is not None and s.id in truth.ids:
                tp = truth.by_id(s.id).position_m
                ax.plot(tp[a], tp[b], "x", color=COLORS["truth"], markersize=5)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("xyz"[a] + " (m)")
        ax.set_ylabel("xyz"[b] + " (m)")
        ax.set_title(name)
    fig.suptitle(f"Placement: {ELLIPSE_SIGMAS:g}-sigma ellipses magnified "
                 f"{ELLIPSE_MAGNIFY:g}x, truth as crosses")
    return fig


def plot_calibration(drive: Drive, result: CalibrationResult, out_dir,
                     config: CalibrationConfig = CalibrationConfig()) -> list[Path]:
    """Draw the three figures into ``out_dir``; returns the PNG paths (the accelerometers')."""
    result = dataclasses.replace(result, sensors=result.of_kind("accel"))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    history = estimates_vs_data(drive, result, config)
    paths = [save(history_figure(history, drive.swarm_truth), out / "calibration_history.png"),
             save(validation_figure(result), out / "calibration_residuals.png"),
             save(placement_figure(result, drive.swarm_truth), out / "calibration_placement.png")]
    return paths


def comparison_figure(rows, names) -> Figure:
    """The ``--compare`` table as a figure: per sensor and parameter, each constraint set's
    sigma (log scale) beside its Cramer-Rao bound, and the validation residuals."""
    params = [r["parameter"] for r in rows if r["std"] is not None]
    kinds = list(dict.fromkeys(params))
    fig = Figure(figsize=(13, 7), layout="constrained")
    units = {r["parameter"]: r["unit"] for r in rows}
    mult = {"mm": 1e3, "mrad": 1e3, "mm/s^2": 1e3, "ppm": 1e6}
    sensors = list(dict.fromkeys(r["sensor"] for r in rows))
    palette = [COLORS[c] for c in ("body", "estimate", "reference", "gps", "outage", "sensor")]
    width = 0.8 / max(len(names), 1)
    x = np.arange(len(sensors))
    for k, kind in enumerate(kinds + ["validation_rms"]):
        ax = fig.add_subplot(2, 4, k + 1)
        ax.grid(True, color="#dddddd", linewidth=0.6, axis="y")
        sel = {r["sensor"]: r for r in rows if r["parameter"] == kind}
        m = mult[units[kind]]
        for j, name in enumerate(names):
            key = "estimate" if kind == "validation_rms" else "std"
            vals = [sel[s][key][j] for s in sensors]
            vals = np.array([np.nan if v is None else max(v * m, 1e-12) for v in vals])
            ax.bar(x + (j - (len(names) - 1) / 2) * width, vals, width,
                   color=palette[j % len(palette)], label=name)
            if kind != "validation_rms":
                crb = np.array([np.nan if sel[s]["crb"][j] is None else sel[s]["crb"][j] * m
                                for s in sensors])
                ax.plot(x + (j - (len(names) - 1) / 2) * width, crb, "k_", markersize=8,
                        label="CRB" if j == 0 else None)
        if kind != "validation_rms":
            ax.set_yscale("log")
        ax.set_xticks(x, sensors, rotation=90, fontsize=7)
        ax.set_title(f"{'sigma of ' if kind != 'validation_rms' else ''}{kind} "
                     f"[{units[kind]}]", fontsize=9)
        if k == 0:
            ax.legend(fontsize=7)
    return fig
