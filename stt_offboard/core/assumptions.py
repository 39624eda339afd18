"""Static checks of the paper's assumptions on a mission, made once before flight.

Theorem 3.1 holds only under them; checking them up front turns "the tube did something odd
at t = 12 s" into "the mission was infeasible as specified", with the numbers in the message.
"""

from __future__ import annotations

import math

import numpy as np

from stt_offboard.core.tube import SpatiotemporalTube, validate_params, validate_task
from stt_offboard.core.types import MissionAssumptions, ObstacleSet, ReachAvoidTask, TubeParams
from stt_offboard.core.workspace import face_distance_m

__all__ = ["check_accel_envelope", "check_mission_assumptions", "stopping_distance_m"]


def stopping_distance_m(params: TubeParams, obstacle_speed_max_mps: float) -> float:
    """Worst relative stopping distance of the limited centre, (v_max + v_obs)²/(2 a_c).

    Centre at full speed straight at an obstacle moving at it; inf if no limit is set."""
    if not (math.isfinite(obstacle_speed_max_mps) and obstacle_speed_max_mps >= 0.0):
        raise ValueError(
            f"obstacle_speed_max_mps must be finite and >= 0, got {obstacle_speed_max_mps!r}"
        )
    a_c = params.centre_accel_max_mps2
    if a_c is None:
        return math.inf
    closing = params.centre_speed_max_mps + obstacle_speed_max_mps
    return closing * closing / (2.0 * a_c)


def check_accel_envelope(params: TubeParams, obstacle_speed_max_mps: float) -> str | None:
    """Warning (not a failure) when the centre acceleration limit will often be overridden.

    The braking envelope of the tube (docs/tube.md) lifts the limit for a sub-step whenever a
    closing obstacle is nearer than its relative stopping distance. For that to stay rare the
    avoidance must start earlier: activation_distance_m > (v_max + v_obs)²/(2 a_c). When it does
    not, safety is unchanged (the override keeps the tube clear) but the centre may turn harder
    than a_c and the vehicle may fall out of the funnel (flagged per tick). None = fine, or no
    limit (vehicle mode without centre_accel_max_mps2, or paper mode).
    """
    validate_params(params)
    stop_m = stopping_distance_m(params, obstacle_speed_max_mps)
    if params.mode != "vehicle" or math.isinf(stop_m):
        return None
    if params.activation_distance_m > stop_m:
        return None
    return (
        f"activation_distance_m = {params.activation_distance_m!r} does not exceed the "
        f"stopping distance (centre_speed_max_mps + v_obs)^2/(2 centre_accel_max_mps2) = "
        f"({params.centre_speed_max_mps!r} + {obstacle_speed_max_mps!r})^2/"
        f"(2*{params.centre_accel_max_mps2!r}) = {stop_m:.6g} m: the acceleration limit will "
        "often be overridden near obstacles"
    )


def check_mission_assumptions(
    task: ReachAvoidTask,
    params: TubeParams,
    obstacles0: ObstacleSet,
    speed_margin: float = 0.7,
) -> MissionAssumptions:
    """Check k1·t_c > 1, ρ_max ≤ min(d_S, d_T), a clear start (inside the workspace too),
    (vehicle mode) that the straight-line average speed ‖η − s‖/t_c fits ``speed_margin`` of
    the centre speed limit, and with ``task.workspace`` that B(s, ρ_max) and B(η, ρ_max)
    (grown by the vehicle radius) lie in X.

    ``obstacles0`` are the obstacles known at t = 0 (extrapolated to t = 0 if reported at
    another time). Raises ValueError for unusable inputs; returns the verdicts otherwise.
    Γ(0) is the tube kernel's sample: compiled where numba is loaded (fly, sim), plain Python
    in the ``stt-offboard check`` process (mission/cli.py use_reference_kernels).
    """
    validate_task(task)
    validate_params(params)
    if not (math.isfinite(speed_margin) and 0.0 < speed_margin <= 1.0):
        raise ValueError(f"speed_margin must be in (0, 1], got {speed_margin!r}")
    found = (_k1_tc(task, params), _rho_max(task, params),
             _start_clear(task, params, obstacles0), _speed(task, params, speed_margin),
             _workspace_room(task, params))
    k1, rho, start, speed, ws = found
    return MissionAssumptions(
        k1_tc_gt_1=not k1,
        rho_max_fits=not rho,
        start_clear=not start,
        speed_feasible=not speed,
        messages=tuple(m for msgs in found for m in msgs),
        workspace_fits=not ws,
    )


