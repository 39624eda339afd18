"""The one flight stack: tube (§3) + look-ahead + target approach + funnel (§4) + guard, per tick.

Every user of the real-time STT composes the same layers in the same order, so it is written
once here: the simulator's ``SttMethod`` (sim/stt_method.py) is a thin adapter over it and the
mission runtime calls it on PX4. Per tick, :meth:`FlightStack.step`:

0. the obstacle cap (deviation T18, ``FlightStackParams.max_obstacles`` K > 0): the tube and
   its look-ahead see only the K obstacles with the smallest gap to the centre
   (:func:`nearest_obstacles`), so a tick's compiled work is bounded whatever the report
   holds; the certificate is then re-checked against ALL obstacles
   (:func:`certify_all_obstacles`) and the guard (5.) sees all of them;
1. look-ahead side selection (deviation T14/T16/T17, core/lookahead.py), before the tube step;
2. ``tube.step(t, obstacles)``: Γ(t) = B(σ, ρ) with its certificate (eqs. (6), (10), (15); at
   t = 0 it samples Γ(0) without advancing);
3. target approach (C8, core/target_approach.py): near t_c the funnel tracks Γ' ⊆ Γ;
4. funnel ``update(t, x, v, Γ or Γ')`` (eqs. (18)-(21)): velocity (order 1) or gravity-excluded
   acceleration (order 2) in the task frame;
5. collision guard (C7, core/guard.py) on that command.

The first step after :meth:`FlightStack.reset` checks the mission assumptions (Assumption 3.1,
k1·t_c > 1, ρ_max ≤ min(d_S, d_T), speed feasibility, core/assumptions.py) against the
obstacles of that tick and records the verdict in the tick; the caller decides whether to
refuse (the simulator raises ``InfeasibleMission``; the runtime refuses to arm). Call
:meth:`FlightStack.check_assumptions` earlier to decide before the first step.

Pure: no clock, no I/O; time comes in as ``t_s``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from stt_offboard.core._jit import HAVE_NUMBA, kernel, release_link_ir, widest_array
from stt_offboard.core.assumptions import check_mission_assumptions
from stt_offboard.core.funnel import FunnelController, validate_funnel_params
from stt_offboard.core.guard import CollisionGuard, validate_guard_params
from stt_offboard.core.lookahead import LookaheadParams, SideSelector, validate_lookahead
from stt_offboard.core.target_approach import (
    TargetApproach,
    TargetApproachParams,
    validate_target_approach,
)
from stt_offboard.core.tube import SpatiotemporalTube, validate_params
from stt_offboard.core.types import (
    FloatArray,
    FunnelOutput,
    FunnelParams,
    GuardParams,
    IntArray,
    MissionAssumptions,
    ObstacleSet,
    ReachAvoidTask,
    TubeParams,
    TubeSample,
    VehicleLimits,
    make_tube_sample,
)

__all__ = [
    "CapSelection",
    "FlightStack",
    "FlightStackParams",
    "StackTick",
    "StackWork",
    "WarmUpReport",
    "certify_all_obstacles",
    "nearest_obstacles",
    "validate_stack_params",
    "warm_up",
]


@dataclass(frozen=True, slots=True)
class FlightStackParams:
    """Everything the stack is tuned with; named bundles in core/profiles.py.

    ``lookahead``, ``guard``, ``target_approach``: None switches the layer off (the paper's
    tube alone, the paper's funnel alone, the funnel on Γ itself).

    ``max_obstacles`` (deviation T18): K > 0 hands the tube and the look-ahead at most the K
    obstacles nearest the tube's centre (by gap), bounding a tick's work by construction;
    the certificate and the guard still see every obstacle. 0 = off (every obstacle, the
    simulator's scenarios); on in the flight profiles (core/profiles.py)."""

    tube: TubeParams
    funnel: FunnelParams
    limits: VehicleLimits
    lookahead: LookaheadParams | None = None
    guard: GuardParams | None = None
    target_approach: TargetApproachParams | None = None
    max_obstacles: int = 0


def validate_stack_params(params: FlightStackParams) -> None:
    """ValueError (from the layer's own validator, naming the field) for anything unusable."""
    k = params.max_obstacles
    if isinstance(k, bool) or not isinstance(k, int) or k < 0:
        raise ValueError(f"FlightStackParams.max_obstacles must be an integer >= 0 (0 = no cap),"
                         f" got {k!r}")
    validate_params(params.tube)
    validate_funnel_params(params.funnel, params.limits)
    if params.lookahead is not None:
        validate_lookahead(params.lookahead)
    if params.guard is not None:
        validate_guard_params(params.guard)
    if params.target_approach is not None:
        validate_target_approach(params.target_approach)


def nearest_obstacles(obstacles: ObstacleSet, centre_m: FloatArray, t_s: float,
                      k: int) -> ObstacleSet:
    """The ``k`` obstacles with the smallest gap d̂_j = ‖σ − o_j(t)‖ − ρ_o,j(t) (extrapolated to
    ``t_s`` at constant velocity, as the tube does) to the centre ``centre_m`` (T18); the set
    itself when it has at most ``k`` (or ``k`` ≤ 0). Rows keep their order in the set (the
    tube's per-obstacle side memory is keyed by id, not position). Non-finite rows rank first,
    so the tube still sees and reports them. Deterministic (ties at the k-th gap go to the
    lower rows); O(m) (``_nearest_kernel``: a partition)."""
    return _nearest(obstacles, centre_m, t_s, k)[0]


@kernel
def _nearest_kernel(c: FloatArray, v: FloatArray, r: FloatArray, rr: FloatArray, dt: float,
                    centre: FloatArray, k: int, idx: IntArray) -> float:
    """Rows of the ``k`` smallest gaps ‖c + dt·v − centre‖ − max(r + dt·ṙ, 0) into ``idx``
    (ascending; a non-finite gap counts as −inf; ties at the k-th gap go to the lower rows);
    returns the smallest gap left out. One pass for the gaps and a partition: the numpy
    version took ~10 array passes and an argpartition per tick (~60 µs of ~500 at 1,000
    obstacles; tests/core/test_obstacle_cap.py keeps it as the oracle)."""
    m, n = c.shape[0], c.shape[1]
    gap = np.empty(m)
    for i in range(m):
        s = 0.0
        for j in range(n):
            cj = c[i, j] + dt * v[i, j] if dt != 0.0 else c[i, j]
            d = cj - centre[j]
            s += d * d
        ri = r[i]
        if dt != 0.0:
            ri = ri + dt * rr[i]
            if ri < 0.0:  # np.maximum(ri, 0.0): NaN stays NaN (a -inf gap below)
                ri = 0.0
        g = math.sqrt(s) - ri
        gap[i] = g if math.isfinite(g) else -np.inf
    part = np.partition(gap, k)  # [k]: the smallest left out; [:k] (unordered) the k smallest
    kth = part[0]
    for i in range(1, k):
        if part[i] > kth:
            kth = part[i]
    ties = k
    for i in range(m):
        if gap[i] < kth:
            ties -= 1
    out = 0
    for i in range(m):
        g = gap[i]
        if g < kth or (g == kth and ties > 0):
            if g == kth:
                ties -= 1
            idx[out] = i
            out += 1
    return float(part[k])


_nearest_warm = False


def _warm_up_nearest() -> None:
    """Compile (or load from the disk cache) the cap's one specialisation, then lock it: its
    arrays read-only float64 of any stride (what every ObstacleSet array fits), so no control
    tick compiles; an array of another dtype raises TypeError and ``_nearest`` converts."""
    global _nearest_warm
    if _nearest_warm or not HAVE_NUMBA:
        return
    w = widest_array
    _nearest_kernel(w(np.arange(6.0).reshape(2, 3)), w(np.zeros((2, 3))), w(np.full(2, 0.1)),
                    w(np.zeros(2)), 0.5, w(np.zeros(3)), 1, np.empty(1, dtype=np.int64))
    getattr(_nearest_kernel, "disable_compile")()  # noqa: B009 - numba Dispatcher, not typed
    release_link_ir(_nearest_kernel)
    _nearest_warm = True


def _nearest(obstacles: ObstacleSet, centre_m: FloatArray, t_s: float,
             k: int) -> tuple[ObstacleSet, float]:
    """:func:`nearest_obstacles` and the smallest gap among the obstacles it left out (+inf
    when it left none out): a lower bound the certificate re-check uses."""
    m = obstacles.ids.shape[0]
    if k <= 0 or m <= k:
        return obstacles, math.inf
    c, v = obstacles.centres_m, obstacles.velocities_mps
    r, rr = obstacles.radii_m, obstacles.radius_rates_mps
    centre = np.asarray(centre_m, dtype=np.float64)
    # memory safety: the kernel indexes by c's shape and numba does not bounds-check
    if (c.ndim != 2 or v.shape != c.shape or r.shape != (m,) or rr.shape != (m,)
            or c.shape[0] != m or centre.shape != (c.shape[1],)):
        raise ValueError(f"nearest_obstacles: obstacle arrays disagree: centres {c.shape}, "
                         f"velocities {v.shape}, radii {r.shape}, rates {rr.shape}, "
                         f"ids ({m},), centre {centre.shape}")
    idx = np.empty(k, dtype=np.int64)
    dt = float(t_s - obstacles.t_s)
    try:
        dropped_min = _nearest_kernel(c, v, r, rr, dt, centre, int(k), idx)
    except TypeError:  # arrays of other dtypes than the locked kernel takes (warm_up)
        c, v, r, rr = (np.ascontiguousarray(a, dtype=np.float64) for a in (c, v, r, rr))
        dropped_min = _nearest_kernel(c, v, r, rr, dt, centre, int(k), idx)
    # ``take``: the same copies as fancy indexing, without its per-call overhead (every tick)
    sub = ObstacleSet(t_s=obstacles.t_s, ids=obstacles.ids.take(idx),
                      centres_m=obstacles.centres_m.take(idx, axis=0),
                      velocities_mps=obstacles.velocities_mps.take(idx, axis=0),
                      radii_m=obstacles.radii_m.take(idx),
                      radius_rates_mps=obstacles.radius_rates_mps.take(idx))
    return sub, dropped_min


def certify_all_obstacles(sample: TubeSample, obstacles: ObstacleSet,
                          params: TubeParams) -> TubeSample:
    """``sample`` with its certificate's obstacle facts (Γ ∩ U = ∅, centre margin, clearance;
    T8) recomputed with exact distances against every obstacle of ``obstacles`` (the tube
    computed them against a subset, T18): the safety evidence is never truncated. The same
    object when no obstacle outside the subset is nearer than the subset's nearest."""
    if obstacles.count == 0:
        return sample
    cert = sample.certificate
    rho = sample.radius_m
    dt = sample.t_s - obstacles.t_s
    c = obstacles.centres_m + dt * obstacles.velocities_mps if dt != 0.0 else obstacles.centres_m
    r = np.maximum(obstacles.radii_m + dt * obstacles.radius_rates_mps, 0.0) if dt != 0.0 \
        else obstacles.radii_m
    if params.mode == "vehicle":
        r = r + params.vehicle_radius_m
    diff = c - sample.centre_m
    gap = np.sqrt(np.einsum("ij,ij->i", diff, diff)) - r
    d_all = float(gap.min())
    if math.isnan(d_all):
        d_all = -math.inf
    d_sub = rho + cert.clearance_m  # the subset's exact min gap (+inf without obstacles)
    if d_all >= d_sub:
        return sample
    margin = d_all - params.rho_min_m
    fixed = replace(cert, tube_clear=rho <= d_all, centre_margin_ok=margin > 0.0,
                    clearance_m=d_all - rho, centre_margin_m=margin)
    return make_tube_sample(sample.t_s, sample.centre_m, sample.centre_velocity_mps, rho,
                            sample.radius_rate_mps, sample.phase, sample.active_obstacles,
                            fixed)


@dataclass(frozen=True, slots=True)
class CapSelection:
    """What the obstacle cap (T18) computed on the last tick, for callers that need distances
    to the same obstacles (the runtime's clearance and nearest obstacles): the kept subset
    (rows in the set's order), the centre σ₀ its gaps were measured from and the smallest gap
    ‖σ₀ − o_j‖ − ρ_o,j among the obstacles left out. Every left-out obstacle is then at
    least ``dropped_min_gap_m − ‖p − σ₀‖`` from any point p (triangle inequality), so a
    caller can prove that the subset holds the nearest obstacles to p without a pass over the
    whole set."""

    subset: ObstacleSet
    centre_m: FloatArray
    dropped_min_gap_m: float


@dataclass(slots=True)
class StackWork:
    """Work counters of the last tick (T18; for tests and benchmarks, not for control): how
    many obstacles came in and how many the tube and look-ahead were handed."""

    obstacles_in: int = 0
    obstacles_to_kernels: int = 0
    max_obstacles_to_kernels: int = 0  # over the ticks since reset
    capped_ticks: int = 0  # ticks on which the cap dropped obstacles


@dataclass(frozen=True, slots=True)
class StackTick:
    """One tick of the stack: what the runtime sends and logs, what the supervisor judges."""

    t_s: float
    # velocity (funnel order 1) or gravity-excluded acceleration (order 2), task frame, after
    # the guard
    command: FloatArray
    sample: TubeSample  # Γ(t) as the tube computed it, with its certificate
    funnel: FunnelOutput  # the funnel's own output (command before the guard; e1 vs tracked)
    tracked: TubeSample  # the ball the funnel tracked: Γ, or Γ' of the target approach (C8)
    guard_active: int  # constraints over the guard's trigger (0: the funnel's command as is)
    guard_min_gap_m: float  # smallest gap the guard saw (NaN without a guard)
    side_label: int  # the tube's side label in force (T14)
    detour_active: bool  # a look-ahead detour goal is in force (T16)
    target_shift_m: float  # ‖δ‖ of the target approach (0 without one)
    reference_mps: FloatArray  # the funnel's velocity reference r₂ after saturation
    # max(0, ‖x − σ‖ − ρ): how far the measured position is outside Γ(t) (0 inside)
    tube_exit_m: float
    # the mission-assumption verdict, on the first tick after reset only (else None)
    assumptions: MissionAssumptions | None


# StackTick built through its slot descriptors (as types.make_tube_sample builds TubeSample):
# the same object as the frozen dataclass's __init__ builds, at about half the cost, once a tick
(_s_t, _s_cmd, _s_sample, _s_funnel, _s_tracked, _s_gact, _s_gap, _s_side, _s_detour, _s_shift,
 _s_ref, _s_exit, _s_assume) = (vars(StackTick)[n].__set__ for n in StackTick.__slots__)
assert StackTick.__slots__ == (
    "t_s", "command", "sample", "funnel", "tracked", "guard_active", "guard_min_gap_m",
    "side_label", "detour_active", "target_shift_m", "reference_mps", "tube_exit_m",
    "assumptions")
_new = object.__new__


def _make_tick(t_s: float, command: FloatArray, sample: TubeSample, funnel: FunnelOutput,
               tracked: TubeSample, guard_active: int, guard_min_gap_m: float, side_label: int,
               detour_active: bool, target_shift_m: float, reference_mps: FloatArray,
               tube_exit_m: float, assumptions: MissionAssumptions | None) -> StackTick:
    o: StackTick = _new(StackTick)
    _s_t(o, t_s)
    _s_cmd(o, command)
    _s_sample(o, sample)
    _s_funnel(o, funnel)
    _s_tracked(o, tracked)
    _s_gact(o, guard_active)
    _s_gap(o, guard_min_gap_m)
    _s_side(o, side_label)
    _s_detour(o, detour_active)
    _s_shift(o, target_shift_m)
    _s_ref(o, reference_mps)
    _s_exit(o, tube_exit_m)
    _s_assume(o, assumptions)
    return o


class FlightStack:
    """The layers of the module docstring for one vehicle; ``reset`` per mission."""

    __slots__ = ("_approach", "_assumptions", "_first", "_funnel", "_guard", "_params",
                 "_selector", "_task", "_tube", "last_selection", "last_tick", "work")

    def __init__(self, params: FlightStackParams) -> None:
        validate_stack_params(params)
        self._params = params
        self._task: ReachAvoidTask | None = None
        self._tube: SpatiotemporalTube | None = None
        self._funnel: FunnelController | None = None
        self._selector: SideSelector | None = None
        self._approach: TargetApproach | None = None
        self._guard: CollisionGuard | None = None
        self._assumptions: MissionAssumptions | None = None
        self._first = True
        self.last_tick: StackTick | None = None
        # the cap's selection on the last tick (None: the tick was not capped)
        self.last_selection: CapSelection | None = None
        self.work = StackWork()

    @property
    def params(self) -> FlightStackParams:
        return self._params

    @property
    def task(self) -> ReachAvoidTask | None:
        return self._task

    @property
    def tube(self) -> SpatiotemporalTube | None:
        return self._tube

    @property
    def funnel(self) -> FunnelController | None:
        return self._funnel

    @property
    def selector(self) -> SideSelector | None:
        return self._selector

    @property
    def approach(self) -> TargetApproach | None:
        return self._approach

    @property
    def guard(self) -> CollisionGuard | None:
        return self._guard

    @property
    def assumptions(self) -> MissionAssumptions | None:
        """The verdict of this mission's assumption check (None before it ran)."""
        return self._assumptions

    def reset(self, task: ReachAvoidTask) -> None:
        """A fresh tube (σ(0) = s), funnel, selector, approach and guard for ``task``."""
        p = self._params
        self._task = task
        self._tube = SpatiotemporalTube(task, p.tube)
        self._selector = None if p.lookahead is None else SideSelector(p.lookahead)
        self._funnel = FunnelController(p.funnel, p.limits, task.dim)
        self._approach = None if p.target_approach is None else TargetApproach(
            p.target_approach, task)
        self._guard = None if p.guard is None else CollisionGuard(
            p.guard, p.limits, task.dim, p.funnel.order,
            vehicle_radius_m=p.tube.vehicle_radius_m, workspace=task.workspace)
        self._assumptions = None
        self._first = True
        self.last_tick = None
        self.last_selection = None
        self.work = StackWork()

    def check_assumptions(self, obstacles0: ObstacleSet) -> MissionAssumptions:
        """Check this mission's assumptions against the obstacles at t = 0 (once: the first
        ``step`` reuses the verdict). ValueError for unusable inputs."""
        if self._task is None:
            raise RuntimeError("FlightStack.check_assumptions called before reset")
        if self._assumptions is None:
            self._assumptions = check_mission_assumptions(self._task, self._params.tube,
                                                          obstacles0)
        return self._assumptions

    def step(self, t_s: float, position_m: FloatArray, velocity_mps: FloatArray,
             obstacles: ObstacleSet) -> StackTick:
        """One control tick at ``t_s`` with the measured state (task frame) and the obstacle
        report; returns the command and everything about how it was made."""
        tube, funnel = self._tube, self._funnel
        if tube is None or funnel is None:
            raise RuntimeError("FlightStack.step called before reset")
        assumptions = None
        if self._first:
            self._first = False
            assumptions = self.check_assumptions(obstacles)
        # T18: the tube and the look-ahead see at most max_obstacles (the nearest by gap)
        cap = self._params.max_obstacles
        near, dropped_min = obstacles, math.inf
        self.last_selection = None
        if cap and obstacles.ids.shape[0] > cap:
            sigma0 = tube.centre_m
            near, dropped_min = _nearest(obstacles, sigma0, t_s, cap)
            if obstacles.t_s == t_s:  # gaps of the obstacles as given (no extrapolation)
                self.last_selection = CapSelection(near, sigma0, dropped_min)
        work = self.work
        work.obstacles_in = obstacles.count
        work.obstacles_to_kernels = near.count
        if near.count > work.max_obstacles_to_kernels:
            work.max_obstacles_to_kernels = near.count
        selector = self._selector
        if selector is not None:
            selector.before_step(tube, near)
        sample = tube.step(t_s, near)
        if near is not obstacles:  # the evidence: exact distances to every obstacle
            work.capped_ticks += 1
            tp = self._params.tube
            # a left-out obstacle's gap at the new centre is ≥ dropped_min − ‖σ − σ₀‖ (the
            # triangle inequality; same obstacle time): when that cannot beat the subset's
            # nearest, the tube's certificate is already the exact one over all obstacles
            d = sample.centre_m - sigma0
            inflate = tp.vehicle_radius_m if tp.mode == "vehicle" else 0.0
            bound = dropped_min - inflate - math.sqrt(float(d @ d))
            if sample.t_s != t_s or not bound >= sample.radius_m + sample.certificate.clearance_m:
                sample = certify_all_obstacles(sample, obstacles, tp)
        approach = self._approach
        tracked = sample if approach is None else approach.apply(t_s, position_m, sample)
        out = funnel.update(t_s, position_m, velocity_mps, tracked)
        command = out.command
        guard = self._guard
        if guard is not None:
            guarded = guard.filter(command, position_m, velocity_mps, obstacles)
            command = guarded.command
            guard_active, guard_gap = guarded.active_constraints, guarded.min_gap_m
        else:
            guard_active, guard_gap = 0, math.nan
        d = np.asarray(position_m, dtype=np.float64) - sample.centre_m
        exit_m = math.sqrt(float(d @ d)) - sample.radius_m
        tick = _make_tick(
            t_s, command, sample, out, tracked, guard_active, guard_gap, tube.side_label,
            selector is not None and selector.detour_m is not None,
            0.0 if approach is None else approach.shift_m, funnel.last_reference_mps,
            exit_m if exit_m > 0.0 else 0.0, assumptions)
        self.last_tick = tick
        return tick


@dataclass(frozen=True, slots=True)
class WarmUpReport:
    """What :func:`warm_up` did: compiled specialisations of the entry kernels (first run in an
    environment, or after a source change: slow) and those loaded from numba's disk cache
    (fast); both 0 when already warm or without numba. ``seconds``: the time taken by the
    caller's clock (None without one)."""

    compiled: int
    loaded: int
    seconds: float | None


def _entry_dispatchers(wall_images: bool) -> list[Any]:
    from stt_offboard.core import funnel_kernel, guard, tube_kernel
    from stt_offboard.core import wall_images as wall_images_mod

    out = [tube_kernel.tube_step, tube_kernel.tube_sample, tube_kernel.tube_rollouts,
           funnel_kernel.funnel_update, getattr(guard, "_guard_kernel"),  # noqa: B009
           _nearest_kernel]
    if wall_images:
        out.append(getattr(wall_images_mod, "_images_kernel"))  # noqa: B009
    return out


def _cache_counts(dispatchers: list[Any]) -> tuple[int, int]:
    misses = hits = 0
    for d in dispatchers:
        stats = getattr(d, "stats", None)
        if stats is not None:
            misses += sum(stats.cache_misses.values())
            hits += sum(stats.cache_hits.values())
    return misses, hits


def warm_up(params: FlightStackParams | None = None, *,
            clock: Callable[[], float] | None = None) -> WarmUpReport:
    """Compile (or load from numba's disk cache) every kernel the stack uses: tube (step,
    sample, look-ahead rollouts), funnel, guard, and the wall-image kernel only if
    ``params.lookahead.wall_images`` (simulator-only). Call before arming so that no control
    tick compiles; idempotent, a no-op without numba. ``clock``: a monotonic clock (seconds)
    to time it with (pure core: the caller passes it)."""
    from stt_offboard.core import funnel as funnel_mod
    from stt_offboard.core import guard as guard_mod
    from stt_offboard.core import tube as tube_mod
    from stt_offboard.core import wall_images as wall_images_mod
    from stt_offboard.core._jit import HAVE_NUMBA

    t0 = clock() if clock is not None else 0.0
    walls = (params is not None and params.lookahead is not None
             and params.lookahead.wall_images)
    compiled = loaded = 0
    if HAVE_NUMBA:
        dispatchers = _entry_dispatchers(walls)
        misses0, hits0 = _cache_counts(dispatchers)
        tube_mod.warm_up()
        funnel_mod.warm_up()
        guard_mod.warm_up()
        _warm_up_nearest()
        if walls:
            wall_images_mod.warm_up()
        misses1, hits1 = _cache_counts(dispatchers)
        compiled, loaded = misses1 - misses0, hits1 - hits0
    seconds = clock() - t0 if clock is not None else None
    return WarmUpReport(compiled, loaded, seconds)
