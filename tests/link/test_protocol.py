"""MavlinkSession: every event type decoded from bytes a vehicle codec produced, discovery,
filtering, link liveness, our heartbeat, TIMESYNC answers and obstacle conversion."""

from __future__ import annotations

import math

import pytest
from link_fakes import FakeVehicle, Pair

from stt_offboard.link import events as ev
from stt_offboard.link.obstacles import OBSTACLE_DISTANCE_3D_ID_BASE, OBSTACLE_DISTANCE_ID_BASE
from stt_offboard.link.protocol import LocalProtocolError, MavlinkSession, SessionConfig
from stt_offboard.link.px4_modes import OFFBOARD, POSCTL

NAN21 = [float("nan")] + [0.0] * 20


def _only(events: list, kind: type) -> list:
    return [e for e in events if isinstance(e, kind)]


def test_discovery_from_first_autopilot_heartbeat() -> None:
    p = Pair()
    v = p.vehicle
    gcs = FakeVehicle(255, 190)
    # A GCS and an onboard computer are not vehicles; MAV_AUTOPILOT_INVALID is not an autopilot.
    evs = p.feed(
        gcs.heartbeat(vehicle_type=6, autopilot=8),
        gcs.heartbeat(vehicle_type=18),
        gcs.heartbeat(autopilot=8),
    )
    assert evs == [] and not p.session.vehicle_known
    assert p.session.stats.rx_ignored == 3
    evs = p.feed(v.heartbeat(POSCTL, armed=True))
    (disc,) = _only(evs, ev.VehicleDiscovered)
    assert (disc.system_id, disc.component_id, disc.autopilot, disc.vehicle_type) == (1, 1, 12, 2)
    (hb,) = _only(evs, ev.Heartbeat)
    assert hb.armed and hb.mode == POSCTL and hb.custom_mode_enabled
    assert p.session.state.armed and p.session.state.mode == POSCTL


def test_pinned_target_ignores_other_autopilots() -> None:
    p = Pair(SessionConfig(target_system=2, target_component=1))
    assert p.feed(p.vehicle.heartbeat()) == []  # sysid 1 is not the pinned vehicle
    other = FakeVehicle(2, 1)
    assert _only(p.feed(other.heartbeat()), ev.VehicleDiscovered)


def test_messages_from_other_sources_and_echoes_are_ignored(pair: Pair) -> None:
    stranger = FakeVehicle(1, 100)  # e.g. a camera on the same vehicle
    assert pair.feed(stranger.enc(stranger.mav.attitude_encode(1, 0.1, 0.2, 0.3, 0, 0, 0))) == []
    me = FakeVehicle(1, 191)  # our own ids: an echo on a broadcast link
    assert pair.feed(me.heartbeat()) == []
    assert pair.session.stats.rx_echo == 1 and pair.session.stats.rx_ignored == 1


def test_telemetry_events_decode(pair: Pair) -> None:
    v = pair.vehicle
    m = v.mav
    pair.now_s = 5.0
    evs = pair.feed(
        v.enc(m.local_position_ned_encode(4321, 1.0, -2.0, -3.0, 0.5, -0.25, 0.125)),
        v.enc(m.attitude_encode(4322, 0.01, -0.02, 1.5, 0.1, 0.2, 0.3)),
        v.enc(m.extended_sys_state_encode(0, 2)),
        v.enc(m.sys_status_encode(1, 2, 3, 250, 15800, 1234, 76, 0, 0, 0, 0, 0, 0)),
        v.enc(m.estimator_status_encode(9, 1 | 2 | 8 | 1024, 0.1, 0.2, 0.3, 0, 0, 0, 0.4, 0.5)),
        v.enc(m.statustext_encode(4, b"Preflight Fail: baro", 7, 1)),
        v.enc(m.param_value_encode(b"COM_OF_LOSS_T", 1.0, 9, 900, 42)),
    )
    lp, att, ess, sys, est, txt, pv = evs
    assert isinstance(lp, ev.LocalPosition)
    assert lp.t_s == 5.0 and lp.time_boot_ms == 4321
    assert lp.pos_ned_m == (1.0, -2.0, -3.0) and lp.vel_ned_mps == (0.5, -0.25, 0.125)
    assert isinstance(att, ev.Attitude) and att.yaw_rad == pytest.approx(1.5)
    assert isinstance(ess, ev.ExtendedSysState) and ess.landed_state is ev.LandedState.IN_AIR
    assert isinstance(sys, ev.SysStatus)
    assert sys.voltage_v == pytest.approx(15.8) and sys.current_a == pytest.approx(12.34)
    assert sys.remaining_pct == 76 and sys.load_pct == pytest.approx(25.0)
    assert isinstance(est, ev.EstimatorStatus)
    assert est.flags == ev.EstimatorFlags.ATTITUDE | ev.EstimatorFlags.VELOCITY_HORIZ | (
        ev.EstimatorFlags.POS_HORIZ_REL | ev.EstimatorFlags.GPS_GLITCH
    )
    assert isinstance(txt, ev.StatusText)
    assert (txt.severity, txt.text, txt.text_id, txt.chunk_seq) == (4, "Preflight Fail: baro", 7, 1)
    assert isinstance(pv, ev.ParamValue) and (pv.name, pv.value, pv.index) == (
        "COM_OF_LOSS_T",
        1.0,
        42,
    )
    s = pair.session.state
    assert s.pos_ned_m == (1.0, -2.0, -3.0) and s.position_t_s == 5.0
    assert s.yaw_rad == pytest.approx(1.5) and s.landed_state is ev.LandedState.IN_AIR
    assert s.battery_voltage_v == pytest.approx(15.8)
    assert ev.EstimatorFlags.GPS_GLITCH in s.estimator_flags


