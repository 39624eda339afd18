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
(``LookaheadParams.wall_images`` is False by default). No clock.

One implementation: a compiled kernel (``_jit.kernel``; the same source runs as plain Python
without numba or with STT_OFFBOARD_NO_NUMBA=1). The tests check it against an independent
numpy oracle (tests/core/_wall_images_reference.py) to the bit (the arithmetic is the same:
no sums). Obstacles come in validated (``ObstacleSet.validated``: float64 / int64 arrays);
the kernel checks that its arrays agree in shape itself (numba does not bounds-check).
"""

from __future__ import annotations

import math

import numpy as np

from stt_offboard.core._jit import HAVE_NUMBA, kernel
from stt_offboard.core.types import FloatArray, ObstacleSet, Workspace

__all__ = ["IMAGE_ID_STRIDE", "warm_up", "with_wall_images"]

# A twin's id: the obstacle's id + (2 i + 1 + [hi face]) · IMAGE_ID_STRIDE (face i's lo / hi
# plane), so twins never share an id with a reported obstacle (reported ids < the stride).
IMAGE_ID_STRIDE = 1 << 40
_MIN_SPEED_MPS = 1e-6  # slower than this toward a face: no twin


def with_wall_images(obstacles: ObstacleSet, workspace: Workspace,
                     horizon_s: float) -> ObstacleSet:
    """``obstacles`` plus a mirrored twin of each obstacle that reaches a face of
    ``workspace`` within ``horizon_s`` (the same object when none does)."""
    if not (math.isfinite(horizon_s) and horizon_s >= 0.0):
        raise ValueError(f"with_wall_images horizon_s must be finite and >= 0, got {horizon_s!r}")
    if obstacles.count == 0:
        return obstacles
    o = obstacles
    status, ids, c, v, r, rr = _images_kernel(
        o.ids, o.centres_m, o.velocities_mps, o.radii_m, o.radius_rates_mps,
        np.asarray(workspace.lo_m, dtype=np.float64),
        np.asarray(workspace.hi_m, dtype=np.float64), float(horizon_s))
    if status == _ERR_IDS:
        bad = o.ids[(o.ids < 0) | (o.ids >= IMAGE_ID_STRIDE)]
        raise ValueError(f"with_wall_images: obstacle ids must be in [0, 2**40), got {bad}")
    if status == _ERR_SHAPE:
        raise ValueError("with_wall_images: the obstacle arrays' shapes disagree (ids "
                         f"{o.ids.shape}, centres {o.centres_m.shape}, velocities "
                         f"{o.velocities_mps.shape}, radii {o.radii_m.shape}, radius rates "
                         f"{o.radius_rates_mps.shape}, workspace {len(workspace.lo_m)}-D)")
    if status == 0:
        return obstacles
    return ObstacleSet(t_s=o.t_s, ids=ids, centres_m=c, velocities_mps=v, radii_m=r,
                       radius_rates_mps=rr)


_ERR_IDS = -1  # an id outside [0, 2**40)
_ERR_SHAPE = -2  # arrays of disagreeing shapes


_KernelOut = tuple[int, np.ndarray, FloatArray, FloatArray, FloatArray, FloatArray]


@kernel
def _face_reached(vi: float, ci: float, lo_i: float, hi_i: float,
                  horizon_s: float) -> int:
    """For one centre component: +1 = meets the hi face within the horizon, −1 = the lo
    face, 0 = neither (NaN compares False: 0)."""
    g_hi = hi_i - ci
    if vi > _MIN_SPEED_MPS and g_hi >= 0.0 and g_hi < vi * horizon_s:
        return 1
    g_lo = ci - lo_i
    if vi < -_MIN_SPEED_MPS and g_lo >= 0.0 and g_lo < -vi * horizon_s:
        return -1
    return 0


@kernel
def _images_kernel(
    ids: np.ndarray, c: FloatArray, v: FloatArray, radii: FloatArray, rates: FloatArray,
    lo: FloatArray, hi: FloatArray, horizon_s: float,
) -> _KernelOut:
    """The rule of the module docstring in two passes (count, then fill; twins obstacle by
    obstacle, axis by axis). Returns (status, arrays): status _ERR_SHAPE = arrays of
    disagreeing shapes, _ERR_IDS = an id outside [0, 2⁴⁰) (nothing built), 0 = no twin,
    else the twin count."""
    m, n = c.shape
    # memory safety: numba does not bounds-check, so the shapes are checked here
    if (ids.shape[0] != m or v.shape[0] != m or v.shape[1] != n or radii.shape[0] != m
            or rates.shape[0] != m or lo.shape[0] != n or hi.shape[0] != n):
        return _ERR_SHAPE, ids, c, v, radii, rates
    for j in range(m):
        if ids[j] < 0 or ids[j] >= IMAGE_ID_STRIDE:
            return _ERR_IDS, ids, c, v, radii, rates
    k = 0
    for j in range(m):
        for i in range(n):
            if _face_reached(v[j, i], c[j, i], lo[i], hi[i], horizon_s) != 0:
                k += 1
    if k == 0:
        return 0, ids, c, v, radii, rates
    ids_out = np.empty(m + k, dtype=np.int64)
    c_out = np.empty((m + k, n))
    v_out = np.empty((m + k, n))
    r_out = np.empty(m + k)
    rr_out = np.empty(m + k)
    ids_out[:m] = ids
    c_out[:m] = c
    v_out[:m] = v
    r_out[:m] = radii
    rr_out[:m] = rates
    q = m
    for j in range(m):
        for i in range(n):
            face = _face_reached(v[j, i], c[j, i], lo[i], hi[i], horizon_s)
            if face == 0:
                continue
            upper = face > 0
            plane = hi[i] if upper else lo[i]
            for a in range(n):
                c_out[q, a] = c[j, a]
                v_out[q, a] = v[j, a]
            c_out[q, i] = 2.0 * plane - c[j, i]
            v_out[q, i] = -v[j, i]
            ids_out[q] = ids[j] + (2 * i + 1 + (1 if upper else 0)) * IMAGE_ID_STRIDE
            r_out[q] = radii[j]
            rr_out[q] = rates[j]
            q += 1
    return k, ids_out, c_out, v_out, r_out, rr_out


_warm = False


def warm_up() -> None:
    """Compile (or load from numba's disk cache) the kernel for the float64 / int64 arrays
    the look-ahead passes, 2D and 3D, so the first decision tick does not. Idempotent; a
    no-op without numba."""
    global _warm
    if _warm or not HAVE_NUMBA:
        return
    _warm = True
    for dim in (2, 3):
        _images_kernel(np.zeros(1, dtype=np.int64), np.full((1, dim), 8.5),
                       np.ones((1, dim)), np.full(1, 0.3), np.zeros(1),
                       np.zeros(dim), np.full(dim, 9.0), 4.0)
