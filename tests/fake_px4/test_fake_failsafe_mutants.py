"""Tests that kill mutants tools/mutation.py found surviving in the fake PX4's offboard-loss
detection (docs/testing.md): offboardCheck.cpp's two conditions, pinned at their edges.
Lock-step harness, exact times."""

from __future__ import annotations

import pytest

from stt_offboard.fake_px4.autopilot import FakePx4Config
from stt_offboard.fake_px4.faults import parse_scenario
from stt_offboard.link import px4_modes as pm

ACCEL_ONLY = 3135  # ignore position, velocity, yaw, yaw rate
VELOCITY_ONLY = 3527  # ignore position, acceleration, yaw, yaw rate
POSITION_ONLY = 3576  # ignore velocity, acceleration, yaw, yaw rate


def test_a_setpoint_is_fresh_for_com_of_loss_t_strictly(h) -> None:
    h.boot_until_ready()
    h.send_setpoint(ACCEL_ONLY)
    t = h.t
    loss_s = h.fake.params.get("COM_OF_LOSS_T")
    assert h.fake.offboard_available(t + loss_s - 1e-6)
    assert not h.fake.offboard_available(t + loss_s)  # now < last + COM_OF_LOSS_T, strict
    assert h.fake.offboard_available()  # now_s defaults to the fake's own clock (t)


@pytest.mark.parametrize(("mask", "available"), [(ACCEL_ONLY, True), (VELOCITY_ONLY, False),
                                                 (POSITION_ONLY, False)])
def test_without_a_valid_position_only_acceleration_setpoints_count(h, mask: int,
                                                                    available: bool) -> None:
    assert not h.fake.position_valid  # just booted: the EKF has not converged
    h.send_setpoint(mask)
    assert h.fake.offboard_available() is available


def test_a_position_mode_without_a_position_descends(make_harness) -> None:
    """Hold (AUTO.LOITER) needs a position: while the estimate is invalid PX4 descends
    (shown as AUTO.LAND), and holds again once it is back."""
    h = make_harness(FakePx4Config(), parse_scenario(
        {"faults": [{"kind": "estimator_invalid", "at_s": 30, "duration_s": 1}]}, "test.yaml"))
    h.boot_until_ready()
    h.stream(20.0, ACCEL_ONLY, 1, (0, 0, 0), (0, 0, 0), (0.0, 0.0, -1.5))
    h.run(1.0)
    assert h.set_mode(pm.OFFBOARD) == [0, 0] and h.arm() == 0
    h.run(10.0, until=lambda x: -x.fake.position_ned_m[2] > 2.0)
    assert h.set_mode(pm.AUTO_LOITER) == [0, 0]
    h.stream(None)
    h.run(30.2 - h.t)
    assert h.fake.nav_mode == pm.AUTO_LAND and h.fake.user_mode == pm.AUTO_LOITER
    h.run(31.3 - h.t)
    assert h.fake.nav_mode == pm.AUTO_LOITER


@pytest.mark.parametrize(("act", "mode"), [(0, pm.AUTO_LOITER), (1, pm.AUTO_RTL),
                                           (3, pm.AUTO_LAND)])
def test_low_battery_action(make_harness, act: int, mode) -> None:
    """COM_LOW_BAT_ACT: 0 warns only, 1 returns, 2 and 3 land (armed, here on the ground)."""
    h = make_harness(FakePx4Config(params={"COM_LOW_BAT_ACT": act}), parse_scenario(
        {"faults": [{"kind": "battery_low", "at_s": 3, "remaining_percent": 12,
                     "voltage_v": 14.0}]}, "test.yaml"))
    h.boot_until_ready()
    assert h.set_mode(pm.AUTO_LOITER) == [0, 0] and h.arm() == 0
    h.run(3.1 - h.t)
    assert h.fake.nav_mode == mode
