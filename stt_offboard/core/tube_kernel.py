"""Compiled (numba) kernels of ``SpatiotemporalTube.step`` / ``sample`` (tube.py).

A faithful translation of the numpy reference path in ``stt_offboard/core/tube.py``: same
structure, same function names (``_pass``, ``_active``, ``_tangents``, ``_propose``,
``_accel_limit``, ``_brakes``, ``_acceptable``, ``_last_resort``, ``_radius_from_dhat``), the
same branch conditions and the same formulas, written as loops over obstacles and
coordinates instead of numpy calls on tiny arrays. Every function names the numpy original it
mirrors: **a change of the tube algorithm must be made in both** (tests/core/
test_tube_kernel.py flies both paths against each other and fails when they disagree).

What differs, by design:

* rounding only: loops sum in order where numpy uses pairwise sums / BLAS, and
  ``_hypot`` (√Σx², scaled when it would over/underflow) stands in for ``math.hypot``; results
  agree to ~1e-15 relative, and branch decisions agree unless a value sits on a threshold
  to within rounding (measured: test_tube_kernel.py, docs/tube.md "Performance");
* the v_j memory is stored materialised (the numpy path keeps the fold branch's v_j
  lazily as its ingredients and materialises it with the same formula on demand);
* errors are returned as status codes; tube.py raises the same ``ValueError`` s as the
  numpy path (it calls the same validation functions, which build the messages).

The tube's constants (``_GAP_FLOOR_M`` ...) are imported from tube_constants.py and passed in
the parameter vector at run time (not frozen into the compiled code), so the on-disk cache
can never hold stale constants. State in/out is plain arrays/scalars; tube.py builds the
TubeSample / TubeCertificate dataclasses.
"""

# The kernels are numba functions on numpy arrays and scalars, deliberately unannotated (numba
# types them from the call); the Python-facing helpers are annotated.
# mypy: disable-error-code="no-untyped-def,no-untyped-call"

from __future__ import annotations

import math
from typing import Any

import numpy as np

from stt_offboard.core import tube_constants as T
from stt_offboard.core._jit import HAVE_NUMBA, kernel
from stt_offboard.core.workspace import _EPS_CAP_M

__all__ = ["HAVE_NUMBA", "param_vector", "state_vector", "tube_rollouts", "tube_sample",
           "tube_step"]

# ---- parameter vector layout (param_vector) ----
P_RHO_MIN = 0
P_RHO_MAX = 1
P_NU = 2
P_CUTOFF = 3
P_K2 = 4
P_K3 = 5
P_FRAC = 6
P_STAY = 7
P_DACT = 8
P_VMAX = 9
P_INFLATE = 10
P_AMAX = 11  # NaN: no acceleration limit (numpy: self._amax is None)
P_P = 12  # k1·t_c
P_TC = 13
P_MAXSUB = 14
P_VEHICLE = 15
P_GAP_FLOOR = 16
P_DIST_FLOOR = 17
P_GOAL_FLOOR = 18
P_KEEP_SIN = 19
P_DEG_SIN = 20
P_MAX_HALV = 21
P_FALLBACK_SPEED = 22
P_T_EPS = 23
P_PRUNE_MIN = 24
P_SKIP = 25
P_RELW = 26  # tangent_relative_weight (0 in paper mode)
P_REL_FULL = 27  # tube._REL_SPEED_FULL_MPS
P_REL_MIN = 28  # tube._REL_MIN_NORM
P_DACT_W = 29  # activation distance of the workspace faces (ids < 0; = P_DACT without X)
P_DACT_MAX = 30  # max(P_DACT, P_DACT_W): the screens (numpy: self._d_act)
P_WS = 31  # 1: the tube has a workspace X (workspace.Walls; faces added in _augment)
P_WALL_R = 32  # wall_virtual_radius_m
P_WALL_REACH = 33  # Walls._reach
P_WALL_EPS_CAP = 34  # workspace._EPS_CAP_M
P_SIDE_LABEL = 35  # side label of the look-ahead (T14; 0 = none), set by set_side / rollout
P_SIDE_BIAS = 36  # its weight λ
P_STIFF = 37  # stiffness_step_factor (T15; 0 = off)
P_LEN = 38
# ---- state vector (state_vector): the parameters, then η, σ, σ̇ state, tick velocity, X's
# lo and hi, n each: η at P_LEN, σ at P_LEN + n, σ̇ at P_LEN + 2n, tick velocity at
# P_LEN + 3n, lo at P_LEN + 4n, hi at P_LEN + 5n (0 without a workspace) ----
_NVEC = 6

# ---- status codes ----
OK = 0
ERR_VALUES = 1  # obstacle values: tube.py calls _check_obstacle_values (raises)
ERR_DIST = 2  # non-finite distances at out[S_TAU]: tube.py calls _raise_non_finite
ERR_CENTRE = 3  # centre became non-finite: the candidate is in `centre`
ERR_SHAPE = 4  # obstacle array shapes: tube.py calls _check_obstacles (raises)
ERR_CAPACITY = 5  # the v_j memory buffers are smaller than the obstacle count: grow, retry
ERR_IDS = 6  # a negative obstacle id with a workspace: tube.py raises workspace.py's error

# ---- out vector layout: 5 n-vectors, then scalars at 5n + S_* ----
S_RHO = 0
S_DMIN = 1
S_NSUB = 2
S_FLAGS = 3
S_ACTIVE = 4
S_NEAR = 5
S_TAU = 6
S_MEMK = 7
S_LEN = 8
F_EXHAUSTED = 1
F_LIMITED = 2
F_FALLBACK = 4
F_ACCEL_LIMITED = 8
F_OVERRIDDEN = 16


def param_vector(params: object, t_c: float, walls: object | None = None) -> np.ndarray:
    """The float64 parameter vector of the kernels, built once per tube (tube.py constants
    included, see the module docstring). ``walls``: the tube's workspace.Walls, or None."""
    p = params
    vehicle = p.mode == "vehicle"  # type: ignore[attr-defined]
    a_c = p.centre_accel_max_mps2  # type: ignore[attr-defined]
    out = np.zeros(P_LEN)
    out[P_RHO_MIN] = p.rho_min_m  # type: ignore[attr-defined]
    out[P_RHO_MAX] = p.rho_max_m  # type: ignore[attr-defined]
    out[P_NU] = p.nu_per_m  # type: ignore[attr-defined]
    out[P_CUTOFF] = p.radius_cutoff_extra_m  # type: ignore[attr-defined]
    out[P_K2] = p.k2  # type: ignore[attr-defined]
    out[P_K3] = p.k3  # type: ignore[attr-defined]
    out[P_FRAC] = p.substep_gap_fraction  # type: ignore[attr-defined]
    out[P_STAY] = p.stay_gain_per_s  # type: ignore[attr-defined]
    out[P_DACT] = T._activation(p)  # type: ignore[arg-type]
    out[P_VMAX] = p.centre_speed_max_mps if vehicle else math.inf  # type: ignore[attr-defined]
    out[P_INFLATE] = T._inflation(p)  # type: ignore[arg-type]
    out[P_AMAX] = float(a_c) if (vehicle and a_c is not None) else math.nan
    out[P_P] = p.k1 * t_c  # type: ignore[attr-defined]
    out[P_TC] = t_c
    out[P_MAXSUB] = p.max_substeps  # type: ignore[attr-defined]
    out[P_VEHICLE] = 1.0 if vehicle else 0.0
    out[P_GAP_FLOOR] = T._GAP_FLOOR_M
    out[P_DIST_FLOOR] = T._DIST_FLOOR_M
    out[P_GOAL_FLOOR] = T._GOAL_FLOOR_M
    out[P_KEEP_SIN] = T._KEEP_SIDE_SIN
    out[P_DEG_SIN] = T._DEGENERATE_SIN
    out[P_MAX_HALV] = T._MAX_HALVINGS
    out[P_FALLBACK_SPEED] = T._PAPER_FALLBACK_SPEED_MPS
    out[P_T_EPS] = T._T_EPS_S
    out[P_PRUNE_MIN] = T._PRUNE_MIN
    out[P_SKIP] = T._FAST_PATH_SKIP_M
    out[P_RELW] = p.tangent_relative_weight if vehicle else 0.0  # type: ignore[attr-defined]
    out[P_STIFF] = p.stiffness_step_factor  # type: ignore[attr-defined]
    out[P_REL_FULL] = T._REL_SPEED_FULL_MPS
    out[P_REL_MIN] = T._REL_MIN_NORM
    out[P_DACT_W] = out[P_DACT] if walls is None else p.wall_activation_distance_m  # type: ignore[attr-defined]
    out[P_DACT_MAX] = max(out[P_DACT], out[P_DACT_W])
    if walls is not None:
        out[P_WS] = 1.0
        out[P_WALL_R] = walls._r  # type: ignore[attr-defined]
        out[P_WALL_REACH] = walls._reach  # type: ignore[attr-defined]
        out[P_WALL_EPS_CAP] = _EPS_CAP_M
    return out


