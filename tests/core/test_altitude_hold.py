"""Altitude hold of 2D missions: converges on a biased point mass, saturates, anti-windup."""

from __future__ import annotations

import math

import pytest

from stt_offboard.core.altitude_hold import AltitudeHold
from stt_offboard.core.types import VehicleLimits

LIMITS = VehicleLimits(accel_max_up_mps2=4.0, accel_max_down_mps2=3.0)


def _fly(bias_mps2: float, seconds: float = 20.0, z0: float = -1.0) -> tuple[float, float]:
    """Point mass with 50 ms first-order lag and a constant vertical bias (hover error)."""
    hold = AltitudeHold(-2.5, LIMITS)
    z, vz, a_act, dt = z0, 0.0, 0.0, 0.002
    worst = 0.0
    for k in range(int(seconds / 0.02)):
        a_cmd = hold.update(k * 0.02, z, vz)
        for _ in range(10):
            a_act += (a_cmd - a_act) * dt / 0.05
            vz += (a_act + bias_mps2) * dt
            z += vz * dt
        if k * 0.02 > 15.0:
            worst = max(worst, abs(z + 2.5))
    return z, worst


@pytest.mark.parametrize("bias", [-0.98, 0.0, 0.25, 0.98])  # ±10 % hover thrust ≈ ±0.98 m/s²
def test_holds_altitude_against_a_hover_thrust_error(bias: float) -> None:
    z, worst = _fly(bias)
    assert worst < 0.03, (bias, z)


def test_output_respects_the_vertical_limits() -> None:
    hold = AltitudeHold(-10.0, LIMITS)
    assert hold.update(0.0, 0.0, 0.0) == -LIMITS.accel_max_up_mps2  # far below: full climb
    hold = AltitudeHold(0.0, LIMITS)
    assert hold.update(0.0, -10.0, 0.0) == LIMITS.accel_max_down_mps2


def test_integral_is_clamped() -> None:
    hold = AltitudeHold(-2.0, LIMITS)
    for k in range(5000):  # pinned 1 m low for 100 s
        hold.update(k * 0.02, -1.0, 0.0)
    assert math.isclose(hold._integral_mps2, -hold.params.integral_max_mps2)


def test_rejects_non_finite_reference() -> None:
    with pytest.raises(ValueError, match="z_ref_ned_m"):
        AltitudeHold(math.nan, LIMITS)
