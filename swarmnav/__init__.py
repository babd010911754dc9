"""swarmnav: GPS + a swarm of low-cost accelerometers (no gyroscope) for high-accuracy
land-vehicle trajectories.

This package is the front door: the command line (:mod:`swarmnav.cli`), the file formats of
../shared/FORMATS.md (:mod:`swarmnav.io`), importers of real recordings, plots, reports and
Monte Carlo runs. The physics is in :mod:`models`, the estimators in :mod:`calibration` and
:mod:`mhe`.
"""
from swarmnav._version import __version__

__all__ = ["__version__"]