def test_sys_status_unknown_values_are_none(pair: Pair) -> None:
    v = pair.vehicle
    (sys,) = pair.feed(v.enc(v.mav.sys_status_encode(0, 0, 0, 0, 0xFFFF, -1, -1, 0, 0, 0, 0, 0, 0)))
    assert (sys.voltage_v, sys.current_a, sys.remaining_pct) == (None, None, None)


def test_odometry_and_ekf_reset_including_uint8_wrap(pair: Pair) -> None:
    v = pair.vehicle

    def odom(counter: int) -> bytes:
        return v.enc(
            v.mav.odometry_encode(
                10,
                1,
                12,
                1,
                2,
                -3,
                [1, 0, 0, 0],
                0.5,
                0,
                0,
                0,
                0,
                0.1,
                NAN21,
                NAN21,
                counter,
                1,
                100,
            )
        )

    evs = pair.feed(odom(254))
    (o,) = evs
    assert isinstance(o, ev.Odometry)
    assert o.pos_m == (1.0, 2.0, -3.0) and o.child_frame_id == 12 and o.reset_counter == 254
    assert [type(e) for e in pair.feed(odom(254))] == [ev.Odometry]  # unchanged: no reset
    evs = pair.feed(odom(255))
    assert [type(e) for e in evs] == [ev.Odometry, ev.EkfReset]
    evs = pair.feed(odom(0))  # wrap 255 -> 0 is a reset, not a jump backwards
    (reset,) = _only(evs, ev.EkfReset)
    assert (reset.previous_counter, reset.reset_counter, reset.resets) == (255, 0, 1)
    evs = pair.feed(odom(3))
    assert _only(evs, ev.EkfReset)[0].resets == 3
    assert pair.session.state.ekf_reset_count == 5
    assert not _only(pair.feed(odom(3)), ev.EkfReset)


def test_command_before_discovery_is_our_error() -> None:
    s = MavlinkSession()
    with pytest.raises(LocalProtocolError, match="no vehicle discovered"):
        s.arm(0.0)
    with pytest.raises(LocalProtocolError, match="now_s must be finite"):
        s.tick(float("nan"))
    with pytest.raises(LocalProtocolError, match="now_s must be finite"):
        s.receive_data(b"", float("inf"))


def test_our_heartbeat_at_1hz_as_onboard_controller() -> None:
    p = Pair()
    sent = []
    for k in range(251):  # 50 Hz, t = 0 .. 5.0 s
        p.now_s = k / 50
        sent += p.sent("HEARTBEAT", p.vehicle.read(p.session.tick(p.now_s)))
    assert len(sent) == 6  # t = 0, 1, 2, 3, 4, 5
    hb = sent[0]
    assert (hb.type, hb.autopilot, hb.base_mode, hb.custom_mode) == (18, 8, 0, 0)
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (1, 191)


def test_link_lost_and_regained(pair: Pair) -> None:
    v = pair.vehicle
    assert pair.session.link_up
    pair.tick(3.0)
    assert not _only(list(pair.session.events()), ev.LinkLost)  # exactly the timeout: still up
    pair.tick(0.02)
    (lost,) = _only(list(pair.session.events()), ev.LinkLost)
    assert lost.t_s == pytest.approx(3.02) and lost.last_heartbeat_t_s == 0.0
    assert not pair.session.state.link_up
    pair.tick(1.0)
    assert not _only(list(pair.session.events()), ev.LinkLost)  # reported once
    (regained,) = _only(pair.feed(v.heartbeat()), ev.LinkRegained)
    assert regained.outage_s == pytest.approx(4.02)
    assert pair.session.state.link_up


