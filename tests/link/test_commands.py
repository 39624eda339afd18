"""Command and parameter protocols in lock-step time, through real bytes (Pair), plus the pure
managers' edge cases: ACK matching, retries with confirmation 0,1,2, timeout, IN_PROGRESS and
PX4's double-ACK DO_SET_MODE."""

from __future__ import annotations

import math

import pytest
from link_fakes import Pair

from stt_offboard.link import commands as cmd
from stt_offboard.link.events import CommandOutcome, CommandResult, MavResult, ParamResult
from stt_offboard.link.protocol import SessionConfig
from stt_offboard.link.px4_modes import AUTO_LAND, AUTO_LOITER, OFFBOARD

ACCEPTED, TEMP_REJ, DENIED, IN_PROGRESS = 0, 1, 2, 5


def _results(pair: Pair) -> list[CommandResult]:
    return [e for e in pair.take() if isinstance(e, CommandResult)]


def _command_longs(pair: Pair, data: bytes | None = None) -> list:
    raw = pair.session.data_to_send() if data is None else data
    return [m for m in pair.vehicle.read(raw) if m.get_type() == "COMMAND_LONG"]


def test_ack_matching_by_command_id(pair: Pair) -> None:
    op = pair.session.set_message_interval(32, 50.0, pair.now_s)
    (c,) = _command_longs(pair)
    assert (c.command, c.confirmation, c.param1, c.param2) == (511, 0, 32.0, 20000.0)
    assert (c.target_system, c.target_component) == (1, 1)
    pair.feed(pair.vehicle.ack(512, ACCEPTED))  # a different command's ACK: not ours
    assert _results(pair) == []
    pair.now_s = 0.1
    pair.feed(pair.vehicle.ack(511, ACCEPTED))
    (r,) = _results(pair)
    assert r.ok and r.op_id == op and r.result is MavResult.ACCEPTED and r.attempts == 1
    assert r.t_s == 0.1 and r.command == 511


def test_retries_with_confirmation_then_timeout(pair: Pair) -> None:
    pair.session.request_message(148, 0.0)
    sent = _command_longs(pair)
    for _ in range(100):  # 50 Hz for 2 s
        pair.now_s = round(pair.now_s + 0.02, 6)
        sent += _command_longs(pair, pair.session.tick(pair.now_s))
    assert [c.confirmation for c in sent] == [0, 1, 2]
    (r,) = _results(pair)
    assert r.outcome is CommandOutcome.TIMEOUT and r.result is None and r.attempts == 3
    assert r.t_s == pytest.approx(1.5)  # 3 tries x 0.5 s


def test_ack_after_a_retry_succeeds(pair: Pair) -> None:
    pair.session.request_message(148, 0.0)
    pair.session.data_to_send()
    pair.now_s = 0.5
    (c,) = _command_longs(pair, pair.session.tick(0.5))
    assert c.confirmation == 1
    pair.feed(pair.vehicle.ack(512, ACCEPTED))
    (r,) = _results(pair)
    assert r.ok and r.attempts == 2


def test_rejection_is_final(pair: Pair) -> None:
    pair.session.takeoff(0.0)
    (c,) = _command_longs(pair)
    assert c.command == 22 and math.isnan(c.param7)  # PX4 uses MIS_TAKEOFF_ALT
    pair.feed(pair.vehicle.ack(22, DENIED))
    (r,) = _results(pair)
    assert r.outcome is CommandOutcome.REJECTED and r.result is MavResult.DENIED
    pair.now_s = 2.0
    assert _command_longs(pair, pair.session.tick(2.0)) == []  # no retry after an answer


