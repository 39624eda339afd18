"""The workspace X (a geofence box) as a constraint of the tube: Γ(t) ⊂ X (deviation T13).

The paper's output space is unbounded; a flight has a geofence, and a tube that swerves round
an obstacle must not carry the vehicle out of it. The tube already knows how to keep Γ clear
of balls, with every discrete-time guarantee of tube.py (gap-sized sub-steps, exact re-check,
braking envelope, last resort, certificate). So each face of X near the centre is handed to it
as one more obstacle: a *virtual ball* of radius R (``TubeParams.wall_virtual_radius_m``)
tangent to the face from outside at the foot point of the current centre σ(t0), recentred
every tick, static (velocity 0: the wall does not move).

Why this is safe in discrete time: over one tick the centre moves at most ℓ = v_max·dt
sideways from the foot point, and the ball's distance then exceeds the plane's by at most
ℓ²/(2R). The ball is therefore tangent to the face moved *inward* by ε = (v_max·dt)²/(2R)
(0.45 mm at 1.5 m/s, 50 Hz, R = 1 m), so its distance never exceeds the true plane distance
during the tick: every guarantee the tube gives for the ball holds for the plane. ε is capped
at _EPS_CAP_M (a tick longer than ~0.2 s); beyond the cap the exact check below still tells
the truth. After each tick the exact plane distances are certified
(``TubeCertificate.in_workspace``, ``workspace_clearance_m``; part of ``certificate.ok``).

Behaviour near a wall is that of an obstacle of radius R: repulsion θ (k2 m + k3 v) from the
face's own activation distance on (``TubeParams.wall_activation_distance_m``, default 0.9 m:
at most the distance of s and η to the faces, so θ_face(t_c) = 0 as Theorem 3.1 (i) needs),
the radius shrinks toward the wall by the smooth minimum (15), the tangent v steers along
the wall. Faces farther than max(d_act, ρ_max + radius cutoff) + the
tick's travel are left out (they cannot change θ, ρ or the certificate). Vehicle mode only:
paper mode ignores the workspace, as it ignores every vehicle-mode extension (the paper has
no workspace constraint, and paper mode no centre speed bound to size ε by).
Ids −1 … −2n are the faces (lo face of axis i: −(2i + 1), hi face: −(2i + 2)); reported
obstacles must have ids ≥ 0 when a workspace is set.
"""

from __future__ import annotations

import math

import numpy as np

from stt_offboard.core.types import (
    FloatArray,
    ObstacleSet,
    ReachAvoidTask,
    TubeCertificate,
    TubeParams,
    TubeSample,
    Workspace,
)

__all__ = ["validate_workspace", "workspace_clearance_m"]

_EPS_CAP_M = 0.05  # inward shift of a virtual wall ball at most this (ticks up to ~0.2 s)
_IN_WS_SET = getattr(TubeCertificate, "in_workspace").__set__  # noqa: B009 (slot descriptor)
_WS_CL_SET = getattr(TubeCertificate, "workspace_clearance_m").__set__  # noqa: B009


def validate_workspace(task: ReachAvoidTask, params: TubeParams) -> None:
    """Raise ValueError naming the field if ``task.workspace`` is unusable with ``params``."""
    ws = task.workspace
    if ws is None:
        return
    n = task.dim
    if not isinstance(ws, Workspace):
        raise ValueError(f"task.workspace must be a Workspace or None, got {ws!r}")
    for name in ("lo_m", "hi_m"):
        value = getattr(ws, name)
        if len(value) != n:
            raise ValueError(
                f"task.workspace.{name} has {len(value)} coordinates but the task has {n}"
            )
        for i, x in enumerate(value):
            if not math.isfinite(x):
                raise ValueError(f"task.workspace.{name}[{i}] must be finite, got {x!r}")
    for i, (lo, hi) in enumerate(zip(ws.lo_m, ws.hi_m, strict=True)):
        if not lo < hi:
            raise ValueError(
                f"task.workspace.lo_m[{i}] ({lo!r}) must be < task.workspace.hi_m[{i}] ({hi!r})"
            )
    r = params.wall_virtual_radius_m
    if not (math.isfinite(r) and r > 0.0):
        raise ValueError(f"params.wall_virtual_radius_m must be finite and > 0, got {r!r}")