def test_timesync_request_answered_immediately(pair: Pair) -> None:
    v = pair.vehicle
    pair.now_s = 2.5
    (ts,) = pair.feed(v.enc(v.mav.timesync_encode(0, 123456789)))
    assert ts.tc1_ns == 0 and ts.ts1_ns == 123456789
    (reply,) = v.read(pair.session.data_to_send())
    assert reply.get_type() == "TIMESYNC"
    assert (reply.tc1, reply.ts1) == (2_500_000_000, 123456789)
    pair.feed(v.enc(v.mav.timesync_encode(99, 5)))  # a reply to someone: not answered
    assert pair.session.data_to_send() == b""


# ---------------------------------------------------------------- obstacles
def _pose(pair: Pair, pos: tuple[float, float, float], yaw: float) -> None:
    v = pair.vehicle
    pair.feed(
        v.enc(v.mav.local_position_ned_encode(1, *pos, 0, 0, 0)),
        v.enc(v.mav.attitude_encode(1, 0, 0, yaw, 0, 0, 0)),
    )


def test_stt_obstacle_add_and_remove(pair: Pair) -> None:
    perception = FakeVehicle(1, 195)  # another component on the companion
    m = perception.mav
    (rep,) = pair.feed(
        perception.enc(
            m.stt_obstacle_encode(77, 1.0, 2.0, -1.5, 0.5, -0.5, 0.0, 0.4, 0.05, 0.1, 9, 1, 0)
        )
    )
    assert isinstance(rep, ev.ObstacleReport) and rep.source == "STT_OBSTACLE"
    (b,) = rep.balls
    assert b.obstacle_id == 9 and b.centre_ned_m == (1.0, 2.0, -1.5)
    assert b.velocity_ned_mps == (0.5, -0.5, 0.0)
    assert b.radius_m == pytest.approx(0.4) and b.radius_rate_mps == pytest.approx(0.05)
    assert b.position_std_m == pytest.approx(0.1) and rep.sender_time_us == 77
    (rm,) = pair.feed(perception.enc(m.stt_obstacle_encode(78, 0, 0, 0, 0, 0, 0, 0, 0, 0, 9, 1, 2)))
    assert rm.balls == () and rm.removed_ids == (9,)
    # Not LOCAL_NED: rejected and counted, nothing reported.
    assert (
        pair.feed(perception.enc(m.stt_obstacle_encode(79, 1, 2, 3, 0, 0, 0, 0.4, 0, 0, 9, 12, 0)))
        == []
    )
    assert pair.session.stats.obstacles_rejected == 1
    # Non-finite state: rejected.
    assert (
        pair.feed(
            perception.enc(m.stt_obstacle_encode(80, math.nan, 2, 3, 0, 0, 0, 0.4, 0, 0, 9, 1, 0))
        )
        == []
    )
    assert pair.session.stats.obstacles_rejected == 2
    # Finite but absurd (float32 can hold 3e38): rejected before it reaches the tube.
    assert (
        pair.feed(
            perception.enc(m.stt_obstacle_encode(81, 3e38, 0, 0, 0, 0, 0, 0.4, 0, 0, 9, 1, 0))
        )
        == []
    )
    assert "beyond" in pair.session.stats.last_obstacle_reject


def test_obstacle_sources_allowlist() -> None:
    p = Pair(SessionConfig(obstacle_sources=frozenset({(1, 195)}))).discovered()
    ok, other = FakeVehicle(1, 195), FakeVehicle(7, 1)
    msg = (0, 1.0, 2.0, -1.5, 0, 0, 0, 0.4, 0, 0, 9, 1, 0)
    assert p.feed(other.enc(other.mav.stt_obstacle_encode(*msg))) == []
    assert len(p.feed(ok.enc(ok.mav.stt_obstacle_encode(*msg)))) == 1


