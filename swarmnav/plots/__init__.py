"""Figures of drives, calibrations and trajectories, as PNG files.

Every module here draws on :class:`matplotlib.figure.Figure` objects (no pyplot state) with the
Agg backend, so plotting works on a machine without a display. :mod:`swarmnav.plots.style`
holds what all figures share (colours, sizes, saving); :mod:`swarmnav.plots.drive` draws a
drive (planimetry, altimetry, speed, sensor placement).
"""
import matplotlib

matplotlib.use("Agg")
