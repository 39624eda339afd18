"""Independent numpy oracle of core/wall_images.py (deviation T17): the rule of its module
docstring written with array operations, for tests/core/test_wall_images.py to check the
kernel (compiled, and its source uncompiled) against, array by array, to the bit.

Formerly the module's own numpy path (``kernel="numpy"``); kept here on purpose, as the tube's
and the funnel's oracles are (tests/core/_tube_reference.py, _funnel_reference.py).
"""

from __future__ import annotations

import numpy as np

from stt_offboard.core.types import ObstacleSet, Workspace
from stt_offboard.core.wall_images import IMAGE_ID_STRIDE

_MIN_SPEED_MPS = 1e-6  # slower than this toward a face: no twin (as the module)


def with_wall_images_reference(obstacles: ObstacleSet, workspace: Workspace,
                               horizon_s: float) -> ObstacleSet:
    """``obstacles`` plus a mirrored twin of each obstacle inside the box on an axis, moving
    toward that axis' face and meeting it within ``horizon_s`` (the same object when none)."""
    if obstacles.count == 0:
        return obstacles
    bad_ids = (obstacles.ids < 0) | (obstacles.ids >= IMAGE_ID_STRIDE)
    if bad_ids.any():
        raise ValueError(f"with_wall_images: obstacle ids must be in [0, 2**40), got "
                         f"{obstacles.ids[bad_ids]}")
    c, v = obstacles.centres_m, obstacles.velocities_mps
    lo = np.asarray(workspace.lo_m, dtype=np.float64)
    hi = np.asarray(workspace.hi_m, dtype=np.float64)
    gap_hi = hi - c  # (m, n) distance of each centre to each hi / lo face, > 0 inside
    gap_lo = c - lo
    # a NaN component compares False: no twin on that axis
    to_hi = (v > _MIN_SPEED_MPS) & (gap_hi >= 0.0) & (gap_hi < v * horizon_s)
    to_lo = (v < -_MIN_SPEED_MPS) & (gap_lo >= 0.0) & (gap_lo < -v * horizon_s)
    reach = to_hi | to_lo
    if not reach.any():
        return obstacles
    rows, axes = np.nonzero(reach)
    upper = to_hi[rows, axes]
    plane = np.where(upper, hi[axes], lo[axes])
    k = np.arange(rows.size)
    tc = c[rows].copy()
    tv = v[rows].copy()
    tc[k, axes] = 2.0 * plane - c[rows, axes]
    tv[k, axes] = -v[rows, axes]
    ids = obstacles.ids[rows] + (2 * axes + 1 + upper) * IMAGE_ID_STRIDE
    return ObstacleSet(
        t_s=obstacles.t_s,
        ids=np.concatenate((obstacles.ids, ids.astype(np.int64))),
        centres_m=np.concatenate((c, tc)),
        velocities_mps=np.concatenate((v, tv)),
        radii_m=np.concatenate((obstacles.radii_m, obstacles.radii_m[rows])),
        radius_rates_mps=np.concatenate((obstacles.radius_rates_mps,
                                         obstacles.radius_rates_mps[rows])),
    )
