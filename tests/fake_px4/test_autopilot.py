"""Pure state-machine tests of FakePx4 in lock-step simulated time (no sockets, exact times)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stt_offboard.fake_px4.autopilot import FakePx4Config
from stt_offboard.fake_px4.params import MAV_PARAM_TYPE_INT32, wire_to_int
from stt_offboard.link import px4_modes as pm

ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
UP_1 = dict(acc=(0.0, 0.0, -1.0))


def custom_mode(h) -> pm.Px4Mode:
    return pm.Px4Mode.from_custom_mode(h.last("HEARTBEAT").custom_mode)


def airborne_in_offboard(h, height_m: float = 2.0):
    """Boot, stream, arm in OFFBOARD, climb with a = -1 up to ``height_m``."""
    h.boot_until_ready()
    h.stream(20.0, 3135, 1, (0, 0, 0), (0, 0, 0), (0.0, 0.0, -1.5))
    h.run(1.0)
    assert h.set_mode(pm.OFFBOARD) == [ACCEPTED, ACCEPTED]
    assert h.arm() == ACCEPTED
    h.run(10.0, until=lambda x: -x.fake.position_ned_m[2] > height_m)
    assert -h.fake.position_ned_m[2] > height_m
    h.stream(20.0, 3135, 1, (0, 0, 0), (0, 0, 0), (0.0, 0.0, -0.25))  # cancels the hover bias


def test_boot_heartbeat_and_ekf_convergence(h):
    h.run(0.5)
    hb = h.last("HEARTBEAT")
    assert (hb.autopilot, hb.type, hb.get_srcSystem(), hb.get_srcComponent()) == (12, 2, 1, 1)
    assert hb.base_mode & 1 and not hb.base_mode & 128
    assert custom_mode(h) == pm.AUTO_LOITER
    assert h.last("LOCAL_POSITION_NED") is None  # xy not valid before the EKF converges
    assert h.last("EXTENDED_SYS_STATE").landed_state == 1
    assert h.arm() == TEMP_REJECTED
    assert not h.last("SYS_STATUS").onboard_control_sensors_health & 0x10000000
    h.boot_until_ready()
    h.run(0.3)
    assert h.last("LOCAL_POSITION_NED") is not None
    assert h.last("SYS_STATUS").onboard_control_sensors_health & 0x10000000  # PREARM ok
    assert h.last("ESTIMATOR_STATUS").flags & 8  # POS_HORIZ_REL
    assert h.arm() == ACCEPTED
    h.run(1.1)
    assert h.last("HEARTBEAT").base_mode & 128


def test_stream_rates_match_px4_onboard_link(h):
    h.boot_until_ready()
    start = h.t
    h.run(2.0)
    n = {k: len(h.of_type(k, since_s=start)) / 2.0 for k in
         ("HEARTBEAT", "LOCAL_POSITION_NED", "ODOMETRY", "EXTENDED_SYS_STATE", "ATTITUDE")}
    assert n["HEARTBEAT"] == pytest.approx(1.0, abs=0.5)
    assert n["LOCAL_POSITION_NED"] == pytest.approx(30.0, abs=2.0)
    assert n["ODOMETRY"] == pytest.approx(30.0, abs=2.0)
    assert n["EXTENDED_SYS_STATE"] == pytest.approx(5.0, abs=1.0)
    assert n["ATTITUDE"] == pytest.approx(100.0, abs=15.0)  # 250 Hz stepping quantises


def test_set_message_interval(h):
    h.boot_until_ready()
    assert [a.result for a in h.command(511, 32, 20_000)] == [ACCEPTED]  # LPN at 50 Hz
    assert [a.result for a in h.command(511, 230, 100_000)] == [ACCEPTED]
    assert [a.result for a in h.command(511, 245, 100_000)] == [ACCEPTED]
    assert [a.result for a in h.command(511, 0, 100_000)] == [FAILED]  # HEARTBEAT
    start = h.t
    h.run(2.0)
    assert len(h.of_type("LOCAL_POSITION_NED", start)) / 2.0 == pytest.approx(50.0, abs=3.0)
    assert [a.result for a in h.command(511, 32, -1)] == [ACCEPTED]
    start = h.t
    h.run(0.5)
    assert h.of_type("LOCAL_POSITION_NED", start) == []


def test_every_command_long_gets_an_ack_and_own_id_is_ignored(h):
    h.boot_until_ready()
    assert [a.result for a in h.command(31337, 1)] == [UNSUPPORTED]
    acks = h.command(512, 148)  # REQUEST_MESSAGE AUTOPILOT_VERSION
    assert [a.result for a in acks] == [ACCEPTED]
    av = h.last("AUTOPILOT_VERSION")
    assert av is not None and av.capabilities & 16  # PARAM_ENCODE_BYTEWISE
    assert [a.result for a in h.command(520, 1)] == [ACCEPTED]
    assert [a.result for a in h.command(512, 9999)] == [FAILED]
    # a command for another system is not answered; one from our own ids is ignored
    assert h.command(400, 1, target=(7, 1)) == []
    own = h.fake._mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    own.pack(h.fake._mav)  # stamps src 1/1
    h.fake.receive(own, h.t)
    h.run(0.05)
    assert not h.fake.armed and h.fake.counters["rx_ignored_own_id"] == 1


def test_offboard_while_disarmed_accepted_without_setpoints(h):
    h.boot_until_ready()
    assert h.set_mode(pm.OFFBOARD) == [ACCEPTED, ACCEPTED]
    h.run(1.1)
    assert custom_mode(h) == pm.OFFBOARD
    assert h.arm() == TEMP_REJECTED  # no stream: offboard signal missing
    assert not h.fake.armed
    h.stream(10.0, 3135)
    h.run(1.0)
    assert h.arm() == ACCEPTED
    assert h.fake.armed


def test_armed_switch_to_offboard_without_stream_is_refused_with_two_acks(h):
    h.boot_until_ready()
    assert h.arm() == ACCEPTED
    assert h.set_mode(pm.OFFBOARD) == [ACCEPTED, TEMP_REJECTED]
    h.run(1.1)
    assert custom_mode(h) == pm.AUTO_LOITER
    h.stream(10.0, 3135)
    h.run(0.5)
    assert h.set_mode(pm.OFFBOARD) == [ACCEPTED, ACCEPTED]
    assert h.fake.nav_mode == pm.OFFBOARD


def test_land_always_accepted_and_disarm_in_air_rejected(h):
    airborne_in_offboard(h)
    assert h.disarm() == TEMP_REJECTED
    assert h.fake.armed
    assert h.set_mode(pm.AUTO_LAND) == [ACCEPTED, ACCEPTED]
    assert h.fake.nav_mode == pm.AUTO_LAND


def test_forced_disarm_in_air(h):
    airborne_in_offboard(h)
    assert h.disarm(force=True) == ACCEPTED
    assert not h.fake.armed
    h.run(3.0)
    assert h.fake.vehicle.on_ground  # it fell


@pytest.mark.parametrize(
    ("action", "expected"), [(0, pm.POSCTL), (4, pm.AUTO_LAND), (5, pm.AUTO_LOITER)]
)
def test_offboard_loss_action_and_timing(make_harness, action, expected):
    h = make_harness(FakePx4Config(params={"COM_OBL_RC_ACT": action}))
    airborne_in_offboard(h)
    h.run(0.5)
    h.stream(None)
    t_last = max(t for t, _ in [(h.t, None)])  # last setpoint went out in the previous step
    h.run(3.0, until=lambda x: x.fake.nav_mode != pm.OFFBOARD)
    lost_after = h.t - t_last
    assert h.fake.nav_mode == expected
    assert h.fake.user_mode == pm.OFFBOARD  # the intended mode stays OFFBOARD
    assert 1.0 <= lost_after <= 1.2  # COM_OF_LOSS_T = 1 + rate of checks (SITL: 1.05-1.16 s)
    h.run(1.05)  # HEARTBEAT is 1 Hz
    assert custom_mode(h) == expected
    assert h.last("HEARTBEAT").system_status == 5  # failsafe active: CRITICAL
    if action == 5:
        h.run(4.0)  # Hold brakes first, then holds
        z0 = h.fake.position_ned_m[2]
        h.run(3.0)
        assert abs(h.fake.position_ned_m[2] - z0) < 0.3  # Hold holds


def test_position_fallback_without_rc_descends_lands_and_disarms(make_harness):
    h = make_harness(FakePx4Config(params={"COM_OBL_RC_ACT": 0}))
    airborne_in_offboard(h)
    h.stream(None)
    h.run(30.0, until=lambda x: not x.fake.armed)
    assert not h.fake.armed
    assert h.fake.vehicle.on_ground
    assert h.fake.statustexts[-1] == "Disarmed by landing"


def test_offboard_reentry_when_setpoints_resume(make_harness):
    h = make_harness(FakePx4Config(params={"COM_OBL_RC_ACT": 5}))
    airborne_in_offboard(h)
    h.stream(None)
    h.run(3.0, until=lambda x: x.fake.nav_mode != pm.OFFBOARD)
    assert h.fake.nav_mode == pm.AUTO_LOITER
    h.run(0.5)
    t0 = h.t
    h.stream(20.0, 3135, 1, (0, 0, 0), (0, 0, 0), (0.0, 0.0, -0.25))
    h.run(1.0, until=lambda x: x.fake.nav_mode == pm.OFFBOARD)
    assert h.fake.nav_mode == pm.OFFBOARD
    assert h.t - t0 <= 0.06  # no DO_SET_MODE needed (SITL: within ~60 ms)


def test_setpoint_frames_and_masks(h):
    h.boot_until_ready()
    c = h.fake.counters
    h.send_setpoint(frame=7)  # LOCAL_OFFSET_NED: unsupported
    h.send_setpoint(frame=1, mask=3135 | 512)  # FORCE with acceleration
    h.send_setpoint(frame=1, mask=0b0000_1111_1111_1111)  # everything ignored
    assert c["setpoint_rejected_unsupported_frame"] == 1
    assert c["setpoint_rejected_force_not_supported"] == 1
    assert c["setpoint_rejected_invalid_no_setpoint"] == 1
    assert c["setpoint_accepted"] == 0
    assert not h.fake.offboard_available()
    h.send_setpoint(frame=8, mask=0b0000_1100_0111_1111 ^ 0b0111_1000)  # BODY_NED velocity
    assert c["setpoint_accepted"] == 1 and h.fake.offboard_available()
    assert h.fake.setpoint is None  # proof of life only: not in OFFBOARD


def test_body_ned_velocity_rotates_by_yaw():
    from stt_offboard.fake_px4.offboard import parse_set_position_target_local_ned
    from stt_offboard.link.dialect import load_dialect

    mav = load_dialect().MAVLink(None, 255, 190)
    m = mav.set_position_target_local_ned_encode(0, 1, 1, 8, 0b1101_1100_0111, 0, 0, 0,
                                                 1.0, 0, 0, 0, 0, 0, 0, 0)
    sp, why = parse_set_position_target_local_ned(m, 1, 1, np.eye(3), math.pi / 2)
    assert why == "" and sp is not None
    np.testing.assert_allclose(sp.velocity_ned_mps, [0.0, 1.0, 0.0], atol=1e-12)  # forward = east
    assert np.all(np.isnan(sp.position_ned_m)) and np.all(np.isnan(sp.accel_ned_mps2))
    assert math.isnan(sp.yaw_rad)


def test_acceleration_flight_moves_the_commanded_way(make_harness):
    h = make_harness(FakePx4Config.idealised())  # no drag, no tilt lag: ½·a·t²
    airborne_in_offboard(h)
    p0 = h.fake.position_ned_m
    h.stream(50.0, 3135, 1, (0, 0, 0), (0, 0, 0), (1.0, -0.5, -0.25))
    h.run(2.0)
    d = h.fake.position_ned_m - p0
    assert d[0] > 1.5 and d[1] < -0.7  # ½·a·t² = 2 m north, 1 m west
    lpn = h.last("LOCAL_POSITION_NED")
    assert lpn.vx > 1.5 and lpn.vy < -0.7


def test_afz_zero_loses_altitude_open_loop(make_harness):
    h = make_harness(FakePx4Config.idealised())  # hover_bias_mps2 0.25: a = 0 sinks
    airborne_in_offboard(h)
    h.stream(20.0, 0b1101_1100_0111, 1, (0, 0, 0), (0.0, 0.0, 0.0))  # stop with v = 0
    h.run(6.0)
    assert abs(h.fake.velocity_ned_mps[2]) < 0.1
    h.stream(50.0, 3135)  # a = 0: hover thrust on a wrong hover estimate
    z0 = h.fake.position_ned_m[2]
    h.run(2.0)
    assert h.fake.position_ned_m[2] - z0 > 0.3  # sank (PX4 #26693), bias 0.25 m/s²


def test_velocity_and_position_setpoints(make_harness):
    h = make_harness(FakePx4Config.idealised())  # drag-free: the PI settles within 4 s
    airborne_in_offboard(h)
    h.stream(20.0, 0b1101_1100_0111, 1, (0, 0, 0), (1.0, 0.0, 0.0))  # velocity only, yaw ign.
    h.run(4.0)
    assert h.fake.velocity_ned_mps[0] == pytest.approx(1.0, abs=0.1)
    assert abs(h.fake.velocity_ned_mps[2]) < 0.1  # vz = 0 held by the integrator
    h.stream(20.0, 0b1101_1111_1000, 1, (2.0, 3.0, -4.0))  # position only
    h.run(12.0)
    np.testing.assert_allclose(h.fake.position_ned_m, [2.0, 3.0, -4.0], atol=0.15)


def test_takeoff_hold_land_auto_disarm_and_landed_states(h):
    h.boot_until_ready()
    assert h.arm() == ACCEPTED
    assert [a.result for a in h.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)] \
        == [ACCEPTED]
    h.run(0.5)
    assert h.fake.nav_mode == pm.AUTO_TAKEOFF and h.fake.landed_state == 1  # thrust ramp
    h.run(3.0)  # MPC_TKO_RAMP_T: lift-off (SITL: 3.0-3.5 s after NAV_TAKEOFF)
    assert h.fake.landed_state == 3  # takeoff
    h.run(15.0, until=lambda x: x.fake.nav_mode == pm.AUTO_LOITER)
    assert h.fake.nav_mode == pm.AUTO_LOITER
    assert -h.fake.position_ned_m[2] == pytest.approx(2.5, abs=0.2)  # MIS_TAKEOFF_ALT
    h.run(0.3)
    assert h.fake.landed_state == 2
    assert [a.result for a in h.command(21)] == [ACCEPTED]
    h.run(0.3)
    assert h.fake.landed_state == 4
    h.run(20.0, until=lambda x: not x.fake.armed)
    assert not h.fake.armed and h.fake.landed_state == 1
    # UserModeIntention::onDisarm: the last mode chosen that allows arming (not AUTO.LAND)
    assert h.fake.nav_mode == pm.AUTO_LOITER
    states = [m.landed_state for _, m in h.of_type("EXTENDED_SYS_STATE")]
    seq = [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]]
    assert seq == [1, 3, 2, 4, 1]


def test_takeoff_param7_is_amsl(h):
    h.boot_until_ready()
    h.arm()
    h.command(22, 0, 0, 0, math.nan, math.nan, math.nan, 488.0 + 4.0)
    h.run(20.0, until=lambda x: x.fake.nav_mode == pm.AUTO_LOITER)
    assert -h.fake.position_ned_m[2] == pytest.approx(4.0, abs=0.2)


def test_rtl_returns_home_and_lands(make_harness):
    h = make_harness(FakePx4Config(params={"RTL_RETURN_ALT": 3.0}))
    airborne_in_offboard(h)
    h.stream(20.0, 0b1101_1111_1000, 1, (4.0, 0.0, -2.0))
    h.run(8.0)
    h.stream(None)
    assert [a.result for a in h.command(20)] == [ACCEPTED]
    h.run(40.0, until=lambda x: not x.fake.armed)
    assert not h.fake.armed
    assert np.linalg.norm(h.fake.position_ned_m[:2]) < 0.5


def test_preflight_auto_disarm(h):
    h.boot_until_ready()
    h.arm()
    h.run(9.5)
    assert h.fake.armed
    h.run(1.0)
    assert not h.fake.armed  # COM_DISARM_PRFLT = 10 s


def test_params_read_list_set(h):
    h.boot_until_ready()
    h.fake.receive(h.gcs.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1), h.t)
    h.run(0.02)
    pv = h.last("PARAM_VALUE")
    assert pv.param_id == "COM_OF_LOSS_T" and pv.param_value == pytest.approx(1.0)
    h.fake.receive(h.gcs.param_request_read_encode(1, 1, b"", 0), h.t)
    h.run(0.02)
    assert h.last("PARAM_VALUE").param_index == 0
    h.fake.receive(h.gcs.param_set_encode(1, 1, b"COM_OBL_RC_ACT", 4, MAV_PARAM_TYPE_INT32), h.t)
    h.run(0.02)
    pv = h.last("PARAM_VALUE")
    assert pv.param_id == "COM_OBL_RC_ACT" and pv.param_type == MAV_PARAM_TYPE_INT32
    assert wire_to_int(pv.param_value) == 0  # 4.0 as float bits is not int 4: PX4 is bytewise
    from stt_offboard.fake_px4.params import int_to_wire

    h.fake.receive(h.gcs.param_set_encode(1, 1, b"COM_OBL_RC_ACT", int_to_wire(4),
                                          MAV_PARAM_TYPE_INT32), h.t)
    h.run(0.02)
    assert wire_to_int(h.last("PARAM_VALUE").param_value) == 4
    assert h.fake.params.get_int("COM_OBL_RC_ACT") == 4
    start = h.t
    h.fake.receive(h.gcs.param_request_list_encode(1, 1), h.t)
    h.run(0.2)
    names = {m.param_id for _, m in h.of_type("PARAM_VALUE", start)}
    assert len(names) == len(h.fake.params) and {"MPC_XY_VEL_MAX", "MIS_TAKEOFF_ALT",
                                                  "COM_RC_IN_MODE", "COM_RCL_EXCEPT"} <= names


def test_timesync_reply(h):
    h.run(1.0)
    h.fake.receive(h.gcs.timesync_encode(0, 123456789), h.t)
    h.run(0.01)
    ts = h.last("TIMESYNC")
    assert ts.ts1 == 123456789 and ts.tc1 == pytest.approx(1.0e9, rel=0.02)


def test_set_mode_and_arm_edge_cases_follow_commander(h):
    h.boot_until_ready()
    assert [a.result for a in h.command(176, 1, 4, 9)] == [ACCEPTED, TEMP_REJECTED]  # PRECLAND
    assert [a.result for a in h.command(176, 1, 9, 0)] == [ACCEPTED, ACCEPTED]  # unknown main
    assert h.fake.user_mode == pm.AUTO_LOITER  # ... and nothing changed
    assert [a.result for a in h.command(176, 64 | 8, 0, 0)] == [ACCEPTED, ACCEPTED]  # base mode
    assert h.fake.user_mode == pm.POSCTL  # MANUAL_INPUT | GUIDED → Position
    assert h.arm() == TEMP_REJECTED  # Position needs manual control (no RC here)
    assert h.set_mode(pm.AUTO_LOITER) == [ACCEPTED, ACCEPTED]
    assert [a.result for a in h.command(400, 3)] == [UNSUPPORTED]
    assert [a.result for a in h.command(400, 0.9)] == [ACCEPTED]  # lroundf(0.9) = 1: arm
    assert h.fake.armed
    assert h.set_mode(pm.AUTO_MISSION) == [ACCEPTED, TEMP_REJECTED]  # no mission


def test_odometry_as_px4_streams_it(h):
    airborne_in_offboard(h)
    h.stream(50.0, 3135, 1, (0, 0, 0), (0, 0, 0), (1.0, 0.0, -0.25))
    h.run(1.0)
    odo, lpn = h.last("ODOMETRY"), h.last("LOCAL_POSITION_NED")
    assert (odo.frame_id, odo.child_frame_id, odo.estimator_type) == (1, 1, 8)
    assert odo.vx == pytest.approx(lpn.vx, abs=0.2) and odo.vx > 0.5  # NED, not body
    assert math.isnan(odo.pose_covariance[1]) and odo.pose_covariance[0] > 0
    assert sum(c * c for c in odo.q) == pytest.approx(1.0, abs=1e-5)
    assert h.last("ATTITUDE").pitch < -0.05  # nose down to accelerate north


def test_estimation_error_is_seeded_and_bounded(make_harness):
    cfg = FakePx4Config(est_pos_error_std_m=0.5, est_vel_error_std_mps=0.3, seed=4)
    runs = []
    for _ in range(2):
        h = make_harness(cfg)
        h.boot_until_ready()
        errs = []
        for _ in range(100):
            h.run(0.1)
            errs.append(h.fake.estimated_position_ned_m - h.fake.position_ned_m)
        runs.append(np.array(errs))
    np.testing.assert_array_equal(runs[0], runs[1])  # same seed, same error
    assert 0.1 < float(np.std(runs[0])) < 1.5
    assert h.last("LOCAL_POSITION_NED").x == pytest.approx(
        float(h.fake.estimated_position_ned_m[0]), abs=0.2)


def test_prearm_bit_follows_the_current_mode(h):
    h.boot_until_ready()
    h.run(0.3)
    assert h.last("SYS_STATUS").onboard_control_sensors_health & 0x10000000
    h.set_mode(pm.OFFBOARD)
    h.run(0.3)
    assert not h.last("SYS_STATUS").onboard_control_sensors_health & 0x10000000  # no signal
    h.stream(10.0, 3135)
    h.run(0.3)
    assert h.last("SYS_STATUS").onboard_control_sensors_health & 0x10000000
