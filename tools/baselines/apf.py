"""Artificial potential field baseline (Khatib 1986), vectorised over obstacles.

Attractive potential: quadratic within ``conic_radius_m`` of the goal η, conic beyond it, so
the pull is k_att (η − x) near the goal and has constant magnitude k_att · d* far from it.
Repulsive potential (Khatib): U_rep,j = ½ k_rep (1/g_j − 1/g_0)² for gaps g_j < g_0, whose
negative gradient is k_rep (1/g_j − 1/g_0) / g_j² · n_j (n_j the unit normal away from
obstacle j). Obstacles are used at their current positions only (no prediction), as the
classic method does.

Arena walls: each of the 2n faces of the arena box is one more repulsive source of exactly the
same form, influence distance g_0 and inflation, with g the distance from the vehicle to the
plane minus the vehicle radius and the inflation margin (instead of the distance to the
ball) and n the inward unit normal of the face. Near a corner the two faces add up.

First-order vehicle: the force is the velocity command. Second-order vehicle: the force is a
desired velocity and the acceleration is k_v (F − v), i.e. the force plus velocity damping
k_v v; the terminal speed along a constant force is therefore |F|, capped at the cruise speed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stt_offboard.core.types import FloatArray, ObstacleSet, ReachAvoidTask, VehicleLimits
from tools.baselines.common import (
    Arena,
    BaselineBase,
    MethodStats,
    as_vector,
    clip_norm,
    cruise_speed_mps,
    finite_command,
    wall_geometry,
)


@dataclass(frozen=True, slots=True)
class ApfParams:
    """APF tuning (fixed before the final benchmark run; see docs/benchmark.md)."""

    k_att_per_s: float = 1.0  # attractive gain: desired speed per metre near the goal
    conic_radius_m: float = 1.0  # quadratic inside, conic outside; far pull = cruise speed
    k_rep: float = 0.1  # repulsive gain (m³/s); swept 0.1-1.2 on tuning seeds
    influence_m: float = 0.5  # g_0: gap beyond which no force; swept 0.5-1.2
    gap_floor_m: float = 0.02  # the 1/g² singularity is evaluated no closer than this
    k_v_per_s: float = 3.0  # velocity damping / tracking gain (second order)
    inflation_m: float = 0.1  # obstacles are inflated by this safety margin


def apf_force(
    position_m: FloatArray,
    target_m: FloatArray,
    centres_m: FloatArray,
    radii_m: FloatArray,
    params: ApfParams,
    speed_cap_mps: float,
    arena: Arena | None = None,
) -> FloatArray:
    """Negative gradient of the total potential at ``position_m`` (a desired velocity, m/s).

    Pure and vectorised: ``centres_m`` (m, n), ``radii_m`` (m,). The attractive part is scaled
    so that its conic (far-field) magnitude is ``speed_cap_mps``; the sum is capped at it.
    ``arena`` = (lo, hi): the box the vehicle's *centre* must stay in (the caller shrinks the
    arena by the vehicle radius, as it grows ``radii_m`` by it); each face repels like an
    obstacle. None: no walls.
    """
    to_goal = target_m - position_m
    dist_goal = float(np.linalg.norm(to_goal))
    # k_att d* equals the cruise speed, so far from the goal the pull asks for cruise speed.
    k_att = min(params.k_att_per_s, speed_cap_mps / params.conic_radius_m)
    if dist_goal <= params.conic_radius_m:
        force = k_att * to_goal
    else:
        force = (k_att * params.conic_radius_m / dist_goal) * to_goal
    if centres_m.shape[0]:
        rel = position_m[None, :] - centres_m
        dist = np.linalg.norm(rel, axis=1)
        gap = dist - radii_m - params.inflation_m
        near = gap < params.influence_m
        if np.any(near):
            normals = rel[near] / np.maximum(dist[near], 1e-9)[:, None]
            force = force + _repulsion(gap[near], normals, params)
    if arena is not None:
        force = force + _repulsion(*wall_geometry(position_m, arena, params.inflation_m), params)
    return clip_norm(force, speed_cap_mps)


def _repulsion(gaps_m: FloatArray, normals: FloatArray, params: ApfParams) -> FloatArray:
    """Σ_j k_rep (1/g_j − 1/g_0)/g_j² n_j over the sources with g_j < g_0 (Khatib's gradient)."""
    near = gaps_m < params.influence_m
    g = np.maximum(gaps_m[near], params.gap_floor_m)
    mag = params.k_rep * (1.0 / g - 1.0 / params.influence_m) / (g * g)
    out: FloatArray = mag @ normals[near]
    return out


def apf_step(
    position_m: FloatArray,
    velocity_mps: FloatArray,
    target_m: FloatArray,
    centres_m: FloatArray,
    radii_m: FloatArray,
    params: ApfParams,
    speed_cap_mps: float,
    second_order: bool = True,
    arena: Arena | None = None,
) -> FloatArray:
    """One unsaturated APF command: velocity (first order) or acceleration (second order).

    This is the function ``tools/bench_tick.py`` times against the STT tick. ``arena``: as in
    ``apf_force`` (already shrunk by the vehicle radius).
    """
    force = apf_force(position_m, target_m, centres_m, radii_m, params, speed_cap_mps, arena)
    if second_order:
        return params.k_v_per_s * (force - velocity_mps)
    return force


class ApfMethod(BaselineBase):
    """The APF as a ``Method`` for the shared runner."""

    def __init__(
        self,
        kind: str = "second_order",
        limits: VehicleLimits | None = None,
        params: ApfParams | None = None,
        vehicle_radius_m: float = 0.0,
        arena: Arena | None = None,
    ) -> None:
        super().__init__("apf", kind, limits, vehicle_radius_m, arena)
        self.params = params or ApfParams()
        # the box the centre must stay in: the arena shrunk by the body radius
        self._centre_box: Arena | None = None
        if self.arena is not None:
            lo, hi = self.arena
            self._centre_box = (lo + vehicle_radius_m, hi - vehicle_radius_m)
        self._target = np.zeros(3)
        self._speed_cap = 1.0

    def reset(self, task: ReachAvoidTask, position_m: FloatArray, velocity_mps: FloatArray) -> None:
        self._target = as_vector("target_m", task.target_m, task.dim)
        self._speed_cap = cruise_speed_mps(task, self.limits)
        self.stats = MethodStats()

    def step(
        self,
        t_s: float,
        position_m: FloatArray,
        velocity_mps: FloatArray,
        obstacles: ObstacleSet,
    ) -> FloatArray:
        self.stats.ticks += 1
        cmd = apf_step(
            position_m,
            velocity_mps,
            self._target,
            obstacles.centres_m,
            obstacles.radii_m + self.vehicle_radius_m,
            self.params,
            self._speed_cap,
            second_order=self.kind == "second_order",
            arena=self._centre_box,
        )
        out, fell_back = finite_command(cmd, velocity_mps, self.kind, self.limits)
        self.stats.fallback_ticks += int(fell_back)
        return out
