"""Altitude hold for 2D missions: the vertical axis the planar tube does not control.

A 2D mission (paper §5.1's plane) is flown at a fixed altitude: the tube and the funnel act on
NED (x, y), and this PID closes the loop on z. PX4's acceleration mode is open loop on its
hover-thrust estimate (PX4 #26693; SITL drifted 0.77 m in 3 s at a = 0), so the integral term
is what holds the altitude; it is clamped (anti-windup) to the vertical acceleration limits.
Pure: time is an argument.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from stt_offboard.core.types import VehicleLimits

__all__ = ["AltitudeHold", "AltitudeHoldParams"]


@dataclass(frozen=True, slots=True)
class AltitudeHoldParams:
    """Gains for a point mass behind ~50 ms of lag: ω ≈ 1.6 rad/s, ζ ≈ 0.8 (kp, kd), slow
    integral (ki) for the hover-thrust error."""

    kp_per_s2: float = 2.5
    kd_per_s: float = 2.5
    ki_per_s3: float = 0.8
    integral_max_mps2: float = 2.0


class AltitudeHold:
    """a_z (NED, gravity excluded) = kp·(z_ref − z) − kd·v_z + ki·∫(z_ref − z), clipped."""

    def __init__(self, z_ref_ned_m: float, limits: VehicleLimits,
                 params: AltitudeHoldParams | None = None) -> None:
        if not math.isfinite(z_ref_ned_m):
            raise ValueError(f"z_ref_ned_m must be finite, got {z_ref_ned_m!r}")
        self.z_ref_ned_m = z_ref_ned_m
        self.limits = limits
        self.params = params or AltitudeHoldParams()
        self._integral_mps2 = 0.0
        self._t_s: float | None = None

    def update(self, t_s: float, z_ned_m: float, vz_ned_mps: float) -> float:
        p = self.params
        err = self.z_ref_ned_m - z_ned_m
        dt = 0.0 if self._t_s is None else max(0.0, min(t_s - self._t_s, 0.1))
        self._t_s = t_s
        cap = p.integral_max_mps2
        self._integral_mps2 = min(cap, max(-cap, self._integral_mps2 + p.ki_per_s3 * err * dt))
        a = p.kp_per_s2 * err - p.kd_per_s * vz_ned_mps + self._integral_mps2
        # NED: up is negative z
        return min(self.limits.accel_max_down_mps2, max(-self.limits.accel_max_up_mps2, a))