def workspace_clearance_m(
    workspace: Workspace, centre_m: FloatArray, radius_m: float, vehicle_radius_m: float = 0.0
) -> float:
    """min over the faces of (plane distance − vehicle radius) − ρ: ≥ 0 ⇔ Γ ⊂ X ⊖ r_v."""
    c = np.asarray(centre_m, dtype=np.float64)
    lo = np.asarray(workspace.lo_m, dtype=np.float64)
    hi = np.asarray(workspace.hi_m, dtype=np.float64)
    plane = min(float((c - lo).min()), float((hi - c).min()))
    return plane - vehicle_radius_m - radius_m


class Walls:
    """The faces of X as virtual ball obstacles for one tube (see the module docstring)."""

    __slots__ = ("_dim", "_hi", "_ids_hi", "_ids_lo", "_inflate", "_lo", "_r", "_reach",
                 "_vmax")

    def __init__(self, workspace: Workspace, params: TubeParams, dim: int) -> None:
        self._dim = dim
        self._lo = np.asarray(workspace.lo_m, dtype=np.float64)
        self._hi = np.asarray(workspace.hi_m, dtype=np.float64)
        self._r = float(params.wall_virtual_radius_m)
        self._inflate = float(params.vehicle_radius_m)
        self._vmax = float(params.centre_speed_max_mps)
        self._reach = max(params.wall_activation_distance_m,
                          params.rho_max_m + params.radius_cutoff_extra_m)
        axes = np.arange(dim, dtype=np.int64)
        self._ids_lo = -(2 * axes + 1)
        self._ids_hi = -(2 * axes + 2)

    def augment(self, obstacles: ObstacleSet, centre_m: FloatArray, dt_s: float) -> ObstacleSet:
        """``obstacles`` plus the virtual balls of the faces within reach of σ(t0) =
        ``centre_m`` over a tick of ``dt_s`` (0 for a sample)."""
        ids = obstacles.ids
        if ids.shape[0] and int(ids.min()) < 0:
            raise ValueError(
                f"obstacle ids must be >= 0 when task.workspace is set (negative ids name "
                f"the workspace faces), got {ids!r}"
            )
        travel = self._vmax * dt_s if dt_s > 0.0 and math.isfinite(dt_s) else 0.0
        eps = min(_EPS_CAP_M, travel * travel / (2.0 * self._r))
        d_lo = centre_m - self._lo  # distance of σ(t0) to each lo face
        d_hi = self._hi - centre_m
        reach = self._reach + travel + self._inflate + eps
        near_lo = (d_lo <= reach).nonzero()[0]
        near_hi = (d_hi <= reach).nonzero()[0]
        k = near_lo.shape[0] + near_hi.shape[0]
        if k == 0:
            return obstacles
        n = self._dim
        walls = np.empty((k, n))
        walls[:] = centre_m
        rows = np.arange(k)
        nl = near_lo.shape[0]
        # ball centre: the foot point on the face moved inward by ε, then R outward
        walls[rows[:nl], near_lo] = self._lo[near_lo] + (eps - self._r)
        walls[rows[nl:], near_hi] = self._hi[near_hi] - (eps - self._r)
        wall_ids = np.concatenate([self._ids_lo[near_lo], self._ids_hi[near_hi]])
        m = ids.shape[0]
        return ObstacleSet(
            t_s=obstacles.t_s,
            ids=np.concatenate([ids, wall_ids]) if m else wall_ids,
            centres_m=np.concatenate([obstacles.centres_m, walls]) if m else walls,
            velocities_mps=(np.concatenate([obstacles.velocities_mps, np.zeros((k, n))])
                            if m else np.zeros((k, n))),
            radii_m=np.concatenate([obstacles.radii_m, np.full(k, self._r)]) if m
            else np.full(k, self._r),
            radius_rates_mps=np.concatenate([obstacles.radius_rates_mps, np.zeros(k)]) if m
            else np.zeros(k),
        )

    def certify(self, sample: TubeSample) -> TubeSample:
        """Set the exact workspace facts on ``sample``'s certificate (a fresh object the tube
        just built and nobody holds yet, so its slots are filled in place)."""
        c = sample.centre_m
        plane = min(float((c - self._lo).min()), float((self._hi - c).min()))
        clearance = plane - self._inflate - sample.radius_m
        cert = sample.certificate
        _IN_WS_SET(cert, clearance >= 0.0)
        _WS_CL_SET(cert, clearance)
        return sample
