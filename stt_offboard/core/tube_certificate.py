"""The tube's certificate (paper §3, docs/tube.md "sub-steps"): how long a sub-step of (6)
may be (the sub-step rule: frac·gap ≥ (v_b + s_o)·h, the stiffness cap T15), whether a
proposed sub-step is accepted (the gaps at its end and along it, the swept gap), the last
resort when none is, the σ̇ bookkeeping of the acceleration limit (T11), and the numbers
and flags of the certificate a tick reports.

Pure functions of arrays (numba kernels; docs/tube.md "Safe in discrete time", steps 3-5).
The tick that strings them together is tube_kernel._tube_step.
"""

# The kernels are numba functions on numpy arrays and scalars, deliberately unannotated (numba
# types them from the call).
# mypy: disable-error-code="no-untyped-def,no-untyped-call"

from __future__ import annotations

import math

import numpy as np

from stt_offboard.core._jit import kernel
from stt_offboard.core.tube_dynamics import _accel_limit, _brakes, _propose, _speed_bound
from stt_offboard.core.tube_geometry import (
    _active_count,
    _bad,
    _has_walls,
    _hypot,
    _near,
    _pass,
    _radius_from_dhat,
    _slack,
)
from stt_offboard.core.tube_layout import (
    ERR_CENTRE,
    ERR_DIST,
    F_ACCEL_LIMITED,
    F_EXHAUSTED,
    F_FALLBACK,
    F_LIMITED,
    F_OVERRIDDEN,
    OK,
    P_AMAX,
    P_CUTOFF,
    P_DACT,
    P_DACT_MAX,
    P_DIST_FLOOR,
    P_FALLBACK_SPEED,
    P_FRAC,
    P_LEN,
    P_MAX_HALV,
    P_NU,
    P_PRUNE_MIN,
    P_RHO_MAX,
    P_RHO_MIN,
    P_STIFF,
    P_VEHICLE,
    P_VMAX,
    S_ACTIVE,
    S_DMIN,
    S_FLAGS,
    S_MEMK,
    S_NEAR,
    S_NSUB,
    S_RHO,
    S_TAU,
    share_cache_stamp,
)
from stt_offboard.core.tube_obstacles import _closing_speeds

# --------------------------------------------------------------------------------------
# The sub-step rule (T6: no sub-step closes more than frac of a gap; T15: h ≤ c/L)
# --------------------------------------------------------------------------------------


@kernel
def _fast_path_certified(goal, disp_norm, g_dhat, g_dmin, crude, dt, t0, reach, ids, prm):
    """The fast path's test (docs/tube.md). The whole tick is one certified sub-step: no obstacle
    can have been active along it (the start's d̂ bounded from the end's by the travel) and
    the sub-step rule holds for the tick."""
    travel = disp_norm + crude * dt
    dmin_start_lb = g_dmin - travel
    if not _has_walls(ids, prm):
        nothing_active = dmin_start_lb > prm[P_DACT]
    else:
        nothing_active = _slack(g_dhat, ids, prm) - travel > 0.0
    if nothing_active:
        vb = prm[P_VMAX] if prm[P_VEHICLE] != 0.0 else _speed_bound(goal, goal, False, t0,
                                                                    reach, prm)
        gmin_lb = dmin_start_lb - prm[P_RHO_MIN]
        if prm[P_FRAC] * gmin_lb >= (vb + crude) * dt and travel < gmin_lb:
            return True
    return False


@kernel
def _substep_length(goal, a, has_a, k_act, stiff, tau, reach, seg, h_floor, gmin, geo_dhat,
                    cvel, v, rr, rates, crude, so, so_done, so_max, prm):
    """The sub-step rule (T6). The longest h ≤ seg with frac·gap_j ≥ (v_b + s_o,j)·h
    (the cheap bounds first, the per-row closing speeds only when needed), then the
    stiffness cap (T15). Returns (h, so_done, so_max); ``so`` filled when computed."""
    m = geo_dhat.shape[0]
    frac = prm[P_FRAC]
    vehicle = prm[P_VEHICLE] != 0.0
    amax = prm[P_AMAX]
    if m == 0 or math.isinf(gmin):
        h = seg
    else:
        vb = prm[P_VMAX] if vehicle else _speed_bound(goal, a, has_a, tau, reach, prm)
        cb = so_max if so_done else crude  # the cheap bound until the so_j are computed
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
                if amax == amax:
                    tight = max(tight, _hypot(cvel) + amax * seg)
                vb = min(vb, tight)
            if frac * gmin >= (vb + so_max) * seg:
                h = seg
            else:
                rho_min = prm[P_RHO_MIN]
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
    # the stiffness cap (T15): h ≤ c/L, never below 4 h_floor
    if prm[P_STIFF] > 0.0 and k_act > 0 and stiff > 0.0:
        h_cap = prm[P_STIFF] / stiff
        if h_cap < 4.0 * h_floor:
            h_cap = 4.0 * h_floor
        if h_cap < h:
            h = h_cap
    return h, so_done, so_max


