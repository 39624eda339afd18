"""Vehicle-level collision guard: a braking envelope on the vehicle itself (deviation C7).

Why. The paper's guarantee is a chain: the tube Γ(t) avoids every obstacle (Theorem 3.1, and
the per-tick certificate T8 checks it), and the funnel keeps the vehicle inside Γ(t)
(Theorem 4.1). The second link assumes an ideal vehicle. A quad with a 5 m/s² limit and 50 ms
of lag cannot follow a centre that reverses at 1.5 m/s within a tick or two among obstacles
(docs/funnel.md, "2D quad: why it collides"); e₁ passes 1, and from then on nothing in the
funnel knows where the obstacles are. Every Table-2 collision left at 6e4dbc6 was of this kind.
The guard closes that gap with the one thing the funnel does not use: the obstacle reports.

What. For every obstacle j (ball B(o_j, R_j), velocity w_j, radius rate Ṙ_j) and every face of
the workspace box X (static), with n_j the unit normal pointing from the constraint to the
vehicle::

    g_j = ‖x − o_j‖ − R_j − r_v − margin          (faces: distance to the face − r_v − margin)
    s_j = −(v − w_j)·n_j + Ṙ_j                     (closing speed, > 0 when approaching)

Order 2 (acceleration command u): if u were passed through, the lag τ would go by with the
closing acceleration c_j = max(0, −u·n_j) still acting (closing speed s_j + c_j τ, gap
g_j − s_j τ − c_j τ²/2 after it); stopping from there takes the deceleration
a_j = (s_j + c_j τ)²/(2 max(g_j − s_j τ − c_j τ²/2, 1 mm)) (∞ once g_j ≤ 0 while closing).
Where a_j > f·a_b (f = ``trigger_fraction``, a_b = ``brake_accel_mps2``) the command's
component along n_j is raised to min(a_j, a_b); the constraints are applied from the least to
the most urgent, so the most urgent one holds exactly before the vehicle's acceleration limits
are re-applied, braking first: over the horizontal limit the most urgent constraint's
component is kept and the rest shortened; then up/down.
Order 1 (velocity command): the commanded closing speed −(u − w_j)·n_j + Ṙ_j is capped at
max(g_j, 0)/t_h (t_h = ``contact_time_s``), least to most urgent, then the speed limits.

Where the vehicle is inside a certified tube and not closing fast, nothing changes (the
envelope is not near): the paper's behaviour. ``SttMethod(guard=None)`` and the paper presets
switch it off. It is not a proof: several constraints can ask for opposite pushes (a vehicle
squeezed between two obstacles), and then the last one wins; the benchmark counts what is left.

Two implementations of the same rule (the project's pattern, core/_jit.py): the numpy reference
``guard_reference`` and the compiled ``_guard_kernel`` (default when numba imports); tests
check they agree. Constraint order is the same in both (obstacles in report order, then the
faces axis by axis, lower face first) and ties in urgency keep that order.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from stt_offboard.core._jit import HAVE_NUMBA, KernelChoice, kernel, resolve_kernel
from stt_offboard.core.types import (
    FloatArray,
    GuardOutput,
    GuardParams,
    ObstacleSet,
    VehicleLimits,
    Workspace,
)

_STATUS_BAD_SHAPE = 1
_GAP_FLOOR_M = 1e-3  # the lag-reduced gap is floored here (a_j finite but huge near contact)
# Braking at the limit (within rounding: a_b is often the limit itself) leaves no tangential
# part; without the band, √(lim² − along²) of a rounding error would decide it.
_AT_LIMIT = 1.0 - 1e-9

# constants array layout (kernel and reference read the same numbers)
_C_ORDER, _C_DIM, _C_BRAKE, _C_LAG, _C_TRIGGER, _C_MARGIN, _C_CONTACT, _C_RANGE = range(8)
_C_RV, _C_AXY, _C_AUP, _C_ADOWN, _C_VXY, _C_VZ, _C_HAS_WS = range(8, 15)
_C_LO = 15  # workspace lower corner (dim values), then the upper corner (dim values)
_N_CONST = _C_LO  # + 2·dim
_empty = np.empty


def validate_guard_params(params: GuardParams) -> None:
    """ValueError naming the field for a value the guard cannot work with."""
    for name in ("brake_accel_mps2", "lag_s", "trigger_fraction", "margin_m", "contact_time_s",
                 "range_m"):
        value = getattr(params, name)
        if not isinstance(value, int | float) or isinstance(value, bool) or not math.isfinite(
                value):
            raise ValueError(f"GuardParams.{name} must be a finite number, got {value!r}")
    if params.brake_accel_mps2 <= 0.0:
        raise ValueError(f"GuardParams.brake_accel_mps2 must be > 0, got {params.brake_accel_mps2}")
    if params.contact_time_s <= 0.0:
        raise ValueError(f"GuardParams.contact_time_s must be > 0, got {params.contact_time_s}")
    for name in ("lag_s", "margin_m", "range_m"):
        if getattr(params, name) < 0.0:
            raise ValueError(f"GuardParams.{name} must be >= 0, got {getattr(params, name)}")
    if not 0.0 <= params.trigger_fraction <= 1.0:
        raise ValueError(
            f"GuardParams.trigger_fraction must be in [0, 1], got {params.trigger_fraction}")


def _constants(params: GuardParams, limits: VehicleLimits, dim: int, order: int,
               vehicle_radius_m: float, workspace: Workspace | None) -> FloatArray:
    c = np.zeros(_N_CONST + 2 * dim)
    c[_C_ORDER], c[_C_DIM] = float(order), float(dim)
    c[_C_BRAKE], c[_C_LAG] = params.brake_accel_mps2, params.lag_s
    c[_C_TRIGGER], c[_C_MARGIN] = params.trigger_fraction, params.margin_m
    c[_C_CONTACT], c[_C_RANGE] = params.contact_time_s, params.range_m
    c[_C_RV] = vehicle_radius_m
    c[_C_AXY], c[_C_AUP] = limits.accel_max_xy_mps2, limits.accel_max_up_mps2
    c[_C_ADOWN] = limits.accel_max_down_mps2
    c[_C_VXY], c[_C_VZ] = limits.speed_max_xy_mps, limits.speed_max_z_mps
    c[_C_HAS_WS] = 1.0 if (workspace is not None and params.include_workspace) else 0.0
    if workspace is not None:
        c[_C_LO:_C_LO + dim] = workspace.lo_m
        c[_C_LO + dim:_C_LO + 2 * dim] = workspace.hi_m
    return c


# --- numpy reference --------------------------------------------------------------------
def _constraint_arrays(
    x: FloatArray, v: FloatArray, centres: FloatArray, velocities: FloatArray,
    radii: FloatArray, rates: FloatArray, c: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """(normals (K, n), gaps (K,), constraint velocities (K, n), radius rates (K,)) in the
    guard's constraint order, before the range filter."""
    dim = x.shape[0]
    margin, r_v = c[_C_MARGIN], c[_C_RV]
    d = x - centres
    dist = np.sqrt(np.einsum("ij,ij->i", d, d))
    normals = np.zeros_like(d)
    pos = dist > 0.0
    normals[pos] = d[pos] / dist[pos, None]
    normals[~pos, 0] = 1.0  # vehicle at an obstacle's centre: any unit normal, the first axis
    gaps = dist - radii - r_v - margin
    vel, rr = velocities, rates
    if c[_C_HAS_WS]:
        lo, hi = c[_C_LO:_C_LO + dim], c[_C_LO + dim:_C_LO + 2 * dim]
        eye = np.eye(dim)
        face_n = np.empty((2 * dim, dim))
        face_n[0::2], face_n[1::2] = eye, -eye  # axis by axis, lower face first
        face_g = np.empty(2 * dim)
        face_g[0::2] = x - lo - r_v - margin
        face_g[1::2] = hi - x - r_v - margin
        normals = np.vstack([normals, face_n])
        gaps = np.concatenate([gaps, face_g])
        vel = np.vstack([vel, np.zeros((2 * dim, dim))])
        rr = np.concatenate([rr, np.zeros(2 * dim)])
    return normals, gaps, vel, rr


