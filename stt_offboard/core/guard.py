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

One implementation: ``_guard_kernel`` and its pieces below, compiled with numba (plain Python
without it, ``core/_jit.py``). Constraint order: obstacles in report order, then the faces axis
by axis, lower face first; ties in urgency keep that order. The test oracle is
``tests/core/_guard_reference.py`` (numpy, independent: it builds its own numbers from the
parameters); a change to the rule goes here and is checked against it.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from stt_offboard.core._jit import HAVE_NUMBA, kernel, release_link_ir, widest_array
from stt_offboard.core.types import (
    FloatArray,
    GuardOutput,
    GuardParams,
    IntArray,
    ObstacleSet,
    VehicleLimits,
    Workspace,
)

_STATUS_BAD_SHAPE = 1
_GAP_FLOOR_M = 1e-3  # the lag-reduced gap is floored here (a_j finite but huge near contact)
# Braking at the limit (within rounding: a_b is often the limit itself) leaves no tangential
# part; without the band, √(lim² − along²) of a rounding error would decide it.
_AT_LIMIT = 1.0 - 1e-9

# constants array layout (``_constants`` writes it, the kernel reads it)
_C_ORDER, _C_DIM, _C_BRAKE, _C_LAG, _C_TRIGGER, _C_MARGIN, _C_CONTACT, _C_RANGE = range(8)
_C_RV, _C_AXY, _C_AUP, _C_ADOWN, _C_VXY, _C_VZ, _C_HAS_WS = range(8, 15)
_C_LO = 15  # workspace lower corner (dim values), then the upper corner (dim values)
_N_CONST = _C_LO  # + 2·dim
# the kernel's work array, one row per constraint in range: normal n_j (3 columns; 2D uses
# two), velocity w_j (3), gap g_j, radius rate Ṙ_j, urgency key (a_j or the speed excess)
_R_N, _R_W, _R_GAP, _R_RATE, _R_KEY, _R_COLS = 0, 3, 6, 7, 8, 9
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


# --- the kernel: constraints in range, urgency, the pushes, the limits -------------------
@kernel
def _collect_constraints(
    x: FloatArray, centres: FloatArray, velocities: FloatArray, radii: FloatArray,
    rates: FloatArray, c: FloatArray, rows: FloatArray,
) -> tuple[int, float]:
    """The constraints with g_j ≤ ``range_m`` into rows 0..k−1 of ``rows`` (layout ``_R_*``,
    zeros on entry): normal n_j (unit, from the constraint to the vehicle), velocity w_j, gap
    g_j, radius rate Ṙ_j (faces: static); returns (k, the smallest gap over every
    constraint, +inf if none)."""
    dim = x.shape[0]
    margin = c[_C_MARGIN]
    r_v = c[_C_RV]
    rng = c[_C_RANGE]
    min_gap = math.inf
    k = 0
    for j in range(centres.shape[0]):  # g_j = ‖x − o_j‖ − R_j − r_v − margin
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
        for i in range(dim):  # at the centre: any unit normal, the first axis
            rows[k, _R_N + i] = (x[i] - centres[j, i]) / dist if dist > 0.0 else (
                1.0 if i == 0 else 0.0)
            rows[k, _R_W + i] = velocities[j, i]
        rows[k, _R_GAP] = g
        rows[k, _R_RATE] = rates[j]
        k += 1
    if c[_C_HAS_WS] != 0.0:  # the faces of X, axis by axis, lower face first
        for i in range(dim):
            for side in range(2):
                g = (x[i] - c[_C_LO + i] if side == 0 else c[_C_LO + dim + i] - x[i]) - r_v - margin
                if g < min_gap:
                    min_gap = g
                if g > rng:
                    continue
                for a in range(dim):
                    rows[k, _R_N + a] = 0.0
                rows[k, _R_N + i] = 1.0 if side == 0 else -1.0
                rows[k, _R_GAP] = g
                k += 1
    return k, min_gap


