"""Control barrier function safety filter (Ames et al. 2019) over a nominal goal controller.

Nominal controller: v_des = clip(k_p (η − x), v_cruise); u_nom = k_v (v_des − v) for the
double integrator, u_nom = v_des for the first-order robot.

Per nearby obstacle j, with p = x − o_j, w = v − v_o,j (relative velocity, the obstacle's
current velocity taken constant), n = p/‖p‖ and R_j = ρ_o,j + vehicle radius + margin:
    h_j = ‖p‖ − R_j,     ḣ_j = n·w,     ḧ_j = n·(u − a_o) + (‖w‖² − (n·w)²)/‖p‖,  a_o = 0.
Second order (relative degree 2, exponential / high-order CBF):
    ḧ_j + (α₁ + α₂) ḣ_j + α₁α₂ h_j ≥ 0  ⇔  n·u ≥ −(‖w‖² − ḣ_j²)/‖p‖ − (α₁+α₂) ḣ_j − α₁α₂ h_j.
First order: ḣ_j + α h_j ≥ 0  ⇔  n·u ≥ n·v_o,j − α h_j.
Arena walls (one row per face whose gap is within ``range_m``, like the obstacles): with the
inward unit normal n of the face and h = n·x − (its plane offset) − vehicle radius − margin
(distance to the plane minus the same inflation as an obstacle), ḣ = n·v and ḧ = n·u (a
plane has no curvature term), so the same high-order CBF gives the linear half-space
    n·u ≥ −(α₁+α₂) n·v − α₁α₂ h             (second order),   n·u ≥ −α h   (first order).
With an arena these 2n rows are always in the QP (lower bound −∞ for faces out of range).
QP: min ‖u − u_nom‖² subject to those rows and the input set (horizontal octagon inscribed in
the accel/speed circle, vertical box), solved by OSQP with a fixed sparsity pattern (padding
rows for absent obstacles) and warm start. If OSQP reports anything but "solved", the
vehicle brakes at the limit and the tick is counted as infeasible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
from scipy import sparse

from stt_offboard.core.types import FloatArray, ObstacleSet, ReachAvoidTask, VehicleLimits
from tools.baselines.common import (
    Arena,
    BaselineBase,
    MethodStats,
    as_vector,
    brake_command,
    clip_norm,
    cruise_speed_mps,
    finite_command,
    nearest_indices,
    obstacle_geometry,
    wall_geometry,
)

_N_POLY = 8  # sides of the horizontal input polygon


@dataclass(frozen=True, slots=True)
class CbfParams:
    """CBF tuning (fixed before the final benchmark run; see docs/benchmark.md)."""

    k_p_per_s: float = 1.0  # nominal position gain
    k_v_per_s: float = 2.5  # nominal velocity gain (second order)
    alpha1_per_s: float = 3.0  # class-K gains of the high-order CBF (swept 1-6 on tuning seeds)
    alpha2_per_s: float = 3.0
    alpha_first_order_per_s: float = 2.0
    margin_m: float = 0.1  # safety margin added to every obstacle radius
    max_obstacles: int = 12  # constraints for at most this many nearest obstacles
    range_m: float = 3.0  # obstacles with a gap beyond this get no constraint


class CbfMethod(BaselineBase):
    """The CBF-QP as a ``Method`` for the shared runner."""

    def __init__(
        self,
        kind: str = "second_order",
        limits: VehicleLimits | None = None,
        params: CbfParams | None = None,
        vehicle_radius_m: float = 0.0,
        arena: Arena | None = None,
    ) -> None:
        super().__init__("cbf", kind, limits, vehicle_radius_m, arena)
        self.params = params or CbfParams()
        self._target = np.zeros(3)
        self._cap = 1.0
        self._dim = 0
        self._solver: osqp.OSQP | None = None
        self._l = np.zeros(0)
        self._u = np.zeros(0)
        self._a_dense = np.zeros((0, 0))

    # --- QP structure -------------------------------------------------------------------
    def _input_rows(self, dim: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Rows (r, n), lower and upper bounds of the input set."""
        lim = self.limits
        if self.kind == "second_order":
            r_xy = lim.accel_max_xy_mps2
            z_lo, z_hi = -lim.accel_max_up_mps2, lim.accel_max_down_mps2
        else:
            r_xy = min(lim.speed_max_xy_mps, self._cap * 1.5)
            z_lo, z_hi = -lim.speed_max_z_mps, lim.speed_max_z_mps
        ang = np.arange(_N_POLY) * (2.0 * np.pi / _N_POLY)
        rows = np.zeros((_N_POLY, dim))
        rows[:, 0], rows[:, 1] = np.cos(ang), np.sin(ang)
        upper = np.full(_N_POLY, r_xy * np.cos(np.pi / _N_POLY))  # inscribed octagon
        lower = np.full(_N_POLY, -np.inf)
        if dim == 3:
            ez = np.zeros((1, 3))
            ez[0, 2] = 1.0
            rows = np.vstack([rows, ez])
            upper = np.append(upper, z_hi)
            lower = np.append(lower, z_lo)
        return rows, lower, upper

    def _setup(self, dim: int) -> None:
        k = self.params.max_obstacles
        rows, lo, hi = self._input_rows(dim)
        # obstacle rows (rewritten every tick), the 2n wall rows (fixed normals), input set
        n_w = 2 * dim if self.arena is not None else 0
        walls = np.vstack([np.eye(dim), -np.eye(dim)])[:n_w]
        self._a_dense = np.vstack([np.zeros((k, dim)), walls, rows])
        self._l = np.concatenate([np.full(k + n_w, -np.inf), lo])
        self._u = np.concatenate([np.full(k + n_w, np.inf), hi])
        m = self._a_dense.shape[0]
        # Every entry is structural (explicit zeros kept) so later Ax updates keep the pattern.
        indptr = np.arange(0, m * dim + 1, m)
        indices = np.tile(np.arange(m), dim)
        a_csc = sparse.csc_matrix((self._a_dense.T.reshape(-1), indices, indptr), shape=(m, dim))
        p_csc = sparse.csc_matrix(sparse.eye(dim, format="csc"))
        self._solver = osqp.OSQP()
        self._solver.setup(
            p_csc,
            np.zeros(dim),
            a_csc,
            self._l,
            self._u,
            verbose=False,
            eps_abs=1e-6,
            eps_rel=1e-6,
            polishing=False,
            max_iter=4000,
            warm_starting=True,
        )

    def reset(self, task: ReachAvoidTask, position_m: FloatArray, velocity_mps: FloatArray) -> None:
        self._dim = task.dim
        self._target = as_vector("target_m", task.target_m, task.dim)
        self._cap = cruise_speed_mps(task, self.limits)
        self._setup(task.dim)
        self.stats = MethodStats()

    # --- control ------------------------------------------------------------------------
    def nominal(self, position_m: FloatArray, velocity_mps: FloatArray) -> FloatArray:
        v_des = clip_norm(self.params.k_p_per_s * (self._target - position_m), self._cap)
        if self.kind == "second_order":
            return self.params.k_v_per_s * (v_des - velocity_mps)
        return v_des

    def _wall_bounds(
        self, position_m: FloatArray, velocity_mps: FloatArray, arena: Arena
    ) -> FloatArray:
        """Lower bounds of the 2n wall rows n·u ≥ ... (−∞ for faces beyond ``range_m``)."""
        p = self.params
        h, normals = wall_geometry(position_m, arena, self.vehicle_radius_m + p.margin_m)
        if self.kind == "second_order":
            h_dot = normals @ velocity_mps
            rhs = -(p.alpha1_per_s + p.alpha2_per_s) * h_dot - p.alpha1_per_s * p.alpha2_per_s * h
        else:
            rhs = -p.alpha_first_order_per_s * h
        out: FloatArray = np.where(h <= p.range_m, rhs, -np.inf)
        return out

    def step(
        self,
        t_s: float,
        position_m: FloatArray,
        velocity_mps: FloatArray,
        obstacles: ObstacleSet,
    ) -> FloatArray:
        if self._solver is None:
            raise RuntimeError("CbfMethod.step called before reset")
        p = self.params
        self.stats.ticks += 1
        u_nom = self.nominal(position_m, velocity_mps)
        k = p.max_obstacles
        a_dense = self._a_dense
        lower = self._l.copy()
        a_dense[:k] = 0.0
        if obstacles.count:
            gaps, normals, dist = obstacle_geometry(
                position_m, obstacles, self.vehicle_radius_m + p.margin_m
            )
            idx = nearest_indices(gaps, k, p.range_m)
            n_j = normals[idx]
            h = gaps[idx]
            if self.kind == "second_order":
                w = velocity_mps[None, :] - obstacles.velocities_mps[idx]
                h_dot = np.einsum("ij,ij->i", n_j, w)
                curv = (np.einsum("ij,ij->i", w, w) - h_dot**2) / np.maximum(dist[idx], 1e-6)
                rhs = (
                    -curv
                    - (p.alpha1_per_s + p.alpha2_per_s) * h_dot
                    - p.alpha1_per_s * p.alpha2_per_s * h
                )
            else:
                rhs = (
                    np.einsum("ij,ij->i", n_j, obstacles.velocities_mps[idx])
                    - p.alpha_first_order_per_s * h
                )
            a_dense[: idx.shape[0]] = n_j
            lower[: idx.shape[0]] = rhs
        if self.arena is not None:
            lower[k : k + 2 * self._dim] = self._wall_bounds(position_m, velocity_mps, self.arena)
        self._solver.update(q=-u_nom, l=lower, Ax=a_dense.T.reshape(-1))
        res = self._solver.solve(raise_error=False)
        if res.info.status_val != osqp.SolverStatus.OSQP_SOLVED or res.x is None:
            self.stats.mark_infeasible(t_s)
            return brake_command(velocity_mps, self.kind, self.limits)
        out, fell_back = finite_command(
            np.asarray(res.x, dtype=np.float64), velocity_mps, self.kind, self.limits
        )
        self.stats.fallback_ticks += int(fell_back)
        return out
