"""Where the sensors are: random positions inside the van body and random axes, or a nominal
placement from a :class:`~models.records.Swarm`.

The van body is a box in body FLU axes from ``O_B`` (the rear-axle centre): 1.0 m behind the
rear axle to 3.4 m ahead of it, 0.9 m either side, 0.1 to 1.9 m above the axle
(:data:`VAN_BOX`). Axes are uniform on the unit sphere.
"""
from __future__ import annotations

import numpy as np

from models.records import Swarm

VAN_BOX = ((-1.0, 3.4), (-0.9, 0.9), (0.1, 1.9))     # m, (x, y, z) ranges in body FLU


def sensor_ids(n: int) -> list[str]:
    """``['a00', 'a01', ...]``."""
    return [f"a{i:02d}" for i in range(n)]


def random_placement(n: int, rng: np.random.Generator, box=VAN_BOX):
    """``n`` positions (n, 3) m uniform in ``box`` and unit axes (n, 3) uniform on the sphere."""
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"the number of sensors must be a positive integer, got {n!r}")
    lo = np.array([b[0] for b in box])
    hi = np.array([b[1] for b in box])
    positions = lo + (hi - lo) * rng.uniform(size=(n, 3))
    axes = rng.normal(size=(n, 3))
    return positions, axes / np.linalg.norm(axes, axis=1, keepdims=True)


def nominal_placement(swarm: Swarm):
    """Ids, positions (S, 3) m and unit axes (S, 3) of a nominal placement."""
    if not swarm.sensors:
        raise ValueError("the placement swarm has no sensors")
    axes = swarm.axes()
    norms = np.linalg.norm(axes, axis=1)
    if np.any(norms < 1e-9):
        raise ValueError("a placement sensor has a zero axis")
    return list(swarm.ids), swarm.positions(), axes / norms[:, None]
