"""Test-only oracle: the collision guard's rule (deviation C7) in numpy, vectorised.

The numpy reference that lived in ``stt_offboard/core/guard.py`` (``guard_reference``) until
the compiled kernel became the one implementation (issue 20), moved here and made independent
of the kernel's constants layout: ``ReferenceGuard`` reads its numbers from the parameters.
``tests/core/test_guard.py`` checks ``CollisionGuard`` against it (random scenes, both orders
and dims, with and without the workspace). Do not "fix" it to match the kernel: a disagreement
is a finding.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np

from stt_offboard.core.types import (
    FloatArray,
    GuardOutput,
    GuardParams,
    ObstacleSet,
    VehicleLimits,
    Workspace,
)

_GAP_FLOOR_M = 1e-3  # the lag-reduced gap is floored here (a_j finite but huge near contact)
_AT_LIMIT = 1.0 - 1e-9  # braking at the limit within rounding leaves no tangential part


class ReferenceGuard:
    """``CollisionGuard``'s rule: same constructor arguments (unvalidated), same ``filter``."""

    def __init__(self, params: GuardParams, limits: VehicleLimits, dim: int,
                 order: Literal[1, 2], *, vehicle_radius_m: float = 0.0,
                 workspace: Workspace | None = None) -> None:
        self.p, self.lim, self.dim, self.order = params, limits, dim, order
        self.r_v = vehicle_radius_m
        self.ws = workspace if params.include_workspace else None

    def _constraints(self, x: FloatArray, obs: ObstacleSet
                     ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(normals (K, n), gaps (K,), constraint velocities (K, n), radius rates (K,)) in the
        guard's constraint order, before the range filter."""
        dim, margin, r_v = self.dim, self.p.margin_m, self.r_v
        centres = np.asarray(obs.centres_m, float).reshape(-1, dim)
        d = x - centres
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        normals = np.zeros_like(d)
        pos = dist > 0.0
        normals[pos] = d[pos] / dist[pos, None]
        normals[~pos, 0] = 1.0  # vehicle at an obstacle's centre: any unit normal, the first axis
        gaps = dist - np.asarray(obs.radii_m, float) - r_v - margin
        vel = np.asarray(obs.velocities_mps, float).reshape(-1, dim)
        rr = np.asarray(obs.radius_rates_mps, float)
        if self.ws is not None:
            lo, hi = np.asarray(self.ws.lo_m, float), np.asarray(self.ws.hi_m, float)
            eye = np.eye(dim)
            face_n = np.empty((2 * dim, dim))
            face_n[0::2], face_n[1::2] = eye, -eye  # axis by axis, lower face first
            face_g = np.empty(2 * dim)
            face_g[0::2] = x - lo - r_v - margin
            face_g[1::2] = hi - x - r_v - margin
            normals = np.vstack([normals, face_n])
            gaps = np.concatenate([gaps, face_g])
            vel = np.vstack([vel, np.zeros((2 * dim, dim))])
            rr = np.concatenate([rr, np.zeros(2 * dim)])
        return normals, gaps, vel, rr

    def _saturate(self, u: FloatArray, normal: FloatArray) -> FloatArray:
        """The vehicle limits, braking first; over the horizontal limit the component along
        ``normal`` (horizontal part) is kept (up to the limit), the rest shortened."""
        lim = self.lim
        lim_xy = lim.accel_max_xy_mps2 if self.order == 2 else lim.speed_max_xy_mps
        out = u.copy()
        nxy = math.hypot(out[0], out[1])
        if nxy > lim_xy:
            hx, hy = normal[0], normal[1]
            hn = math.hypot(hx, hy)
            if hn > 0.0:
                hx, hy = hx / hn, hy / hn
                along = out[0] * hx + out[1] * hy
                tx, ty = out[0] - along * hx, out[1] - along * hy
                if abs(along) >= lim_xy * _AT_LIMIT:
                    kept = math.copysign(lim_xy, along)
                    out[0], out[1] = kept * hx, kept * hy
                else:
                    f = math.sqrt(lim_xy * lim_xy - along * along) / math.hypot(tx, ty)
                    out[0], out[1] = along * hx + f * tx, along * hy + f * ty
            else:
                out[:2] *= lim_xy / nxy
        if self.dim == 3:
            if self.order == 2:
                out[2] = min(max(out[2], -lim.accel_max_up_mps2), lim.accel_max_down_mps2)
            else:
                out[2] = min(max(out[2], -lim.speed_max_z_mps), lim.speed_max_z_mps)
        return out

    def filter(self, command: FloatArray, position_m: FloatArray, velocity_mps: FloatArray,
               obstacles: ObstacleSet) -> GuardOutput:
        u = np.array(command, dtype=float)
        x, v = np.asarray(position_m, float), np.asarray(velocity_mps, float)
        normals, gaps, vel, rr = self._constraints(x, obstacles)
        min_gap = float(gaps.min()) if gaps.size else math.inf
        near = gaps <= self.p.range_m
        if not np.any(near):
            return GuardOutput(u, 0, min_gap, 0.0)
        normals, gaps, vel, rr = normals[near], gaps[near], vel[near], rr[near]
        if self.order == 2:
            closing = -np.einsum("ij,ij->i", v - vel, normals) + rr
            lag, brake = self.p.lag_s, self.p.brake_accel_mps2
            toward = np.maximum(-(normals @ u), 0.0)  # the command's acceleration at it
            after = closing + toward * lag  # closing speed and gap once the lag has passed
            gap_after = gaps - closing * lag - 0.5 * toward * lag * lag
            with np.errstate(divide="ignore", invalid="ignore"):
                eff = np.maximum(gap_after, _GAP_FLOOR_M)
                need = np.where(after > 0.0,
                                np.where(gaps > 0.0, after * after / (2.0 * eff), math.inf), 0.0)
            max_need = float(need.max())
            idx = np.flatnonzero(need > self.p.trigger_fraction * brake)
            if idx.size == 0:
                return GuardOutput(u, 0, min_gap, max_need)
            ordered = idx[np.argsort(need[idx], kind="stable")]
            for j in ordered:  # most urgent last
                target = min(float(need[j]), brake)
                un = float(u @ normals[j])
                if un < target:
                    u = u + (target - un) * normals[j]
            return GuardOutput(self._saturate(u, normals[ordered[-1]]), int(idx.size), min_gap,
                               max_need)
        # order 1: the commanded closing speed is capped at max(g, 0) / t_h
        allowed = np.maximum(gaps, 0.0) / self.p.contact_time_s
        excess = -np.einsum("ij,ij->i", u - vel, normals) + rr - allowed
        idx = np.flatnonzero(excess > 0.0)
        if idx.size == 0:
            return GuardOutput(u, 0, min_gap, 0.0)
        ordered = idx[np.argsort(excess[idx], kind="stable")]
        for j in ordered:  # most urgent last
            over = float(-(u - vel[j]) @ normals[j] + rr[j] - allowed[j])
            if over > 0.0:
                u = u + over * normals[j]
        return GuardOutput(self._saturate(u, normals[ordered[-1]]), int(idx.size), min_gap, 0.0)
