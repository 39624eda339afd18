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

Two implementations of the same rule (the project's pattern, core/_jit.py): the numpy reference
and a compiled kernel (default when numba imports: the reference is ~25 small numpy calls,
~50 µs a call whatever the obstacle count, on every look-ahead decision of the 2D quad); tests
check they return the same arrays to the bit (the arithmetic is the same: no sums).
"""

from __future__ import annotations

import math

import numpy as np

from stt_offboard.core._jit import HAVE_NUMBA, KernelChoice, kernel, resolve_kernel
from stt_offboard.core.types import FloatArray, ObstacleSet, Workspace

__all__ = ["IMAGE_ID_STRIDE", "warm_up", "with_wall_images"]

# A twin's id: the obstacle's id + (2 i + 1 + [hi face]) · IMAGE_ID_STRIDE (face i's lo / hi
# plane), so twins never share an id with a reported obstacle (reported ids < the stride).
IMAGE_ID_STRIDE = 1 << 40
_MIN_SPEED_MPS = 1e-6  # slower than this toward a face: no twin


def with_wall_images(obstacles: ObstacleSet, workspace: Workspace, horizon_s: float,
                     kernel: KernelChoice = "auto") -> ObstacleSet:
    """``obstacles`` plus a mirrored twin of each obstacle that reaches a face of
    ``workspace`` within ``horizon_s`` (the same object when none does). ``kernel``: "numpy"
    = the reference, "numba" = the compiled kernel, "auto" = the kernel when numba imports."""
    if not (math.isfinite(horizon_s) and horizon_s >= 0.0):
        raise ValueError(f"with_wall_images horizon_s must be finite and >= 0, got {horizon_s!r}")
    if resolve_kernel(kernel, "with_wall_images") == "numba":
        return _with_images_compiled(obstacles, workspace, float(horizon_s))
    return _with_images_reference(obstacles, workspace, horizon_s)


def _check_ids(obstacles: ObstacleSet) -> None:
    bad_ids = (obstacles.ids < 0) | (obstacles.ids >= IMAGE_ID_STRIDE)
    if bad_ids.any():
        raise ValueError(f"with_wall_images: obstacle ids must be in [0, 2**40), got "
                         f"{obstacles.ids[bad_ids]}")


def _with_images_reference(obstacles: ObstacleSet, workspace: Workspace,
                           horizon_s: float) -> ObstacleSet:
    """The rule of the module docstring in numpy."""
    if obstacles.count == 0:
        return obstacles
    _check_ids(obstacles)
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


def _with_images_compiled(obstacles: ObstacleSet, workspace: Workspace,
                          horizon_s: float) -> ObstacleSet:
    if obstacles.count == 0:
        return obstacles
    lo = np.asarray(workspace.lo_m, dtype=np.float64)
    hi = np.asarray(workspace.hi_m, dtype=np.float64)
    status, ids, c, v, r, rr = _images_kernel(
        np.asarray(obstacles.ids, dtype=np.int64),
        np.asarray(obstacles.centres_m, dtype=np.float64),
        np.asarray(obstacles.velocities_mps, dtype=np.float64),
        np.asarray(obstacles.radii_m, dtype=np.float64),
        np.asarray(obstacles.radius_rates_mps, dtype=np.float64), lo, hi, horizon_s)
    if status < 0:
        _check_ids(obstacles)  # raises, naming the ids
    if status <= 0:
        return obstacles
    return ObstacleSet(t_s=obstacles.t_s, ids=ids, centres_m=c, velocities_mps=v, radii_m=r,
                       radius_rates_mps=rr)


_KernelOut = tuple[int, np.ndarray, FloatArray, FloatArray, FloatArray, FloatArray]


@kernel
def _face_reached(vi: float, ci: float, lo_i: float, hi_i: float,
                  horizon_s: float) -> int:  # pragma: no cover - compiled; tested vs the reference
    """The reference's to_hi / to_lo for one centre component: +1 = meets the hi face within
    the horizon, −1 = the lo face, 0 = neither (NaN compares False: 0)."""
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
) -> _KernelOut:  # pragma: no cover - compiled; tested vs the reference
    """``_with_images_reference`` in two compiled passes (count, then fill; twins in the
    reference's order: obstacle by obstacle, axis by axis). Returns (status, arrays): status
    −1 = an id outside [0, 2⁴⁰) (nothing built), 0 = no twin, else the twin count."""
    m, n = c.shape
    for j in range(m):
        if ids[j] < 0 or ids[j] >= IMAGE_ID_STRIDE:
            return -1, ids, c, v, radii, rates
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