def _saturate(u: FloatArray, c: FloatArray, normal: FloatArray) -> FloatArray:
    """The vehicle limits on a guarded command, braking first: acceleration (order 2) or speed
    (order 1), horizontal norm then up/down (NED, up is −z) or |v_z|. Over the horizontal
    limit, the component along ``normal`` (the most urgent constraint's, horizontal part) is
    kept (up to the limit) and only the rest is shortened."""
    order, dim = int(c[_C_ORDER]), int(c[_C_DIM])
    lim_xy = c[_C_AXY] if order == 2 else c[_C_VXY]
    out = u.copy()
    nxy = math.hypot(out[0], out[1])
    if nxy > lim_xy:
        hx, hy = normal[0], normal[1]
        hn = math.hypot(hx, hy)
        if hn > 0.0:
            hx, hy = hx / hn, hy / hn
            along = out[0] * hx + out[1] * hy
            tx, ty = out[0] - along * hx, out[1] - along * hy
            if abs(along) >= lim_xy * _AT_LIMIT:
                kept = math.copysign(lim_xy, along)
                out[0], out[1] = kept * hx, kept * hy
            else:
                f = math.sqrt(lim_xy * lim_xy - along * along) / math.hypot(tx, ty)
                out[0], out[1] = along * hx + f * tx, along * hy + f * ty
        else:
            out[:2] *= lim_xy / nxy
    if dim == 3:
        if order == 2:
            out[2] = min(max(out[2], -c[_C_AUP]), c[_C_ADOWN])
        else:
            out[2] = min(max(out[2], -c[_C_VZ]), c[_C_VZ])
    return out


