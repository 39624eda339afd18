"""The obstacle set as the compiled tube reads it: shape and value screens (memory safety:
numba does not bounds-check; the values were validated once by ObstacleSet.validated), the
speed bounds the sub-step rule uses, the virtual balls of the workspace faces (the one place
the walls join the obstacle arrays; oracle tests/core/_workspace_reference.py), and the rows
a rollout can meet.

Errors are status codes (tube_layout); tube.py raises the ValueErrors (its _kernel_error
calls the validation functions, which build the messages).
"""

# The kernels are numba functions on numpy arrays and scalars, deliberately unannotated (numba
# types them from the call).
# mypy: disable-error-code="no-untyped-def,no-untyped-call"

from __future__ import annotations

import math

import numpy as np

from stt_offboard.core._jit import kernel
from stt_offboard.core.tube_geometry import _min_nan
from stt_offboard.core.tube_layout import (
    ERR_IDS,
    ERR_SHAPE,
    OK,
    P_DACT,
    P_INFLATE,
    P_LEN,
    P_VMAX,
    P_WALL_EPS_CAP,
    P_WALL_R,
    P_WALL_REACH,
    share_cache_stamp,
)


@kernel
def _shapes_ok(n, c, v, r0, rr, ids):
    """The arrays agree in shape (tube.py checks the number of dimensions before the call)."""
    m = ids.shape[0]
    return (c.shape[0] == m and c.shape[1] == n and v.shape[0] == m and v.shape[1] == n
            and r0.shape[0] == m and rr.shape[0] == m)



@kernel
def _ids_ok(ids):
    """Every obstacle id ≥ 0 (negative ids name the workspace faces)."""
    for j in range(ids.shape[0]):  # noqa: SIM110 (numba: no generator expressions)
        if ids[j] < 0:
            return False
    return True



@kernel
def _faces_inputs_ok(n, c, v, r0, rr, ids):
    """What _augment needs of the obstacle arrays: OK,
    ERR_SHAPE or ERR_IDS."""
    if not _shapes_ok(n, c, v, r0, rr, ids):
        return ERR_SHAPE
    if not _ids_ok(ids):
        return ERR_IDS
    return OK



@kernel
def _augment(c, v, r0, rr, ids, kst, n, dt):
    """The obstacles plus the virtual balls of the faces of X within reach of σ(t0) over
    ``dt`` (T13: tangent to the faces moved inward by (v_max·dt)²/(2R))."""
    sigma = kst[P_LEN + n:P_LEN + 2 * n]
    lo = kst[P_LEN + 4 * n:P_LEN + 5 * n]
    hi = kst[P_LEN + 5 * n:P_LEN + 6 * n]
    travel = kst[P_VMAX] * dt if dt > 0.0 and math.isfinite(dt) else 0.0
    r = kst[P_WALL_R]
    eps = travel * travel / (2.0 * r)
    if eps > kst[P_WALL_EPS_CAP]:
        eps = kst[P_WALL_EPS_CAP]
    reach = kst[P_WALL_REACH] + travel + kst[P_INFLATE] + eps
    shift = eps - r
    k = 0
    for i in range(n):
        if sigma[i] - lo[i] <= reach:
            k += 1
        if hi[i] - sigma[i] <= reach:
            k += 1
    m = ids.shape[0]
    c2 = np.empty((m + k, n))
    v2 = np.zeros((m + k, n))
    r2 = np.empty(m + k)
    rr2 = np.zeros(m + k)
    ids2 = np.empty(m + k, dtype=np.int64)
    for j in range(m):
        for i in range(n):
            c2[j, i] = c[j, i]
            v2[j, i] = v[j, i]
        r2[j] = r0[j]
        rr2[j] = rr[j]
        ids2[j] = ids[j]
    row = m
    for i in range(n):
        for face in range(2):
            if face == 0:
                if not sigma[i] - lo[i] <= reach:
                    continue
                coord = lo[i] + shift
                fid = -2 * i - 1
            else:
                if not hi[i] - sigma[i] <= reach:
                    continue
                coord = hi[i] - shift
                fid = -2 * i - 2
            for q in range(n):
                c2[row, q] = sigma[q]
            c2[row, i] = coord
            r2[row] = r
            ids2[row] = fid
            row += 1
    return c2, v2, r2, rr2, ids2