@kernel
def _urgency_order2(
    command: FloatArray, v: FloatArray, c: FloatArray, rows: FloatArray, k: int, act: IntArray,
) -> tuple[int, float]:
    """Order 2: a_j = (s_j + c_j τ)²/(2 max(g_j − s_j τ − c_j τ²/2, 1 mm)) (∞ once g_j ≤ 0
    while closing; 0 when not closing) with s_j the closing speed and c_j the command's
    acceleration toward j. Constraints with a_j > f·a_b go into ``act`` (key a_j); returns
    (their count, the largest a_j)."""
    dim = v.shape[0]
    lag = c[_C_LAG]
    brake = c[_C_BRAKE]
    thr = c[_C_TRIGGER] * brake
    max_need = 0.0
    n_act = 0
    for q in range(k):
        cl = rows[q, _R_RATE]
        un = 0.0
        for i in range(dim):
            cl -= (v[i] - rows[q, _R_W + i]) * rows[q, _R_N + i]
            un += command[i] * rows[q, _R_N + i]
        toward = -un if un < 0.0 else 0.0
        after = cl + toward * lag
        if after > 0.0:
            if rows[q, _R_GAP] > 0.0:
                eff = rows[q, _R_GAP] - cl * lag - 0.5 * toward * lag * lag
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
            rows[q, _R_KEY] = need
            act[n_act] = q
            n_act += 1
    return n_act, max_need


@kernel
def _urgency_order1(
    command: FloatArray, c: FloatArray, rows: FloatArray, k: int, act: IntArray,
) -> int:
    """Order 1: the commanded closing speed's excess −(u − w_j)·n_j + Ṙ_j − max(g_j, 0)/t_h;
    constraints with excess > 0 go into ``act`` (key: the excess); returns their count."""
    dim = command.shape[0]
    th = c[_C_CONTACT]
    n_act = 0
    for q in range(k):
        gap = rows[q, _R_GAP]
        ex = rows[q, _R_RATE] - (gap if gap > 0.0 else 0.0) / th
        for i in range(dim):
            ex -= (command[i] - rows[q, _R_W + i]) * rows[q, _R_N + i]
        if ex > 0.0:
            rows[q, _R_KEY] = ex
            act[n_act] = q
            n_act += 1
    return n_act


@kernel
def _apply_constraints(
    out: FloatArray, c: FloatArray, rows: FloatArray, act: IntArray, n_act: int,
) -> None:
    """Sort the active constraints by urgency (stable insertion sort, ascending), then push
    ``out`` along each normal, least to most urgent (the most urgent holds exactly): order 2
    raises the normal component to min(a_j, a_b), order 1 removes the closing-speed excess."""
    dim = out.shape[0]
    for p in range(1, n_act):
        q = act[p]
        r = p - 1
        while r >= 0 and rows[act[r], _R_KEY] > rows[q, _R_KEY]:
            act[r + 1] = act[r]
            r -= 1
        act[r + 1] = q
    order2 = c[_C_ORDER] == 2.0
    for p in range(n_act):
        q = act[p]
        if order2:
            target = rows[q, _R_KEY] if rows[q, _R_KEY] < c[_C_BRAKE] else c[_C_BRAKE]
            un = 0.0
            for i in range(dim):
                un += out[i] * rows[q, _R_N + i]
            if un < target:
                for i in range(dim):
                    out[i] += (target - un) * rows[q, _R_N + i]
        else:
            gap = rows[q, _R_GAP]
            over = rows[q, _R_RATE] - (gap if gap > 0.0 else 0.0) / c[_C_CONTACT]
            for i in range(dim):
                over -= (out[i] - rows[q, _R_W + i]) * rows[q, _R_N + i]
            if over > 0.0:
                for i in range(dim):
                    out[i] += over * rows[q, _R_N + i]


@kernel
def _saturate(u0: float, u1: float, u2: float, hx: float, hy: float, lim_xy: float, zlo: float,
              zhi: float) -> tuple[float, float, float]:
    """The vehicle limits on the guarded command, braking first: the horizontal norm ≤
    ``lim_xy`` (acceleration for order 2, speed for order 1), then zlo ≤ u_z ≤ zhi (NED, up is
    −z; 2D: u_z is 0 and unused). Over the horizontal limit the component along (hx, hy) (the
    most urgent constraint's normal, horizontal part) is kept, up to the limit, and only the
    rest is shortened."""
    nxy = math.hypot(u0, u1)
    if nxy > lim_xy:
        hn = math.hypot(hx, hy)
        if hn > 0.0:
            hx /= hn
            hy /= hn
            along = u0 * hx + u1 * hy
            tx = u0 - along * hx
            ty = u1 - along * hy
            if abs(along) >= lim_xy * _AT_LIMIT:
                u0 = math.copysign(lim_xy, along) * hx
                u1 = math.copysign(lim_xy, along) * hy
            else:
                f = math.sqrt(lim_xy * lim_xy - along * along) / math.hypot(tx, ty)
                u0 = along * hx + f * tx
                u1 = along * hy + f * ty
        else:
            f = lim_xy / nxy
            u0 *= f
            u1 *= f
    if u2 < zlo:
        u2 = zlo
    elif u2 > zhi:
        u2 = zhi
    return u0, u1, u2