def guard_reference(
    command: FloatArray, x: FloatArray, v: FloatArray, centres: FloatArray,
    velocities: FloatArray, radii: FloatArray, rates: FloatArray, c: FloatArray,
) -> tuple[FloatArray, int, float, float]:
    """The guard rule in numpy (module docstring): (command, active, min gap, max a_j)."""
    normals, gaps, vel, rr = _constraint_arrays(x, v, centres, velocities, radii, rates, c)
    min_gap = float(gaps.min()) if gaps.size else math.inf
    near = gaps <= c[_C_RANGE]
    if not np.any(near):
        return command.copy(), 0, min_gap, 0.0
    normals, gaps, vel, rr = normals[near], gaps[near], vel[near], rr[near]
    u = command.copy()
    if int(c[_C_ORDER]) == 2:
        closing = -np.einsum("ij,ij->i", v - vel, normals) + rr
        lag, brake = c[_C_LAG], c[_C_BRAKE]
        toward = np.maximum(-(normals @ u), 0.0)  # the command's acceleration at the constraint
        after = closing + toward * lag  # closing speed and gap once the lag has passed
        gap_after = gaps - closing * lag - 0.5 * toward * lag * lag
        with np.errstate(divide="ignore", invalid="ignore"):
            eff = np.maximum(gap_after, _GAP_FLOOR_M)
            need = np.where(after > 0.0,
                            np.where(gaps > 0.0, after * after / (2.0 * eff), math.inf), 0.0)
        max_need = float(need.max())
        idx = np.flatnonzero(need > c[_C_TRIGGER] * brake)
        if idx.size == 0:
            return u, 0, min_gap, max_need
        ordered = idx[np.argsort(need[idx], kind="stable")]
        for j in ordered:  # most urgent last
            target = min(float(need[j]), brake)
            un = float(u @ normals[j])
            if un < target:
                u = u + (target - un) * normals[j]
        return _saturate(u, c, normals[ordered[-1]]), int(idx.size), min_gap, max_need
    # order 1: the commanded closing speed is capped at max(g, 0) / t_h
    allowed = np.maximum(gaps, 0.0) / c[_C_CONTACT]
    excess = -np.einsum("ij,ij->i", u - vel, normals) + rr - allowed
    idx = np.flatnonzero(excess > 0.0)
    if idx.size == 0:
        return u, 0, min_gap, 0.0
    ordered = idx[np.argsort(excess[idx], kind="stable")]
    for j in ordered:  # most urgent last
        over = float(-(u - vel[j]) @ normals[j] + rr[j] - allowed[j])
        if over > 0.0:
            u = u + over * normals[j]
    return _saturate(u, c, normals[ordered[-1]]), int(idx.size), min_gap, 0.0