@kernel
def _clamp_substep(h, seg, h_floor, last):
    """The sub-step budget. The last allowed sub-step takes the rest of the segment, others
    at least h_floor = dt / max_substeps and at most the segment. Returns (h, exhausted:
    the rule's h was overridden)."""
    exhausted = False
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
    return h, exhausted


# --------------------------------------------------------------------------------------
# Sub-step acceptance (T6): exact re-check, halving, last resort
# --------------------------------------------------------------------------------------


@kernel
def _substep(sigma, goal, a, has_a, k_act, stiff, theta, g3, t_idx, tau, h, h_rule, seg,
             seg_end, reach, last, gmin, geo_diff, geo_dist, geo_dhat, geo_dmin, cvel, new_vel,
             t_obs, c, v, r0, rr, r_static, rates, inflate, crude, so, so_done, so_max, ids,
             prm, res):
    """One certified sub-step of the tick. Propose (6) over h (the accel-limited candidate
    first, T11), accept it (_accept), else halve h up to _MAX_HALVINGS times, then the last
    resort. Returns (status, σ', its diff, dist, d̂, min d̂, h, clipped, last resort taken,
    over, new_vel written, accel-limited, halved, so_done, so_max); on ERR_DIST the time is
    in res[S_TAU]. ``new_vel``: the σ̇ this sub-step applies (written when accel-limited)."""
    n = sigma.shape[0]
    frac = prm[P_FRAC]
    amax = prm[P_AMAX]
    has_amax = amax == amax
    halvings = 0
    halved = False
    over = False
    while True:
        max_disp = math.nan
        if h > h_rule and gmin > 0.0:
            cap = frac * gmin - h * so_max  # budget-floor cap (so_max = 0.0 until computed)
            if cap > 0.0:
                max_disp = cap
        a_h = a
        if prm[P_STIFF] > 0.0 and k_act > 0 and h * stiff > prm[P_STIFF]:
            # the avoidance velocity scaled to h·L_eff = c (T15)
            kk = prm[P_STIFF] / (h * stiff)
            a_h = np.empty(n)
            for i in range(n):
                a_h[i] = a[i] * kk
        cand, clipped, disp, dn = _propose(sigma, goal, a_h, has_a, tau, h, reach, max_disp,
                                           prm)
        t_end = tau + h if h < seg else seg_end
        if has_amax:
            binds, ldisp, ldn, _lv = _accel_limit(disp, h, amax, cvel)
            if binds and (max_disp != max_disp or ldn <= max_disp):
                (status, ok, lcand, l_diff, l_dist, l_dhat, l_dmin, so_done,
                 so_max) = _limited_trial(sigma, ldisp, ldn, h, t_end, amax, geo_diff,
                                          geo_dist, geo_dhat, geo_dmin, t_obs, c, v, r0, rr,
                                          r_static, rates, inflate, crude, so, so_done,
                                          so_max, ids, prm)
                if status != OK:
                    res[S_TAU] = t_end
                    return (status, lcand, l_diff, l_dist, l_dhat, l_dmin, h, clipped, False,
                            over, False, False, halved, so_done, so_max)
                if ok:
                    inv_h = 1.0 / h
                    for i in range(n):
                        new_vel[i] = (lcand[i] - sigma[i]) * inv_h
                    return (OK, lcand, l_diff, l_dist, l_dhat, l_dmin, h, clipped, False,
                            over, True, True, halved, so_done, so_max)
            over = binds
        c_diff, c_dist, c_dhat, c_dmin = _pass(cand, t_end, t_obs, c, v, r0, rr, r_static,
                                               rates, inflate)
        if _bad(c_dmin):
            res[S_TAU] = t_end
            return (ERR_DIST, cand, c_diff, c_dist, c_dhat, c_dmin, h, clipped, False, over,
                    False, False, halved, so_done, so_max)
        ok_a, so_done, so_max = _accept(geo_diff, geo_dist, geo_dhat, geo_dmin, c_dist,
                                        c_dhat, c_dmin, disp, dn, h, v, rr, rates, crude, so,
                                        so_done, so_max, prm[P_RHO_MIN])
        if ok_a:
            return (OK, cand, c_diff, c_dist, c_dhat, c_dmin, h, clipped, False, over, False,
                    False, halved, so_done, so_max)
        if last or halvings >= prm[P_MAX_HALV]:
            (cand, c_diff, c_dist, c_dhat, c_dmin, t_lr, so_done, so_max) = _last_resort(
                sigma, geo_diff, geo_dist, geo_dhat, has_a, theta, g3, t_idx, tau, h, seg,
                seg_end, t_obs, c, v, r0, rr, r_static, rates, inflate, so, so_done, so_max,
                prm)
            status = OK
            if _bad(c_dmin):
                res[S_TAU] = t_lr
                status = ERR_DIST
            return (status, cand, c_diff, c_dist, c_dhat, c_dmin, h, False, True, False,
                    False, False, halved, so_done, so_max)
        h *= 0.5
        halvings += 1
        halved = True