def state_vector(params: object, t_c: float, eta: np.ndarray, sigma: np.ndarray,
                 cvel: np.ndarray, velocity: np.ndarray, walls: object | None = None
                 ) -> np.ndarray:
    """The kernels' state vector: param_vector, η, σ, σ̇ state, tick velocity, X's lo, hi."""
    n = eta.shape[0]
    lo = np.zeros(n) if walls is None else walls._lo  # type: ignore[attr-defined]
    hi = np.zeros(n) if walls is None else walls._hi  # type: ignore[attr-defined]
    return np.concatenate([param_vector(params, t_c, walls), eta, sigma, cvel, velocity,
                           lo, hi])


@kernel
def _ids_ok(ids):
    """numpy: Walls.augment's check, every obstacle id ≥ 0."""
    for j in range(ids.shape[0]):  # noqa: SIM110 (numba: no generator expressions)
        if ids[j] < 0:
            return False
    return True


@kernel
def _faces_inputs_ok(n, c, v, r0, rr, ids):
    """What _augment needs of the obstacle arrays (numpy: Walls.augment's checks): OK,
    ERR_SHAPE or ERR_IDS."""
    if not _shapes_ok(n, c, v, r0, rr, ids):
        return ERR_SHAPE
    if not _ids_ok(ids):
        return ERR_IDS
    return OK


@kernel
def _augment(c, v, r0, rr, ids, kst, n, dt):
    """numpy: workspace.Walls.augment (same rows, same order, same arithmetic): the
    obstacles plus the virtual balls of the faces of X within reach of σ(t0) over ``dt``."""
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
def _has_walls(ids, prm):
    """numpy: not _Obs.act_scalar (rows with their own activation distance present)."""
    if prm[P_DACT_W] == prm[P_DACT]:
        return False
    for j in range(ids.shape[0]):  # noqa: SIM110 (numba: no generator expressions)
        if ids[j] < 0:
            return True
    return False


@kernel
def _slack(dhat, ids, prm):
    """numpy: _Obs.slack, min_j (d̂_j − act_j)."""
    s = math.inf
    for j in range(dhat.shape[0]):
        x = dhat[j] - _row_act(ids, j, prm)
        if x < s or x != x:
            s = x
    return s


@kernel
def _near(dhat, dmin, ids, prm):
    """numpy: _Obs.near."""
    if not _has_walls(ids, prm):
        return dmin <= prm[P_DACT] + prm[P_SKIP]
    return _slack(dhat, ids, prm) <= prm[P_SKIP]


@kernel
def _row_act(ids, j, prm):
    """Activation distance of row j (numpy: _Obs.act): the workspace faces (ids < 0) have
    their own (T13)."""
    return prm[P_DACT_W] if ids[j] < 0 else prm[P_DACT]


# --------------------------------------------------------------------------------------
# Small vector helpers
# --------------------------------------------------------------------------------------


@kernel
def _hypot(x):
    """‖x‖ (numpy path: math.hypot(*x) / _norm). √Σx² when that cannot over/underflow,
    else scaled by max|x_i|; inf if any entry is ±inf (as math.hypot), else NaN with NaN."""
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * x[i]
    if s > 1e-290 and s < 1e290:
        return math.sqrt(s)
    mx = 0.0
    has_inf = False
    has_nan = False
    for i in range(x.shape[0]):
        a = abs(x[i])
        if a == math.inf:
            has_inf = True
        elif a != a:
            has_nan = True
        elif a > mx:
            mx = a
    if has_inf:
        return math.inf
    if has_nan:
        return math.nan
    if mx == 0.0:
        return 0.0
    s = 0.0
    for i in range(x.shape[0]):
        y = x[i] / mx
        s += y * y
    return mx * math.sqrt(s)


@kernel
def _min_nan(a):
    """np.minimum.reduce: NaN if any entry is NaN; +inf for an empty array."""
    mn = math.inf
    for j in range(a.shape[0]):
        x = a[j]
        if x != x:
            return math.nan
        if x < mn:
            mn = x
    return mn


# --------------------------------------------------------------------------------------
# Obstacles (numpy: class _Obs) and the distance pass (numpy: SpatiotemporalTube._pass)
# --------------------------------------------------------------------------------------


@kernel
def _screen(c, v, r0, rr, crude):
    """_check_obstacle_values with speed_screen = crude (numpy: _Obs.__init__). True = ok;
    False: tube.py calls the numpy check, which raises with the field's message."""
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
def _shapes_ok(n, c, v, r0, rr, ids):
    """numpy: _check_obstacles (tube.py checks the number of dimensions before the call)."""
    m = ids.shape[0]
    return (c.shape[0] == m and c.shape[1] == n and v.shape[0] == m and v.shape[1] == n
            and r0.shape[0] == m and rr.shape[0] == m)


@kernel
def _crude_speed_bound(v, rr, rates):
    """numpy: _Obs.crude_speed_bound (before closing_speeds): Frobenius norms."""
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
    """numpy: _Obs.closing_speeds: so_j = ‖ȯ_j‖ + |ρ̇_o,j| into ``so``; returns max_j so_j."""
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
def _pass(sigma, tau, t_obs, c, v, r0, rr, r_static, rates, inflate):
    """numpy: SpatiotemporalTube._pass. diff, dist, d̂ and min d̂ (NaN if any d̂ is NaN)
    with obstacles extrapolated to ``tau``. The caller checks min d̂ (NaN / −inf: error)."""
    m = c.shape[0]
    n = c.shape[1]
    diff = np.empty((m, n))
    dist = np.empty(m)
    dhat = np.empty(m)
    if m == 0:
        return diff, dist, dhat, math.inf
    dt_o = tau - t_obs
    moved = dt_o != 0.0
    for j in range(m):
        s = 0.0
        for i in range(n):
            d = sigma[i] - c[j, i]
            if moved:
                d -= dt_o * v[j, i]
            diff[j, i] = d
            s += d * d
        dist[j] = math.sqrt(s)
        if moved and rates:
            r = r0[j] + dt_o * rr[j]
            if r < 0.0:  # np.maximum(r, 0.0) (NaN stays NaN)
                r = 0.0
            if inflate:
                r += inflate
        else:
            r = r_static[j]
        dhat[j] = dist[j] - r
    return diff, dist, dhat, _min_nan(dhat)


@kernel
def _bad(dmin):
    """numpy: `math.isnan(dmin) or dmin == -math.inf` in _pass (→ _raise_non_finite)."""
    return dmin != dmin or dmin == -math.inf


# --------------------------------------------------------------------------------------
# Radius (15) and the avoidance term (6)-(7)
# --------------------------------------------------------------------------------------


@kernel
def _radius_from_dhat(dhat, dhat_min, rho_max, nu, cutoff, prune_min):
    """numpy: _radius_from_dhat (same prune rule: far obstacles are left out only when all
    are far, or in sets larger than _PRUNE_MIN)."""
    limit = rho_max + cutoff
    if not dhat_min <= limit:
        return rho_max
    shift = rho_max if rho_max < dhat_min else dhat_min
    prune = dhat.shape[0] > prune_min
    acc = 0.0
    for j in range(dhat.shape[0]):
        x = dhat[j]
        if prune and not x <= limit:
            continue
        acc += math.exp((x - shift) * -nu)
    total = math.exp(-nu * (rho_max - shift)) + acc
    return shift - math.log(total) / nu


