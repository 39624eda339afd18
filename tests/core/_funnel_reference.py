"""Test-only reference: the funnel controller as it was before the float fast path.

A verbatim copy of ``stt_offboard/core/funnel.py`` at commit 62a8064 (numpy on 2-/3-vectors),
with the class renamed. ``test_funnel.py`` checks the production controller against it
(outputs, flags, γ state over update sequences). Do not "fix" it: it is the behaviour the fast
path must reproduce.
"""

from __future__ import annotations

import math

import numpy as np

from stt_offboard.core.types import (
    FloatArray,
    FunnelOutput,
    FunnelParams,
    TubeSample,
    VehicleLimits,
)

# Intermediate magnitudes are capped at this multiple of the relevant limit: anything above it is
# saturated anyway, and capping keeps huge (finite) inputs from overflowing to inf/NaN.
_CAP_FACTOR = 1.0e3
# p is raised to this factor times the initial velocity error when that error does not fit.
_P_MARGIN = 1.25


def _norm(v: FloatArray) -> float:
    """Overflow-safe Euclidean norm."""
    m = float(np.max(np.abs(v))) if v.size else 0.0
    if m == 0.0 or not math.isfinite(m):
        return m
    return m * float(np.sqrt(np.sum((v / m) ** 2)))


def _require_finite(name: str, v: FloatArray, dim: int) -> FloatArray:
    arr = np.asarray(v, dtype=np.float64).reshape(-1)
    if arr.shape != (dim,):
        raise ValueError(f"funnel {name} must have {dim} components, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"funnel {name} must be finite, got {arr.tolist()}")
    return arr


class ReferenceFunnelController:
    """Eq. (18) for N ∈ {1, 2} in 2D or 3D, with saturation and violation reporting."""

    def __init__(self, params: FunnelParams, limits: VehicleLimits, dim: int) -> None:
        if dim not in (2, 3):
            raise ValueError(f"funnel dim must be 2 or 3, got {dim}")
        if params.order not in (1, 2):
            raise ValueError(f"funnel order must be 1 or 2, got {params.order}")
        for name in ("kappa1", "kappa2", "gamma_p_mps", "gamma_q_mps"):
            value = getattr(params, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"funnel {name} must be finite and > 0, got {value}")
        if params.gamma_p_mps <= params.gamma_q_mps:
            raise ValueError(
                f"funnel needs gamma_p_mps > gamma_q_mps, got p={params.gamma_p_mps} "
                f"q={params.gamma_q_mps}")
        if not (math.isfinite(params.gamma_mu_per_s) and params.gamma_mu_per_s >= 0.0):
            raise ValueError(f"funnel gamma_mu_per_s must be ≥ 0, got {params.gamma_mu_per_s}")
        if not (0.0 < params.boundary_eps < 0.5):
            raise ValueError(f"funnel boundary_eps must be in (0, 0.5), got {params.boundary_eps}")
        for name in ("accel_max_xy_mps2", "accel_max_up_mps2", "accel_max_down_mps2",
                     "speed_max_xy_mps", "speed_max_z_mps"):
            value = getattr(limits, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"vehicle limit {name} must be finite and > 0, got {value}")
        self.params = params
        self.limits = limits
        self.dim = dim
        self._e_max = 1.0 - params.boundary_eps
        self._t0_s: float | None = None
        self._p_eff = params.gamma_p_mps
        self.last_reference_mps: FloatArray = np.zeros(dim)
        self.last_gamma_mps: float = params.gamma_p_mps

    def reset(self) -> None:
        """Forget the velocity funnel's origin: the next update starts γ at p."""
        self._t0_s = None
        self._p_eff = self.params.gamma_p_mps
        self.last_reference_mps = np.zeros(self.dim)

    def gamma(self, t_s: float) -> float:
        """γ(t) = (p − q) e^{−μ (t − t₀)} + q (same for every axis)."""
        p, q, mu = self._p_eff, self.params.gamma_q_mps, self.params.gamma_mu_per_s
        elapsed = 0.0 if self._t0_s is None else max(0.0, t_s - self._t0_s)
        return (p - q) * math.exp(-mu * elapsed) + q

    # --- saturation --------------------------------------------------------------------
    def _saturate_speed(self, v: FloatArray) -> tuple[FloatArray, bool]:
        out = v.copy()
        lim = self.limits
        clipped = False
        nxy = _norm(out[:2])
        if nxy > lim.speed_max_xy_mps:
            out[:2] *= lim.speed_max_xy_mps / nxy
            clipped = True
        if self.dim == 3 and abs(out[2]) > lim.speed_max_z_mps:
            out[2] = math.copysign(lim.speed_max_z_mps, out[2])
            clipped = True
        return out, clipped

    def _saturate_accel(self, a: FloatArray) -> tuple[FloatArray, bool]:
        lim = self.limits
        # Per-axis clip first, then the horizontal norm: when one axis' velocity error sits at
        # its funnel boundary its raw command is ~10⁴ m/s², and scaling the raw vector would
        # zero the other horizontal axis even if its error is large too.
        out = a.copy()
        out[:2] = np.clip(out[:2], -lim.accel_max_xy_mps2, lim.accel_max_xy_mps2)
        clipped = bool(np.any(out[:2] != a[:2]))
        nxy = _norm(out[:2])
        if nxy > lim.accel_max_xy_mps2:
            out[:2] *= lim.accel_max_xy_mps2 / nxy
            clipped = True
        if self.dim == 3:
            z = min(max(out[2], -lim.accel_max_up_mps2), lim.accel_max_down_mps2)
            clipped = clipped or z != out[2]
            out[2] = z
        return out, clipped

    # --- the law -------------------------------------------------------------------------
    def update(
        self, t_s: float, position_m: FloatArray, velocity_mps: FloatArray, tube: TubeSample
    ) -> FunnelOutput:
        """One tick of eq. (18): command for the measured state and the current tube sample."""
        if not math.isfinite(t_s):
            raise ValueError(f"funnel t_s must be finite, got {t_s}")
        x = _require_finite("position_m", position_m, self.dim)
        v = _require_finite("velocity_mps", velocity_mps, self.dim)
        sigma = _require_finite("tube centre_m", tube.centre_m, self.dim)
        sigma_dot = _require_finite("tube centre_velocity_mps", tube.centre_velocity_mps,
                                    self.dim)
        p = self.params
        lim = self.limits
        speed_cap = _CAP_FACTOR * max(lim.speed_max_xy_mps, lim.speed_max_z_mps)

        # Stage 1: ball funnel on the position error.
        err = x - sigma
        dist = _norm(err)
        rho = float(tube.radius_m)
        ff = np.clip(sigma_dot, -speed_cap, speed_cap) if p.feedforward else np.zeros(self.dim)
        if not (math.isfinite(rho) and rho > 0.0):
            e1 = math.inf
            toward = -err / dist if dist > 0.0 else np.zeros(self.dim)
            r2_raw = ff + speed_cap * toward
        else:
            e1 = dist / rho
            e1c = min(e1, self._e_max)
            eps1 = math.log((1.0 + e1c) / (1.0 - e1c))
            magnitude = min(p.kappa1 * eps1 * dist, speed_cap)
            toward = -err / dist if dist > 0.0 else np.zeros(self.dim)
            r2_raw = ff + magnitude * toward
        r2, ref_sat = self._saturate_speed(r2_raw)
        self.last_reference_mps = r2
        outside = e1 >= self._e_max

        if p.order == 1:
            return FunnelOutput(
                command=r2, e1=e1, e2_max=0.0, outside_tube=outside,
                velocity_funnel_violated=False, reference_saturated=ref_sat,
                command_saturated=ref_sat,
            )

        # Stage 2: box funnel on the velocity error, per axis.
        verr = v - r2
        if self._t0_s is None:
            self._t0_s = t_s
            worst = float(np.max(np.abs(verr)))
            self._p_eff = max(p.gamma_p_mps, _P_MARGIN * worst)
        g = self.gamma(t_s)
        self.last_gamma_mps = g
        e2 = verr / g
        e2_max = float(np.max(np.abs(e2)))
        e2c = np.clip(e2, -self._e_max, self._e_max)
        eps2 = np.log((1.0 + e2c) / (1.0 - e2c))
        xi2 = 4.0 / (g * (1.0 - e2c * e2c))
        u_raw = -p.kappa2 * xi2 * eps2
        u, cmd_sat = self._saturate_accel(u_raw)
        return FunnelOutput(
            command=u, e1=e1, e2_max=e2_max, outside_tube=outside,
            velocity_funnel_violated=e2_max >= self._e_max, reference_saturated=ref_sat,
            command_saturated=cmd_sat,
        )
