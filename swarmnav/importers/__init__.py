"""Importers of real recordings into the files of ../shared/FORMATS.md.

=====================================  ======================================================
:func:`rtklib.read_rtklib_pos`         RTKLIB ``.pos`` solutions -> :class:`GnssSolutions`
:func:`nmea.read_nmea`                 NMEA 0183 GGA/RMC -> :class:`GnssSolutions`
:func:`solutions.to_gps_fixes`         :class:`GnssSolutions` -> ``GpsFixes`` in a drive's ENU
:func:`comma2k19.import_segment`       a comma2k19 segment -> a whole ``Drive``
:mod:`gnss_time`                       GPS time as integer nanoseconds, leap seconds, ISO GPST
=====================================  ======================================================

Every parser raises :class:`swarmnav.errors.InputError` naming the file, line and field of the
first thing it cannot read.
"""
from swarmnav.importers.solutions import GnssSolutions, to_gps_fixes

__all__ = ["GnssSolutions", "to_gps_fixes"]