# --- compiled kernel --------------------------------------------------------------------
@kernel
def _guard_kernel(
    command: FloatArray, x: FloatArray, v: FloatArray, centres: FloatArray,
    velocities: FloatArray, radii: FloatArray, rates: FloatArray, c: FloatArray,
    out: FloatArray,
) -> tuple[int, int, float, float]:  # pragma: no cover - compiled; tested vs the reference
    """``guard_reference`` in one compiled pass: writes the command into ``out``. Returns
    (status, active, min gap, max a_j); status ≠ 0 (nothing computed): the shapes disagree
    with the guard's dimension (the caller's converting path names them)."""
    dim = int(c[_C_DIM])
    m = centres.shape[0]
    if (x.shape[0] != dim or command.shape[0] != dim or v.shape[0] != dim
            or out.shape[0] != dim or (m > 0 and centres.shape[1] != dim)
            or velocities.shape[0] != m or (m > 0 and velocities.shape[1] != dim)
            or radii.shape[0] != m or rates.shape[0] != m):
        return _STATUS_BAD_SHAPE, 0, math.inf, 0.0
    order = int(c[_C_ORDER])
    margin = c[_C_MARGIN]
    r_v = c[_C_RV]
    rng = c[_C_RANGE]
    has_ws = c[_C_HAS_WS] != 0.0
    k_max = m + (2 * dim if has_ws else 0)
    normals = np.empty((k_max, dim))
    gaps = np.empty(k_max)
    key = np.empty(k_max)
    vel = np.zeros((k_max, dim))
    rr = np.zeros(k_max)
    min_gap = math.inf
    k = 0
    for j in range(m):
        s = 0.0
        for i in range(dim):
            d = x[i] - centres[j, i]
            s += d * d
        dist = math.sqrt(s)
        g = dist - radii[j] - r_v - margin
        if g < min_gap:
            min_gap = g
        if g > rng:
            continue
        for i in range(dim):
            normals[k, i] = (x[i] - centres[j, i]) / dist if dist > 0.0 else (
                1.0 if i == 0 else 0.0)
            vel[k, i] = velocities[j, i]
        gaps[k] = g
        rr[k] = rates[j]
        k += 1
    if has_ws:
        for i in range(dim):
            for side in range(2):
                g = (x[i] - c[_C_LO + i] if side == 0 else c[_C_LO + dim + i] - x[i]) - r_v - margin
                if g < min_gap:
                    min_gap = g
                if g > rng:
                    continue
                for a in range(dim):
                    normals[k, a] = 0.0
                normals[k, i] = 1.0 if side == 0 else -1.0
                gaps[k] = g
                k += 1
    for i in range(dim):
        out[i] = command[i]
    if k == 0:
        return 0, 0, min_gap, 0.0
    max_need = 0.0
    n_act = 0
    act = np.empty(k, dtype=np.int64)
    if order == 2:
        lag = c[_C_LAG]
        brake = c[_C_BRAKE]
        thr = c[_C_TRIGGER] * brake
        for q in range(k):
            cl = rr[q]
            un = 0.0
            for i in range(dim):
                cl -= (v[i] - vel[q, i]) * normals[q, i]
                un += command[i] * normals[q, i]
            toward = -un if un < 0.0 else 0.0
            after = cl + toward * lag
            if after > 0.0:
                if gaps[q] > 0.0:
                    eff = gaps[q] - cl * lag - 0.5 * toward * lag * lag
                    if eff < _GAP_FLOOR_M:
                        eff = _GAP_FLOOR_M
                    need = after * after / (2.0 * eff)
                else:
                    need = math.inf
            else:
                need = 0.0
            if need > max_need:
                max_need = need
            if need > thr:
                key[q] = need
                act[n_act] = q
                n_act += 1
    else:
        th = c[_C_CONTACT]
        for q in range(k):
            ex = rr[q] - (gaps[q] if gaps[q] > 0.0 else 0.0) / th
            for i in range(dim):
                ex -= (command[i] - vel[q, i]) * normals[q, i]
            if ex > 0.0:
                key[q] = ex
                act[n_act] = q
                n_act += 1
    if n_act == 0:
        return 0, 0, min_gap, max_need
    # stable insertion sort of the active constraints by urgency (ascending)
    for p in range(1, n_act):
        q = act[p]
        r = p - 1
        while r >= 0 and key[act[r]] > key[q]:
            act[r + 1] = act[r]
            r -= 1
        act[r + 1] = q
    for p in range(n_act):
        q = act[p]
        if order == 2:
            target = key[q] if key[q] < c[_C_BRAKE] else c[_C_BRAKE]
            un = 0.0
            for i in range(dim):
                un += out[i] * normals[q, i]
            if un < target:
                for i in range(dim):
                    out[i] += (target - un) * normals[q, i]
        else:
            over = rr[q] - (gaps[q] if gaps[q] > 0.0 else 0.0) / c[_C_CONTACT]
            for i in range(dim):
                over -= (out[i] - vel[q, i]) * normals[q, i]
            if over > 0.0:
                for i in range(dim):
                    out[i] += over * normals[q, i]
    # the vehicle limits, braking first (``_saturate``)
    lim_xy = c[_C_AXY] if order == 2 else c[_C_VXY]
    nxy = math.hypot(out[0], out[1])
    if nxy > lim_xy:
        last = act[n_act - 1]
        hx = normals[last, 0]
        hy = normals[last, 1]
        hn = math.hypot(hx, hy)
        if hn > 0.0:
            hx /= hn
            hy /= hn
            along = out[0] * hx + out[1] * hy
            tx = out[0] - along * hx
            ty = out[1] - along * hy
            if abs(along) >= lim_xy * _AT_LIMIT:
                out[0] = math.copysign(lim_xy, along) * hx
                out[1] = math.copysign(lim_xy, along) * hy
            else:
                f = math.sqrt(lim_xy * lim_xy - along * along) / math.hypot(tx, ty)
                out[0] = along * hx + f * tx
                out[1] = along * hy + f * ty
        else:
            f = lim_xy / nxy
            out[0] *= f
            out[1] *= f
    if dim == 3:
        zlo = -c[_C_AUP] if order == 2 else -c[_C_VZ]
        zhi = c[_C_ADOWN] if order == 2 else c[_C_VZ]
        if out[2] < zlo:
            out[2] = zlo
        elif out[2] > zhi:
            out[2] = zhi
    return 0, n_act, min_gap, max_need


