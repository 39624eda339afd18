"""The workspace X (a geofence box) as a constraint of the tube: Γ(t) ⊂ X (deviation T13).

The paper's output space is unbounded; a flight has a geofence, and a tube that swerves round
an obstacle must not carry the vehicle out of it. The tube already knows how to keep Γ clear
of balls, with every discrete-time guarantee of tube.py (gap-sized sub-steps, exact re-check,
braking envelope, last resort, certificate). So each face of X near the centre is handed to it
as one more obstacle: a *virtual ball* of radius R (``TubeParams.wall_virtual_radius_m``)
tangent to the face from outside at the foot point of the current centre σ(t0), recentred
every tick, static (velocity 0: the wall does not move). The kernel adds them, in one place
(``tube_obstacles._augment``, reading X, R and the reach from the state vector that
``tube_layout.state_vector`` builds from ``Walls``).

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
from collections.abc import Sequence

import numpy as np

from stt_offboard.core.types import (
    FloatArray,
    IntArray,
    ReachAvoidTask,
    TubeCertificate,
    TubeParams,
    TubeSample,
    Workspace,
)

__all__ = ["face_distance_m", "refuse_negative_ids", "validate_workspace",
           "workspace_clearance_m"]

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


def refuse_negative_ids(ids: IntArray) -> None:
    """ValueError if an obstacle id is negative: with a workspace set, ids −1 … −2n name its
    faces (the tube kernel's ERR_IDS)."""
    if ids.shape[0] and int(_MIN_REDUCE(ids)) < 0:
        raise ValueError(
            f"obstacle ids must be >= 0 when task.workspace is set (negative ids name "
            f"the workspace faces), got {ids!r}"
        )


def face_distance_m(
    point_m: Sequence[float], lo_m: Sequence[float], hi_m: Sequence[float]
) -> float:
    """Distance of ``point_m`` to the nearest face of the box [lo_m, hi_m] (< 0 outside)."""
    d = math.inf
    for x, lo, hi in zip(point_m, lo_m, hi_m, strict=True):
        d = min(d, x - lo, hi - x)
    return d


def workspace_clearance_m(
    workspace: Workspace, centre_m: FloatArray, radius_m: float, vehicle_radius_m: float = 0.0
) -> float:
    """min over the faces of (plane distance − vehicle radius) − ρ: ≥ 0 ⇔ Γ ⊂ X ⊖ r_v."""
    c = np.asarray(centre_m, dtype=np.float64).tolist()
    return face_distance_m(c, workspace.lo_m, workspace.hi_m) - vehicle_radius_m - radius_m


class Walls:
    """The workspace X of one tube: what the kernel's state vector reads of it
    (tube_layout.param_vector / state_vector: X's lo and hi, R, the reach of the faces) and
    the exact certificate facts (``certify``). The faces themselves join the obstacle arrays
    in one place, the kernel's ``tube_obstacles._augment`` (see the module docstring; its
    numpy oracle is tests/core/_workspace_reference.py)."""

    __slots__ = ("_hi", "_hi_l", "_inflate", "_lo", "_lo_l", "_r", "_reach")

    def __init__(self, workspace: Workspace, params: TubeParams) -> None:
        self._lo = np.asarray(workspace.lo_m, dtype=np.float64)
        self._hi = np.asarray(workspace.hi_m, dtype=np.float64)
        self._lo_l = [float(x) for x in workspace.lo_m]
        self._hi_l = [float(x) for x in workspace.hi_m]
        self._r = float(params.wall_virtual_radius_m)
        self._inflate = float(params.vehicle_radius_m)
        self._reach = max(params.wall_activation_distance_m,
                          params.rho_max_m + params.radius_cutoff_extra_m)

    def certify(self, sample: TubeSample) -> TubeSample:
        """Set the exact workspace facts on ``sample``'s certificate (a fresh object the tube
        just built and nobody holds yet, so its slots are filled in place)."""
        plane = face_distance_m(sample.centre_m.tolist(), self._lo_l, self._hi_l)
        clearance = plane - self._inflate - sample.radius_m
        cert = sample.certificate
        _IN_WS_SET(cert, clearance >= 0.0)
        _WS_CL_SET(cert, clearance)
        return sample


_MIN_REDUCE = np.minimum.reduce
