"""Centre dynamics of the tube (paper §3, eq. (6)-(7)): the avoidance term
Σ_j θ_j (k2 m_j/gap_j³ + k3 v_j) of the active obstacles, with the v_j memory, and the
vehicle-mode limits on one sub-step: the speed bound, the proposed displacement (goal term
with the prescribed-time shrink, clipped to v_max·h), the centre acceleration limit (T11)
and the brake check on the accel-limited candidate.

Pure functions of arrays (numba kernels); where the numpy oracle
tests/core/_tube_reference.py has the same rule, the docstring names it.
"""

# The kernels are numba functions on numpy arrays and scalars, deliberately unannotated (numba
# types them from the call).
# mypy: disable-error-code="no-untyped-def,no-untyped-call"

from __future__ import annotations

import math

import numpy as np

from stt_offboard.core._jit import kernel
from stt_offboard.core.tube_geometry import _hypot, _relative_tangents, _row_act, _tangents
from stt_offboard.core.tube_layout import (
    P_DACT_MAX,
    P_DEG_SIN,
    P_DIST_FLOOR,
    P_GAP_FLOOR,
    P_GOAL_FLOOR,
    P_K2,
    P_K3,
    P_KEEP_SIN,
    P_P,
    P_RELW,
    P_RHO_MIN,
    P_STAY,
    P_STIFF,
    P_TC,
    P_VEHICLE,
    P_VMAX,
    share_cache_stamp,
)

# --------------------------------------------------------------------------------------
# The avoidance term of (6): θ_j (7), m_j, v_j, and the v_j memory (T5)
# --------------------------------------------------------------------------------------


@kernel
def _active(sigma, goal, diff, dist, dhat, dmin, ids, ov, mem_ids, mem_v, prm):
    """The avoidance term of (6), Σ_j θ_j (k2 m_j + k3 v_j), m_j = (σ − o_j)/gap_j³, over
    the active rows. Returns (k, idx, theta, g3, velocity, mem_ids, mem_v, stiff): k = 0
    when nothing is active (memory cleared); velocity = the term; the new v_j memory; the
    stiffness bound L (T15). σ − o_j is read in place (diff[idx[r]]), not copied. ``ov``:
    obstacle velocities (T12). Oracle: tests/core/_tube_reference.py
    SpatiotemporalTube._active."""
    n = sigma.shape[0]
    d_act = prm[P_DACT_MAX]
    velocity = np.zeros(n)
    if not dmin <= d_act:
        e1 = np.empty(0)
        return (0, np.empty(0, dtype=np.int64), e1, e1, velocity,
                np.empty(0, dtype=np.int64), np.empty((0, n)), 0.0)
    k2 = prm[P_K2]
    k3 = prm[P_K3]
    keep = prm[P_KEEP_SIN]
    k, idx, ids_a, theta, g3, di, stiff = _active_rows(dist, dhat, dmin, ids, prm)
    gn = _hypot(goal)
    has_goal = gn > prm[P_GOAL_FLOOR]
    ghat = np.zeros(n)
    c = np.empty(k)
    if has_goal:
        inv = 1.0 / gn
        for i in range(n):
            ghat[i] = goal[i] * inv
    relative = has_goal and prm[P_RELW] > 0.0
    if has_goal and not relative and _goal_cosines(diff, idx, di, ghat, keep, c):
        v = _folded_avoidance(diff, idx, theta, g3, di, c, ghat, k2, k3, velocity)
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
def _active_rows(dist, dhat, dmin, ids, prm):
    """The rows _active sums over (d̂_j ≤ their activation distance, T3):
    (k, idx, ids, θ_j (7), gap_j³, ‖σ − o_j‖, stiffness L_eff (T15; 0 when off)), the gaps,
    d̂ and distances floored when the centre is at/inside a margin."""
    rho_min = prm[P_RHO_MIN]
    k2 = prm[P_K2]
    k3 = prm[P_K3]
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
    stiff = 0.0  # 0 where the cap is off (T15), e.g. in tube_rollouts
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
        if use_stiff:  # L: docs/tube.md T15's row-wise Jacobian bound, summed in row order
            stiff += k2 * (th * 3.0 * dj / (g3_r * gap) + dj / (g3_r * dh * dh)) + k3 * (
                th / dj + 1.0 / (dh * dh))
        r += 1
    return k, idx, ids_a, theta, g3, di, stiff