class CollisionGuard:
    """The braking envelope of the module docstring around one vehicle's commands."""

    def __init__(
        self,
        params: GuardParams,
        limits: VehicleLimits,
        dim: int,
        order: Literal[1, 2],
        *,
        vehicle_radius_m: float = 0.0,
        workspace: Workspace | None = None,
        kernel: KernelChoice = "auto",
    ) -> None:
        validate_guard_params(params)
        if dim not in (2, 3):
            raise ValueError(f"CollisionGuard dim must be 2 or 3, got {dim}")
        if order not in (1, 2):
            raise ValueError(f"CollisionGuard order must be 1 or 2, got {order}")
        if not (math.isfinite(vehicle_radius_m) and vehicle_radius_m >= 0.0):
            raise ValueError(f"CollisionGuard vehicle_radius_m must be >= 0, got "
                             f"{vehicle_radius_m}")
        if workspace is not None and len(workspace.lo_m) != dim:
            raise ValueError(f"CollisionGuard workspace has {len(workspace.lo_m)} axes, the "
                             f"vehicle {dim}")
        self._params = params
        self._dim = dim
        self._kernel = resolve_kernel(kernel, "CollisionGuard")
        self._c = _constants(params, limits, dim, order, vehicle_radius_m, workspace)
        if self._kernel == "numba" and not _warm:
            warm_up()  # compiled (or loaded from the disk cache) here, not on the first tick

    @property
    def params(self) -> GuardParams:
        return self._params

    @property
    def kernel(self) -> Literal["numba", "numpy"]:
        return self._kernel

    def filter(self, command: FloatArray, position_m: FloatArray, velocity_mps: FloatArray,
               obstacles: ObstacleSet) -> GuardOutput:
        """The command with the braking envelope applied (module docstring). ``command`` is the
        controller's output (order 2: acceleration, order 1: velocity); x, v measured, same
        frame as the obstacles."""
        if self._kernel == "numba":
            out = _empty(self._dim)
            # float64 ndarrays (any stride, writable or not: the specialisation warm_up
            # compiles) go straight to the kernel, which checks their shapes itself (~2 µs of
            # Python checks saved a tick); anything else (lists, other dtypes: the dispatcher
            # is frozen after warm_up, so it raises instead of compiling) or a shape it
            # rejects takes the converting path.
            try:
                status, n_act, min_gap, max_need = _guard_kernel(
                    command, position_m, velocity_mps, obstacles.centres_m,
                    obstacles.velocities_mps, obstacles.radii_m, obstacles.radius_rates_mps,
                    self._c, out)
            except Exception:  # not a type the specialisation takes: converted below
                status = _STATUS_BAD_SHAPE
            if status != 0:
                u, x, v = self._vectors(command, position_m, velocity_mps)
                centres, vels, radii, rates = self._obstacle_arrays(obstacles)
                status, n_act, min_gap, max_need = _guard_kernel(
                    u, x, v, centres, vels, radii, rates, self._c, out)
                if status != 0:  # pragma: no cover - the conversions above check the shapes
                    raise AssertionError("guard kernel rejected converted inputs")
            return GuardOutput(out, n_act, min_gap, max_need)
        u, x, v = self._vectors(command, position_m, velocity_mps)
        centres, vels, radii, rates = self._obstacle_arrays(obstacles)
        cmd, n_act, min_gap, max_need = guard_reference(u, x, v, centres, vels, radii, rates,
                                                        self._c)
        return GuardOutput(cmd, n_act, min_gap, max_need)

    def _vectors(self, *vectors: object) -> tuple[FloatArray, ...]:
        dim = self._dim
        out = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in vectors)
        if any(a.shape != (dim,) for a in out):
            raise ValueError(f"CollisionGuard.filter needs ({dim},) command, position and "
                             f"velocity, got {', '.join(str(a.shape) for a in out)}")
        return out

    def _obstacle_arrays(self, obstacles: ObstacleSet) -> tuple[FloatArray, ...]:
        dim = self._dim
        centres = np.ascontiguousarray(obstacles.centres_m, dtype=np.float64)
        m = centres.shape[0] if centres.ndim else 0
        if centres.size and (centres.ndim != 2 or centres.shape[1] != dim):
            raise ValueError(f"CollisionGuard.filter: obstacle centres have shape "
                             f"{centres.shape}, the vehicle is {dim}-D")
        vels = np.ascontiguousarray(obstacles.velocities_mps, dtype=np.float64)
        radii = np.ascontiguousarray(obstacles.radii_m, dtype=np.float64)
        rates = np.ascontiguousarray(obstacles.radius_rates_mps, dtype=np.float64)
        if vels.shape != (m, dim) or radii.shape != (m,) or rates.shape != (m,):
            raise ValueError(f"CollisionGuard.filter: obstacle arrays disagree: centres "
                             f"{centres.shape}, velocities {vels.shape}, radii {radii.shape}, "
                             f"radius rates {rates.shape}")
        return centres.reshape(m, dim), vels, radii, rates