@kernel
def _limited_trial(sigma, ldisp, ldn, h, t_end, amax, geo_diff, geo_dist, geo_dhat, geo_dmin,
                   t_obs, c, v, r0, rr, r_static, rates, inflate, crude, so, so_done, so_max,
                   ids, prm):
    """The accel-limited candidate σ + Δσ_lim (T11): accepted when it can still
    brake before every active obstacle (_brakes) and passes _accept. Returns (status,
    accepted, σ', its diff, dist, d̂, min d̂, so_done, so_max)."""
    n = sigma.shape[0]
    m = r0.shape[0]
    lcand = np.empty(n)
    for i in range(n):
        lcand[i] = sigma[i] + ldisp[i]
    l_diff, l_dist, l_dhat, l_dmin = _pass(lcand, t_end, t_obs, c, v, r0, rr, r_static,
                                           rates, inflate)
    if _bad(l_dmin):
        return ERR_DIST, False, lcand, l_diff, l_dist, l_dhat, l_dmin, so_done, so_max
    lvel = np.empty(n)
    inv_h = 1.0 / h
    for i in range(n):
        lvel[i] = ldisp[i] * inv_h
    ok_b = True
    if m != 0 and l_dmin <= prm[P_DACT_MAX]:  # _brakes reads so_max
        if not so_done:
            so_max = _closing_speeds(v, rr, rates, so)
            so_done = True
        ok_b = _brakes(l_diff, l_dist, l_dhat, l_dmin, lvel, h, amax, v, rr, rates, so_max,
                       ids, prm)
    ok_a = False
    if ok_b:
        ok_a, so_done, so_max = _accept(geo_diff, geo_dist, geo_dhat, geo_dmin, l_dist,
                                        l_dhat, l_dmin, ldisp, ldn, h, v, rr, rates, crude,
                                        so, so_done, so_max, prm[P_RHO_MIN])
    return OK, ok_a, lcand, l_diff, l_dist, l_dhat, l_dmin, so_done, so_max


@kernel
def _accept(geo_diff, geo_dist, geo_dhat, geo_dmin, c_dist, c_dhat, c_dmin, disp, dn, h, v,
            rr, rates, crude, so, so_done, so_max, rho_min):
    """Acceptance of a candidate: _acceptable with the cheap speed bound, the
    closing speeds computed first when the cheap bound does not settle it. Returns
    (accepted, so_done, so_max)."""
    if geo_dhat.shape[0] == 0:
        return True, so_done, so_max
    cb = so_max if so_done else crude
    if not so_done and not dn + h * cb < geo_dmin - rho_min:
        so_max = _closing_speeds(v, rr, rates, so)
        so_done = True
    ok = _acceptable(geo_diff, geo_dist, geo_dhat, geo_dmin, c_dist, c_dhat, c_dmin, disp, dn,
                     h, v, cb, so_max, rho_min)
    return ok, so_done, so_max


@kernel
def _acceptable(g_diff, g_dist, g_dhat, g_dmin, c_dist, c_dhat, c_dmin, disp, disp_norm,
                h, v, crude, so_max, rho_min):
    """Exact re-check of a sub-step (T6): accepted at once when the travel bound
    ‖Δσ‖ + h·s_o is below the smallest start gap; else no gap may reach ≤ 0 (a gap already
    ≤ 0 may not shrink), at the end point and along the segment (closest approach of the
    linear relative motion, against the larger end radius). ``crude``: the cheap speed
    bound (max s_o once computed); ``so_max``: max s_o (0.0 before). Oracle:
    tests/core/_tube_reference.py SpatiotemporalTube._acceptable."""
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