def test_in_progress_stops_retries_and_extends_wait(pair: Pair) -> None:
    cfg = SessionConfig().commands
    pair.session.request_message(148, 0.0)
    pair.session.data_to_send()
    pair.now_s = 0.4
    pair.feed(pair.vehicle.ack(512, IN_PROGRESS, progress=10))
    for t in (0.6, 1.0, 1.5):
        pair.now_s = t
        assert _command_longs(pair, pair.session.tick(t)) == []  # the vehicle has it
        assert _results(pair) == []
    pair.feed(pair.vehicle.ack(512, IN_PROGRESS, progress=50))  # refreshes the deadline
    pair.now_s = 1.5 + cfg.in_progress_timeout_s - 0.01
    pair.session.tick(pair.now_s)
    assert _results(pair) == []
    pair.feed(pair.vehicle.ack(512, ACCEPTED))
    (r,) = _results(pair)
    assert r.ok and r.attempts == 1


def test_in_progress_without_final_ack_times_out(pair: Pair) -> None:
    pair.session.request_message(148, 0.0)
    pair.session.data_to_send()
    pair.feed(pair.vehicle.ack(512, IN_PROGRESS))
    pair.now_s = SessionConfig().commands.in_progress_timeout_s + 0.02
    pair.session.tick(pair.now_s)
    (r,) = _results(pair)
    assert r.outcome is CommandOutcome.TIMEOUT and r.result is MavResult.IN_PROGRESS


# ---------------------------------------------------------------- DO_SET_MODE double ACK
def _set_offboard(pair: Pair) -> None:
    pair.session.set_mode(OFFBOARD, pair.now_s)
    (c,) = _command_longs(pair)
    assert (c.command, c.param1, c.param2, c.param3) == (176, 1.0, 6.0, 0.0)


def test_set_mode_accepted_then_temporarily_rejected_is_failure(pair: Pair) -> None:
    _set_offboard(pair)
    pair.feed(pair.vehicle.ack(176, ACCEPTED))  # the MAVLink receiver's ACK
    assert _results(pair) == []
    pair.now_s = 0.05
    pair.feed(pair.vehicle.ack(176, TEMP_REJ))  # Commander's real answer
    (r,) = _results(pair)
    assert r.outcome is CommandOutcome.REJECTED and r.result is MavResult.TEMPORARILY_REJECTED


def test_set_mode_accepted_then_heartbeat_shows_mode_is_success(pair: Pair) -> None:
    _set_offboard(pair)
    pair.feed(pair.vehicle.ack(176, ACCEPTED))
    pair.now_s = 0.3
    pair.feed(pair.vehicle.heartbeat(AUTO_LOITER))  # not yet
    assert _results(pair) == []
    pair.now_s = 0.8
    pair.feed(pair.vehicle.heartbeat(OFFBOARD))
    (r,) = _results(pair)
    assert r.ok and r.t_s == 0.8 and "HEARTBEAT shows OFFBOARD" in r.detail
    pair.feed(pair.vehicle.ack(176, ACCEPTED))  # a late second ACK changes nothing
    assert _results(pair) == []


def test_set_mode_accepted_without_heartbeat_change_times_out(pair: Pair) -> None:
    confirm_s = SessionConfig().commands.confirm_timeout_s
    _set_offboard(pair)
    pair.feed(pair.vehicle.ack(176, ACCEPTED))
    t = 0.0
    while t < confirm_s + 0.5:
        t = round(t + 0.02, 6)
        pair.now_s = t
        if abs(t - round(t)) < 1e-9:
            pair.feed(pair.vehicle.heartbeat(AUTO_LOITER))  # 1 Hz, mode unchanged
        assert _command_longs(pair, pair.session.tick(t)) == []  # ACKed: never resent
    (r,) = _results(pair)
    assert r.outcome is CommandOutcome.TIMEOUT and r.result is MavResult.ACCEPTED
    assert r.t_s == pytest.approx(confirm_s, abs=0.021)


def test_arm_confirmed_by_heartbeat_armed_bit(pair: Pair) -> None:
    pair.session.arm(0.0)
    (c,) = _command_longs(pair)
    assert (c.command, c.param1, c.param2) == (400, 1.0, 0.0)
    pair.feed(pair.vehicle.ack(400, ACCEPTED))
    assert _results(pair) == []
    pair.feed(pair.vehicle.heartbeat(OFFBOARD, armed=True))
    (r,) = _results(pair)
    assert r.ok