@kernel
def _remember(ids_a, v):
    """numpy: SpatiotemporalTube._remember: memory as ids sorted (stable) + v rows."""
    k = ids_a.shape[0]
    inc = True
    for j in range(1, k):
        if not ids_a[j] > ids_a[j - 1]:
            inc = False
            break
    if k > 1 and not inc:
        order = np.argsort(ids_a, kind="mergesort")
        ids_s = np.empty(k, dtype=np.int64)
        v_s = np.empty((k, v.shape[1]))
        for r in range(k):
            ids_s[r] = ids_a[order[r]]
            for i in range(v.shape[1]):
                v_s[r, i] = v[order[r], i]
        return ids_s, v_s
    return ids_a, v  # (fresh arrays of the caller: no copy needed)


@kernel
def _tangents(ghat, mhat, ids, mem_ids, mem_v, has_goal, c, known, keep, deg):
    """numpy: _tangents. Unit v_j ⟂ m_j toward the goal, with the per-id hysteresis memory.
    ``known``: c_j = m̂_j·ĝ given by the caller (else computed here)."""
    k = mhat.shape[0]
    n = mhat.shape[1]
    v = np.empty((k, n))
    if k == 0:
        return v
    if not known:
        c = np.empty(k)
        for j in range(k):
            s = 0.0
            for i in range(n):
                s += mhat[j, i] * ghat[i]
            c[j] = s
    p = np.empty((k, n))
    for j in range(k):
        for i in range(n):
            p[j, i] = ghat[i] - c[j] * mhat[j, i]
    if has_goal and not known:
        ok = True
        for j in range(k):
            if not 1.0 - c[j] * c[j] >= keep * keep:
                ok = False
                break
        if ok:
            for j in range(k):
                sq = math.sqrt(1.0 - c[j] * c[j])
                for i in range(n):
                    v[j, i] = p[j, i] / sq
            return v
    pn = np.empty(k)
    any_weak = False
    pn_min_ok = True
    for j in range(k):
        s = 0.0
        for i in range(n):
            s += p[j, i] * p[j, i]
        pn[j] = math.sqrt(s)
        den = pn[j] if pn[j] > deg else deg  # np.maximum(pn, deg)
        if pn[j] != pn[j]:
            den = pn[j]
        for i in range(n):
            v[j, i] = p[j, i] / den
        if pn[j] < keep:
            any_weak = True
        if not pn[j] >= deg:
            pn_min_ok = False
    if not any_weak:
        return v
    use_prev = np.zeros(k, dtype=np.bool_)
    km = mem_ids.shape[0]
    if km:
        pos = np.searchsorted(mem_ids, ids)
        q = np.empty(n)
        for j in range(k):
            pj = pos[j] if pos[j] < km - 1 else km - 1
            found = mem_ids[pj] == ids[j]
            s = 0.0
            for i in range(n):
                s += mem_v[pj, i] * mhat[j, i]
            qq = 0.0
            for i in range(n):
                q[i] = mem_v[pj, i] - s * mhat[j, i]
                qq += q[i] * q[i]
            qn = math.sqrt(qq)
            use = (pn[j] < keep) and found and (qn > deg)
            use_prev[j] = use
            if use:
                den = qn if qn > deg else deg
                for i in range(n):
                    v[j, i] = q[i] / den
    if pn_min_ok:
        return v
    for j in range(k):
        if pn[j] < deg and not use_prev[j]:
            # least aligned world axis (first minimum of |m̂_j|), projected on ⟂ m̂_j
            ax = 0
            best = abs(mhat[j, 0])
            for i in range(1, n):
                a = abs(mhat[j, i])
                if a < best:
                    best = a
                    ax = i
            f = np.empty(n)
            mra = -mhat[j, ax]
            for i in range(n):
                f[i] = mra * mhat[j, i]
            f[ax] += 1.0
            ff = 0.0
            for i in range(n):
                ff += f[i] * f[i]
            fn = math.sqrt(ff)
            for i in range(n):
                v[j, i] = f[i] / fn
    return v


@kernel
def _active(sigma, goal, diff, dist, dhat, dmin, ids, ov, mem_ids, mem_v, prm):
    """numpy: SpatiotemporalTube._active. Returns (k, idx, theta, g3, velocity, mem_ids,
    mem_v): k = 0 when nothing is active (numpy: None; memory cleared). numpy's
    d = diff.take(idx), dh, di and gap are read in place (diff[idx[r]], floored as numpy
    floors them), not copied. ``ov``: obstacle velocities (the relative side choice)."""
    n = sigma.shape[0]
    d_act = prm[P_DACT_MAX]
    velocity = np.zeros(n)
    if not dmin <= d_act:
        e1 = np.empty(0)
        return (0, np.empty(0, dtype=np.int64), e1, e1, velocity,
                np.empty(0, dtype=np.int64), np.empty((0, n)), 0.0)
    rho_min = prm[P_RHO_MIN]
    k2 = prm[P_K2]
    k3 = prm[P_K3]
    keep = prm[P_KEEP_SIN]
    m = dhat.shape[0]
    k = 0
    for j in range(m):
        if dhat[j] <= _row_act(ids, j, prm):
            k += 1
    idx = np.empty(k, dtype=np.int64)
    ids_a = np.empty(k, dtype=np.int64)
    theta = np.empty(k)
    g3 = np.empty(k)
    di = np.empty(k)  # ‖σ − o_j‖ (floored)
    floor = dmin - rho_min <= prm[P_GAP_FLOOR]  # = min_j gap_j: at/inside a margin
    gfl = prm[P_GAP_FLOOR]
    dfl = prm[P_DIST_FLOOR]
    stiff = 0.0  # 0 where the cap is off (numpy: _stiffness_of), e.g. in tube_rollouts
    use_stiff = prm[P_STIFF] > 0.0
    r = 0
    for j in range(m):
        a_j = _row_act(ids, j, prm)
        if not dhat[j] <= a_j:
            continue
        idx[r] = j
        ids_a[r] = ids[j]
        dh = dhat[j]
        gap = dh - rho_min
        dj = dist[j]
        if floor:  # np.maximum(x, floor)
            if gap < gfl:
                gap = gfl
            if dh < gfl:
                dh = gfl
            if dj < dfl:
                dj = dfl
        di[r] = dj
        th = 1.0 / dh - 1.0 / a_j
        theta[r] = th
        g3_r = gap * gap * gap
        g3[r] = g3_r
        if use_stiff:  # numpy: tube._stiffness (the same terms, summed in row order)
            stiff += k2 * (th * 3.0 * dj / (g3_r * gap) + dj / (g3_r * dh * dh)) + k3 * (
                th / dj + 1.0 / (dh * dh))
        r += 1
    gn = _hypot(goal)
    has_goal = gn > prm[P_GOAL_FLOOR]
    ghat = np.zeros(n)
    c = np.empty(k)
    if has_goal:
        inv = 1.0 / gn
        for i in range(n):
            ghat[i] = goal[i] * inv
    relative = has_goal and prm[P_RELW] > 0.0
    if has_goal and not relative:
        qmin_ok = True
        for r in range(k):
            j = idx[r]
            s = 0.0
            for i in range(n):
                s += diff[j, i] * ghat[i]
            c[r] = s / di[r]
            if not 1.0 - c[r] * c[r] >= keep * keep:
                qmin_ok = False
        if qmin_ok:
            # folded sum: α ĝ + Σ_j β_j (σ − o_j) (numpy: the same fold); v_j stored
            # materialised with the formula numpy's _memory uses for the lazy memory.
            v = np.empty((k, n))
            sum_ts = 0.0
            for r in range(k):
                j = idx[r]
                s_ = math.sqrt(1.0 - c[r] * c[r])
                ts = theta[r] / s_
                beta = theta[r] * (k2 / g3[r]) - ts * (k3 * c[r] / di[r])
                for i in range(n):
                    velocity[i] += beta * diff[j, i]
                sum_ts += ts
                cd = c[r] / di[r]
                for i in range(n):
                    v[r, i] = (ghat[i] - cd * diff[j, i]) / s_
            alpha = k3 * sum_ts
            for i in range(n):
                velocity[i] += alpha * ghat[i]
            mi, mv = _remember(ids_a, v)
            return k, idx, theta, g3, velocity, mi, mv, stiff
    mhat = np.empty((k, n))
    for r in range(k):
        j = idx[r]
        for i in range(n):
            mhat[r, i] = diff[j, i] / di[r]
    if relative:
        v = _relative_tangents(ghat, mhat, idx, ids_a, ov, mem_ids, mem_v, prm, c)
    else:
        v = _tangents(ghat, mhat, ids_a, mem_ids, mem_v, has_goal, c, has_goal, keep,
                      prm[P_DEG_SIN])
    for r in range(k):
        j = idx[r]
        for i in range(n):
            velocity[i] += theta[r] * (k2 * (diff[j, i] / g3[r]) + k3 * v[r, i])
    mi, mv = _remember(ids_a, v)
    return k, idx, theta, g3, velocity, mi, mv, stiff


