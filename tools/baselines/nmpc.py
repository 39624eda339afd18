"""Nonlinear MPC baseline: CasADi + IPOPT, receding horizon, constant-velocity obstacles.

Model (exact discretisation of the double integrator at ``dt_s``, inputs held per interval):
    p_{k+1} = p_k + v_k dt + ½ u_k dt²,   v_{k+1} = v_k + u_k dt        (second order)
    p_{k+1} = p_k + u_k dt                                                (first order)
States are eliminated (single shooting: they are linear in u), so the decision vector is the
N inputs plus one slack per considered obstacle. Problem, re-solved at every 50 Hz tick:
    min  Σ_k w_goal ‖p_k − η‖² / d₀² + w_u ‖u_k‖² + w_T ‖p_N − η‖² / d₀²  + w_s Σ_j (s_j + s_j²)
    s.t. ‖p_k − (o_j + k·dt·v_o,j)‖² ≥ R_j² − s_j,   s_j ≥ 0          (k = 1..N, j = 1..K)
         ‖v_k‖² ≤ v_cap², horizontal ‖u_k‖ ≤ a_xy, vertical u_k within the NED limits.
The K obstacles include the wall twins (``wall_images``, on: an obstacle meeting an arena
face within the horizon also enters as its mirror image, i.e. after a specular bounce; T17).
Arena (when given): path constraints on every predicted position, per axis,
    lo + r_v + margin − s_a ≤ p_k,i ≤ hi − r_v − margin + s_a,   s_a ≥ 0   (k = 1..N),
i.e. state bounds on the positions (single shooting makes them general constraints), with one
more slack s_a penalised like the obstacle slacks (w_s (s_a + s_a²)), so a vehicle already in
the margin band (or pushed out by a disturbance) still has a feasible problem. ``margin`` is
the obstacles' margin. Without an arena the problem is built exactly as before (no s_a).
Obstacles: the K nearest ones in range at their current position and velocity (no future
knowledge); absent ones are padded far away. The solver is built once per (dim, model) and
reused as a CasADi function; warm start from the previous solution (primal and dual);
IPOPT is silent and capped by ``max_iter`` (not by CPU time, so runs are deterministic).
Fallback: if IPOPT fails and its iterate is not feasible, the previous plan, shifted by the
time elapsed since it was made, is replayed while it lasts; after that the vehicle brakes.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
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
    nearest_indices,
    obstacle_geometry,
    with_arena_images,
)

_FAR_M = 1.0e4  # where padding obstacles are put
_OK_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True, slots=True)
class NmpcParams:
    """NMPC tuning (fixed before the final benchmark run; see docs/benchmark.md)."""

    horizon: int = 15  # N intervals
    dt_s: float = 0.1  # interval length: a 1.5 s look-ahead
    max_obstacles: int = 8  # K
    w_goal: float = 1.0
    w_terminal: float = 5.0
    w_u: float = 0.01
    w_slack: float = 1.0e3
    margin_m: float = 0.15  # added to every obstacle radius
    speed_factor: float = 1.0  # v_cap = this x cruise speed
    max_iter: int = 40
    feasibility_tol_m2: float = 1e-3  # an unconverged iterate is accepted below this violation
    # predict obstacles heading for an arena face as bouncing off it (wall twins, T17): on, as
    # it helped on tuning seeds 1400-1449 (both conditions): 98 -> 100 of 100 (docs/benchmark.md)
    wall_images: bool = True


_SOLVER_CACHE: dict[tuple[int, str, NmpcParams, bool], Any] = {}


def _build_solver(dim: int, kind: str, p: NmpcParams, arena: bool = False) -> Any:
    """(solver, (n_obs_g, n_speed_g, n_acc_g, n_arena_g)); decision vector (vec(u), s[, s_a])."""
    key = (dim, kind, p, arena)
    if key in _SOLVER_CACHE:
        return _SOLVER_CACHE[key]
    n, k_obs, dt = p.horizon, p.max_obstacles, p.dt_s
    u = ca.SX.sym("u", dim, n)
    s = ca.SX.sym("s", k_obs)
    s_a = ca.SX.sym("s_a", 1 if arena else 0)
    # parameters: x0 (pos, vel), goal, 1/d0², v_cap², a_xy², obstacles (pos, vel, radius)
    par = ca.SX.sym("par", 2 * dim + dim + 3 + k_obs * (2 * dim + 1))
    pos = par[0:dim]
    vel = par[dim : 2 * dim]
    goal = par[2 * dim : 3 * dim]
    inv_d0_sq, v_cap_sq, a_xy_sq = par[3 * dim], par[3 * dim + 1], par[3 * dim + 2]
    o_base = 3 * dim + 3
    obs_p = [
        par[o_base + j * (2 * dim + 1) : o_base + j * (2 * dim + 1) + dim] for j in range(k_obs)
    ]
    obs_v = [
        par[o_base + j * (2 * dim + 1) + dim : o_base + j * (2 * dim + 1) + 2 * dim]
        for j in range(k_obs)
    ]
    obs_r = [par[o_base + j * (2 * dim + 1) + 2 * dim] for j in range(k_obs)]

    cost: Any = ca.SX(0)
    g_obs, g_speed, g_acc, g_lo, g_hi = [], [], [], [], []
    for k in range(n):
        uk = u[:, k]
        if kind == "second_order":
            pos = pos + vel * dt + 0.5 * uk * dt**2
            vel = vel + uk * dt
            g_speed.append(ca.sumsqr(vel) - v_cap_sq)
            g_acc.append(ca.sumsqr(uk[0:2]) - a_xy_sq)
        else:
            pos = pos + uk * dt
            g_speed.append(ca.sumsqr(uk) - v_cap_sq)
        if arena:  # lbg = lo', ubg = hi' per axis (numbers given at solve time)
            g_lo.append(pos + s_a)
            g_hi.append(pos - s_a)
        w = p.w_terminal if k == n - 1 else p.w_goal
        cost += w * ca.sumsqr(pos - goal) * inv_d0_sq + p.w_u * ca.sumsqr(uk)
        t_k = (k + 1) * dt
        for j in range(k_obs):
            o_k = obs_p[j] + t_k * obs_v[j]
            g_obs.append(ca.sumsqr(pos - o_k) - obs_r[j] ** 2 + s[j])
    cost += p.w_slack * (ca.sum1(s) + ca.sumsqr(s))
    if arena:
        cost += p.w_slack * (ca.sum1(s_a) + ca.sumsqr(s_a))
    g = ca.vertcat(*g_obs, *g_speed, *g_acc, *g_lo, *g_hi)
    nlp: dict[str, Any] = {"x": ca.vertcat(ca.vec(u), s, s_a), "p": par, "f": cost, "g": g}
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "ipopt.sb": "yes",
        "print_time": False,
        "ipopt.max_iter": p.max_iter,
        "ipopt.tol": 1e-4,
        "ipopt.acceptable_tol": 1e-2,
        "ipopt.acceptable_iter": 3,
        "ipopt.warm_start_init_point": "yes",
        "ipopt.mu_init": 1e-3,
        "error_on_fail": False,
    }
    solver = ca.nlpsol("nmpc", "ipopt", nlp, opts)
    n_g = (len(g_obs), len(g_speed), len(g_acc), dim * (len(g_lo) + len(g_hi)))
    _SOLVER_CACHE[key] = (solver, n_g)
    return _SOLVER_CACHE[key]


class NmpcMethod(BaselineBase):
    """The NMPC as a ``Method`` for the shared runner."""

    def __init__(
        self,
        kind: str = "second_order",
        limits: VehicleLimits | None = None,
        params: NmpcParams | None = None,
        vehicle_radius_m: float = 0.0,
        arena: Arena | None = None,
    ) -> None:
        super().__init__("nmpc", kind, limits, vehicle_radius_m, arena)
        self.params = params or NmpcParams()
        self.solver_failures = 0
        self._dim = 0
        self._target = np.zeros(3)
        self._cap = 1.0
        self._inv_d0_sq = 1.0
        self._solver: Any = None
        self._n_g = (0, 0, 0, 0)
        self._lbg = np.zeros(0)
        self._ubg = np.zeros(0)
        self._lbx = np.zeros(0)
        self._ubx = np.zeros(0)
        self._x0 = np.zeros(0)
        self._lam_x = np.zeros(0)
        self._lam_g = np.zeros(0)
        self._plan: FloatArray | None = None  # (N, dim) last accepted inputs
        self._plan_t_s = 0.0

    def reset(self, task: ReachAvoidTask, position_m: FloatArray, velocity_mps: FloatArray) -> None:
        p = self.params
        dim = task.dim
        self._dim = dim
        self._target = as_vector("target_m", task.target_m, dim)
        self._cap = p.speed_factor * cruise_speed_mps(task, self.limits)
        d0 = max(float(np.linalg.norm(self._target - position_m)), 1.0)
        self._inv_d0_sq = 1.0 / d0**2
        has_arena = self.arena is not None
        self._solver, self._n_g = _build_solver(dim, self.kind, p, has_arena)
        n_obs_g, n_speed_g, n_acc_g, n_arena_g = self._n_g
        self._lbg = np.concatenate([np.zeros(n_obs_g), np.full(n_speed_g + n_acc_g, -np.inf)])
        self._ubg = np.concatenate([np.full(n_obs_g, np.inf), np.zeros(n_speed_g + n_acc_g)])
        if self.arena is not None:
            half = n_arena_g // 2
            inset = self.vehicle_radius_m + p.margin_m
            lo, hi = self.arena[0] + inset, self.arena[1] - inset
            self._lbg = np.concatenate([self._lbg, np.full(half, lo), np.full(half, -np.inf)])
            self._ubg = np.concatenate([self._ubg, np.full(half, np.inf), np.full(half, hi)])
        n_slack = p.max_obstacles + int(has_arena)
        n_u = dim * p.horizon
        lim = self.limits
        lb_u = np.full((p.horizon, dim), -np.inf)
        ub_u = np.full((p.horizon, dim), np.inf)
        if dim == 3 and self.kind == "second_order":
            lb_u[:, 2], ub_u[:, 2] = -lim.accel_max_up_mps2, lim.accel_max_down_mps2
        if dim == 3 and self.kind == "first_order":
            lb_u[:, 2], ub_u[:, 2] = -lim.speed_max_z_mps, lim.speed_max_z_mps
        self._lbx = np.concatenate([lb_u.reshape(-1), np.zeros(n_slack)])
        self._ubx = np.concatenate([ub_u.reshape(-1), np.full(n_slack, np.inf)])
        self._x0 = np.zeros(n_u + n_slack)
        self._lam_x = np.zeros_like(self._x0)
        self._lam_g = np.zeros(sum(self._n_g))
        self._plan = None
        self.stats = MethodStats()
        self.solver_failures = 0

    def _params_vector(
        self, position_m: FloatArray, velocity_mps: FloatArray, obstacles: ObstacleSet
    ) -> FloatArray:
        p = self.params
        dim = self._dim
        obs = np.zeros((p.max_obstacles, 2 * dim + 1))
        obs[:, :dim] = _FAR_M
        if p.wall_images:
            obstacles = with_arena_images(obstacles, self.arena, p.horizon * p.dt_s)
        if obstacles.count:
            gaps, _, _ = obstacle_geometry(position_m, obstacles, self.vehicle_radius_m)
            reach = (
                p.horizon * p.dt_s * (self._cap + np.linalg.norm(obstacles.velocities_mps, axis=1))
                + 1.0
            )
            # obstacles that can reach the horizon's swept region, nearest (by gap) first
            near = np.flatnonzero(gaps <= reach)
            idx = near[nearest_indices(gaps[near], p.max_obstacles, np.inf)]
            m = idx.shape[0]
            obs[:m, :dim] = obstacles.centres_m[idx]
            obs[:m, dim : 2 * dim] = obstacles.velocities_mps[idx]
            obs[:m, 2 * dim] = obstacles.radii_m[idx] + self.vehicle_radius_m + p.margin_m
        a_xy = self.limits.accel_max_xy_mps2
        head = np.concatenate(
            [position_m, velocity_mps, self._target, [self._inv_d0_sq, self._cap**2, a_xy**2]]
        )
        return np.concatenate([head, obs.reshape(-1)])

    def _fallback(self, t_s: float, velocity_mps: FloatArray) -> FloatArray:
        """The previous plan at the current time, or maximum braking once it is used up."""
        p = self.params
        if self._plan is not None:
            k = int((t_s - self._plan_t_s) / p.dt_s)
            if 0 <= k < p.horizon:
                step_cmd: FloatArray = self._plan[k].copy()
                return step_cmd
        return brake_command(velocity_mps, self.kind, self.limits)

    def step(
        self,
        t_s: float,
        position_m: FloatArray,
        velocity_mps: FloatArray,
        obstacles: ObstacleSet,
    ) -> FloatArray:
        if self._solver is None:
            raise RuntimeError("NmpcMethod.step called before reset")
        p = self.params
        dim = self._dim
        self.stats.ticks += 1
        par = self._params_vector(position_m, velocity_mps, obstacles)
        lbg, ubg = self._lbg, self._ubg
        sol = self._solver(
            x0=self._x0,
            p=par,
            lbx=self._lbx,
            ubx=self._ubx,
            lbg=lbg,
            ubg=ubg,
            lam_x0=self._lam_x,
            lam_g0=self._lam_g,
        )
        status = self._solver.stats()["return_status"]
        x = np.asarray(sol["x"], dtype=np.float64).reshape(-1)
        g = np.asarray(sol["g"], dtype=np.float64).reshape(-1)
        violation = max(
            float(np.max(np.maximum(lbg - g, 0.0), initial=0.0)),
            float(np.max(np.maximum(g - ubg, 0.0), initial=0.0)),
        )
        ok = np.all(np.isfinite(x)) and (status in _OK_STATUS or violation < p.feasibility_tol_m2)
        if not ok:
            self.solver_failures += 1
            self.stats.mark_infeasible(t_s)
            # restart the next solve cold: a failed iterate is a poor initial guess
            self._x0 = np.zeros_like(self._x0)
            self._lam_x = np.zeros_like(self._lam_x)
            self._lam_g = np.zeros_like(self._lam_g)
            cmd = self._fallback(t_s, velocity_mps)
        else:
            plan = x[: dim * p.horizon].reshape(p.horizon, dim)
            self._plan, self._plan_t_s = plan, t_s
            self._x0 = x
            self._lam_x = np.asarray(sol["lam_x"], dtype=np.float64).reshape(-1)
            self._lam_g = np.asarray(sol["lam_g"], dtype=np.float64).reshape(-1)
            cmd = plan[0].copy()
        out, fell_back = finite_command(cmd, velocity_mps, self.kind, self.limits)
        self.stats.fallback_ticks += int(fell_back)
        return out