def test_forced_disarm_and_land_helpers(pair: Pair) -> None:
    pair.session.disarm(0.0, force=True)
    (c,) = _command_longs(pair)
    assert (c.command, c.param1, c.param2) == (400, 0.0, 21196.0)
    pair.session.land(0.0)
    (c,) = _command_longs(pair)
    assert c.command == 21
    pair.feed(pair.vehicle.ack(21, ACCEPTED), pair.vehicle.heartbeat(AUTO_LAND, armed=False))
    results = _results(pair)
    assert {r.command for r in results} == {21, 400} and all(r.ok for r in results)


def test_same_command_id_is_queued_not_interleaved(pair: Pair) -> None:
    first = pair.session.set_message_interval(32, 10.0, 0.0)
    second = pair.session.set_message_interval(31, 0.0, 0.0)
    (c,) = _command_longs(pair)  # only the first is on the wire
    assert c.param1 == 32.0
    pair.feed(pair.vehicle.ack(511, ACCEPTED))
    (c2,) = _command_longs(pair)  # the ACK started the next one
    assert (c2.param1, c2.param2, c2.confirmation) == (31.0, -1.0, 0)
    pair.feed(pair.vehicle.ack(511, DENIED))
    r1, r2 = _results(pair)
    assert (r1.op_id, r1.ok) == (first, True)
    assert (r2.op_id, r2.result) == (second, MavResult.DENIED)


def test_ack_addressed_to_someone_else_is_ignored(pair: Pair) -> None:
    pair.session.request_message(148, 0.0)
    v = pair.vehicle
    pair.feed(v.enc(v.mav.command_ack_encode(512, 0, 0, 0, 255, 190)))  # QGC's ACK
    assert _results(pair) == []
    pair.feed(v.enc(v.mav.command_ack_encode(512, 0, 0, 0, 1, 191)))  # ours
    assert _results(pair)[0].ok


def test_command_config_validation() -> None:
    with pytest.raises(ValueError, match="timeout_s"):
        cmd.CommandConfig(timeout_s=0.0)
    with pytest.raises(ValueError, match="tries"):
        cmd.CommandConfig(tries=0)
    with pytest.raises(ValueError, match="rate_hz"):
        cmd.set_message_interval_request(32, float("nan"))


def test_custom_timing() -> None:
    p = Pair(SessionConfig(commands=cmd.CommandConfig(timeout_s=0.2, tries=5))).discovered()
    p.session.request_message(148, 0.0)
    sent = _command_longs(p)
    for k in range(1, 60):
        p.now_s = k / 50
        sent += _command_longs(p, p.session.tick(p.now_s))
    assert [c.confirmation for c in sent] == [0, 1, 2, 3, 4]
    (r,) = _results(p)
    assert r.outcome is CommandOutcome.TIMEOUT and r.t_s == pytest.approx(1.0)


# ---------------------------------------------------------------- parameters
def _params(pair: Pair, raw: bytes | None = None) -> list:
    data = pair.session.data_to_send() if raw is None else raw
    return [
        m for m in pair.vehicle.read(data) if m.get_type() in ("PARAM_REQUEST_READ", "PARAM_SET")
    ]


def _presults(pair: Pair) -> list[ParamResult]:
    return [e for e in pair.take() if isinstance(e, ParamResult)]


def test_param_read_with_retry(pair: Pair) -> None:
    pair.session.param_read("COM_OF_LOSS_T", 0.0)
    (rq,) = _params(pair)
    assert (rq.param_id, rq.param_index) == ("COM_OF_LOSS_T", -1)
    pair.now_s = 0.5
    assert len(_params(pair, pair.session.tick(0.5))) == 1  # retry
    v = pair.vehicle
    pair.feed(v.enc(v.mav.param_value_encode(b"OTHER", 3.0, 9, 10, 1)))
    assert _presults(pair) == []
    pair.feed(v.enc(v.mav.param_value_encode(b"COM_OF_LOSS_T", 1.0, 9, 10, 2)))
    (r,) = _presults(pair)
    assert r.ok and r.value == 1.0 and r.attempts == 2


