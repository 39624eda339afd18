"""Independent numpy oracle of the workspace faces as virtual balls (deviation T13): the rule
of core/workspace.py's module docstring written on numpy arrays, for tests/core/
test_workspace.py to check the tube's kernel ``tube_obstacles._augment`` against, to the bit.

Formerly ``workspace.Walls.augment`` (the numpy twin of the kernel, called by nothing but its
tests); kept here on purpose, as the tube's and the funnel's oracles are
(tests/core/_tube_reference.py, _funnel_reference.py). It reads the parameters, not Walls or
the kernel's state vector, so a wrong entry of either shows up as a difference. The only
thing shared with the product is the cap of ε (``workspace._EPS_CAP_M``, a constant).
"""

from __future__ import annotations

import math

import numpy as np

from stt_offboard.core.types import ObstacleSet, TubeParams, Workspace
from stt_offboard.core.workspace import _EPS_CAP_M


def augment_reference(workspace: Workspace, params: TubeParams, obstacles: ObstacleSet,
                      centre_m: np.ndarray, dt_s: float) -> ObstacleSet:
    """``obstacles`` plus the virtual balls (radius R, static) of the faces of X within reach
    of σ(t0) = ``centre_m`` over a tick of ``dt_s`` (0 for a sample), lo face before hi face,
    axis by axis; the same object when no face is within reach.

    reach = max(d_act,w, ρ_max + cutoff) + travel + r_v + ε with travel = v_max·dt and
    ε = min(travel²/(2R), cap): the ball is tangent to the face moved inward by ε, at the
    foot point of σ(t0) (workspace.py's discrete-time argument)."""
    n = len(workspace.lo_m)
    r = float(params.wall_virtual_radius_m)
    travel = params.centre_speed_max_mps * dt_s if dt_s > 0.0 and math.isfinite(dt_s) else 0.0
    eps = min(travel * travel / (2.0 * r), _EPS_CAP_M)
    reach0 = max(params.wall_activation_distance_m,
                 params.rho_max_m + params.radius_cutoff_extra_m)
    reach = reach0 + travel + params.vehicle_radius_m + eps
    shift = eps - r  # ball centre: the foot point on the face moved inward by ε, then R out
    ids: list[int] = []
    centres: list[np.ndarray] = []
    for i in range(n):
        for face_id, gap, coord in ((-2 * i - 1, centre_m[i] - workspace.lo_m[i],
                                     workspace.lo_m[i] + shift),
                                    (-2 * i - 2, workspace.hi_m[i] - centre_m[i],
                                     workspace.hi_m[i] - shift)):
            if gap <= reach:
                row = np.array(centre_m, dtype=np.float64)
                row[i] = coord
                ids.append(face_id)
                centres.append(row)
    k = len(ids)
    if k == 0:
        return obstacles
    return ObstacleSet(
        obstacles.t_s,
        np.concatenate([obstacles.ids, np.array(ids, dtype=np.int64)]),
        np.concatenate([obstacles.centres_m.reshape(-1, n), np.array(centres)]),
        np.concatenate([obstacles.velocities_mps.reshape(-1, n), np.zeros((k, n))]),
        np.concatenate([obstacles.radii_m, np.full(k, r)]),
        np.concatenate([obstacles.radius_rates_mps, np.zeros(k)]),
    )