@kernel
def _relative_tangents(ghat, mhat, idx, ids_a, ov, mem_ids, mem_v, prm, c):
    """numpy: SpatiotemporalTube._relative_tangents (docs/tube.md T12).
    v_j = P⊥m_j(ĝ + w s_j r̂_j + λ e_L) normalised, r_j = σ̇_prev − ȯ_j (σ̇_prev: the tick
    velocity in the state vector, the last tick's), s_j = min(‖r_j‖/full, 1), e_L the side
    direction of the look-ahead's label L (_side_direction; nothing for L = 0); the
    goal/hysteresis tangent where that projection is shorter than P_REL_MIN. The caller
    forms the avoidance sum."""
    k = idx.shape[0]
    n = ghat.shape[0]
    relw = prm[P_RELW]
    full = prm[P_REL_FULL]
    pmin = prm[P_REL_MIN]
    vt0 = P_LEN + 3 * n  # tick velocity
    label = int(prm[P_SIDE_LABEL])
    side = np.zeros(n)
    if label != 0:
        _side_direction(ghat, label, side)
        lam = prm[P_SIDE_BIAS]
        for i in range(n):
            side[i] *= lam
    v = np.empty((k, n))
    strong = np.empty(k, dtype=np.bool_)
    all_strong = True
    pref = np.empty(n)
    for r in range(k):
        j = idx[r]
        rn2 = 0.0
        for i in range(n):
            rel_i = prm[vt0 + i] - ov[j, i]
            rn2 += rel_i * rel_i
        rn = math.sqrt(rn2)
        q = full / (rn if rn > 1e-300 else 1e-300)  # numpy: np.minimum(1, full/max(rn, tiny))
        scale = (relw / full) * (q if q < 1.0 else 1.0)
        dot = 0.0
        for i in range(n):
            pref[i] = ghat[i] + scale * (prm[vt0 + i] - ov[j, i]) + side[i]
            dot += pref[i] * mhat[r, i]
        pn2 = 0.0
        for i in range(n):
            pp = pref[i] - dot * mhat[r, i]
            v[r, i] = pp
            pn2 += pp * pp
        ppn = math.sqrt(pn2)
        strong[r] = ppn >= pmin
        if not strong[r]:
            all_strong = False
        den = ppn if ppn > pmin else pmin  # np.maximum(ppn, pmin)
        for i in range(n):
            v[r, i] = v[r, i] / den
    if not all_strong:
        vt = _tangents(ghat, mhat, ids_a, mem_ids, mem_v, True, c, False, prm[P_KEEP_SIN],
                       prm[P_DEG_SIN])
        for r in range(k):
            if not strong[r]:
                for i in range(n):
                    v[r, i] = vt[r, i]
    return v


@kernel
def _side_direction(ghat, label, out):
    """numpy: tube.side_direction. Unit e_L ⟂ ĝ of side label L (look-ahead, T14): 2D
    L = 1/2: ±R90 ĝ; 3D L = 1/2: ±e1, 3/4: ±e2 with e1 the first least-aligned world axis
    projected ⟂ ĝ, e2 = ĝ × e1."""
    n = ghat.shape[0]
    if n == 2:
        sign = 1.0 if label == 1 else -1.0
        out[0] = -sign * ghat[1]
        out[1] = sign * ghat[0]
        return
    ax = 0
    best = abs(ghat[0])
    for i in range(1, n):
        a = abs(ghat[i])
        if a < best:
            best = a
            ax = i
    e1 = np.empty(3)
    for i in range(3):
        e1[i] = -ghat[ax] * ghat[i]
    e1[ax] += 1.0
    en = math.sqrt(e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2])
    for i in range(3):
        e1[i] /= en
    if label <= 2:
        sign = 1.0 if label == 1 else -1.0
        for i in range(3):
            out[i] = sign * e1[i]
        return
    sign = 1.0 if label == 3 else -1.0
    out[0] = sign * (ghat[1] * e1[2] - ghat[2] * e1[1])
    out[1] = sign * (ghat[2] * e1[0] - ghat[0] * e1[2])
    out[2] = sign * (ghat[0] * e1[1] - ghat[1] * e1[0])


@kernel
def _reachable_rows(kst, n, t0, t_obs, c, v, r0, rr, horizon_s):
    """numpy: SpatiotemporalTube._reachable (vehicle mode): the rows that can come within
    the activation distance of the predicted centre within the horizon."""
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


@kernel
def _target_distance(ks, n, target):
    """‖σ − η‖ of a state vector's σ (numpy: _norm(σ − η), same summation order)."""
    d2 = 0.0
    for i in range(n):
        e = ks[P_LEN + n + i] - target[i]
        d2 += e * e
    return math.sqrt(d2)


@kernel
def _rollout_one(kst, t0, near, t_obs, c, v, r0, rr, ids, mem_ids, mem_v, mem_k, label,
                 bias, horizon, step_s, goal, target, out, q, cutoff, weight):
    """One label of tube_rollouts into out[q] (min ρ, or −inf; ‖σ − η‖ at the end, η =
    ``target``), the centre pulled toward ``goal`` (the η slot of the state vector)."""
    n = (kst.shape[0] - P_LEN) // _NVEC
    ks = kst.copy()
    for i in range(n):
        ks[P_LEN + i] = goal[i]
    ks[P_SIDE_LABEL] = label
    ks[P_SIDE_BIAS] = bias
    ks[P_STIFF] = 0.0  # numpy: the rollout clone's params (no stiffness cap, T15)
    mi = mem_ids.copy()
    mv = mem_v.copy()
    mk = mem_k
    res = np.empty(S_LEN)
    centre = np.empty(n)
    velocity = np.empty(n)
    rmin = math.inf
    t = t0
    nr = near
    for k in range(1, horizon + 1):
        t1 = t0 + k * step_s
        status = tube_step(ks, t, t1, nr, t_obs, c, v, r0, rr, ids, mi, mv, mk, res, centre,
                           velocity)
        if status != OK:
            return status
        rho = res[S_RHO]
        dmin = res[S_DMIN]
        if not (rho <= dmin and rho > 0.0 and dmin - kst[P_RHO_MIN] > 0.0):
            rmin = -math.inf
            break
        if rho < rmin:
            rmin = rho
        mk = int(res[S_MEMK])
        nr = res[S_NEAR] != 0.0
        t = t1
        if cutoff > -math.inf and k < horizon:
            lb = _target_distance(ks, n, target) - ks[P_VMAX] * (horizon - k) * step_s * (
                1.0 + 1e-9)
            if rmin - weight * (lb if lb > 0.0 else 0.0) < cutoff:
                rmin = -math.inf
                break
    out[q, 0] = rmin
    out[q, 1] = _target_distance(ks, n, target)
    return OK


