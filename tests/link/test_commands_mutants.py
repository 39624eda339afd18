"""Tests that kill mutants tools/mutation.py found surviving in the link's COMMAND_ACK
matching (docs/testing.md): each pins one detail the other link tests left open."""

from __future__ import annotations

import math

import pytest
from link_fakes import Pair

from stt_offboard.link import commands as cmd
from stt_offboard.link.events import CommandAckEvent, CommandOutcome, Heartbeat, MavResult
from stt_offboard.link.px4_modes import OFFBOARD

ACCEPTED = 0
MAV_CMD_REQUEST_MESSAGE = 512


def test_each_ack_for_someone_else_counts_once_as_ignored(pair: Pair) -> None:
    """stats.rx_ignored (the run summary's ``not_from_target``) counts every COMMAND_ACK
    addressed to another component, one per frame, and our own ACK does not count."""
    cfg = pair.session.config
    other = (int(cfg.src_system), (int(cfg.src_component) + 1) % 256)
    pair.session.request_message(148, pair.now_s)
    pair.session.data_to_send()
    v = pair.vehicle
    before = pair.session.stats.rx_ignored
    for _ in range(2):
        pair.feed(v.enc(v.mav.command_ack_encode(MAV_CMD_REQUEST_MESSAGE, ACCEPTED, 0, 0, *other)))
    assert pair.session.stats.rx_ignored == before + 2
    pair.feed(v.enc(v.mav.command_ack_encode(MAV_CMD_REQUEST_MESSAGE, ACCEPTED, 0, 0,
                                             int(cfg.src_system), int(cfg.src_component))))
    assert pair.session.stats.rx_ignored == before + 2


# ------------------------------------------------------------------ the pure CommandManager

P7 = (0.0,) * 7
ARM, MODE, MSG = 400, 176, 512


def _ack(command: int, result: MavResult, t_s: float) -> CommandAckEvent:
    return CommandAckEvent(t_s, command, result, 0, 0)


def _hb(t_s: float, armed: bool) -> Heartbeat:
    return Heartbeat(t_s, armed, OFFBOARD, True, 4, 0, OFFBOARD.custom_mode, 2, 12)


def _mgr() -> cmd.CommandManager:
    return cmd.CommandManager(cmd.CommandConfig())


@pytest.mark.parametrize(("tries", "ok"), [(0, False), (1, True), (255, True), (256, False)])
def test_config_tries_range(tries: int, ok: bool) -> None:
    for field in ("tries", "param_tries"):
        if ok:
            assert getattr(cmd.CommandConfig(**{field: tries}), field) == tries
        else:
            with pytest.raises(ValueError, match=r"must be 1\.\.255"):
                cmd.CommandConfig(**{field: tries})


@pytest.mark.parametrize(("command", "ok"), [(-1, False), (0, True), (65535, True),
                                             (65536, False)])
def test_request_command_id_range(command: int, ok: bool) -> None:
    if ok:
        assert cmd.CommandRequest(command, P7).command == command
    else:
        with pytest.raises(ValueError, match=r"0\.\.65535"):
            cmd.CommandRequest(command, P7)


def test_infinite_param_is_named_one_based() -> None:
    with pytest.raises(ValueError, match="param1 is infinite"):
        cmd.CommandRequest(MSG, (math.inf, *P7[1:]))


def test_op_ids_count_from_one_or_come_from_the_shared_counter() -> None:
    m = _mgr()
    assert [m.submit(cmd.CommandRequest(c, P7), 0.0) for c in (1, 2)] == [1, 2]
    assert [s.op_id for s in m.take_sends()] == [1, 2]
    shared = cmd.CommandManager(op_ids=iter([7, 9]))
    assert shared.submit(cmd.CommandRequest(1, P7), 0.0) == 7


def test_result_details_and_stamps() -> None:
    m = _mgr()
    m.submit(cmd.CommandRequest(MSG, P7), 0.0)
    (r,) = m.on_ack(_ack(MSG, MavResult.ACCEPTED, 0.1), 0.1)
    assert (r.t_s, r.detail, r.outcome) == (0.1, "", CommandOutcome.ACCEPTED)
    m.submit(cmd.CommandRequest(MSG, P7, label="msg"), 0.2)
    (r,) = m.on_ack(_ack(MSG, MavResult.DENIED, 0.3), 0.3)
    assert (r.t_s, r.detail, r.outcome) == (0.3, "msg: vehicle answered DENIED",
                                            CommandOutcome.REJECTED)


def test_in_progress_times_out_as_in_progress() -> None:
    m = _mgr()
    m.submit(cmd.CommandRequest(MSG, P7), 0.0)
    m.take_sends()
    assert m.on_ack(_ack(MSG, MavResult.IN_PROGRESS, 0.1), 0.1) == []
    assert m.poll(0.1 + 1.5 - 1e-3) == ([], [])  # in_progress_timeout_s after the ACK
    _, (r,) = m.poll(0.1 + 1.5)
    assert r.detail == "IN_PROGRESS, no final ACK" and r.result is MavResult.IN_PROGRESS