# One function per assumption: the messages of its violations (empty: it holds).


def _k1_tc(task: ReachAvoidTask, params: TubeParams) -> list[str]:
    """Remark after Lemma 3.2: k1·t_c > 1, else the goal term of eq. (6) leaves σ̇ ≠ 0 at t_c."""
    k1_tc = params.k1 * task.t_c_s
    if k1_tc > 1.0:
        return []
    return [f"k1*t_c = {params.k1!r}*{task.t_c_s!r} = {k1_tc:.6g} must be > 1 "
            "(Remark after Lemma 3.2: else σ̇ does not vanish at t_c)"]


def _rho_max(task: ReachAvoidTask, params: TubeParams) -> list[str]:
    """ρ_max ≤ min(d_S, d_T): Γ(0) ⊂ Ŝ and Γ(t_c) ⊂ T̂ (eqs. (4)-(5), (15): ρ ≤ ρ_max)."""
    rho_limit = min(task.start_radius_m, task.target_radius_m)
    if params.rho_max_m <= rho_limit:
        return []
    return [f"rho_max_m = {params.rho_max_m!r} exceeds min(d_S, d_T) = {rho_limit!r}: "
            "Γ(0) ⊄ Ŝ or Γ(t_c) ⊄ T̂"]


def _start_clear(task: ReachAvoidTask, params: TubeParams,
                 obstacles0: ObstacleSet) -> list[str]:
    """Assumption 3.1 at t = 0: Γ(0) clear of U(0) with a positive centre margin (and inside
    X): the certificate of the tube's own sample Γ(0)."""
    cert = SpatiotemporalTube(task, params).sample(obstacles0).certificate
    if cert.ok:
        return []
    return [f"start not clear: centre margin {cert.centre_margin_m:.6g} m (must be > 0), "
            f"tube clearance {cert.clearance_m:.6g} m (must be >= 0), radius positive: "
            f"{cert.radius_positive}, workspace clearance {cert.workspace_clearance_m:.6g} m "
            "(must be >= 0)"]


def _speed(task: ReachAvoidTask, params: TubeParams, speed_margin: float) -> list[str]:
    """Vehicle mode: the straight-line average speed ‖η − s‖/t_c fits ``speed_margin`` of the
    centre speed limit (the limit is not in the paper: deviation T2)."""
    if params.mode != "vehicle":
        return []
    distance_m = float(np.linalg.norm(np.asarray(task.target_m) - np.asarray(task.start_m)))
    avg_mps = distance_m / task.t_c_s
    limit_mps = speed_margin * params.centre_speed_max_mps
    if avg_mps <= limit_mps:
        return []
    return [f"average speed ‖η − s‖/t_c = {distance_m:.6g}/{task.t_c_s!r} = "
            f"{avg_mps:.6g} m/s exceeds {speed_margin!r} * centre_speed_max_mps "
            f"= {limit_mps:.6g} m/s"]


def _workspace_room(task: ReachAvoidTask, params: TubeParams) -> list[str]:
    """With a workspace X (vehicle mode, T13): Γ(0), Γ(t_c) ⊂ X, and θ_face = 0 at s and η
    (d̂ > the faces' activation distance), as Theorem 3.1 (i) needs of every unsafe set."""
    ws = task.workspace if params.mode == "vehicle" else None  # paper mode ignores X
    if ws is None:
        return []
    need = max(params.rho_max_m, params.wall_activation_distance_m) + params.vehicle_radius_m
    out = []
    for label, point in (("start s", task.start_m), ("target η", task.target_m)):
        room = face_distance_m(point, ws.lo_m, ws.hi_m)
        if not room > need:
            out.append(
                f"{label} = {tuple(point)!r} is {room:.6g} m from the nearest face of "
                f"task.workspace [{tuple(ws.lo_m)!r}, {tuple(ws.hi_m)!r}]; needs > "
                "max(rho_max_m, wall_activation_distance_m) + vehicle_radius_m = "
                f"{need:.6g} m (Γ inside X, and no wall avoidance at {label.split()[-1]})")
    return out