@kernel
def tube_rollouts(kst, t0, near, t_obs, c, v, r0, rr, ids, mem_ids, mem_v, mem_k, labels,
                  bias, horizon, step_s, prune, weight, margin, goals, target, out):
    """numpy: SpatiotemporalTube.rollouts. For each of ``labels`` the tube flown
    ``horizon`` steps of ``step_s`` from t0 on copies of its state with that side label
    (weight ``bias``), obstacles as reported (constant velocity; in vehicle mode only those
    that can come within the activation distance within the horizon, _reachable_rows).
    out[q] = (min ρ, or −inf if a step's certificate fails; final ‖σ − η‖, η = ``target``),
    label q's centre pulled toward ``goals[q]`` (T16: a detour, or the goal in force).

    ``prune`` (vehicle mode): branch and bound for the score min ρ − ``weight``·‖σ − η‖;
    labels[0] is flown to the end, a later label stops (min ρ = −inf, ‖σ − η‖ where it
    stopped) once its score bound — min ρ so far − weight · max(0, ‖σ_k − η‖ −
    v_max·(horizon − k)·step_s); min ρ cannot grow and the centre moves at most v_max —
    falls below max(score of labels[0] + ``margin``, best score so far). Returns a status
    code (the first failing step's)."""
    n = (kst.shape[0] - P_LEN) // _NVEC
    if kst[P_VEHICLE] != 0.0 and c.shape[0] > 0:
        idx = _reachable_rows(kst, n, t0, t_obs, c, v, r0, rr, horizon * step_s)
        if idx.shape[0] < c.shape[0]:
            c, v, r0, rr, ids = c[idx], v[idx], r0[idx], rr[idx], ids[idx]
    for q in range(labels.shape[0]):
        cutoff = -math.inf
        if prune and q > 0:
            cutoff = out[0, 0] - weight * out[0, 1] + margin
            for p in range(q):
                sp = out[p, 0] - weight * out[p, 1]
                if sp > cutoff:
                    cutoff = sp
        status = _rollout_one(kst, t0, near, t_obs, c, v, r0, rr, ids, mem_ids, mem_v, mem_k,
                              labels[q], bias, horizon, step_s, goals[q], target, out, q,
                              cutoff, weight)
        if status != OK:
            return status
    return OK


# --------------------------------------------------------------------------------------
# Integration pieces (numpy: the methods of SpatiotemporalTube with the same names)
# --------------------------------------------------------------------------------------


@kernel
def _speed_bound(goal, a, has_a, tau, reach, prm):
    """numpy: SpatiotemporalTube._speed_bound."""
    gain = prm[P_P] / (prm[P_TC] - tau) if reach else prm[P_STAY]
    vb = gain * _hypot(goal)
    if has_a:
        vb += _hypot(a)
    return vb


@kernel
def _propose(sigma, goal, a, has_a, tau, h, reach, max_disp, prm):
    """numpy: SpatiotemporalTube._propose (max_disp NaN = None). (σ', clipped, Δσ, ‖Δσ‖)."""
    n = sigma.shape[0]
    if reach:
        rem = prm[P_TC] - tau
        shrink = 0.0 if h >= rem else ((rem - h) / rem) ** prm[P_P]
    else:
        shrink = math.exp(-prm[P_STAY] * h)
    f = 1.0 - shrink
    dl = np.empty(n)
    for i in range(n):
        if has_a:
            dl[i] = goal[i] * f + h * a[i]
        else:
            dl[i] = goal[i] * f
    dn = _hypot(dl)
    clipped = False
    if max_disp == max_disp and dn > max_disp:
        kk = max_disp / dn
        for i in range(n):
            dl[i] = dl[i] * kk
        dn = max_disp
    if prm[P_VEHICLE] != 0.0:
        limit = prm[P_VMAX] * h
        if dn > limit:
            kk = limit / dn
            for i in range(n):
                dl[i] = dl[i] * kk
            dn = limit
            clipped = True
    cand = np.empty(n)
    for i in range(n):
        cand[i] = sigma[i] + dl[i]
    return cand, clipped, dl, dn


@kernel
def _accel_limit(disp, h, amax, cvel):
    """numpy: SpatiotemporalTube._accel_limit. (binds, Δσ, ‖Δσ‖, σ̇); binds False = None."""
    n = disp.shape[0]
    inv_h = 1.0 / h
    budget = amax * h
    dv = np.empty(n)
    for i in range(n):
        dv[i] = disp[i] * inv_h - cvel[i]
    dvn = _hypot(dv)
    ol = np.empty(n)
    vl = np.empty(n)
    if dvn <= budget:
        return False, ol, 0.0, vl
    kk = budget / dvn
    for i in range(n):
        vl[i] = cvel[i] + dv[i] * kk
        ol[i] = vl[i] * h
    return True, ol, _hypot(ol), vl


@kernel
def _brakes(diff, dist, dhat, dmin, vel, h, amax, v, rr, rates, so_max, ids, prm):
    """numpy: SpatiotemporalTube._brakes (screen, then every active obstacle). ``so_max``:
    the caller has run _closing_speeds."""
    m = dhat.shape[0]
    d_act = prm[P_DACT_MAX]
    rho_min = prm[P_RHO_MIN]
    if m == 0 or not dmin <= d_act:
        return True
    big_c = (_hypot(vel) + so_max) * (1.0 + 1e-9)
    if dmin - rho_min > big_c * big_c * (0.5 / amax) + big_c * h:
        return True
    n = vel.shape[0]
    dfl = prm[P_DIST_FLOOR]
    for j in range(m):
        if not dhat[j] <= _row_act(ids, j, prm):
            continue
        s = 0.0
        for i in range(n):
            s += diff[j, i] * (v[j, i] - vel[i])
        den = dist[j] if dist[j] > dfl else dfl
        c = s / den
        if rates:
            c = c + rr[j]
        gap = dhat[j] - rho_min
        need = c * c * (0.5 / amax) + c * h
        if c > 0.0 and gap <= need:
            return False
    return True


@kernel
def _acceptable(g_diff, g_dist, g_dhat, g_dmin, c_dist, c_dhat, c_dmin, disp, disp_norm,
                h, v, crude, so_max, rho_min):
    """numpy: SpatiotemporalTube._acceptable. ``crude`` is the cheap bound as numpy's
    crude_speed_bound() returns it at this point; ``so_max`` after closing_speeds()."""
    if disp_norm + h * crude < g_dmin - rho_min:
        return True
    if disp_norm + h * so_max < g_dmin - rho_min:
        return True
    m = g_dhat.shape[0]
    n = disp.shape[0]
    if c_dmin - rho_min <= 0.0:
        for j in range(m):
            ge = c_dhat[j] - rho_min
            gs = g_dhat[j] - rho_min
            if not (ge > 0.0 or (gs <= 0.0 and ge >= gs)):
                return False
    for j in range(m):
        ge = c_dhat[j] - rho_min
        gs = g_dhat[j] - rho_min
        if gs <= 0.0 and ge >= gs:  # not_worse
            continue
        wr = 0.0
        rr_ = 0.0
        for i in range(n):
            rel = disp[i] - h * v[j, i]
            wr += g_diff[j, i] * rel
            rr_ += rel * rel
        den = rr_ if rr_ > 1e-300 else 1e-300
        s = -wr / den
        s = s if s > 0.0 else 0.0  # np.maximum(.., 0.0)
        if s != s:
            s = math.nan
        s = s if s < 1.0 else 1.0  # np.minimum(.., 1.0)
        ww = 0.0
        for i in range(n):
            rel = disp[i] - h * v[j, i]
            w = g_diff[j, i] + s * rel
            ww += w * w
        closest = math.sqrt(ww)
        ra = g_dist[j] - g_dhat[j]
        rb = c_dist[j] - c_dhat[j]
        r_hi = ra if ra >= rb else rb
        if not closest - r_hi - rho_min > 0.0:
            return False
    return True


# --------------------------------------------------------------------------------------
# The tick (numpy: SpatiotemporalTube.step, _finish, sample, _negligible_tick)
# --------------------------------------------------------------------------------------


@kernel
def _active_count(dhat, dmin, ids, prm):
    if not dmin <= prm[P_DACT_MAX]:
        return 0
    k = 0
    for j in range(dhat.shape[0]):
        if dhat[j] <= _row_act(ids, j, prm):
            k += 1
    return k


