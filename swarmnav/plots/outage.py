"""The seed's Fig. 4: planimetric error against time through a GPS outage, filtered against
smoothed, the outage shaded."""
from __future__ import annotations

from matplotlib.figure import Figure

from swarmnav.plots import style

LINES = {"mhe": ("MHE (filtered)", "-", style.COLORS["estimate"]),
         "smoother": ("smoother", "-", style.COLORS["reference"]),
         "ekf": ("EKF (filtered)", "--", style.COLORS["sensor"]),
         "ekf_rts": ("EKF + RTS", "--", style.COLORS["gps"])}


def outage_figure(series: dict, outage: tuple[float, float], title: str | None = None) -> Figure:
    """Planimetric error (m, log scale) against time (s) for each output in ``series``.

    Parameters
    ----------
    series : dict
        ``{variant: {"t": (N,) s, "planimetric_m": (N,) m}}``.
    outage : (start_s, length_s)
    """
    fig, ax = style.new_figure(style.FIGSIZE_WIDE)
    start, length = outage
    style.shade_windows(ax, [(start, start + length)])
    for variant, s in series.items():
        label, dash, color = LINES.get(variant, (variant, "-", None))
        ax.plot(s["t"], s["planimetric_m"], dash, color=color, linewidth=1.0, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("planimetric error [m]")
    ax.set_title(title or "Planimetric error through the GPS outage")
    ax.legend(loc="upper left", fontsize=8)
    return fig