def test_param_read_timeout(pair: Pair) -> None:
    pair.session.param_read("NO_SUCH", 0.0)
    for k in range(1, 80):
        pair.now_s = k / 50
        pair.session.tick(pair.now_s)
    (r,) = _presults(pair)
    assert r.outcome is CommandOutcome.TIMEOUT and r.attempts == 3 and r.value is None


def test_param_set_int32_bytewise_and_echo(pair: Pair) -> None:
    pair.session.param_set("COM_OBL_RC_ACT", 5, 0.0, cmd.MAV_PARAM_TYPE_INT32)
    (ps,) = _params(pair)
    assert ps.param_type == 6
    assert cmd.decode_param_value(ps.param_value, 6) == 5.0  # int32 bits in the float field
    v = pair.vehicle
    pair.feed(v.enc(v.mav.param_value_encode(b"COM_OBL_RC_ACT", ps.param_value, 6, 900, 3)))
    (r,) = _presults(pair)
    assert r.ok and r.value == 5.0


def test_param_set_refused_when_echo_differs(pair: Pair) -> None:
    pair.session.param_set("MPC_XY_VEL_MAX", 50.0, 0.0)
    pair.session.data_to_send()
    v = pair.vehicle
    pair.feed(v.enc(v.mav.param_value_encode(b"MPC_XY_VEL_MAX", 20.0, 9, 900, 3)))
    (r,) = _presults(pair)
    assert r.outcome is CommandOutcome.REJECTED and r.value == 20.0


@pytest.mark.parametrize(("value", "ptype"), [(0, 6), (-1, 6), (2**31 - 1, 6), (255, 1), (1.25, 9)])
def test_param_encoding_roundtrip(value: float, ptype: int) -> None:
    assert cmd.decode_param_value(cmd.encode_param_value(value, ptype), ptype) == value


def test_param_validation() -> None:
    with pytest.raises(ValueError, match=r"1\.\.16 characters"):
        cmd.ParamManager().read("A_VERY_LONG_PARAMETER", 0.0)
    with pytest.raises(ValueError, match="integral"):
        cmd.encode_param_value(1.5, cmd.MAV_PARAM_TYPE_INT32)
    with pytest.raises(ValueError, match="out of range"):
        cmd.encode_param_value(2**31, cmd.MAV_PARAM_TYPE_INT32)
    with pytest.raises(ValueError, match="finite"):
        cmd.encode_param_value(float("inf"), cmd.MAV_PARAM_TYPE_REAL32)


def test_stale_second_ack_cannot_fail_the_next_set_mode(pair: Pair) -> None:
    window_s = SessionConfig().commands.stale_ack_window_s
    _set_offboard(pair)
    pair.feed(pair.vehicle.ack(176, ACCEPTED), pair.vehicle.heartbeat(OFFBOARD))
    (r,) = _results(pair)
    assert r.ok  # confirmed before Commander's ACK arrived
    pair.session.set_mode(AUTO_LAND, pair.now_s)
    assert _command_longs(pair) == []  # held back: a late ACK for 176 may still come
    pair.now_s = 0.05
    pair.feed(pair.vehicle.ack(176, TEMP_REJ))  # the first request's late second ACK
    assert _command_longs(pair, pair.session.tick(pair.now_s)) == [] and _results(pair) == []
    pair.now_s = window_s
    (c,) = _command_longs(pair, pair.session.tick(pair.now_s))
    assert (c.param2, c.param3) == (4.0, 6.0)  # AUTO.LAND now on the wire
    pair.feed(pair.vehicle.ack(176, ACCEPTED), pair.vehicle.heartbeat(AUTO_LAND))
    (r2,) = _results(pair)
    assert r2.ok and "AUTO.LAND" in r2.detail
