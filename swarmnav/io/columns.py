"""Number formats of the written columns, chosen so a write/read round trip is lossless enough.

========================  =========  ==============================================
columns                   format     round-trip error
========================  =========  ==============================================
``t_s``                   ``%.6f``   1 us
``lat_deg``, ``lon_deg``  ``%.10f``  5e-11 deg = 6 um on the ground
``alt_m``, ``e/n/u_m``    ``%.5f``   5 um
everything else           ``%.10g``  5e-10 relative (5e-9 m/s^2 on gravity)
========================  =========  ==============================================
"""
from __future__ import annotations

TIME_FMT = "%.6f"
LATLON_FMT = "%.10f"
METRE_FMT = "%.5f"
VALUE_FMT = "%.10g"

_SPECIAL = {"t_s": TIME_FMT, "lat_deg": LATLON_FMT, "lon_deg": LATLON_FMT, "alt_m": METRE_FMT,
            "e_m": METRE_FMT, "n_m": METRE_FMT, "u_m": METRE_FMT, "gps_used": "%d"}


def formats(columns) -> list[str]:
    """The ``%``-format of each column name."""
    return [_SPECIAL.get(c, VALUE_FMT) for c in columns]