_warm = False


def warm_up() -> None:
    """Compile (or load from numba's disk cache) the one specialisation ``CollisionGuard`` uses
    (2D and 3D, both orders), then freeze the dispatcher: from then on an argument of another
    type raises TypeError and ``filter`` takes its converting path, instead of compiling in the
    control loop. The specialisation takes every input as a read-only float64 array of any
    stride (writable, read-only, contiguous and strided arrays all fit it). Idempotent; a
    no-op without numba."""
    global _warm
    if _warm or not HAVE_NUMBA:
        return
    _warm = True

    def loose(a: FloatArray) -> FloatArray:  # read-only and strided: the widest array type
        wide = np.zeros((*a.shape[:-1], 2 * a.shape[-1]))[..., ::2]
        wide[...] = a
        wide.flags.writeable = False
        return wide

    c = _constants(GuardParams(), VehicleLimits(), 3, 2, 0.0,
                   Workspace(lo_m=(0.0,) * 3, hi_m=(9.0,) * 3))
    _guard_kernel(loose(np.zeros(3)), loose(np.full(3, 0.5)), loose(np.ones(3)),
                  loose(np.ones((1, 3))), loose(np.zeros((1, 3))), loose(np.full(1, 0.3)),
                  loose(np.zeros(1)), loose(c), np.empty(3))
    getattr(_guard_kernel, "disable_compile")()  # noqa: B009 - numba Dispatcher, not typed