@kernel
def _screen(c, v, r0, rr, crude):
    """The value screen: centres, velocities, rates finite and radii ≥ 0 (one sum decides
    when all are finite; ``crude`` carries the velocities and rates). True = ok; False:
    ERR_VALUES, and tube.py's _kernel_error raises with the field's message."""
    m = r0.shape[0]
    if m == 0:
        return True
    s = 0.0
    for j in range(m):
        for i in range(c.shape[1]):
            s += c[j, i]
    if not math.isfinite(s + crude):
        for j in range(m):
            for i in range(c.shape[1]):
                if not math.isfinite(c[j, i]) or not math.isfinite(v[j, i]):
                    return False
            if not math.isfinite(rr[j]):
                return False
    return _min_nan(r0) >= 0.0  # False for NaN



@kernel
def _screened(c, v, r0, rr, inflate):
    """The obstacle set as a tick reads it (rates: any ρ̇_o,j ≠ 0; the static radii r_j +
    inflation, T4; the crude speed bound; then the value screen). Returns (values ok,
    rates, r_static, crude)."""
    m = r0.shape[0]
    rates = False
    for j in range(m):
        if rr[j] != 0.0:
            rates = True
            break
    r_static = r0 + inflate if inflate else r0
    crude = _crude_speed_bound(v, rr, rates) if m else 0.0
    return _screen(c, v, r0, rr, crude), rates, r_static, crude


@kernel
def _crude_speed_bound(v, rr, rates):
    """A cheap bound ≥ max_j (‖ȯ_j‖ + |ρ̇_o,j|): the Frobenius norms (one reduction).
    Oracle: tests/core/_tube_reference.py _Obs.crude_speed_bound."""
    s = 0.0
    for j in range(v.shape[0]):
        for i in range(v.shape[1]):
            s += v[j, i] * v[j, i]
    crude = math.sqrt(s)
    if rates:
        s = 0.0
        for j in range(rr.shape[0]):
            s += rr[j] * rr[j]
        crude += math.sqrt(s)
    return crude



@kernel
def _closing_speeds(v, rr, rates, so):
    """The sub-step rule's obstacle speeds (T6): so_j = ‖ȯ_j‖ + |ρ̇_o,j| into ``so``;
    returns max_j so_j. Oracle: tests/core/_tube_reference.py _Obs.closing_speeds."""
    m = v.shape[0]
    mx = 0.0
    for j in range(m):
        s = 0.0
        for i in range(v.shape[1]):
            s += v[j, i] * v[j, i]
        x = math.sqrt(s)
        if rates:
            x = x + abs(rr[j])
        so[j] = x
        if j == 0 or x > mx:  # finite or +inf (values are screened): np.maximum.reduce
            mx = x
    return mx if m else 0.0



@kernel
def _reachable_rows(kst, n, t0, t_obs, c, v, r0, rr, horizon_s):
    """The rows a look-ahead rollout can meet (vehicle mode, T14): those that can come
    within the activation distance of the predicted centre within the horizon (centre at
    v_max, obstacle at ‖ȯ_j‖ + max(ρ̇_o,j, 0)); the others are left out of the rollouts."""
    m = c.shape[0]
    keep = np.empty(m, dtype=np.int64)
    k = 0
    span = horizon_s + abs(t0 - t_obs)
    vmax = kst[P_VMAX]
    for j in range(m):
        s = 0.0
        w = 0.0
        for i in range(n):
            d = c[j, i] - kst[P_LEN + n + i]
            s += d * d
            w += v[j, i] * v[j, i]
        dhat = math.sqrt(s) - r0[j] - kst[P_INFLATE]
        g = rr[j] if rr[j] > 0.0 else 0.0
        reach = kst[P_DACT] + vmax * span + (math.sqrt(w) + g) * span
        if not dhat > reach:  # NaN rows are kept: the step reports them
            keep[k] = j
            k += 1
    return keep[:k]



share_cache_stamp(globals())
