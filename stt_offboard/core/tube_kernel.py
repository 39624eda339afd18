"""Compiled (numba) kernels of ``SpatiotemporalTube.step`` / ``sample`` / ``rollouts``
(tube.py): the stateful entry points, the top layer of the kernel.

The kernel is the tube's one implementation (tube.py holds the state and calls it);
without numba ``_jit.kernel`` leaves the same functions plain Python. The tests check it
against the independent oracle tests/core/_tube_reference.py and the golden recordings
(tests/core/test_golden.py). Its layers, one module each, import one way (tube_layout.py
says what is where): tube_layout (vectors, status codes, the shared cache stamp) →
tube_geometry (distances, radius (9)/(15), tangents) → tube_obstacles (screens, speed bounds,
workspace faces) → tube_dynamics ((6)-(7), the vehicle-mode limits) → tube_certificate
(sub-step rule and acceptance) → this module. Loops sum in a fixed order and ``_hypot``
(√Σx², scaled when it would over/underflow) stands in for ``math.hypot``, so compiled and
plain runs agree bit for bit. Errors are returned as status codes; tube.py raises the
``ValueError`` s (it calls the validation functions, which build the messages).

The parameter / state / result vector layouts, the status codes and param_vector /
state_vector live in tube_layout.py and are re-exported here (tube.py reads them as
``tube_kernel.<name>``).
"""

# The kernels are numba functions on numpy arrays and scalars, deliberately unannotated (numba
# types them from the call); the Python-facing helpers are annotated.
# mypy: disable-error-code="no-untyped-def,no-untyped-call"

from __future__ import annotations

import math
from typing import Any

import numpy as np

from stt_offboard.core._jit import HAVE_NUMBA, kernel, release_link_ir
from stt_offboard.core.tube_certificate import (
    _applied_velocity,
    _certificate_numbers,
    _clamp_substep,
    _commit,
    _fast_path_certified,
    _finish_out,
    _store_memory,
    _substep,
    _substep_length,
    _tick_flags,
)
from stt_offboard.core.tube_dynamics import _accel_limit, _active, _propose
from stt_offboard.core.tube_geometry import _bad, _pass
from stt_offboard.core.tube_layout import (
    _NVEC,
    ERR_CAPACITY,
    ERR_CENTRE,
    ERR_DIST,
    ERR_IDS,
    ERR_SHAPE,
    ERR_VALUES,
    F_ACCEL_LIMITED,
    F_EXHAUSTED,
    F_FALLBACK,
    F_LIMITED,
    F_OVERRIDDEN,
    NOT_TAKEN,
    OK,
    P_AMAX,
    P_INFLATE,
    P_LEN,
    P_MAXSUB,
    P_RHO_MIN,
    P_SIDE_BIAS,
    P_SIDE_LABEL,
    P_STIFF,
    P_T_EPS,
    P_TC,
    P_VEHICLE,
    P_VMAX,
    P_WS,
    S_ACTIVE,
    S_DMIN,
    S_FLAGS,
    S_LEN,
    S_MEMK,
    S_NEAR,
    S_NSUB,
    S_RHO,
    S_TAU,
    param_vector,
    share_cache_stamp,
    state_vector,
)
from stt_offboard.core.tube_obstacles import (
    _augment,
    _faces_inputs_ok,
    _reachable_rows,
    _screened,
    _shapes_ok,
)

__all__ = [
    "ERR_CAPACITY", "ERR_CENTRE", "ERR_DIST", "ERR_IDS", "ERR_SHAPE", "ERR_VALUES",
    "F_ACCEL_LIMITED", "F_EXHAUSTED", "F_FALLBACK", "F_LIMITED", "F_OVERRIDDEN", "HAVE_NUMBA",
    "OK", "P_LEN", "P_SIDE_BIAS", "P_SIDE_LABEL", "STEP_ENTRY", "S_ACTIVE", "S_DMIN",
    "S_FLAGS", "S_LEN", "S_MEMK", "S_NEAR", "S_NSUB", "S_RHO", "S_TAU", "load",
    "param_vector", "state_vector", "tube_rollouts", "tube_sample", "tube_step",
]