@kernel
def _last_resort(sigma, g_diff, g_dist, g_dhat, has_terms, theta, g3, t_idx, tau, h, seg,
                 seg_end, t_obs, c, v, r0, rr, r_static, rates, inflate, so, so_done, so_max,
                 prm):
    """The last resort (T6): pure repulsion (Σ_j θ_j m_j, else away from the nearest
    obstacle) at the speed limit (paper mode: max(fallback, 2 max s_o)), or hold, whichever
    leaves the larger minimum gap. Returns (σ', diff, dist, d̂, min d̂, t_end, so_done,
    so_max); a bad min d̂ (NaN / −inf) is returned at once (the caller: ERR_DIST). Oracle:
    tests/core/_tube_reference.py SpatiotemporalTube._last_resort."""
    n = sigma.shape[0]
    t_end = tau + h if h < seg else seg_end
    push = np.zeros(n)
    dfl = prm[P_DIST_FLOOR]
    if has_terms and theta.shape[0]:  # Σ_j θ_j m_j, m_j = (σ − o_j)/gap_j³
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
            if not so_done:  # the so_j, at most once a tick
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



# --------------------------------------------------------------------------------------
# σ̇ under the acceleration limit (T11) and the certificate a tick reports
# --------------------------------------------------------------------------------------


@kernel
def _applied_velocity(sigma, cand, h, cvel, new_vel, have_new_vel, fallback, over, amax):
    """The σ̇ state of T11 (acceleration limit on). The σ̇ a sub-step applied
    (``new_vel``, filled here unless the accel-limited candidate did) and whether it
    overrode a_c (F_OVERRIDDEN: the acceleration limit was not kept, e.g. by the last
    resort; rounding tolerated). Returns (σ̇, overridden)."""
    n = sigma.shape[0]
    if have_new_vel:
        return new_vel, False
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
    return new_vel, over


@kernel
def _tick_flags(exhausted, limited, fallback, accel_limited, overridden):
    """The certificate's flag bits (F_*; tube.py decodes them)."""
    return ((F_EXHAUSTED if exhausted else 0) + (F_LIMITED if limited else 0)
            + (F_FALLBACK if fallback else 0) + (F_ACCEL_LIMITED if accel_limited else 0)
            + (F_OVERRIDDEN if overridden else 0))


@kernel
def _certificate_numbers(res, dhat, dmin, n_sub, flags, ids, prm):
    """The certificate's numbers (T8): ρ (15) from d̂, min d̂, sub-steps, flags, the active
    count and the fast-path skip flag into ``res`` (tube.py builds the TubeCertificate)."""
    res[S_RHO] = _radius_from_dhat(dhat, dmin, prm[P_RHO_MAX], prm[P_NU], prm[P_CUTOFF],
                                   prm[P_PRUNE_MIN])
    res[S_DMIN] = dmin
    res[S_NSUB] = n_sub
    res[S_FLAGS] = flags
    res[S_ACTIVE] = _active_count(dhat, dmin, ids, prm)
    res[S_NEAR] = 1.0 if _near(dhat, dmin, ids, prm) else 0.0


@kernel
def _finish_out(kst, res, centre, velocity, n, sigma, vel, cvel, dhat, dmin, n_sub, flags,
                ids):
    """The end of a tick: commit the state into ``kst``, the
    sample's vectors into ``centre`` / ``velocity``, the certificate numbers into ``res``."""
    ks = P_LEN + n
    for i in range(n):
        kst[ks + i] = sigma[i]
        kst[ks + n + i] = cvel[i]
        kst[ks + 2 * n + i] = vel[i]
        centre[i] = sigma[i]
        velocity[i] = vel[i]
    _certificate_numbers(res, dhat, dmin, n_sub, flags, ids, kst)


@kernel
def _commit(kst, sigma, sigma0, dt, cvel, dhat, dmin, n_sub, flags, ids, mids, mv, mem_ids,
            mem_v, res, centre, velocity):
    """The end of the general path: σ̇ = Δσ/dt (ERR_CENTRE if Δσ is not finite,
    the centre in ``centre``), then the state, the certificate and the v_j memory."""
    n = sigma.shape[0]
    vel = np.empty(n)
    for i in range(n):
        vel[i] = sigma[i] - sigma0[i]  # Δσ first, then σ̇ = Δσ · (1/dt) in place
    if not math.isfinite(_hypot(vel)):
        centre[:] = sigma
        return ERR_CENTRE
    inv_dt = 1.0 / dt
    for i in range(n):
        vel[i] = vel[i] * inv_dt
    _finish_out(kst, res, centre, velocity, n, sigma, vel, cvel, dhat, dmin, n_sub, flags, ids)
    res[S_MEMK] = _store_memory(mids, mv, mem_ids, mem_v)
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



share_cache_stamp(globals())