@kernel
def _finish_out(kst, res, centre, velocity, n, sigma, vel, cvel, dhat, dmin, n_sub, flags,
                ids):
    """numpy: SpatiotemporalTube._finish / _certify: commit the state into ``kst``, the
    sample's vectors into ``centre`` / ``velocity``, the certificate numbers into ``res``."""
    ks = P_LEN + n
    for i in range(n):
        kst[ks + i] = sigma[i]
        kst[ks + n + i] = cvel[i]
        kst[ks + 2 * n + i] = vel[i]
        centre[i] = sigma[i]
        velocity[i] = vel[i]
    res[S_RHO] = _radius_from_dhat(dhat, dmin, kst[P_RHO_MAX], kst[P_NU], kst[P_CUTOFF],
                                   kst[P_PRUNE_MIN])
    res[S_DMIN] = dmin
    res[S_NSUB] = n_sub
    res[S_FLAGS] = flags
    res[S_ACTIVE] = _active_count(dhat, dmin, ids, kst)
    res[S_NEAR] = 1.0 if _near(dhat, dmin, ids, kst) else 0.0


@kernel
def _last_resort(sigma, g_diff, g_dist, g_dhat, has_terms, theta, g3, t_idx, tau, h, seg,
                 seg_end, t_obs, c, v, r0, rr, r_static, rates, inflate, so, so_done, so_max,
                 prm):
    """numpy: SpatiotemporalTube._last_resort: pure repulsion or hold, whichever leaves the
    larger minimum gap. Returns (σ', diff, dist, d̂, min d̂, t_end, so_done, so_max); a bad
    min d̂ (NaN / −inf) is returned at once (numpy raises there)."""
    n = sigma.shape[0]
    t_end = tau + h if h < seg else seg_end
    push = np.zeros(n)
    dfl = prm[P_DIST_FLOOR]
    if has_terms and theta.shape[0]:  # Σ_j θ_j m_j (numpy: (θ / gap³) @ d, d = diff[idx])
        for r in range(theta.shape[0]):
            w = theta[r] / g3[r]
            j = t_idx[r]
            for i in range(n):
                push[i] += w * g_diff[j, i]
    else:
        j = 0
        best = g_dhat[0]
        for r in range(1, g_dhat.shape[0]):  # np.argmin: first minimum
            if g_dhat[r] < best:
                best = g_dhat[r]
                j = r
        den = g_dist[j] if g_dist[j] > dfl else dfl
        for i in range(n):
            push[i] = g_diff[j, i] / den
    pp = 0.0
    for i in range(n):
        pp += push[i] * push[i]
    pn = math.sqrt(pp)
    if pn > 0.0:
        if prm[P_VEHICLE] != 0.0:
            speed = prm[P_VMAX]
        else:
            if not so_done:  # numpy: ob.closing_speeds()
                so_max = _closing_speeds(v, rr, rates, so)
                so_done = True
            speed = max(prm[P_FALLBACK_SPEED], 2.0 * so_max)
        kk = speed * h / pn
        cand = np.empty(n)
        for i in range(n):
            cand[i] = sigma[i] + push[i] * kk
        a_diff, a_dist, a_dhat, a_dmin = _pass(cand, t_end, t_obs, c, v, r0, rr, r_static,
                                               rates, inflate)
        if _bad(a_dmin):
            return cand, a_diff, a_dist, a_dhat, a_dmin, t_end, so_done, so_max
        b_diff, b_dist, b_dhat, b_dmin = _pass(sigma, t_end, t_obs, c, v, r0, rr, r_static,
                                               rates, inflate)
        if _bad(b_dmin):
            return sigma.copy(), b_diff, b_dist, b_dhat, b_dmin, t_end, so_done, so_max
        if not b_dmin > a_dmin:
            return cand, a_diff, a_dist, a_dhat, a_dmin, t_end, so_done, so_max
        return sigma.copy(), b_diff, b_dist, b_dhat, b_dmin, t_end, so_done, so_max
    b_diff, b_dist, b_dhat, b_dmin = _pass(sigma, t_end, t_obs, c, v, r0, rr, r_static, rates,
                                           inflate)
    return sigma.copy(), b_diff, b_dist, b_dhat, b_dmin, t_end, so_done, so_max


@kernel
def tube_sample(kst, tau, t_obs, c, v, r0, rr, ids, dt_w, out):
    """numpy: sample / _negligible_tick (the pass and the certificate numbers at ``tau``,
    σ from ``kst``). out[0:S_LEN] gets rho, dmin, 0, 0, active, near, tau. Returns a status
    code. With a workspace the faces are added first (``dt_w``: the tick length they are
    sized for, 0 for a sample)."""
    if kst[P_WS] != 0.0:
        n = (kst.shape[0] - P_LEN) // _NVEC
        status = _faces_inputs_ok(n, c, v, r0, rr, ids)
        if status != OK:
            return status
        c2, v2, r2, rr2, ids2 = _augment(c, v, r0, rr, ids, kst, n, dt_w)
        return _tube_sample(kst, tau, t_obs, c2, v2, r2, rr2, ids2, out)
    return _tube_sample(kst, tau, t_obs, c, v, r0, rr, ids, out)


@kernel
def _tube_sample(kst, tau, t_obs, c, v, r0, rr, ids, out):
    prm = kst
    n = (kst.shape[0] - P_LEN) // _NVEC
    sigma = kst[P_LEN + n:P_LEN + 2 * n]
    m = r0.shape[0]
    if not math.isfinite(t_obs):
        return ERR_VALUES
    rates = False
    for j in range(m):
        if rr[j] != 0.0:
            rates = True
            break
    inflate = prm[P_INFLATE]
    r_static = r0 + inflate if inflate else r0
    crude = _crude_speed_bound(v, rr, rates) if m else 0.0
    if not _screen(c, v, r0, rr, crude):
        return ERR_VALUES
    _diff, _dist, dhat, dmin = _pass(sigma, tau, t_obs, c, v, r0, rr, r_static, rates,
                                     inflate)
    out[S_TAU] = tau
    if _bad(dmin):
        return ERR_DIST
    out[S_RHO] = _radius_from_dhat(dhat, dmin, prm[P_RHO_MAX], prm[P_NU], prm[P_CUTOFF],
                                   prm[P_PRUNE_MIN])
    out[S_DMIN] = dmin
    out[S_NSUB] = 0.0
    out[S_FLAGS] = 0.0
    out[S_ACTIVE] = _active_count(dhat, dmin, ids, prm)
    out[S_NEAR] = 1.0 if _near(dhat, dmin, ids, prm) else 0.0
    return OK


@kernel
def tube_step(kst, t0, t_s, near, t_obs, c, v, r0, rr, ids, mem_ids, mem_v, mem_k, res,
              centre, velocity):
    """The compiled tick: with a workspace the faces of X are added to the obstacles first
    (_augment), then _tube_step (below)."""
    if kst[P_WS] != 0.0:
        n = (kst.shape[0] - P_LEN) // _NVEC
        status = _faces_inputs_ok(n, c, v, r0, rr, ids)
        if status != OK:
            return status
        c2, v2, r2, rr2, ids2 = _augment(c, v, r0, rr, ids, kst, n, t_s - t0)
        return _tube_step(kst, t0, t_s, near, t_obs, c2, v2, r2, rr2, ids2, mem_ids, mem_v,
                          mem_k, res, centre, velocity)
    return _tube_step(kst, t0, t_s, near, t_obs, c, v, r0, rr, ids, mem_ids, mem_v, mem_k,
                      res, centre, velocity)


