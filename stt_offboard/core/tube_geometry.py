"""Geometry of the tube (paper §3): norms, the obstacle distances d̂_j, the smooth-minimum
radius (9)/(15), which rows are active (activation distances), and the unit tangents v_j
of the avoidance term (6) with the look-ahead's side directions.

Pure functions of arrays (numba kernels, ``@kernel``; plain Python without numba, bit for
bit the same): loops sum in a fixed order, and ``_hypot`` (√Σx², scaled when it would
over/underflow) stands in for ``math.hypot`` (docs/tube.md "Performance"). The numpy oracle
tests/core/_tube_reference.py (pairwise sums / BLAS) agrees to rounding.
"""

# The kernels are numba functions on numpy arrays and scalars, deliberately unannotated (numba
# types them from the call).
# mypy: disable-error-code="no-untyped-def,no-untyped-call"

from __future__ import annotations

import math

import numpy as np

from stt_offboard.core._jit import kernel
from stt_offboard.core.tube_layout import (
    P_DACT,
    P_DACT_MAX,
    P_DACT_W,
    P_DEG_SIN,
    P_KEEP_SIN,
    P_LEN,
    P_REL_FULL,
    P_REL_MIN,
    P_RELW,
    P_SIDE_BIAS,
    P_SIDE_LABEL,
    P_SKIP,
    share_cache_stamp,
)

# --------------------------------------------------------------------------------------
# Small vector helpers
# --------------------------------------------------------------------------------------


@kernel
def _hypot(x):
    """‖x‖, the kernel's one norm (fixed summation order): √Σx² when that cannot
    over/underflow, else scaled by max|x_i|; inf if any entry is ±inf (as math.hypot), else
    NaN with NaN."""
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
# Distances d̂_j = ‖σ − o_j(τ)‖ − r_j(τ) (radii inflated, T4) and the radius (15) (T1, T9)
# --------------------------------------------------------------------------------------


@kernel
def _pass(sigma, tau, t_obs, c, v, r0, rr, r_static, rates, inflate):
    """One exact distance pass: diff = σ − o_j, dist, d̂ and min d̂ (NaN if any d̂ is NaN)
    with obstacles extrapolated from ``t_obs`` to ``tau`` at constant velocity and radius
    rate (radii ≥ 0, plus the vehicle radius, T4). The caller checks min d̂ (_bad: error).
    Oracle: tests/core/_tube_reference.py SpatiotemporalTube._pass."""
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
    """min d̂ unusable (NaN, or −inf): the caller returns ERR_DIST, tube.py raises."""
    return dmin != dmin or dmin == -math.inf



@kernel
def _radius_from_dhat(dhat, dhat_min, rho_max, nu, cutoff, prune_min):
    """Radius (15): ρ = smoothmin_ν(ρ_max, d̂_1..d̂_m), the log-sum-exp shifted by
    min(ρ_max, min d̂) so it cannot overflow (T1). Obstacles with d̂_j > ρ_max + ``cutoff``
    are left out only when all are (ρ = ρ_max) or in sets larger than ``prune_min`` (T9).
    Oracle: tests/core/_tube_reference.py _radius_from_dhat."""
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



# --------------------------------------------------------------------------------------
# Activation: which rows repel the centre (θ_j > 0 in (7); distances T3, faces of X T13)
# --------------------------------------------------------------------------------------


@kernel
def _row_act(ids, j, prm):
    """Activation distance of row j (T3): the workspace faces (ids < 0) have their own
    (T13)."""
    return prm[P_DACT_W] if ids[j] < 0 else prm[P_DACT]



@kernel
def _has_walls(ids, prm):
    """Some rows (faces of X) have their own activation distance: screen with _slack."""
    if prm[P_DACT_W] == prm[P_DACT]:
        return False
    for j in range(ids.shape[0]):  # noqa: SIM110 (numba: no generator expressions)
        if ids[j] < 0:
            return True
    return False



@kernel
def _slack(dhat, ids, prm):
    """min_j (d̂_j − act_j): ≤ 0 iff some row is active (NaN if any term is NaN)."""
    s = math.inf
    for j in range(dhat.shape[0]):
        x = dhat[j] - _row_act(ids, j, prm)
        if x < s or x != x:
            s = x
    return s



@kernel
def _near(dhat, dmin, ids, prm):
    """The fast-path skip flag: the tick ended within P_SKIP of an activation distance,
    so the next tick goes straight to the general path (performance only)."""
    if not _has_walls(ids, prm):
        return dmin <= prm[P_DACT] + prm[P_SKIP]
    return _slack(dhat, ids, prm) <= prm[P_SKIP]



@kernel
def _active_count(dhat, dmin, ids, prm):
    if not dmin <= prm[P_DACT_MAX]:
        return 0
    k = 0
    for j in range(dhat.shape[0]):
        if dhat[j] <= _row_act(ids, j, prm):
            k += 1
    return k



# --------------------------------------------------------------------------------------
# Tangents v_j ⟂ m_j of the avoidance term (6), side directions of the look-ahead (T14)
# --------------------------------------------------------------------------------------


@kernel
def _tangents(ghat, mhat, ids, mem_ids, mem_v, has_goal, c, known, keep, deg):
    """Tangents of (6) (T5): unit v_j ⟂ m_j toward the goal, with the per-id hysteresis
    memory (_keep_previous) and the world-axis tangent where the goal gives no direction
    (_axis_tangent). ``known``: c_j = m̂_j·ĝ given by the caller (else computed here).
    Oracle: tests/core/_tube_reference.py _tangents."""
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
    use_prev = _keep_previous(mhat, ids, mem_ids, mem_v, pn, keep, deg, v)
    if pn_min_ok:
        return v
    for j in range(k):
        if pn[j] < deg and not use_prev[j]:
            _axis_tangent(mhat, j, v)
    return v


@kernel
def _keep_previous(mhat, ids, mem_ids, mem_v, pn, keep, deg, v):
    """The hysteresis of _tangents (T5). Where the goal's share ⟂ m_j is weak (pn_j < keep) and
    the id has a remembered v_j, row j of ``v`` becomes that v_j re-projected ⟂ m_j
    (normalised). Returns which rows did."""
    k = mhat.shape[0]
    n = mhat.shape[1]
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
    return use_prev


@kernel
def _axis_tangent(mhat, j, v):
    """The degenerate case of _tangents (goal along m_j, nothing remembered): row j of
    ``v`` = the least aligned world axis (first minimum of |m̂_j|), projected ⟂ m̂_j."""
    n = mhat.shape[1]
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


@kernel
def _relative_tangents(ghat, mhat, idx, ids_a, ov, mem_ids, mem_v, prm, c):
    """Tangents with the relative-velocity side choice (T12, docs/tube.md).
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
        q = full / (rn if rn > 1e-300 else 1e-300)  # s_j r̂_j = min(1, full/‖r_j‖) r_j/full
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
    """Unit e_L ⟂ ĝ of side label L (look-ahead, T14; tube.side_direction wraps it): 2D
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



share_cache_stamp(globals())
