"""What the 50 Hz loop flies, as a pure class: the mission's tasks on the one flight stack.

Every setpoint that leaves the app comes from :class:`~stt_offboard.core.flight_stack.FlightStack`
(tube + look-ahead + target approach + funnel + guard). The supervisor chooses a *stream kind*;
this class turns it into a T-RAS task for the stack:

* ``leg``: the mission's leg i, its clock started by the supervisor (``leg_t0_s``);
* ``transit``: from where the vehicle is to the leg's start ball S (a tube like any other, so
  obstacles are avoided on the way), t_c from the distance at half the centre speed limit;
* ``hold_here``: S = T = a ball round the point where streaming began (the stay phase of the
  tube, T7, holds it): used while entering offboard, before PX4 has switched.

Obstacles: the MAVLink table's snapshot (NED, 3D) plus the mission's virtual obstacles (their
clock: seconds since the first leg started; frozen at t = 0 before that). A 2D mission flies
in the plane z = altitude: 3D balls are cut by the plane (radius √(r² − Δz²)) and the vertical
axis is held by :class:`~stt_offboard.core.altitude_hold.AltitudeHold`.

Pure: time is an argument; no asyncio, sockets or clocks.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from stt_offboard.core.altitude_hold import AltitudeHold
from stt_offboard.core.flight_stack import CapSelection, FlightStack, StackTick
from stt_offboard.core.types import FloatArray, IntArray, ObstacleSet, ReachAvoidTask
from stt_offboard.mission.loader import LoadedMission

StreamKind = Literal["none", "transit", "leg", "hold_here"]

VIRTUAL_ID_OFFSET = 1 << 32  # virtual obstacle ids never collide with MAVLink ids (< 2^24)
START_TOLERANCE_FRACTION = 0.5  # a leg starts with the vehicle this deep inside Γ(0)


@dataclass(frozen=True, slots=True)
class ControlTick:
    """One tick of the loop: the setpoint and what the supervisor and the log need."""

    accel_ned_mps2: FloatArray  # (3,) gravity-excluded acceleration setpoint, NED
    mission_t_s: float  # time on the clock of the task being flown
    kind: StreamKind  # what was flown: leg / transit / hold_here
    leg_index: int  # the leg (flown, or transited to)
    stack: StackTick
    obstacles: ObstacleSet  # what the tube saw (task dim)
    clearance_m: float  # min ‖x − o_j‖ − r_j − vehicle radius (inf without obstacles)
    nearest: FloatArray  # (3, 4) nearest obstacles: n, e, d (NaN in 2D), radius; NaN rows
    tube_exit_m: float  # max(0, ‖x − σ‖ − ρ): how far outside Γ(t)
    outside_geofence_m: float  # 0 inside the box (or without one)
    infeasible: str  # non-empty: the task failed its assumption check on the first tick


def _project_to_plane(obs: ObstacleSet, z_ned_m: float) -> ObstacleSet:
    """3D balls cut by the plane z = z_ned_m → 2D discs (balls that miss the plane drop)."""
    if obs.count == 0:
        return ObstacleSet.empty(2, obs.t_s)
    dz = obs.centres_m[:, 2] - z_ned_m
    r = obs.radii_m
    keep = np.abs(dz) < r
    r2 = np.sqrt(np.maximum(r[keep] ** 2 - dz[keep] ** 2, 0.0))
    # d(r')/dt from r'² = r² − Δz²: r' ṙ' = r ṙ − Δz v_z
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = np.where(r2 > 1e-9, (r[keep] * obs.radius_rates_mps[keep]
                                    - dz[keep] * obs.velocities_mps[keep, 2]) / r2, 0.0)
    return ObstacleSet(t_s=obs.t_s, ids=obs.ids[keep], centres_m=obs.centres_m[keep, :2].copy(),
                       velocities_mps=obs.velocities_mps[keep, :2].copy(), radii_m=r2,
                       radius_rates_mps=rate)


def _norm(v: FloatArray) -> float:
    """``float(np.linalg.norm(v))`` of a 1-D vector, bit for bit (numpy computes it as
    sqrt(v·v)), without its ~5 µs of Python-level dispatch (three calls a tick)."""
    return math.sqrt(float(v.dot(v)))


def _gaps_m(obs: ObstacleSet, point_m: FloatArray) -> FloatArray:
    """‖o_j − p‖ − r_j for every obstacle: one vectorised O(N) pass (the same arithmetic as
    ``np.linalg.norm(..., axis=1)``, bit for bit, without its Python-level overhead)."""
    diff = obs.centres_m - point_m
    gaps: FloatArray = np.sqrt(np.add.reduce(diff * diff, axis=1)) - obs.radii_m
    return gaps


def _three_nearest(gaps: FloatArray) -> IntArray:
    """Indices of the (up to) 3 smallest ``gaps``, nearest first, ties by index:
    ``argsort(gaps, kind="stable")[:3]`` in O(N) (three ``argmin`` passes, ~10x cheaper than
    sorting all N every tick at N = 1000). NaN or infinite gaps take the sort itself."""
    m = gaps.shape[0]
    if m > 3:
        w = gaps.copy()
        picked = []
        for _ in range(3):
            j = int(w.argmin())
            g = float(w[j])
            if not math.isfinite(g):  # NaN in the set (argmin returns it) or ±inf: sort
                break
            picked.append(j)
            w[j] = math.inf
        else:
            return np.array(picked, dtype=np.int64)
    order: IntArray = np.argsort(gaps, kind="stable")[:3]
    return order


# Floating-point slack of the triangle-inequality bound in _nearest_to (metres): far below
# any distance that matters, far above the rounding of a few additions of metre-sized values.
_BOUND_SLACK_M = 1e-9


def _nearest_to(obs: ObstacleSet, point_m: FloatArray, sel: CapSelection | None
                ) -> tuple[ObstacleSet, FloatArray, IntArray]:
    """(set, its gaps to ``point_m``, the 3 nearest rows of it), for the clearance and the
    logged nearest obstacles. With the cap's selection of this tick (T18): the kept subset's
    gaps only, when the triangle inequality proves that no left-out obstacle is as near as
    the subset's third nearest (so its min and its 3 nearest are those of the whole set,
    same order); otherwise, and without a selection, one pass over all of ``obs``."""
    if sel is not None and sel.subset.count >= 3:
        sub = sel.subset
        gaps = _gaps_m(sub, point_m)
        idx = _three_nearest(gaps)
        d = point_m - sel.centre_m
        bound = sel.dropped_min_gap_m - math.sqrt(float(d @ d)) - _BOUND_SLACK_M
        third = float(gaps[idx[-1]])
        if third < bound and math.isfinite(float(gaps.sum())):
            return sub, gaps, idx
    gaps = _gaps_m(obs, point_m)
    return obs, gaps, _three_nearest(gaps)


class MissionController:
    """Flies the supervisor's stream kind with the mission's flight stack (see module doc)."""

    def __init__(self, mission: LoadedMission, stack: FlightStack | None = None) -> None:
        self.mission = mission
        self.dim = mission.dim
        self.stack = stack if stack is not None else FlightStack(mission.profile)
        self.kind: StreamKind = "none"
        self.leg_index = 0
        self.task: ReachAvoidTask | None = None
        self._t0_s = 0.0
        self._first_leg_t0_s: float | None = None
        self._alt: AltitudeHold | None = None
        if self.dim == 2:
            z = mission.legs_ned[0].altitude_ned_m
            assert z is not None
            self._alt = AltitudeHold(z, mission.profile.limits)
        self.vehicle_radius_m = mission.profile.tube.vehicle_radius_m

    # ------------------------------------------------------------------ tasks
    def _ball_task(self, start_m: FloatArray, start_r: float, target_m: FloatArray,
                   target_r: float, t_c_s: float) -> ReachAvoidTask:
        """A transit/hold task; inside the geofence box only if its start ball fits in it (a
        vehicle that took off at the box's edge must be able to fly into it)."""
        fence = self.mission.geofence_ned
        if fence is not None:
            lo, hi = np.asarray(fence.lo_m), np.asarray(fence.hi_m)
            if np.any(start_m - start_r < lo) or np.any(start_m + start_r > hi):
                fence = None
        return ReachAvoidTask(start_m=tuple(float(v) for v in start_m), start_radius_m=start_r,
                              target_m=tuple(float(v) for v in target_m),
                              target_radius_m=target_r, t_c_s=t_c_s, workspace=fence)

    def _min_t_c_s(self) -> float:
        return max(5.0, 2.0 / max(self.mission.profile.tube.k1, 1e-9))

    def begin(self, kind: StreamKind, now_s: float, pos_ned_m: FloatArray,
              leg_index: int = 0, leg_t0_s: float | None = None) -> None:
        """Start flying ``kind`` at ``now_s`` from the vehicle position ``pos_ned_m`` (3,)."""
        self.kind = kind
        self.leg_index = leg_index
        self._t0_s = now_s
        if kind == "none":
            self.task = None
            return
        x = np.asarray(pos_ned_m, dtype=np.float64)[: self.dim]
        rho_max = self.mission.profile.tube.rho_max_m
        if kind == "leg":
            leg = self.mission.legs_ned[leg_index]
            self.task = leg.task
            self._t0_s = now_s if leg_t0_s is None else leg_t0_s
            if self._first_leg_t0_s is None:
                self._first_leg_t0_s = self._t0_s
        elif kind == "transit":
            s = self.mission.legs_ned[leg_index].task
            goal = np.asarray(s.start_m, dtype=np.float64)
            dist = float(np.linalg.norm(goal - x))
            speed = 0.5 * self.mission.profile.tube.centre_speed_max_mps
            t_c = max(self._min_t_c_s(), dist / max(speed, 1e-3) + 3.0)
            self.task = self._ball_task(x, rho_max, goal, max(rho_max, s.start_radius_m), t_c)
        else:  # hold_here
            self.task = self._ball_task(x, rho_max, x, rho_max, self._min_t_c_s())
        self.stack.reset(self.task)

    # ------------------------------------------------------------------ obstacles
    def obstacles(self, now_s: float, mavlink_ned: ObstacleSet) -> ObstacleSet:
        """The obstacle set the tube sees at ``now_s`` (task dim, NED), stamped with the time
        of the task being flown (the stack's clock: the tube extrapolates from ``t_s``)."""
        t_task = now_s - self._t0_s
        parts: list[ObstacleSet] = []
        if mavlink_ned.count:
            if self.dim == 2:
                assert self._alt is not None
                parts.append(_project_to_plane(mavlink_ned, self._alt.z_ref_ned_m))
            else:
                parts.append(mavlink_ned)
        virt = self.mission.virtual_obstacles
        if virt is not None and virt.count:
            t_v = 0.0 if self._first_leg_t0_s is None else max(0.0, now_s - self._first_leg_t0_s)
            v = virt.at(t_v)
            parts.append(ObstacleSet(t_s=t_task, ids=v.ids + VIRTUAL_ID_OFFSET,
                                     centres_m=v.centres_m[:, : self.dim],
                                     velocities_mps=v.velocities_mps[:, : self.dim],
                                     radii_m=v.radii_m, radius_rates_mps=v.radius_rates_mps))
        parts = [p for p in parts if p.count]
        if not parts:
            return ObstacleSet.empty(self.dim, t_task)
        if len(parts) == 1:  # one source (the common case): re-stamped, not copied
            p = parts[0]
            return ObstacleSet(t_s=t_task, ids=p.ids, centres_m=p.centres_m,
                               velocities_mps=p.velocities_mps, radii_m=p.radii_m,
                               radius_rates_mps=p.radius_rates_mps)
        return ObstacleSet.concat(parts, t_task)

    # ------------------------------------------------------------------ the tick
    def step(self, now_s: float, pos_ned_m: FloatArray, vel_ned_mps: FloatArray,
             mavlink_obstacles_ned: ObstacleSet, *, measure: bool = True) -> ControlTick:
        """The setpoint for ``now_s`` and what the supervisor needs. ``measure=False`` leaves
        ``clearance_m`` NaN and ``nearest`` empty: the app sends the setpoint first and then
        calls ``measure`` (the clearance is for the log and the summary, not the command)."""
        if self.task is None:
            raise RuntimeError("MissionController.step while no task is flown (kind 'none')")
        pos = np.asarray(pos_ned_m, dtype=np.float64)
        vel = np.asarray(vel_ned_mps, dtype=np.float64)
        d = self.dim
        obs = self.obstacles(now_s, mavlink_obstacles_ned)
        t = now_s - self._t0_s
        tick = self.stack.step(t, pos[:d], vel[:d], obs)
        accel = np.zeros(3)
        accel[:d] = tick.command
        if self._alt is not None:
            accel[2] = self._alt.update(now_s, float(pos[2]), float(vel[2]))
        infeasible = ""
        if tick.assumptions is not None and not tick.assumptions.ok:
            infeasible = "; ".join(tick.assumptions.messages) or "assumptions failed"
        sample = tick.sample
        tube_exit = max(0.0, _norm(pos[:d] - sample.centre_m) - sample.radius_m)
        fence = self.mission.geofence_ned
        outside = 0.0
        if fence is not None:
            lo = np.asarray(fence.lo_m)
            hi = np.asarray(fence.hi_m)
            p = pos[: lo.shape[0]]
            outside = float(max(0.0, np.max(lo - p), np.max(p - hi)))
        ct = ControlTick(accel_ned_mps2=accel, mission_t_s=t, kind=self.kind,
                         leg_index=self.leg_index, stack=tick, obstacles=obs,
                         clearance_m=math.nan, nearest=np.full((3, 4), np.nan),
                         tube_exit_m=tube_exit, outside_geofence_m=outside,
                         infeasible=infeasible)
        return self.measure(ct, pos) if measure else ct

    def measure(self, tick: ControlTick, pos_ned_m: FloatArray) -> ControlTick:
        """``tick`` with ``clearance_m`` (vehicle to the nearest surface of what the tube saw,
        inf without obstacles) and the 3 nearest obstacles filled in, for ``pos_ned_m``."""
        obs, d = tick.obstacles, self.dim
        pos = np.asarray(pos_ned_m, dtype=np.float64)
        clearance = math.inf
        nearest = np.full((3, 4), np.nan)
        if obs.count:
            near_obs, near_gaps, near_idx = _nearest_to(obs, pos[:d], self.stack.last_selection)
            clearance = float(near_gaps.min()) - self.vehicle_radius_m
            for row, j in enumerate(near_idx):
                nearest[row, :d] = near_obs.centres_m[j]
                nearest[row, 3] = near_obs.radii_m[j]
        return replace(tick, clearance_m=clearance, nearest=nearest)

    def inside_ball(self, pos_ned_m: FloatArray, which: Literal["start", "target"],
                    leg_index: int) -> bool:
        """Inside T; or, for S, close enough to s to start the leg's clock: the paper needs
        x(0) ∈ Γ(0) = B(s, ρ(0)) with ρ(0) ≤ ρ_max < d_S, so "inside S" is not enough. The
        vehicle must be within START_TOLERANCE_FRACTION·min(ρ_max, d_S) of s."""
        task = self.mission.legs_ned[leg_index].task
        if which == "start":
            c = task.start_m
            r = START_TOLERANCE_FRACTION * min(self.mission.profile.tube.rho_max_m,
                                               task.start_radius_m)
        else:
            c, r = task.target_m, task.target_radius_m
        p = np.asarray(pos_ned_m, dtype=np.float64)[: self.dim]
        return _norm(p - np.asarray(c)) <= r