@kernel
def _tube_step(kst, t0, t_s, near, t_obs, c, v, r0, rr, ids, mem_ids, mem_v, mem_k, res,
               centre, velocity):
    """numpy: SpatiotemporalTube.step after its time checks (dt > 0 and not negligible).

    ``kst``: parameter vector, then η, σ(t0), σ̇ state, tick velocity (n each; see
    state_vector); σ, σ̇ and the tick velocity are overwritten on success. ``near``: the
    fast-path skip flag. The v_j memory: ``mem_ids[:mem_k]`` (sorted), ``mem_v[:mem_k]``;
    capacity ≥ the number of obstacles, overwritten with the new memory. Out: ``res``
    (S_LEN: rho, min d̂, sub-steps, flags, active count, near, error time, memory size),
    ``centre`` and ``velocity`` (n each: the sample's; the candidate centre on ERR_CENTRE).
    Returns a status code (OK / ERR_*); on an error nothing is committed."""
    prm = kst
    n = (kst.shape[0] - P_LEN) // _NVEC
    eta = kst[P_LEN:P_LEN + n]
    sigma0 = kst[P_LEN + n:P_LEN + 2 * n].copy()
    cvel0 = kst[P_LEN + 2 * n:P_LEN + 3 * n]
    m = r0.shape[0]
    b = 0
    out = res
    if not _shapes_ok(n, c, v, r0, rr, ids):
        return ERR_SHAPE
    if mem_ids.shape[0] < m or mem_v.shape[0] < m or mem_v.shape[1] != n:
        return ERR_CAPACITY
    if not math.isfinite(t_obs):
        return ERR_VALUES
    dt = t_s - t0
    rho_min = prm[P_RHO_MIN]
    frac = prm[P_FRAC]
    t_c = prm[P_TC]
    d_act = prm[P_DACT_MAX]  # the screens (numpy: self._d_act); rows: _row_act
    vehicle = prm[P_VEHICLE] != 0.0
    vmax = prm[P_VMAX]
    amax = prm[P_AMAX]
    has_amax = amax == amax
    max_sub = int(prm[P_MAXSUB])
    t_eps = prm[P_T_EPS]
    inflate = prm[P_INFLATE]
    # ---- _Obs ----
    rates = False
    for j in range(m):
        if rr[j] != 0.0:
            rates = True
            break
    r_static = r0 + inflate if inflate else r0
    crude = _crude_speed_bound(v, rr, rates) if m else 0.0
    if not _screen(c, v, r0, rr, crude):
        return ERR_VALUES
    so = np.empty(m)
    so_done = False
    so_max = 0.0
    mids = mem_ids[:mem_k]  # views: read only; _active returns new arrays
    mv = mem_v[:mem_k]
    reach = t0 < t_c
    cvel = cvel0  # (never written in place: only rebound to new arrays below)
    tick_limited = False
    tick_overridden = False
    # ---- fast path (numpy: the block before the general path in step) ----
    if not near and not (reach and t_s > t_c):
        goal = np.empty(n)
        for i in range(n):
            goal[i] = eta[i] - sigma0[i]
        cand, clipped, disp, disp_norm = _propose(sigma0, goal, goal, False, t0, dt, reach,
                                                  math.nan, prm)
        if not math.isfinite(disp_norm):
            centre[:] = cand
            return ERR_CENTRE
        if has_amax:
            binds, ldisp, ldn, _lv = _accel_limit(disp, dt, amax, cvel)
            if binds:
                disp = ldisp
                disp_norm = ldn
                for i in range(n):
                    cand[i] = sigma0[i] + disp[i]
                tick_limited = True
        _g_diff, _g_dist, g_dhat, g_dmin = _pass(cand, t_s, t_obs, c, v, r0, rr, r_static,
                                                 rates, inflate)
        out[b + S_TAU] = t_s
        if _bad(g_dmin):
            return ERR_DIST
        take = m == 0
        if not take:
            travel = disp_norm + crude * dt
            dmin_start_lb = g_dmin - travel
            if not _has_walls(ids, prm):
                nothing_active = dmin_start_lb > prm[P_DACT]
            else:
                nothing_active = _slack(g_dhat, ids, prm) - travel > 0.0
            if nothing_active:
                vb = vmax if vehicle else _speed_bound(goal, goal, False, t0, reach, prm)
                gmin_lb = dmin_start_lb - rho_min
                if frac * gmin_lb >= (vb + crude) * dt and travel < gmin_lb:
                    take = True
                    mids = np.empty(0, dtype=np.int64)
                    mv = np.empty((0, n))
        if take:
            vel = np.empty(n)
            inv_dt = 1.0 / dt
            for i in range(n):
                vel[i] = disp[i] * inv_dt
            if has_amax:
                cvel = vel
            flags = (F_LIMITED if clipped else 0) + (F_ACCEL_LIMITED if tick_limited else 0)
            _finish_out(kst, res, centre, velocity, n, cand, vel, cvel, g_dhat, g_dmin, 1,
                        flags, ids)
            out[b + S_MEMK] = _store_memory(mids, mv, mem_ids, mem_v)
            return OK
        tick_limited = False
    # ---- general path ----
    geo_diff, geo_dist, geo_dhat, geo_dmin = _pass(sigma0, t0, t_obs, c, v, r0, rr, r_static,
                                                   rates, inflate)
    out[b + S_TAU] = t0
    if _bad(geo_dmin):
        return ERR_DIST
    h_floor = dt / max_sub
    sigma = sigma0  # (never written in place)
    tau = t0
    n_sub = 0
    exhausted = False
    limited = False
    fallback = False
    goal = np.empty(n)
    while True:
        reach = tau < t_c
        split = reach and t_s > t_c
        seg_end = t_c if split else t_s
        seg = seg_end - tau
        if seg <= t_eps * max(1.0, abs(seg_end)):
            if split:
                tau = t_c
                continue
            break
        for i in range(n):
            goal[i] = eta[i] - sigma[i]
        k_act, t_idx, theta, g3, a, mids, mv, stiff = _active(
            sigma, goal, geo_diff, geo_dist, geo_dhat, geo_dmin, ids, v, mids, mv, prm)
        has_a = k_act > 0
        last = n_sub >= max_sub - (2 if split else 1)
        gmin = geo_dmin - rho_min
        if m == 0 or math.isinf(gmin):
            h = seg
        else:
            vb = vmax if vehicle else _speed_bound(goal, a, has_a, tau, reach, prm)
            cb = so_max if so_done else crude  # numpy: ob.crude_speed_bound()
            if gmin <= 0.0:
                h = h_floor
            elif frac * gmin >= (vb + cb) * seg:
                h = seg
            else:
                if not so_done:
                    so_max = _closing_speeds(v, rr, rates, so)
                    so_done = True
                if vehicle:
                    tight = _speed_bound(goal, a, has_a, tau, reach, prm)
                    if has_amax:
                        tight = max(tight, _hypot(cvel) + amax * seg)
                    vb = min(vb, tight)
                if frac * gmin >= (vb + so_max) * seg:
                    h = seg
                else:
                    mn = math.inf
                    for j in range(m):
                        den = vb + so[j]
                        den = den if den > 1e-300 else 1e-300
                        x = (geo_dhat[j] - rho_min) / den
                        if x != x:
                            mn = math.nan
                            break
                        if x < mn:
                            mn = x
                    h = frac * mn
        # numpy: the stiffness cap (T15)
        if prm[P_STIFF] > 0.0 and k_act > 0 and stiff > 0.0:
            h_cap = prm[P_STIFF] / stiff
            if h_cap < 4.0 * h_floor:
                h_cap = 4.0 * h_floor
            if h_cap < h:
                h = h_cap
        h_rule = h
        if last:
            if h < seg:
                exhausted = True
            h = seg
        else:
            if h < h_floor and h < seg:
                h = h_floor
                exhausted = True
            if h > seg:
                h = seg
        halvings = 0
        new_vel = np.empty(n) if has_amax else cvel  # σ̇ applied over this sub-step
        have_new_vel = False
        over = False
        while True:
            max_disp = math.nan
            if h > h_rule and gmin > 0.0:
                cap = frac * gmin - h * so_max  # (so_max = 0.0 until computed, as numpy's)
                if cap > 0.0:
                    max_disp = cap
            a_h = a
            if prm[P_STIFF] > 0.0 and k_act > 0 and h * stiff > prm[P_STIFF]:
                # numpy: the avoidance velocity scaled to h·L_eff = c (T15)
                kk = prm[P_STIFF] / (h * stiff)
                a_h = np.empty(n)
                for i in range(n):
                    a_h[i] = a[i] * kk
            cand, clipped, disp, dn = _propose(sigma, goal, a_h, has_a, tau, h, reach,
                                               max_disp, prm)
            t_end = tau + h if h < seg else seg_end
            binds = False
            if has_amax:
                binds, ldisp, ldn, _lv = _accel_limit(disp, h, amax, cvel)
                if binds and (max_disp != max_disp or ldn <= max_disp):
                    lcand = np.empty(n)
                    for i in range(n):
                        lcand[i] = sigma[i] + ldisp[i]
                    l_diff, l_dist, l_dhat, l_dmin = _pass(lcand, t_end, t_obs, c, v, r0,
                                                           rr, r_static, rates, inflate)
                    if _bad(l_dmin):
                        out[b + S_TAU] = t_end
                        return ERR_DIST
                    lvel = np.empty(n)
                    inv_h = 1.0 / h
                    for i in range(n):
                        lvel[i] = ldisp[i] * inv_h
                    ok_b = True
                    if m != 0 and l_dmin <= d_act:  # numpy: _brakes reads so_max
                        if not so_done:
                            so_max = _closing_speeds(v, rr, rates, so)
                            so_done = True
                        ok_b = _brakes(l_diff, l_dist, l_dhat, l_dmin, lvel, h, amax, v,
                                       rr, rates, so_max, ids, prm)
                    if ok_b:
                        ok_a = m == 0
                        if not ok_a:
                            cb = so_max if so_done else crude
                            if not so_done and not ldn + h * cb < geo_dmin - rho_min:
                                so_max = _closing_speeds(v, rr, rates, so)
                                so_done = True
                            ok_a = _acceptable(geo_diff, geo_dist, geo_dhat, geo_dmin,
                                               l_dist, l_dhat, l_dmin, ldisp, ldn, h, v,
                                               cb, so_max, rho_min)
                        if ok_a:
                            cand = lcand
                            disp = ldisp
                            dn = ldn
                            c_diff, c_dist, c_dhat, c_dmin = l_diff, l_dist, l_dhat, l_dmin
                            tick_limited = True
                            for i in range(n):
                                new_vel[i] = (cand[i] - sigma[i]) * inv_h
                            have_new_vel = True
                            break
                over = binds
            c_diff, c_dist, c_dhat, c_dmin = _pass(cand, t_end, t_obs, c, v, r0, rr, r_static,
                                                   rates, inflate)
            if _bad(c_dmin):
                out[b + S_TAU] = t_end
                return ERR_DIST
            ok_a = m == 0
            if not ok_a:
                cb = so_max if so_done else crude
                if not so_done and not dn + h * cb < geo_dmin - rho_min:
                    so_max = _closing_speeds(v, rr, rates, so)
                    so_done = True
                ok_a = _acceptable(geo_diff, geo_dist, geo_dhat, geo_dmin, c_dist, c_dhat,
                                   c_dmin, disp, dn, h, v, cb, so_max, rho_min)
            if ok_a:
                break
            if last or halvings >= prm[P_MAX_HALV]:
                (cand, c_diff, c_dist, c_dhat, c_dmin, t_lr, so_done,
                 so_max) = _last_resort(
                    sigma, geo_diff, geo_dist, geo_dhat, has_a, theta, g3, t_idx, tau, h, seg,
                    seg_end, t_obs, c, v, r0, rr, r_static, rates, inflate, so, so_done, so_max,
                    prm)
                if _bad(c_dmin):
                    out[b + S_TAU] = t_lr
                    return ERR_DIST
                clipped = False
                fallback = True
                over = False
                have_new_vel = False
                break
            h *= 0.5
            halvings += 1
            exhausted = True
        limited = limited or clipped
        if has_amax:
            if not have_new_vel:
                inv_h = 1.0 / h
                for i in range(n):
                    new_vel[i] = (cand[i] - sigma[i]) * inv_h
                if fallback and not over:
                    smax = 0.0
                    dvv = 0.0
                    for i in range(n):
                        if abs(sigma[i]) > smax or abs(sigma[i]) != abs(sigma[i]):
                            smax = abs(sigma[i])
                        dv = new_vel[i] - cvel[i]
                        dvv += dv * dv
                    tol = amax * h * 1e-9 + 1e-15 * (1.0 + smax) / h
                    over = math.sqrt(dvv) > amax * h + tol
                if over:
                    tick_overridden = True
            cvel = new_vel
        sigma = cand
        geo_diff, geo_dist, geo_dhat, geo_dmin = c_diff, c_dist, c_dhat, c_dmin
        tau = seg_end if h >= seg else tau + h
        n_sub += 1
    # ---- _finish ----
    vel = np.empty(n)
    for i in range(n):
        vel[i] = sigma[i] - sigma0[i]  # Δσ first, then σ̇ = Δσ · (1/dt) in place
    if not math.isfinite(_hypot(vel)):
        centre[:] = sigma
        return ERR_CENTRE
    inv_dt = 1.0 / dt
    for i in range(n):
        vel[i] = vel[i] * inv_dt
    flags = ((F_EXHAUSTED if exhausted else 0) + (F_LIMITED if limited else 0)
             + (F_FALLBACK if fallback else 0) + (F_ACCEL_LIMITED if tick_limited else 0)
             + (F_OVERRIDDEN if tick_overridden else 0))
    _finish_out(kst, res, centre, velocity, n, sigma, vel, cvel, geo_dhat, geo_dmin, n_sub,
                flags, ids)
    out[b + S_MEMK] = _store_memory(mids, mv, mem_ids, mem_v)
    return OK


