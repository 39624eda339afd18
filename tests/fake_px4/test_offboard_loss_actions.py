"""Every COM_OBL_RC_ACT value → the fallback the fake PX4 takes when our setpoints stop.

PX4 v1.16 commander/failsafe/failsafe.cpp fromOffboardLossActParam: 0 Position, 1 Altitude,
2 Manual (Stabilized), 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm (the switch's default
is Position, but the parameter's range 0..7 refuses other values). docs/fake_px4.md: the
fake models 6 and 7 both as flight termination (it disarms). Lock-step (FakePx4.receive /
step via the Harness): exact times.
"""

from __future__ import annotations

import pytest

from stt_offboard.fake_px4.autopilot import TERMINATION, FakePx4Config
from stt_offboard.fake_px4.params import ParamError
from stt_offboard.link import px4_modes as pm

ACCEPTED = 0
ACCEL_ONLY = 3135
FLYING = {0: pm.POSCTL, 1: pm.ALTCTL, 2: pm.STABILIZED, 3: pm.AUTO_RTL, 4: pm.AUTO_LAND,
          5: pm.AUTO_LOITER}


def _airborne_in_offboard(h, height_m: float = 2.0) -> None:
    h.boot_until_ready()
    h.stream(20.0, ACCEL_ONLY, 1, (0, 0, 0), (0, 0, 0), (0.0, 0.0, -1.5))
    h.run(1.0)
    assert h.set_mode(pm.OFFBOARD) == [ACCEPTED, ACCEPTED]
    assert h.arm() == ACCEPTED
    h.run(10.0, until=lambda x: -x.fake.position_ned_m[2] > height_m)
    assert -h.fake.position_ned_m[2] > height_m
    h.stream(20.0, ACCEL_ONLY, 1, (0, 0, 0), (0, 0, 0), (0.0, 0.0, -0.25))
    h.run(0.5)


def _lose_offboard(h) -> float:
    """Stop the stream; run until the fake leaves OFFBOARD (or disarms). Returns the time
    from the last setpoint."""
    h.stream(None)
    h.send_setpoint(ACCEL_ONLY, 1, (0, 0, 0), (0, 0, 0), (0.0, 0.0, -0.25))  # the last one
    t_last = h.t
    h.run(3.0, until=lambda x: x.fake.nav_mode != pm.OFFBOARD or not x.fake.armed)
    return h.t - t_last


def _on_time(h, lost_after_s: float) -> bool:
    """COM_OF_LOSS_T (1 s) + failsafe_delay_s (0.06 s), each seen on a 20 ms commander tick:
    1.06-1.10 s (measured 1.092 s here; SITL 1.05-1.16 s). Tight enough that a doubled
    failsafe delay fails."""
    d = h.fake.cfg.failsafe_delay_s
    return 1.0 + d - 0.005 <= lost_after_s <= 1.0 + d + 0.04 + 1e-9


@pytest.mark.parametrize("action", sorted(FLYING))
def test_flying_fallbacks(make_harness, action: int) -> None:
    h = make_harness(FakePx4Config(params={"COM_OBL_RC_ACT": action}))
    _airborne_in_offboard(h)
    lost_after = _lose_offboard(h)
    assert h.fake.nav_mode == FLYING[action]
    assert h.fake.armed  # a flying fallback: the vehicle is still armed
    assert h.fake.user_mode == pm.OFFBOARD  # the intended mode stays OFFBOARD
    assert _on_time(h, lost_after)
    h.run(1.05)  # HEARTBEAT at 1 Hz: the mode PX4 reports
    hb = h.last("HEARTBEAT")
    assert hb.custom_mode == FLYING[action].custom_mode
    assert hb.system_status == 5  # MAV_STATE_CRITICAL: failsafe active


@pytest.mark.parametrize("action", [6, 7])
def test_terminate_and_disarm_end_the_flight(make_harness, action: int) -> None:
    h = make_harness(FakePx4Config(params={"COM_OBL_RC_ACT": action}))
    _airborne_in_offboard(h)
    lost_after = _lose_offboard(h)
    assert not h.fake.armed, h.fake.nav_mode
    assert h.fake.counters[f"mode_{TERMINATION.name}"] == 1
    assert "Flight termination" in h.fake.statustexts
    assert _on_time(h, lost_after)
    z_air = h.fake.position_ned_m[2]
    h.run(3.0)
    assert h.fake.position_ned_m[2] > z_air + 0.5 or h.fake.vehicle.on_ground  # falls
    assert not h.fake.armed


@pytest.mark.parametrize("action", [8, -1, 99])
def test_values_outside_0_to_7_are_refused(make_harness, action: int) -> None:
    """PX4's parameter range is 0..7; the fake refuses the rest (it never reaches the
    switch's Position default)."""
    with pytest.raises(ParamError, match="COM_OBL_RC_ACT"):
        make_harness(FakePx4Config(params={"COM_OBL_RC_ACT": action}))


def test_offboard_stays_while_setpoints_keep_coming(make_harness) -> None:
    """The other side of the timing: a stream at 20 Hz never triggers the fallback."""
    h = make_harness(FakePx4Config(params={"COM_OBL_RC_ACT": 4}))
    _airborne_in_offboard(h)
    h.run(3.0, until=lambda x: x.fake.nav_mode != pm.OFFBOARD)
    assert h.fake.nav_mode == pm.OFFBOARD and h.fake.armed
