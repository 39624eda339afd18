"""Wall reflections for constant-velocity predictions (method of images; deviation T17).

Predictions in this project are constant velocity from the latest report (no future
knowledge). Inside a walled room that prediction is wrong in one certain way: an obstacle
heading for a wall cannot pass through it, yet its straight-line prediction leaves the room
and the space it will sweep on its way back looks free. Where the workspace faces are
*physical walls that obstacles reflect off* (the simulator's ``Bouncing`` obstacles, people
and robots in a closed hall to a first approximation), an obstacle heading for face i is
given a twin: its centre mirrored in the face's plane, its normal velocity reversed. The
twin's own constant-velocity prediction is the obstacle after a specular bounce; before the
bounce the twin is outside the room and farther than the obstacle from every point inside
(reflection in the plane), so it never tightens what the obstacle itself already imposes.
The obstacle stays in the set too (its prediction past the wall is outside the room).

Only obstacles inside the box on that axis, moving toward the face, and close enough to meet
it within ``horizon_s`` get a twin (one per face they reach; corners are not reflected twice).
Where the workspace is only a geofence (obstacles cross it freely) this is wrong: keep it off
(``LookaheadParams.wall_images`` is False by default). Pure numpy, no clock.
"""

from __future__ import annotations

import math

import numpy as np

from stt_offboard.core.types import ObstacleSet, Workspace

__all__ = ["IMAGE_ID_STRIDE", "with_wall_images"]

# A twin's id: the obstacle's id + (2 i + 1 + [hi face]) · IMAGE_ID_STRIDE (face i's lo / hi
# plane), so twins never share an id with a reported obstacle (reported ids < the stride).
IMAGE_ID_STRIDE = 1 << 40
_MIN_SPEED_MPS = 1e-6  # slower than this toward a face: no twin


def with_wall_images(obstacles: ObstacleSet, workspace: Workspace, horizon_s: float) -> ObstacleSet:
    """``obstacles`` plus a mirrored twin of each obstacle that reaches a face of
    ``workspace`` within ``horizon_s`` (the same object when none does)."""
    if not (math.isfinite(horizon_s) and horizon_s >= 0.0):
        raise ValueError(f"with_wall_images horizon_s must be finite and >= 0, got {horizon_s!r}")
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
    # a NaN component compares False: no twin on that axis (the tube reports NaN rows itself)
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
