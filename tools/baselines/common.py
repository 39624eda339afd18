"""Pieces every baseline shares: the goal, the cruise speed, saturation and the braking fallback.

Every baseline sees exactly what the STT sees (the task, the measured state and the current
``ObstacleSet``: positions, velocities and radii now, nothing about the future) and must
produce a finite command inside the same vehicle limits. Keeping these helpers in one place is
what makes the comparison fair: the same cruise speed, the same saturation, the same fallback.

The arena: ``make_baseline(..., arena=(lo_m, hi_m))`` gives every baseline the workspace box
[lo, hi]ⁿ (same bounds on every axis, the generator's ``Scenario.arena_lo_m/arena_hi_m``); each
one keeps the vehicle's body inside it in the way natural to the method (see its module
docstring). ``arena=None`` is the old, unbounded behaviour. ``wall_geometry`` is the shared
description of the 2n wall planes.

Frames: whatever the task uses (PX4 local NED in flight: index 2 is "down", so "up" is
negative z and the asymmetric vertical limits of ``VehicleLimits`` apply to it).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stt_offboard.core.types import (
    FloatArray,
    ObstacleSet,
    ReachAvoidTask,
    VehicleLimits,
    Workspace,
)
from stt_offboard.core.wall_images import with_wall_images
from stt_offboard.sim.types import VehicleKind

CONTROL_DT_S = 0.02  # the 50 Hz tick every method is stepped at
# Below this speed a heading or a braking direction is not defined.
SPEED_EPS_MPS = 1e-6
# Nobody is asked to fly faster than this share of the straight-line average speed needed
# to arrive on time; with 1.5 the baselines can lose a third of the time to detours.
CRUISE_FACTOR = 1.5
CRUISE_MIN_MPS = 0.5


def as_vector(name: str, value: object, dim: int) -> FloatArray:
    """``value`` as a finite float64 vector of length ``dim``, or a ValueError naming it."""
    arr = np.asarray(value, dtype=np.float64).reshape(-1)
    if arr.shape != (dim,):
        raise ValueError(f"{name} must have {dim} components, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def check_kind(kind: str) -> VehicleKind:
    if kind not in ("first_order", "second_order"):
        raise ValueError(f"vehicle kind must be 'first_order' or 'second_order', got {kind!r}")
    return kind  # type: ignore[return-value]


def cruise_speed_mps(task: ReachAvoidTask, limits: VehicleLimits) -> float:
    """The speed a baseline aims for: CRUISE_FACTOR x the straight-line speed to arrive at t_c.

    The baselines have no notion of prescribed time; giving them the task's average speed
    (with margin) is the fairest way to let them arrive on time without racing at the limit.
    """
    dist_m = float(np.linalg.norm(np.subtract(task.target_m, task.start_m)))
    nominal = CRUISE_FACTOR * dist_m / max(task.t_c_s, 1e-3)
    return float(np.clip(nominal, CRUISE_MIN_MPS, limits.speed_max_xy_mps))


def clip_norm(v: FloatArray, max_norm: float) -> FloatArray:
    n = float(np.linalg.norm(v))
    if n > max_norm and n > 0.0:
        return v * (max_norm / n)
    return v


def saturate_accel(accel_mps2: FloatArray, limits: VehicleLimits) -> FloatArray:
    """Clip an acceleration to the vehicle: horizontal norm, then asymmetric vertical (NED)."""
    out = np.array(accel_mps2, dtype=np.float64)
    out[:2] = clip_norm(out[:2], limits.accel_max_xy_mps2)
    if out.shape[0] == 3:
        out[2] = np.clip(out[2], -limits.accel_max_up_mps2, limits.accel_max_down_mps2)
    return out


def saturate_velocity(velocity_mps: FloatArray, limits: VehicleLimits) -> FloatArray:
    out = np.array(velocity_mps, dtype=np.float64)
    out[:2] = clip_norm(out[:2], limits.speed_max_xy_mps)
    if out.shape[0] == 3:
        out[2] = np.clip(out[2], -limits.speed_max_z_mps, limits.speed_max_z_mps)
    return out


def saturate(command: FloatArray, kind: VehicleKind, limits: VehicleLimits) -> FloatArray:
    if kind == "second_order":
        return saturate_accel(command, limits)
    return saturate_velocity(command, limits)


def brake_command(velocity_mps: FloatArray, kind: VehicleKind, limits: VehicleLimits) -> FloatArray:
    """Maximum braking: the fallback of every method that has no valid command.

    Second order: decelerate along -v at the limit, but not past zero within one tick
    (no sign chatter). First order: command zero velocity.
    """
    if kind == "first_order":
        return np.zeros_like(velocity_mps)
    stop = -np.asarray(velocity_mps, dtype=np.float64) / CONTROL_DT_S
    return saturate_accel(stop, limits)


def finite_command(
    command: FloatArray, velocity_mps: FloatArray, kind: VehicleKind, limits: VehicleLimits
) -> tuple[FloatArray, bool]:
    """Saturated command, or the braking fallback if it is not finite. Returns (cmd, fell_back)."""
    if np.all(np.isfinite(command)):
        return saturate(command, kind, limits), False
    return brake_command(velocity_mps, kind, limits), True


@dataclass(slots=True)
class MethodStats:
    """Counters a baseline keeps over one run, read by the benchmark after ``simulate``.

    ``infeasible_ticks``: the optimisation (or sampling) had no valid solution and the
    fallback was used; their times let the benchmark blame a later collision on it.
    """

    ticks: int = 0
    infeasible_ticks: int = 0
    fallback_ticks: int = 0  # non-finite command replaced by braking
    infeasible_times_s: list[float] = field(default_factory=list)

    def mark_infeasible(self, t_s: float) -> None:
        self.infeasible_ticks += 1
        self.infeasible_times_s.append(t_s)


Arena = tuple[float, float]  # (lo_m, hi_m): the box [lo, hi]^n, same bounds on every axis


def check_arena(arena: object) -> Arena | None:
    """``arena`` as a finite (lo, hi) pair with lo < hi, or None; a ValueError naming it."""
    if arena is None:
        return None
    try:
        lo, hi = (float(v) for v in arena)  # type: ignore[attr-defined]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"arena must be (lo_m, hi_m) or None, got {arena!r}") from exc
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ValueError(f"arena must be finite with lo < hi, got {arena!r}")
    return lo, hi


def wall_geometry(
    position_m: FloatArray, arena: Arena, inflation_m: float
) -> tuple[FloatArray, FloatArray]:
    """Gaps and inward unit normals of the 2n arena walls: lower faces first, then upper.

    Gap of the lower face on axis i: x_i − lo − inflation; of the upper face: hi − x_i −
    inflation (negative: the inflated body is through that wall). The normal points into the
    arena (+e_i, −e_i), i.e. it is the gradient of the gap, like ``obstacle_geometry``'s.
    """
    lo, hi = arena
    x = np.asarray(position_m, dtype=np.float64)
    gaps = np.concatenate([x - lo, hi - x]) - inflation_m
    eye = np.eye(x.shape[0])
    normals = np.vstack([eye, -eye])
    return gaps, normals


class BaselineBase:
    """What every baseline holds: its name, vehicle kind, limits, body radius, arena and run
    counters.

    The benchmark reads ``stats`` after each run; ``limits`` are the scenario's, the same the
    STT's funnel saturates to; ``arena`` is (lo_m, hi_m) or None (unbounded).
    """

    def __init__(
        self,
        name: str,
        kind: str,
        limits: VehicleLimits | None,
        vehicle_radius_m: float,
        arena: Arena | None = None,
    ) -> None:
        self.name = name
        self.kind = check_kind(kind)
        self.limits = limits or VehicleLimits()
        self.vehicle_radius_m = vehicle_radius_m
        self.arena = check_arena(arena)
        if self.arena is not None and 2.0 * vehicle_radius_m >= self.arena[1] - self.arena[0]:
            raise ValueError(f"vehicle radius {vehicle_radius_m} m does not fit arena {arena}")
        self.stats = MethodStats()


def with_arena_images(obstacles: ObstacleSet, arena: Arena | None, horizon_s: float) -> ObstacleSet:
    """``obstacles`` plus their wall twins (core/wall_images.py, deviation T17: the obstacle
    after a specular bounce off an arena face it meets within ``horizon_s``) for a baseline's
    constant-velocity predictions; unchanged without an arena. The same prediction aid STT's
    look-ahead has where its preset sets ``LookaheadParams.wall_images``."""
    if arena is None:
        return obstacles
    lo, hi = arena
    dim = obstacles.centres_m.shape[1]
    return with_wall_images(obstacles, Workspace(lo_m=(lo,) * dim, hi_m=(hi,) * dim), horizon_s)


def obstacle_geometry(
    position_m: FloatArray, obstacles: ObstacleSet, inflation_m: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Gaps ‖x − o_j‖ − ρ_o,j − inflation, unit normals (x − o_j)/‖·‖ and distances ‖x − o_j‖.

    Vectorised over obstacles; a vehicle exactly at an obstacle centre gets an arbitrary
    (first-axis) normal rather than a NaN.
    """
    rel = position_m[None, :] - obstacles.centres_m
    dist = np.linalg.norm(rel, axis=1)
    safe = np.maximum(dist, 1e-9)
    normals = rel / safe[:, None]
    degenerate = dist < 1e-9
    if np.any(degenerate):
        normals[degenerate] = 0.0
        normals[degenerate, 0] = 1.0
    gaps = dist - obstacles.radii_m - inflation_m
    return gaps, normals, dist


def nearest_indices(gaps_m: FloatArray, k: int, range_m: float) -> np.ndarray:
    """Indices of at most ``k`` obstacles with gap ≤ ``range_m``, nearest first."""
    idx = np.flatnonzero(gaps_m <= range_m)
    if idx.shape[0] > k:
        part = np.argpartition(gaps_m[idx], k - 1)[:k]
        idx = idx[part]
    return idx[np.argsort(gaps_m[idx], kind="stable")]