def test_in_progress_after_accepted_keeps_the_confirm_deadline() -> None:
    m = _mgr()
    m.submit(cmd.arm_request(), 0.0)
    m.take_sends()
    assert m.on_ack(_ack(ARM, MavResult.ACCEPTED, 0.1), 0.1) == []
    assert m.on_ack(_ack(ARM, MavResult.IN_PROGRESS, 0.2), 0.2) == []
    assert m.poll(0.1 + 3.0 - 1e-3) == ([], [])  # confirm_timeout_s after the ACCEPTED
    _, (r,) = m.poll(0.1 + 3.0)
    assert r.detail.endswith("ACK ACCEPTED but HEARTBEAT never confirmed"), r


def test_one_heartbeat_confirms_every_op_it_satisfies() -> None:
    m = _mgr()
    m.submit(cmd.arm_request(), 0.0)
    m.submit(cmd.set_mode_request(OFFBOARD), 0.0)
    m.take_sends()
    for c in (ARM, MODE):
        m.on_ack(_ack(c, MavResult.ACCEPTED, 0.1), 0.1)
    done = m.on_heartbeat(_hb(0.5, armed=True), 0.5)
    assert sorted(r.command for r in done) == sorted([ARM, MODE])
    arm = next(r for r in done if r.command == ARM)
    assert arm.result is MavResult.ACCEPTED and arm.detail.endswith("HEARTBEAT shows armed")
    m.submit(cmd.disarm_request(), 1.0)
    m.poll(1.0)
    m.on_ack(_ack(ARM, MavResult.ACCEPTED, 1.1), 1.1)
    (d,) = m.on_heartbeat(_hb(1.2, armed=False), 1.2)
    assert d.detail.endswith("HEARTBEAT shows disarmed")


def test_retry_is_sent_exactly_at_the_ack_deadline() -> None:
    m = _mgr()
    m.submit(cmd.CommandRequest(MSG, P7), 0.0)
    (first,) = m.take_sends()
    assert first.confirmation == 0
    (retry,), _ = m.poll(0.5)  # timeout_s = 0.5: due at, not after
    assert retry.confirmation == 1


def test_after_a_timeout_the_next_op_waits_the_stale_ack_window() -> None:
    m = _mgr()
    m.submit(cmd.CommandRequest(MSG, P7), 0.0)
    for t in (0.5, 1.0):
        m.poll(t)
    _, (r,) = m.poll(1.5)
    assert r.outcome is CommandOutcome.TIMEOUT
    m.submit(cmd.CommandRequest(MSG, P7), 1.5)
    assert m.take_sends() == [] and m.poll(1.8 - 1e-3)[0] == []
    (s,), _ = m.poll(1.8)  # stale_ack_window_s = 0.3, due at the window's end
    assert s.confirmation == 0


def test_after_an_ack_to_a_retransmission_the_next_op_waits_a_round_trip() -> None:
    m = _mgr()
    m.submit(cmd.CommandRequest(MSG, P7), 0.0)
    m.take_sends()
    m.poll(0.5)  # the retry
    m.on_ack(_ack(MSG, MavResult.ACCEPTED, 0.6), 0.6)
    m.submit(cmd.CommandRequest(MSG, P7), 0.6)
    assert m.take_sends() == []
    # round trip ≤ 0.6 s (since the first copy) after the last copy (0.5), + 0.3 s window
    assert m.poll(1.4 - 1e-3)[0] == []
    (s,), _ = m.poll(1.4)
    assert s.confirmation == 0


def test_cancel_all_times_out_active_and_queued_ops_and_pending_counts_them() -> None:
    m = _mgr()
    a = m.submit(cmd.CommandRequest(MSG, P7, label="msg"), 0.0)
    b = m.submit(cmd.CommandRequest(MSG, P7), 0.0)  # same command id: queued behind a
    c = m.submit(cmd.arm_request(), 0.0)
    m.take_sends()
    m.on_ack(_ack(ARM, MavResult.ACCEPTED, 0.1), 0.1)  # c waits for its HEARTBEAT
    assert m.pending == 3
    done = m.cancel_all(0.2, "vehicle rebooted")
    assert m.pending == 0 and m.poll(10.0) == ([], [])
    by_id = {r.op_id: r for r in done}
    assert sorted(by_id) == sorted([a, b, c])
    assert all(r.outcome is CommandOutcome.TIMEOUT and r.t_s == 0.2 for r in done)
    assert by_id[a].detail == "msg: vehicle rebooted" and by_id[a].attempts == 1
    assert by_id[b].detail == "vehicle rebooted" and by_id[b].attempts == 0
    assert by_id[b].result is None and by_id[c].result is MavResult.ACCEPTED