@kernel
def _goal_cosines(diff, idx, di, ghat, keep, c):
    """c_j = m̂_j·ĝ of every active row into ``c``; True when the goal's share ⟂ m_j is at
    least ``keep`` for all of them (then _active folds the sum, _folded_avoidance)."""
    n = ghat.shape[0]
    qmin_ok = True
    for r in range(idx.shape[0]):
        j = idx[r]
        s = 0.0
        for i in range(n):
            s += diff[j, i] * ghat[i]
        c[r] = s / di[r]
        if not 1.0 - c[r] * c[r] >= keep * keep:
            qmin_ok = False
    return qmin_ok


@kernel
def _folded_avoidance(diff, idx, theta, g3, di, c, ghat, k2, k3, velocity):
    """The avoidance term when every v_j is the plain projection (ĝ − c_j m̂_j)/s_j,
    s_j = √(1 − c_j²) (no hysteresis): α ĝ + Σ_j β_j (σ − o_j), α = k3 Σ_j θ_j/s_j,
    β_j = θ_j (k2/gap_j³ − k3 c_j/(s_j ‖σ − o_j‖)), added into ``velocity``; returns the
    v_j rows (for the memory)."""
    k = idx.shape[0]
    n = ghat.shape[0]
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
    return v


@kernel
def _remember(ids_a, v):
    """The v_j memory (T5): ids sorted (stable) with their v_j rows, for _keep_previous."""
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



# --------------------------------------------------------------------------------------
# One sub-step of (6): speed bound, proposal, acceleration limit (T11), brakes
# --------------------------------------------------------------------------------------


@kernel
def _speed_bound(goal, a, has_a, tau, reach, prm):
    """Bound V on ‖σ̇‖ over a sub-step from ``tau`` (T6): the exact goal solution's start
    speed, (k1 t_c/(t_c − τ) or the stay gain)·‖η − σ‖, plus ‖avoidance velocity‖.
    Oracle: tests/core/_tube_reference.py SpatiotemporalTube._speed_bound."""
    gain = prm[P_P] / (prm[P_TC] - tau) if reach else prm[P_STAY]
    vb = gain * _hypot(goal)
    if has_a:
        vb += _hypot(a)
    return vb



@kernel
def _propose(sigma, goal, a, has_a, tau, h, reach, max_disp, prm):
    """σ after one sub-step of (6): goal term exact, (η − σ)(1 − ((t_c − τ − h)/(t_c −
    τ))^{k1 t_c}) (stay phase: 1 − e^{−g h}; T6, T7), avoidance h·a (explicit Euler),
    capped to ``max_disp`` (NaN: no cap), vehicle mode clipped to v_max·h (T2).
    (σ', clipped, Δσ, ‖Δσ‖). Oracle: tests/core/_tube_reference.py
    SpatiotemporalTube._propose."""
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
    """Centre acceleration limit (T11): σ̇ = σ̇_prev + clip_norm(Δσ/h − σ̇_prev, a_c h).
    (binds, Δσ, ‖Δσ‖, σ̇); binds False: the rest unset, the caller keeps Δσ bit for bit."""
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
    """Braking envelope (T11): every active obstacle keeps gap_j > c_j²/(2 a_c) + c_j h,
    c_j = −û_j·(σ̇ − ȯ_j) + ρ̇_o,j (a screen with c ≤ ‖σ̇‖ + so_max first). ``so_max``: the
    caller has run _closing_speeds. Oracle: tests/core/_tube_reference.py
    SpatiotemporalTube._brakes."""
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



share_cache_stamp(globals())