@kernel
def _store_memory(mids, mv, mem_ids, mem_v):
    """Write the tick's final v_j memory into the caller's buffers; returns its size."""
    k = mids.shape[0]
    for r in range(k):
        mem_ids[r] = mids[r]
        for i in range(mv.shape[1]):
            mem_v[r, i] = mv[r, i]
    return k


STEP_ENTRY: Any = None  # tube_step's compiled entry point (load), for tube.py's hot path


def load() -> None:
    """Compile (first use in an environment, ~17-26 s) or load from numba's on-disk cache
    (~1 s) the three entry points, then lock them (no further specialisation is compiled: a
    call with other dtypes raises TypeError, tube.py converts the inputs and retries).

    The obstacle arrays are typed with any memory layout ("A": views work, at the cost of
    stride arithmetic), the tube's own buffers as C-contiguous. ``STEP_ENTRY`` is the
    compiled step's C entry point: calling it skips numba's type dispatch (~0.5 µs a tick)
    but checks only dtypes while unboxing, not the number of dimensions, so its caller
    must check those (tube.py: ``SpatiotemporalTube._step_kernel``)."""
    global STEP_ENTRY
    if not HAVE_NUMBA:
        return
    from numba import types as nbt

    f1c = nbt.Array(nbt.float64, 1, "C")
    f2c = nbt.Array(nbt.float64, 2, "C")
    f1a = nbt.Array(nbt.float64, 1, "A")
    f2a = nbt.Array(nbt.float64, 2, "A")
    i1a = nbt.Array(nbt.int64, 1, "A")
    i1c = nbt.Array(nbt.int64, 1, "C")
    f64 = nbt.float64
    step_sig = (f1c, f64, f64, nbt.boolean, f64, f2a, f2a, f1a, f1a, i1a, i1c, f2c, nbt.int64,
                f1c, f1c, f1c)
    sample_sig = (f1c, f64, f64, f2a, f2a, f1a, f1a, i1a, f64, f1c)
    rollout_sig = (f1c, f64, nbt.boolean, f64, f2a, f2a, f1a, f1a, i1a, i1c, f2c, nbt.int64,
                   i1c, f64, nbt.int64, f64, nbt.boolean, f64, f64, f2c, f1c, f2c)
    step: Any = tube_step
    sample: Any = tube_sample
    rollout: Any = tube_rollouts
    step.compile(step_sig)
    sample.compile(sample_sig)
    rollout.compile(rollout_sig)
    step.disable_compile()
    sample.disable_compile()
    rollout.disable_compile()
    STEP_ENTRY = step.overloads[step_sig].entry_point