@kernel
def _guard_kernel(
    command: FloatArray, x: FloatArray, v: FloatArray, centres: FloatArray,
    velocities: FloatArray, radii: FloatArray, rates: FloatArray, c: FloatArray,
    out: FloatArray,
) -> tuple[int, int, float, float]:
    """The guard rule (module docstring) on one tick: writes the command into ``out``. Returns
    (status, active, min gap, max a_j); status ≠ 0 (nothing computed): the shapes disagree
    with the guard's dimension (the caller's converting path names them). The pieces share one
    work array ``rows`` and ``_saturate`` takes floats: each array passed to a compiled call
    costs its unpacking and reference counting (measured: five work arrays were ~0.1 µs)."""
    dim = int(c[_C_DIM])
    m = centres.shape[0]
    if (x.shape[0] != dim or command.shape[0] != dim or v.shape[0] != dim
            or out.shape[0] != dim or (m > 0 and centres.shape[1] != dim)
            or velocities.shape[0] != m or (m > 0 and velocities.shape[1] != dim)
            or radii.shape[0] != m or rates.shape[0] != m):
        return _STATUS_BAD_SHAPE, 0, math.inf, 0.0
    k_max = m + (2 * dim if c[_C_HAS_WS] != 0.0 else 0)
    rows = np.zeros((k_max, _R_COLS))
    k, min_gap = _collect_constraints(x, centres, velocities, radii, rates, c, rows)
    for i in range(dim):
        out[i] = command[i]
    if k == 0:
        return 0, 0, float(min_gap), 0.0
    act = np.empty(k, dtype=np.int64)
    max_need = 0.0
    order2 = c[_C_ORDER] == 2.0
    if order2:
        n_act, max_need = _urgency_order2(command, v, c, rows, k, act)
    else:
        n_act = _urgency_order1(command, c, rows, k, act)
    if n_act == 0:
        return 0, 0, float(min_gap), float(max_need)
    _apply_constraints(out, c, rows, act, n_act)
    last = act[n_act - 1]  # the most urgent constraint, after the sort
    if dim == 3:
        out[0], out[1], out[2] = _saturate(
            out[0], out[1], out[2], rows[last, _R_N], rows[last, _R_N + 1],
            c[_C_AXY] if order2 else c[_C_VXY], -c[_C_AUP] if order2 else -c[_C_VZ],
            c[_C_ADOWN] if order2 else c[_C_VZ])
    else:
        out[0], out[1], _ = _saturate(out[0], out[1], 0.0, rows[last, _R_N],
                                      rows[last, _R_N + 1], c[_C_AXY] if order2 else c[_C_VXY],
                                      -math.inf, math.inf)
    return 0, n_act, float(min_gap), float(max_need)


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
        self._c = _constants(params, limits, dim, order, vehicle_radius_m, workspace)
        warm_up()  # compiled (or loaded from the disk cache) here, not on the first tick

    @property
    def params(self) -> GuardParams:
        return self._params

    @property
    def kernel(self) -> Literal["numba", "python"]:
        """How the rule runs: compiled, or as plain Python (no numba)."""
        return "numba" if HAVE_NUMBA else "python"

    def filter(self, command: FloatArray, position_m: FloatArray, velocity_mps: FloatArray,
               obstacles: ObstacleSet) -> GuardOutput:
        """The command with the braking envelope applied (module docstring). ``command`` is the
        controller's output (order 2: acceleration, order 1: velocity); x, v measured, same
        frame as the obstacles."""
        out = _empty(self._dim)
        status = _STATUS_BAD_SHAPE
        if HAVE_NUMBA:
            # float64 ndarrays (any stride, writable or not: the specialisation warm_up
            # compiles) go straight to the kernel, which checks their shapes itself (~2 µs of
            # Python checks saved a tick); anything else (lists, other dtypes: the dispatcher
            # is frozen after warm_up, so it raises instead of compiling) or a shape it
            # rejects takes the converting path. Without numba every input is converted (the
            # plain-Python kernel would compute in float32 on float32 arrays).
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

    w = widest_array
    c = _constants(GuardParams(), VehicleLimits(), 3, 2, 0.0,
                   Workspace(lo_m=(0.0,) * 3, hi_m=(9.0,) * 3))
    _guard_kernel(w(np.zeros(3)), w(np.full(3, 0.5)), w(np.ones(3)),
                  w(np.ones((1, 3))), w(np.zeros((1, 3))), w(np.full(1, 0.3)),
                  w(np.zeros(1)), w(c), np.empty(3))
    getattr(_guard_kernel, "disable_compile")()  # noqa: B009 - numba Dispatcher, not typed
    release_link_ir(_guard_kernel)
