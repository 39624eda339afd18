"""The fake's defaults reproduce PX4 v1.16.0 SITL with SIH (issue 19 fidelity): the vehicle's
response, the takeoff and landing profiles, the mode after disarm, CONST_POS_MODE at rest and
the extra onboard streams. Lock-step, exact simulated time."""

from __future__ import annotations

import math

import pytest

from stt_offboard.fake_px4.autopilot import EKF_CONST_POS_MODE, FakePx4Config
from stt_offboard.link import px4_modes as pm

ACCEPTED = 0
VEL_ONLY = 0b1101_1100_0111
NAN7 = (math.nan,) * 7


def hover_in_offboard(h, height_m: float = 3.0) -> None:
    """Boot, arm in OFFBOARD on a velocity stream, climb to ``height_m``, stop (v = 0)."""
    h.boot_until_ready()
    h.stream(20.0, VEL_ONLY, 1, (0, 0, 0), (0.0, 0.0, -1.0))
    h.run(1.0)
    assert h.set_mode(pm.OFFBOARD) == [ACCEPTED, ACCEPTED]
    assert h.arm() == ACCEPTED
    h.run(10.0, until=lambda x: -x.fake.position_ned_m[2] > height_m)
    h.stream(20.0, VEL_ONLY, 1, (0, 0, 0), (0.0, 0.0, 0.0))
    h.run(6.0)
    assert abs(h.fake.velocity_ned_mps).max() < 0.05


def test_step_north_goes_through_the_tilt_lag_and_drag(h) -> None:
    """SIH: +1 m/s² north for 1 s → 0.30-0.43 m/s (five runs), velocity flat for ~0.2 s."""
    hover_in_offboard(h)
    h.stream(50.0, 3135, 1, (0, 0, 0), (0, 0, 0), (1.0, 0.0, 0.0))
    h.run(0.1)
    assert h.fake.velocity_ned_mps[0] < 0.03  # still tilting
    h.run(0.9)
    assert 0.45 < h.fake.velocity_ned_mps[0] < 0.62  # drag-free, lag-free: 1.0
    h.run(10.0)
    assert h.fake.velocity_ned_mps[0] == pytest.approx(1.0, abs=0.02)  # a / SIH_KDV


def test_zero_acceleration_climbs_on_the_hover_thrust_error(h) -> None:
    hover_in_offboard(h)
    z0 = h.fake.position_ned_m[2]
    h.stream(50.0, 3135)
    h.run(3.0)
    dz = h.fake.position_ned_m[2] - z0
    assert -0.65 < dz < -0.4  # SITL: −0.77 … +0.07 m over five runs, mean −0.30


def test_takeoff_ramps_then_climbs_on_the_px4_profile(h) -> None:
    h.boot_until_ready()
    assert h.arm() == ACCEPTED
    h.command(22, *NAN7)
    t0 = h.t
    h.run(2.9)
    assert h.fake.landed_state == 1 and -h.fake.position_ned_m[2] < 0.01  # MPC_TKO_RAMP_T
    h.run(20.0, until=lambda x: -x.fake.position_ned_m[2] >= 0.95 * 2.5)
    # triangle at a = MPC_TKO_SPEED / MPC_TKO_RAMP_T = 0.5 m/s² over 2.5 m after the 3 s ramp
    assert 6.0 < h.t - t0 < 8.0
    h.run(5.0, until=lambda x: x.fake.nav_mode == pm.AUTO_LOITER)
    assert h.fake.nav_mode == pm.AUTO_LOITER