# --------------------------------------------------------------------------------------
# The tick (SpatiotemporalTube.step)
# --------------------------------------------------------------------------------------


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
    """The tick after tube.py's time checks (dt > 0 and not negligible): the input
    checks, then the fast path (_fast_path) or the sub-steps (_general_path).

    ``kst``: parameter vector, then η, σ(t0), σ̇ state, tick velocity (n each; see
    state_vector); σ, σ̇ and the tick velocity are overwritten on success. ``near``: the
    fast-path skip flag. The v_j memory: ``mem_ids[:mem_k]`` (sorted), ``mem_v[:mem_k]``;
    capacity ≥ the number of obstacles, overwritten with the new memory. Out: ``res``
    (S_LEN: rho, min d̂, sub-steps, flags, active count, near, error time, memory size),
    ``centre`` and ``velocity`` (n each: the sample's; the candidate centre on ERR_CENTRE).
    Returns a status code (OK / ERR_*); on an error nothing is committed."""
    n = (kst.shape[0] - P_LEN) // _NVEC
    sigma0 = kst[P_LEN + n:P_LEN + 2 * n].copy()
    m = r0.shape[0]
    if not _shapes_ok(n, c, v, r0, rr, ids):
        return ERR_SHAPE
    if mem_ids.shape[0] < m or mem_v.shape[0] < m or mem_v.shape[1] != n:
        return ERR_CAPACITY
    if not math.isfinite(t_obs):
        return ERR_VALUES
    ok, rates, r_static, crude = _screened(c, v, r0, rr, kst[P_INFLATE])  # screen, T4 radii, s_o
    if not ok:
        return ERR_VALUES
    mids = mem_ids[:mem_k]  # views: read only; _active returns new arrays
    mv = mem_v[:mem_k]
    reach = t0 < kst[P_TC]
    if not near and not (reach and t_s > kst[P_TC]):
        status = _fast_path(kst, sigma0, t0, t_s, reach, t_obs, c, v, r0, rr, r_static, rates,
                            crude, ids, mids, mv, mem_ids, mem_v, res, centre, velocity)
        if status != NOT_TAKEN:
            return status
    return _general_path(kst, sigma0, t0, t_s, t_obs, c, v, r0, rr, r_static, rates, crude,
                         ids, mids, mv, mem_ids, mem_v, res, centre, velocity)


@kernel
def _fast_path(kst, sigma0, t0, t_s, reach, t_obs, c, v, r0, rr, r_static, rates, crude, ids,
               mids, mv, mem_ids, mem_v, res, centre, velocity):
    """The fast path (docs/tube.md, most ticks). The whole tick as one sub-step of
    (6) without the avoidance term (accel-limited, T11), taken when no obstacle can be
    active along it (_fast_path_certified). Returns OK (taken, committed), an ERR_* code,
    or NOT_TAKEN."""
    n = sigma0.shape[0]
    eta = kst[P_LEN:P_LEN + n]
    cvel = kst[P_LEN + 2 * n:P_LEN + 3 * n]
    dt = t_s - t0
    amax = kst[P_AMAX]
    has_amax = amax == amax
    tick_limited = False
    goal = np.empty(n)
    for i in range(n):
        goal[i] = eta[i] - sigma0[i]
    cand, clipped, disp, disp_norm = _propose(sigma0, goal, goal, False, t0, dt, reach,
                                              math.nan, kst)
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
                                             rates, kst[P_INFLATE])
    res[S_TAU] = t_s
    if _bad(g_dmin):
        return ERR_DIST
    if r0.shape[0] != 0:
        if not _fast_path_certified(goal, disp_norm, g_dhat, g_dmin, crude, dt, t0, reach,
                                    ids, kst):
            return NOT_TAKEN
        mids = np.empty(0, dtype=np.int64)
        mv = np.empty((0, n))
    vel = np.empty(n)
    inv_dt = 1.0 / dt
    for i in range(n):
        vel[i] = disp[i] * inv_dt
    if has_amax:
        cvel = vel
    flags = _tick_flags(False, clipped, False, tick_limited, False)
    _finish_out(kst, res, centre, velocity, n, cand, vel, cvel, g_dhat, g_dmin, 1, flags, ids)
    res[S_MEMK] = _store_memory(mids, mv, mem_ids, mem_v)
    return OK


