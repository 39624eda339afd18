"""Dynamic window approach (Fox, Burgard, Thrun 1997) for a holonomic vehicle, vectorised.

The dynamic window is the set of velocities reachable within ``window_s`` under the
acceleration limit: v* = v + a·window_s for sampled accelerations a (directions x magnitudes
inside the vehicle's acceleration set). Each candidate is rolled out over ``horizon_s``
(accelerate for window_s, then hold v*) against obstacles predicted at constant velocity;
candidates whose rollout comes within the inflated obstacle radius are inadmissible. The rest
are scored by
    cost = w_goal · ‖p(H) − η‖ / d₀  +  w_heading · (1 − cos∠(v*, η − x))
         + w_clear · (1 − min(g_min, g_cap) / g_cap)  +  w_speed · (1 − v*·ĝ / v_cap),
(goal progress, heading, clearance, speed toward the goal) and the best one is commanded as
the acceleration (v* − v)/window_s (second order) or the velocity v* (first order). With no
admissible candidate the vehicle brakes at the limit (counted as infeasible).

Arena walls are treated exactly like obstacles: a face's gap is the distance to its plane
minus the vehicle radius and the same inflation, a rollout that brings any face's gap to ≤ 0
is inadmissible, and the smallest wall gap enters the clearance term g_min with the obstacle
gaps. One addition, because walls never move away: if the vehicle is already inside a face's
inflation band (gap ≤ 0 now, e.g. pushed there by a disturbance), a rollout is admissible for
that face when it goes no deeper than now (gap stays > the current gap), so the vehicle can
steer back out instead of braking forever.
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
    brake_command,
    cruise_speed_mps,
    finite_command,
    saturate_accel,
    saturate_velocity,
    wall_geometry,
    with_arena_images,
)


@dataclass(frozen=True, slots=True)
class DwaParams:
    """DWA tuning (fixed before the final benchmark run; see docs/benchmark.md)."""

    window_s: float = 0.2  # velocities reachable in this time form the dynamic window
    horizon_s: float = 2.0  # rollout length
    rollout_dt_s: float = 0.1  # rollout sampling step (collision checks)
    n_directions_2d: int = 16
    magnitudes: tuple[float, ...] = (0.25, 0.5, 1.0)  # fractions of the acceleration limit
    w_goal: float = 1.0
    w_heading: float = 0.3
    w_clear: float = 0.6
    w_speed: float = 0.3
    clearance_cap_m: float = 1.0  # clearance beyond this earns nothing more
    inflation_m: float = 0.15  # safety margin added to every obstacle radius
    # predict obstacles heading for an arena face as bouncing off it (wall twins, T17): off,
    # no gain on tuning seeds 1400-1499 (both conditions): 194 -> 193 of 200 (docs/benchmark.md)
    wall_images: bool = False


def _unit_directions(dim: int, n_2d: int) -> FloatArray:
    """Evenly spread unit vectors: n_2d on the circle, or the 26 cube-neighbour directions."""
    if dim == 2:
        ang = np.arange(n_2d) * (2.0 * np.pi / n_2d)
        return np.stack([np.cos(ang), np.sin(ang)], axis=1)
    grid = np.array(
        [
            [i, j, k]
            for i in (-1, 0, 1)
            for j in (-1, 0, 1)
            for k in (-1, 0, 1)
            if (i, j, k) != (0, 0, 0)
        ],
        dtype=np.float64,
    )
    unit: FloatArray = grid / np.linalg.norm(grid, axis=1, keepdims=True)
    return unit


class DwaMethod(BaselineBase):
    """DWA as a ``Method`` for the shared runner."""

    def __init__(
        self,
        kind: str = "second_order",
        limits: VehicleLimits | None = None,
        params: DwaParams | None = None,
        vehicle_radius_m: float = 0.0,
        arena: Arena | None = None,
    ) -> None:
        super().__init__("dwa", kind, limits, vehicle_radius_m, arena)
        self.params = params or DwaParams()
        self._target = np.zeros(3)
        self._cap = 1.0
        self._d0 = 1.0
        self._unit: FloatArray = np.zeros((0, 3))
        self._t_roll: FloatArray = np.zeros(0)

    def reset(self, task: ReachAvoidTask, position_m: FloatArray, velocity_mps: FloatArray) -> None:
        p = self.params
        dim = task.dim
        self._target = as_vector("target_m", task.target_m, dim)
        self._cap = cruise_speed_mps(task, self.limits)
        self._d0 = max(float(np.linalg.norm(self._target - position_m)), 1.0)
        dirs = _unit_directions(dim, p.n_directions_2d)
        mags = np.asarray(p.magnitudes, dtype=np.float64)
        # Candidate set in "unit" form: zero plus directions x magnitudes (fractions of the limit).
        self._unit = np.vstack(
            [np.zeros((1, dim)), (mags[:, None, None] * dirs[None]).reshape(-1, dim)]
        )
        n_t = round(p.horizon_s / p.rollout_dt_s)
        self._t_roll = p.rollout_dt_s * np.arange(1, n_t + 1, dtype=np.float64)
        self.stats = MethodStats()

    def _candidates(self, velocity_mps: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(accelerations (S, n), window velocities v* (S, n)) inside the limits."""
        lim = self.limits
        if self.kind == "first_order":
            v_star = self._unit * self._cap
            return np.zeros_like(v_star), v_star
        a = self._unit * lim.accel_max_xy_mps2
        if a.shape[1] == 3:
            a[:, 2] = np.where(
                a[:, 2] < 0,
                a[:, 2] * (lim.accel_max_up_mps2 / lim.accel_max_xy_mps2),
                a[:, 2] * (lim.accel_max_down_mps2 / lim.accel_max_xy_mps2),
            )
        v_star = velocity_mps[None, :] + a * self.params.window_s
        speed = np.linalg.norm(v_star, axis=1)
        over = speed > self._cap
        v_star[over] *= (self._cap / speed[over])[:, None]
        a = (v_star - velocity_mps[None, :]) / self.params.window_s
        return a, v_star

    def _rollout(
        self, position_m: FloatArray, velocity_mps: FloatArray, a: FloatArray, v_star: FloatArray
    ) -> FloatArray:
        """Positions (S, T, n): accelerate for window_s, then hold v*."""
        t = self._t_roll[None, :, None]
        tw = self.params.window_s if self.kind == "second_order" else 0.0
        t_acc = np.minimum(t, tw)
        p_acc = (
            position_m[None, None, :]
            + velocity_mps[None, None, :] * t_acc
            + 0.5 * a[:, None, :] * t_acc**2
        )
        if self.kind == "first_order":
            p_acc = np.broadcast_to(position_m, p_acc.shape)
        traj: FloatArray = p_acc + v_star[:, None, :] * np.maximum(t - tw, 0.0)
        return traj

    def _wall_check(
        self, position_m: FloatArray, traj: FloatArray, arena: Arena
    ) -> tuple[FloatArray, np.ndarray]:
        """Per candidate: the smallest wall gap along its rollout and whether it is admissible.

        Gap of a face = distance to its plane − vehicle radius − inflation (``wall_geometry``).
        Admissible: every face's gap stays > min(0, that face's gap now) at every sample.
        """
        lo, hi = arena
        inset = self.vehicle_radius_m + self.params.inflation_m
        gaps = np.concatenate([traj - lo, hi - traj], axis=2) - inset  # (S, T, 2n)
        now, _ = wall_geometry(position_m, arena, inset)
        ok = np.all(gaps > np.minimum(now, 0.0)[None, None, :], axis=(1, 2))
        smallest: FloatArray = gaps.min(axis=(1, 2))
        return smallest, ok

    def step(
        self,
        t_s: float,
        position_m: FloatArray,
        velocity_mps: FloatArray,
        obstacles: ObstacleSet,
    ) -> FloatArray:
        p = self.params
        self.stats.ticks += 1
        a, v_star = self._candidates(velocity_mps)
        traj = self._rollout(position_m, velocity_mps, a, v_star)  # (S, T, n)
        to_goal = self._target - position_m
        dist_goal = float(np.linalg.norm(to_goal))
        g_hat = to_goal / max(dist_goal, 1e-9)

        min_gap = np.full(a.shape[0], np.inf)
        if p.wall_images:
            obstacles = with_arena_images(obstacles, self.arena, p.horizon_s)
        if obstacles.count:
            r = obstacles.radii_m + self.vehicle_radius_m + p.inflation_m
            gap_now = np.linalg.norm(obstacles.centres_m - position_m, axis=1) - r
            reach = p.horizon_s * (self._cap + np.linalg.norm(obstacles.velocities_mps, axis=1))
            rel = np.flatnonzero(gap_now <= reach + p.clearance_cap_m)
            if rel.shape[0]:
                o_pred = (
                    obstacles.centres_m[rel][None, :, :]
                    + self._t_roll[:, None, None] * obstacles.velocities_mps[rel][None, :, :]
                )
                d = (
                    np.linalg.norm(traj[:, :, None, :] - o_pred[None], axis=3)
                    - r[rel][None, None, :]
                )
                min_gap = d.min(axis=(1, 2))
        admissible = min_gap > 0.0
        if self.arena is not None:
            wall_gap, wall_ok = self._wall_check(position_m, traj, self.arena)
            admissible &= wall_ok
            min_gap = np.minimum(min_gap, wall_gap)
        if not np.any(admissible):
            self.stats.mark_infeasible(t_s)
            return brake_command(velocity_mps, self.kind, self.limits)

        end_dist = np.linalg.norm(traj[:, -1, :] - self._target, axis=1)
        speed = np.linalg.norm(v_star, axis=1)
        cos_head = np.where(speed > 1e-6, (v_star @ g_hat) / np.maximum(speed, 1e-6), 0.0)
        clear = np.minimum(min_gap, p.clearance_cap_m) / p.clearance_cap_m
        progress = np.clip(v_star @ g_hat, -self._cap, self._cap) / self._cap
        if dist_goal < 0.5:  # at the goal, speed toward it is no longer a virtue
            progress = np.zeros_like(progress)
        cost = (
            p.w_goal * end_dist / self._d0
            + p.w_heading * (1.0 - cos_head)
            + p.w_clear * (1.0 - clear)
            + p.w_speed * (1.0 - progress)
        )
        cost[~admissible] = np.inf
        best = int(np.argmin(cost))
        if self.kind == "second_order":
            cmd = saturate_accel(a[best], self.limits)
        else:
            cmd = saturate_velocity(v_star[best], self.limits)
        out, fell_back = finite_command(cmd, velocity_mps, self.kind, self.limits)
        self.stats.fallback_ticks += int(fell_back)
        return out
