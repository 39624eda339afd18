"""Tests that kill the mutants tools/mutation.py left surviving in ``CommandManager``
(docs/testing.md): the stale-ACK window after each of poll's three timeouts, ops of other
commands that must not stop the HEARTBEAT / deadline scan, and the retransmission round trip
measured from a first send that is not at t = 0. Pure, exact times."""

from __future__ import annotations

import pytest

from stt_offboard.link import commands as cmd
from stt_offboard.link.events import CommandAckEvent, CommandOutcome, Heartbeat, MavResult
from stt_offboard.link.px4_modes import OFFBOARD

P7 = (0.0,) * 7
ARM, MSG = 400, 512
WINDOW_S = cmd.CommandConfig().stale_ack_window_s  # 0.3


def _ack(command: int, result: MavResult, t_s: float) -> CommandAckEvent:
    return CommandAckEvent(t_s, command, result, 0, 0)


def _hb(t_s: float, armed: bool) -> Heartbeat:
    return Heartbeat(t_s, armed, OFFBOARD, True, 4, 0, OFFBOARD.custom_mode, 2, 12)


@pytest.mark.parametrize(("request_", "answer", "timeout_s", "detail"), [
    (cmd.CommandRequest(MSG, P7), None, 0.5, "no COMMAND_ACK after 1 tries"),
    (cmd.CommandRequest(MSG, P7), MavResult.IN_PROGRESS, 1.5, "IN_PROGRESS, no final ACK"),
    (cmd.arm_request(), MavResult.ACCEPTED, 3.0, "ACK ACCEPTED but HEARTBEAT never confirmed"),
], ids=["no_ack", "in_progress", "no_confirm"])
def test_an_op_queued_behind_a_timed_out_one_waits_the_stale_ack_window(
        request_: cmd.CommandRequest, answer: MavResult | None, timeout_s: float,
        detail: str) -> None:
    """After a timeout a late ACK for the same command id may still come: the op queued
    behind it starts only when stale_ack_window_s has passed (each of poll's three timeout
    paths), not at once. One try, so the retransmission rule (``attempts > 1``) is not in
    play."""
    m = cmd.CommandManager(cmd.CommandConfig(tries=1))
    first = m.submit(request_, 0.0)
    m.take_sends()
    t_answer = 0.1
    if answer is not None:
        assert m.on_ack(_ack(request_.command, answer, t_answer), t_answer) == []
    second = m.submit(request_, 0.2)  # same command id: queued
    assert m.take_sends() == []
    t_out = (0.0 if answer is None else t_answer) + timeout_s
    sends, (r,) = m.poll(t_out)
    assert (r.op_id, r.outcome, r.t_s) == (first, CommandOutcome.TIMEOUT, t_out)
    assert r.detail.endswith(detail)
    assert sends == []  # not started in the same poll
    assert m.poll(t_out + WINDOW_S - 1e-3) == ([], [])
    (s,), _ = m.poll(t_out + WINDOW_S)
    assert (s.op_id, s.confirmation) == (second, 0)


def test_a_heartbeat_confirms_an_op_listed_after_one_without_confirmation() -> None:
    """on_heartbeat looks at every active op: one that needs no HEARTBEAT (MSG) does not end
    the scan before the ARM that does."""
    m = cmd.CommandManager()
    m.submit(cmd.CommandRequest(MSG, P7), 0.0)  # first in the table, confirm None
    arm = m.submit(cmd.arm_request(), 0.0)
    m.take_sends()
    assert m.on_ack(_ack(ARM, MavResult.ACCEPTED, 0.1), 0.1) == []
    (r,) = m.on_heartbeat(_hb(0.2, armed=True), 0.2)
    assert (r.op_id, r.outcome) == (arm, CommandOutcome.ACCEPTED)
    assert m.pending == 1  # MSG still waits for its ACK


def test_poll_handles_a_due_op_listed_after_one_not_yet_due() -> None:
    """poll looks at every active op: one whose deadline is later does not hide the retry
    that is due."""
    m = cmd.CommandManager()
    m.submit(cmd.arm_request(), 0.0)
    assert m.on_ack(_ack(ARM, MavResult.IN_PROGRESS, 0.1), 0.1) == []  # due at 1.6
    msg = m.submit(cmd.CommandRequest(MSG, P7), 0.25)  # ACK deadline 0.75
    m.take_sends()
    (s,), done = m.poll(0.75)
    assert (s.op_id, s.confirmation, done) == (msg, 1, [])


def test_the_round_trip_after_a_retransmission_counts_from_the_first_send() -> None:
    """ACK after a retry: the next op of that id waits one round trip (≤ now − first send)
    after the last copy, plus the window. First send at 10 s, so the round trip is 0.625 s,
    not 10 s longer."""
    m = cmd.CommandManager()
    m.submit(cmd.CommandRequest(MSG, P7), 10.0)
    m.take_sends()
    (retry,), _ = m.poll(10.5)
    assert retry.confirmation == 1
    second = m.submit(cmd.CommandRequest(MSG, P7), 10.5)
    (r,) = m.on_ack(_ack(MSG, MavResult.ACCEPTED, 10.625), 10.625)
    assert (r.outcome, r.attempts) == (CommandOutcome.ACCEPTED, 2)
    due = 10.5 + (10.625 - 10.0) + WINDOW_S  # last send + round trip + window = 11.425
    assert m.poll(due - 1e-3) == ([], [])
    (s,), _ = m.poll(due)
    assert (s.op_id, s.confirmation) == (second, 0)


INTERVAL = 511  # MAV_CMD_SET_MESSAGE_INTERVAL: a third command id


@pytest.mark.parametrize("order", [(0, 1, 2), (1, 2, 0), (2, 0, 1)])
def test_every_timeout_due_in_one_poll_is_reported(order: tuple[int, int, int]) -> None:
    """Three ops time out in the same poll, one on each path (no ACK, IN_PROGRESS, no
    HEARTBEAT confirmation): poll returns all three, whichever is listed first."""
    m = cmd.CommandManager(cmd.CommandConfig(tries=1, timeout_s=3.5))
    reqs = [cmd.CommandRequest(MSG, P7), cmd.CommandRequest(INTERVAL, P7), cmd.arm_request()]
    ids = {i: m.submit(reqs[i], 0.0) for i in order}  # the table keeps this order
    m.take_sends()
    assert m.on_ack(_ack(ARM, MavResult.ACCEPTED, 0.5), 0.5) == []  # due 0.5 + 3.0
    assert m.on_ack(_ack(INTERVAL, MavResult.IN_PROGRESS, 2.0), 2.0) == []  # due 2.0 + 1.5
    assert m.poll(3.5 - 1e-3) == ([], [])  # MSG: no ACK, due 0.0 + 3.5
    _, done = m.poll(3.5)
    assert [r.op_id for r in done] == [ids[i] for i in order]
    assert all(r.outcome is CommandOutcome.TIMEOUT for r in done)
    details = {r.command: r.detail for r in done}
    assert details[MSG] == "no COMMAND_ACK after 1 tries"
    assert details[INTERVAL] == "IN_PROGRESS, no final ACK"
    assert details[ARM].endswith("ACK ACCEPTED but HEARTBEAT never confirmed")