def test_obstacle_distance_3d_frames(pair: Pair) -> None:
    v = pair.vehicle
    # No pose yet: a body-frame obstacle cannot be placed.
    assert (
        pair.feed(v.enc(v.mav.obstacle_distance_3d_encode(1, 0, 12, 5, 2.0, 0.0, 0.0, 0.1, 20)))
        == []
    )
    _pose(pair, (10.0, 20.0, -2.0), math.pi / 2)  # facing east
    (rep,) = pair.feed(
        v.enc(v.mav.obstacle_distance_3d_encode(1, 0, 12, 5, 2.0, 0.0, 0.5, 0.1, 20))
    )
    (b,) = rep.balls
    assert b.obstacle_id == OBSTACLE_DISTANCE_3D_ID_BASE + 5
    assert b.centre_ned_m == pytest.approx((10.0, 22.0, -1.5))  # 2 m ahead = 2 m east
    assert b.radius_m == pytest.approx(0.5) and b.velocity_ned_mps == (0.0, 0.0, 0.0)
    (rep,) = pair.feed(
        v.enc(v.mav.obstacle_distance_3d_encode(1, 0, 1, 6, 3.0, 4.0, -1.0, 0.1, 20))
    )
    assert rep.balls[0].centre_ned_m == pytest.approx((3.0, 4.0, -1.0))  # LOCAL_NED: absolute
    (rep,) = pair.feed(v.enc(v.mav.obstacle_distance_3d_encode(1, 0, 7, 6, 1.0, 0.0, 0.0, 0.1, 20)))
    assert rep.balls[0].centre_ned_m == pytest.approx((11.0, 20.0, -2.0))  # LOCAL_OFFSET_NED
    radius = SessionConfig().obstacles.distance_3d_radius_m
    assert rep.balls[0].radius_m == radius


def test_obstacle_distance_sectors(pair: Pair) -> None:
    v = pair.vehicle
    _pose(pair, (1.0, 1.0, -3.0), math.pi / 2)
    d = [65535] * 72
    d[0] = 200  # 2 m at bin 0
    d[18] = 500  # 5 m at bin 18 (18 x 5 deg = 90 deg)
    d[30] = 2001  # max_distance + 1: free
    d[40] = 10  # below min_distance: invalid
    # Earth frame (MAV_FRAME_GLOBAL default): bin 0 is north, clockwise.
    (rep,) = pair.feed(v.enc(v.mav.obstacle_distance_encode(5, 0, d, 5, 20, 2000, 0.0, 0.0, 0)))
    assert rep.source == "OBSTACLE_DISTANCE"
    b0, b18 = rep.balls
    assert (
        b0.obstacle_id == OBSTACLE_DISTANCE_ID_BASE
        and b18.obstacle_id == OBSTACLE_DISTANCE_ID_BASE + 18
    )
    assert b0.centre_ned_m == pytest.approx((3.0, 1.0, -3.0))
    assert b18.centre_ned_m == pytest.approx((1.0, 6.0, -3.0), abs=1e-9)
    assert b18.radius_m == pytest.approx(max(0.2, 5.0 * math.sin(math.radians(2.5))))
    # Body frame FRD, facing east, increment_f and angle_offset: bin 0 at -90 deg = north.
    (rep,) = pair.feed(v.enc(v.mav.obstacle_distance_encode(5, 0, d, 0, 20, 2000, 5.0, -90.0, 12)))
    assert rep.balls[0].centre_ned_m == pytest.approx((3.0, 1.0, -3.0), abs=1e-6)  # float32 yaw
    # Zero increment: rejected.
    assert pair.feed(v.enc(v.mav.obstacle_distance_encode(5, 0, d, 0, 20, 2000, 0.0, 0.0, 0))) == []
    assert pair.session.stats.obstacles_rejected == 1


def test_event_queue_is_bounded() -> None:
    p = Pair(SessionConfig(max_queued_events=5)).discovered()
    v = p.vehicle
    for i in range(20):
        p.session.receive_data(
            v.enc(v.mav.attitude_encode(i, 0, 0, 0, 0, 0, 0)), 0.0, datagram=True
        )
    evs = list(p.session.events())
    assert len(evs) == 5 and evs[-1].time_boot_ms == 19
    assert p.session.stats.events_dropped == 15


def test_bad_data_event_carries_time(pair: Pair) -> None:
    pair.now_s = 7.0
    (bad,) = pair.feed(b"\x01\x02\x03")
    assert isinstance(bad, ev.BadData) and bad.t_s == 7.0 and bad.kind is ev.BadDataKind.BAD_PREFIX


def test_offboard_heartbeat_mode(pair: Pair) -> None:
    (hb,) = pair.feed(pair.vehicle.heartbeat(OFFBOARD, armed=True))
    assert hb.mode == OFFBOARD and hb.armed


def test_command_ack_event_decodes(pair: Pair) -> None:
    v = pair.vehicle
    pair.now_s = 1.25
    (ack,) = pair.feed(v.enc(v.mav.command_ack_encode(176, 5, 42, 7, 1, 191)))
    assert isinstance(ack, ev.CommandAckEvent)
    assert (ack.t_s, ack.command, ack.result, ack.progress, ack.result_param2) == (
        1.25,
        176,
        ev.MavResult.IN_PROGRESS,
        42,
        7,
    )
    (odd,) = pair.feed(v.enc(v.mav.command_ack_encode(400, 200)))
    assert odd.result == 200  # outside MAV_RESULT: kept as int, not dropped


