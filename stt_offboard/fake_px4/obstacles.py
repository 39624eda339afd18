"""Scripted moving ball obstacles the fake publishes as STT_OBSTACLE (pure, closed form).

A small adapter: the simulator's obstacle scripts (stt_offboard/sim/obstacles.py) were not in
the tree when this was written; switch to them when they land so the fake and the simulator
share one definition. Positions are local NED, metres; times are seconds since the fake booted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stt_offboard.core.types import FloatArray, ObstacleSet

Vec3 = tuple[float, float, float]


def _reflect(x0: float, v: float, lo: float, hi: float, t: float) -> tuple[float, float]:
    """Position and velocity of a point bouncing elastically between lo and hi."""
    span = hi - lo
    if span <= 0.0 or v == 0.0:
        return x0, 0.0 if span <= 0.0 else v
    u = (x0 - lo + v * t) % (2.0 * span)
    if u <= span:
        return lo + u, v
    return hi - (u - span), -v


@dataclass(frozen=True, slots=True)
class ScriptedObstacle:
    obstacle_id: int
    kind: str
    radius_m: float
    start_m: Vec3
    velocity_mps: Vec3 = (0.0, 0.0, 0.0)
    box_min_m: Vec3 = (0.0, 0.0, 0.0)
    box_max_m: Vec3 = (0.0, 0.0, 0.0)
    orbit_radius_m: float = 0.0
    period_s: float = 1.0
    radius_rate_mps: float = 0.0

    @staticmethod
    def constant_velocity(oid: int, radius_m: float, start_m: Vec3, velocity_mps: Vec3,
                          radius_rate_mps: float = 0.0) -> ScriptedObstacle:
        return ScriptedObstacle(oid, "constant_velocity", radius_m, start_m, velocity_mps,
                                radius_rate_mps=radius_rate_mps)

    @staticmethod
    def bounce(oid: int, radius_m: float, start_m: Vec3, velocity_mps: Vec3, box_min_m: Vec3,
               box_max_m: Vec3, radius_rate_mps: float = 0.0) -> ScriptedObstacle:
        for i in range(3):
            if not box_min_m[i] <= start_m[i] <= box_max_m[i]:
                raise ValueError(f"bounce start_m {start_m} outside box {box_min_m}..{box_max_m}")
        return ScriptedObstacle(oid, "bounce", radius_m, start_m, velocity_mps, box_min_m,
                                box_max_m, radius_rate_mps=radius_rate_mps)

    @staticmethod
    def circle(oid: int, radius_m: float, centre_m: Vec3, orbit_radius_m: float, period_s: float,
               radius_rate_mps: float = 0.0) -> ScriptedObstacle:
        return ScriptedObstacle(oid, "circle", radius_m, centre_m, orbit_radius_m=orbit_radius_m,
                                period_s=period_s, radius_rate_mps=radius_rate_mps)

    def state(self, t_s: float) -> tuple[FloatArray, FloatArray, float]:
        """(centre_m, velocity_mps, radius_m) at ``t_s``; the radius never goes below 0."""
        radius = max(self.radius_m + self.radius_rate_mps * t_s, 0.0)
        if self.kind == "constant_velocity":
            p = np.asarray(self.start_m) + t_s * np.asarray(self.velocity_mps)
            return p, np.asarray(self.velocity_mps, dtype=np.float64), radius
        if self.kind == "bounce":
            pv = [_reflect(self.start_m[i], self.velocity_mps[i], self.box_min_m[i],
                           self.box_max_m[i], t_s) for i in range(3)]
            return np.array([a for a, _ in pv]), np.array([b for _, b in pv]), radius
        w = 2.0 * math.pi / self.period_s
        c, s = math.cos(w * t_s), math.sin(w * t_s)
        r = self.orbit_radius_m
        p = np.asarray(self.start_m) + np.array([r * c, r * s, 0.0])
        return p, np.array([-r * w * s, r * w * c, 0.0]), radius


def obstacle_set(obstacles: tuple[ScriptedObstacle, ...], t_s: float) -> ObstacleSet:
    """Ground truth of every scripted obstacle at ``t_s`` (for tests and logs)."""
    if not obstacles:
        return ObstacleSet.empty(3, t_s)
    states = [o.state(t_s) for o in obstacles]
    return ObstacleSet(
        t_s=t_s,
        ids=np.array([o.obstacle_id for o in obstacles], dtype=np.int64),
        centres_m=np.array([s[0] for s in states]),
        velocities_mps=np.array([s[1] for s in states]),
        radii_m=np.array([s[2] for s in states]),
        radius_rates_mps=np.array(
            [o.radius_rate_mps if s[2] > 0.0 else 0.0
             for o, s in zip(obstacles, states, strict=True)]
        ),
    )