@kernel
def _general_path(kst, sigma0, t0, t_s, t_obs, c, v, r0, rr, r_static, rates, crude, ids,
                  mids, mv, mem_ids, mem_v, res, centre, velocity):
    """The general path (T6, T7). Sub-steps of (6) from t0 to t_s (split at t_c): the
    avoidance term (_active), the sub-step rule (_substep_length, _clamp_substep), a
    certified sub-step (_substep), σ̇ under a_c (_applied_velocity); then _commit.
    The sub-step loop's state (σ, τ, σ̇, the flags, the closing speeds) lives here only."""
    n = sigma0.shape[0]
    eta = kst[P_LEN:P_LEN + n]
    cvel = kst[P_LEN + 2 * n:P_LEN + 3 * n]  # (never written in place: only rebound)
    dt = t_s - t0
    t_c = kst[P_TC]
    has_amax = kst[P_AMAX] == kst[P_AMAX]
    max_sub = int(kst[P_MAXSUB])
    inflate = kst[P_INFLATE]
    so = np.empty(r0.shape[0])  # closing speeds s_o,j, computed at most once (so_done)
    so_done = False
    so_max = 0.0
    geo_diff, geo_dist, geo_dhat, geo_dmin = _pass(sigma0, t0, t_obs, c, v, r0, rr, r_static,
                                                   rates, inflate)
    res[S_TAU] = t0
    if _bad(geo_dmin):
        return ERR_DIST
    h_floor = dt / max_sub
    sigma = sigma0  # (never written in place)
    tau = t0
    n_sub = 0
    exhausted = limited = fallback = tick_limited = tick_overridden = False
    goal = np.empty(n)
    while True:
        reach = tau < t_c
        split = reach and t_s > t_c
        seg_end = t_c if split else t_s
        seg = seg_end - tau
        if seg <= kst[P_T_EPS] * max(1.0, abs(seg_end)):
            if split:
                tau = t_c
                continue
            break
        for i in range(n):
            goal[i] = eta[i] - sigma[i]
        k_act, t_idx, theta, g3, a, mids, mv, stiff = _active(
            sigma, goal, geo_diff, geo_dist, geo_dhat, geo_dmin, ids, v, mids, mv, kst)
        has_a = k_act > 0
        last = n_sub >= max_sub - (2 if split else 1)
        gmin = geo_dmin - kst[P_RHO_MIN]
        h_rule, so_done, so_max = _substep_length(goal, a, has_a, k_act, stiff, tau, reach,
                                                  seg, h_floor, gmin, geo_dhat, cvel, v, rr,
                                                  rates, crude, so, so_done, so_max, kst)
        h, short = _clamp_substep(h_rule, seg, h_floor, last)
        new_vel = np.empty(n) if has_amax else cvel  # σ̇ applied over this sub-step
        (status, cand, c_diff, c_dist, c_dhat, c_dmin, h, clipped, fell_back, over,
         have_new_vel, accel_limited, halved, so_done, so_max) = _substep(
            sigma, goal, a, has_a, k_act, stiff, theta, g3, t_idx, tau, h, h_rule, seg,
            seg_end, reach, last, gmin, geo_diff, geo_dist, geo_dhat, geo_dmin, cvel, new_vel,
            t_obs, c, v, r0, rr, r_static, rates, inflate, crude, so, so_done, so_max, ids,
            kst, res)
        if status != OK:
            return status
        exhausted = exhausted or short or halved
        fallback = fallback or fell_back
        tick_limited = tick_limited or accel_limited
        limited = limited or clipped
        if has_amax:
            cvel, overridden = _applied_velocity(sigma, cand, h, cvel, new_vel, have_new_vel,
                                                 fallback, over, kst[P_AMAX])
            tick_overridden = tick_overridden or overridden
        sigma = cand
        geo_diff, geo_dist, geo_dhat, geo_dmin = c_diff, c_dist, c_dhat, c_dmin
        tau = seg_end if h >= seg else tau + h
        n_sub += 1
    flags = _tick_flags(exhausted, limited, fallback, tick_limited, tick_overridden)
    return _commit(kst, sigma, sigma0, dt, cvel, geo_dhat, geo_dmin, n_sub, flags, ids, mids,
                   mv, mem_ids, mem_v, res, centre, velocity)


# --------------------------------------------------------------------------------------
# The sample (SpatiotemporalTube.sample, and a tick too short to integrate)
# --------------------------------------------------------------------------------------


@kernel
def tube_sample(kst, tau, t_obs, c, v, r0, rr, ids, dt_w, out):
    """Γ at ``tau`` without a sub-step, for sample and a negligible tick (the pass and
    the certificate numbers at ``tau``, σ from ``kst``). out[0:S_LEN] gets rho, dmin, 0, 0,
    active, near, tau. Returns a status code. With a workspace the faces are added first
    (``dt_w``: the tick length they are sized for, 0 for a sample)."""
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
    """tube_sample after the workspace faces: the pass at ``tau`` and the certificate
    numbers (no sub-step, no flags)."""
    prm = kst
    n = (kst.shape[0] - P_LEN) // _NVEC
    sigma = kst[P_LEN + n:P_LEN + 2 * n]
    if not math.isfinite(t_obs):
        return ERR_VALUES
    inflate = prm[P_INFLATE]
    ok, rates, r_static, _crude = _screened(c, v, r0, rr, inflate)
    if not ok:
        return ERR_VALUES
    _diff, _dist, dhat, dmin = _pass(sigma, tau, t_obs, c, v, r0, rr, r_static, rates,
                                     inflate)
    out[S_TAU] = tau
    if _bad(dmin):
        return ERR_DIST
    _certificate_numbers(out, dhat, dmin, 0.0, 0.0, ids, prm)
    return OK


# --------------------------------------------------------------------------------------
# Rollouts of the look-ahead (T14, T16; SpatiotemporalTube.rollouts)
# --------------------------------------------------------------------------------------


@kernel
def _target_distance(ks, n, target):
    """‖σ − η‖ of a state vector's σ (√Σe², summed in index order)."""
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
    ks[P_STIFF] = 0.0  # predictions without the stiffness cap (T15)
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
    """The look-ahead's predictions (T14, T16). For each of ``labels`` the tube flown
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



share_cache_stamp(globals())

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
    # Entry kernels first, each released as soon as it is loaded so that the next load reuses
    # the memory (_jit.release_link_ir). tube_step keeps its IR: _rollout_one calls it.
    for dispatcher, sig in ((rollout, rollout_sig), (sample, sample_sig), (step, step_sig)):
        dispatcher.compile(sig)
        dispatcher.disable_compile()
        if dispatcher is not step:
            release_link_ir(dispatcher)
    STEP_ENTRY = step.overloads[step_sig].entry_point