def test_odometry_body_velocity_rotated_to_ned(pair: Pair) -> None:
    v = pair.vehicle
    c = math.cos(math.pi / 4)
    yaw90 = [c, 0.0, 0.0, c]  # facing east
    (o,) = pair.feed(
        v.enc(
            v.mav.odometry_encode(
                1, 1, 12, 0, 0, 0, yaw90, 1.0, 0.0, 0.5, 0, 0, 0, NAN21, NAN21, 0, 1, 100
            )
        )
    )
    assert o.vel_mps == (1.0, 0.0, 0.5)
    assert o.vel_ned_mps == pytest.approx((0.0, 1.0, 0.5), abs=1e-6)  # forward = east
    (o,) = pair.feed(
        v.enc(
            v.mav.odometry_encode(
                2, 1, 1, 0, 0, 0, yaw90, 1.0, 2.0, 0.5, 0, 0, 0, NAN21, NAN21, 0, 1, 100
            )
        )
    )
    assert o.vel_ned_mps == (1.0, 2.0, 0.5)  # already LOCAL_NED
    (o,) = pair.feed(
        v.enc(
            v.mav.odometry_encode(
                3, 1, 12, 0, 0, 0, [0, 0, 0, 0], 1.0, 0, 0, 0, 0, 0, NAN21, NAN21, 0, 1, 100
            )
        )
    )
    assert o.vel_ned_mps is None  # no usable attitude


def test_statustext_and_named_value_float_frames_decode() -> None:
    from stt_offboard.link.codec import MavlinkCodec
    from stt_offboard.link.protocol import LocalProtocolError, MavlinkSession

    s = MavlinkSession()
    rx = MavlinkCodec(1, 1)
    msgs = [m for m in rx.receive(s.statustext(4, "STT: failsafe link_loss -> land" + "x" * 40))
            if not hasattr(m, "kind")]
    assert msgs[0].get_type() == "STATUSTEXT" and msgs[0].severity == 4
    assert len(msgs[0].text) == 50
    nv = next(m for m in rx.receive(s.named_value_float("stt_rho", 0.42, 12.5))
              if not hasattr(m, "kind"))
    assert nv.get_type() == "NAMED_VALUE_FLOAT" and nv.name == "stt_rho"
    assert abs(nv.value - 0.42) < 1e-6 and nv.time_boot_ms == 12500
    with pytest.raises(LocalProtocolError):
        s.statustext(9, "x")
    with pytest.raises(LocalProtocolError):
        s.named_value_float("much_too_long_name", 1.0, 0.0)


def test_obstacle_ids_are_per_source_and_the_alias_cap_rejects(
        pair: Pair, monkeypatch: pytest.MonkeyPatch) -> None:
    """Two perception sources both using id 5 keep separate balls: the first keeps 5, the other
    gets OBSTACLE_ALIAS_BASE + n, stable across reports; past OBSTACLE_ALIAS_MAX aliases a new
    one is rejected and counted, with the reason."""
    import stt_offboard.link.protocol as proto

    monkeypatch.setattr(proto, "OBSTACLE_ALIAS_MAX", 2)
    srcs = [FakeVehicle(1, 195 + k) for k in range(4)]

    def report(src: FakeVehicle, oid: int) -> list[ev.Event]:
        return pair.feed(src.enc(src.mav.stt_obstacle_encode(
            1, 1.0, 2.0, -1.5, 0.0, 0.0, 0.0, 0.4, 0.0, 0.0, oid, 1, 0)))

    def ids(events: list[ev.Event]) -> list[int]:
        return [b.obstacle_id for e in events if isinstance(e, ev.ObstacleReport)
                for b in e.balls]

    base = proto.OBSTACLE_ALIAS_BASE
    assert ids(report(srcs[0], 5)) == [5]
    assert ids(report(srcs[1], 5)) == [base]
    assert ids(report(srcs[1], 6)) == [6]  # id 6 is nobody else's: kept
    assert ids(report(srcs[1], 5)) == [base]  # the alias is stable
    assert ids(report(srcs[2], 5)) == [base + 1]
    assert pair.session.stats.obstacle_ids_remapped == 2
    assert report(srcs[3], 5) == []  # a third alias: over the cap
    assert pair.session.stats.obstacles_rejected == 1
    assert "reuse obstacle ids" in pair.session.stats.last_obstacle_reject
    assert ids(report(srcs[0], 5)) == [5]  # the owner is unaffected