def test_land_crawls_below_alt3_and_disarm_shows_the_users_mode_again(h) -> None:
    """NAV_LAND from OFFBOARD; once disarmed PX4 shows OFFBOARD again (UserModeIntention)."""
    hover_in_offboard(h, 3.0)
    assert [a.result for a in h.command(21)] == [ACCEPTED]
    h.stream(None)
    h.run(30.0, until=lambda x: -x.fake.position_ned_m[2] < 2.0)
    assert h.fake.velocity_ned_mps[2] == pytest.approx(0.7, abs=0.05)  # MPC_LAND_SPEED
    h.run(30.0, until=lambda x: -x.fake.position_ned_m[2] < 0.5)
    assert h.fake.velocity_ned_mps[2] == pytest.approx(0.3, abs=0.05)  # MPC_LAND_CRWL
    assert h.fake.nav_mode == pm.AUTO_LAND
    h.run(30.0, until=lambda x: not x.fake.armed)
    assert not h.fake.armed
    h.run(0.1)
    assert h.fake.nav_mode == pm.OFFBOARD and h.fake.user_mode == pm.OFFBOARD


def test_const_pos_mode_while_landed_only(h) -> None:
    h.boot_until_ready()
    h.run(1.1)
    assert h.last("ESTIMATOR_STATUS").flags & EKF_CONST_POS_MODE
    hover_in_offboard(h)
    h.run(1.1)
    assert not h.last("ESTIMATOR_STATUS").flags & EKF_CONST_POS_MODE


def test_extra_streams_and_px4_initiated_timesync(h) -> None:
    h.run(5.0)
    t0 = h.t - 4.0
    rates = {name: len(h.of_type(name, since_s=t0)) / 4.0 for name in (
        "ATTITUDE_QUATERNION", "HIGHRES_IMU", "TIMESYNC", "VFR_HUD", "POSITION_TARGET_LOCAL_NED",
        "ATTITUDE_TARGET", "SERVO_OUTPUT_RAW", "DISTANCE_SENSOR", "SYSTEM_TIME", "PING",
        "BATTERY_STATUS", "GPS_RAW_INT")}
    assert rates["ATTITUDE_QUATERNION"] == pytest.approx(50.0, abs=1.0)
    assert rates["TIMESYNC"] == pytest.approx(10.0, abs=0.5)
    assert rates["GPS_RAW_INT"] == pytest.approx(8.0, abs=0.5)
    assert all(r > 0.0 for r in rates.values()), rates
    ts = [m for _, m in h.of_type("TIMESYNC")]
    assert all(m.tc1 == 0 for m in ts)  # requests: the companion answers them
    assert [m.ts1 for m in ts] == sorted(m.ts1 for m in ts) and ts[-1].ts1 > 4.0e9


def test_idealised_switches_everything_back(make_harness) -> None:
    h = make_harness(FakePx4Config.idealised())
    h.boot_until_ready()
    assert h.arm() == ACCEPTED
    h.command(22, *NAN7)
    h.run(0.5)
    assert h.fake.landed_state == 3  # no thrust ramp: off the ground at once


def test_response_delay_holds_the_old_command_for_the_dead_time(make_harness) -> None:
    """``response_delay_s`` (default 0, what the tests above fly): the vehicle gets the command
    of that long ago, on every axis; after it the step goes through the same tilt lag."""
    assert FakePx4Config().response_delay_s == 0.0
    delayed = make_harness(FakePx4Config(response_delay_s=0.2))
    plain = make_harness(FakePx4Config())
    for h in (delayed, plain):
        hover_in_offboard(h)
        h.stream(50.0, 3135, 1, (0, 0, 0), (0, 0, 0), (1.0, 0.0, 0.0))
    delayed.run(0.18)
    plain.run(0.18)
    assert abs(delayed.fake.velocity_ned_mps[0]) < 1e-3  # still the old (zero) command
    assert plain.fake.velocity_ned_mps[0] > 0.03
    delayed.run(1.0)  # 1.18 s after the step: 0.98 s of it reached the vehicle
    plain.run(0.8)  # 0.98 s after the step
    assert delayed.fake.velocity_ned_mps[0] == pytest.approx(plain.fake.velocity_ned_mps[0],
                                                             abs=0.03)


@pytest.mark.parametrize("bad", [-0.1, math.inf, math.nan])
def test_response_delay_must_be_finite_and_not_negative(bad: float) -> None:
    with pytest.raises(ValueError, match="response_delay_s"):
        FakePx4Config(response_delay_s=bad)
