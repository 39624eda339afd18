"""COMMAND_ACK target filter (MAVLink 2 target_system / target_component): an ACK addressed to
another system, or to another component of our own system (a camera, a second companion,
a GCS on the same sysid), answers someone else's command and must not resolve ours; 0 is
a broadcast (PX4 fills 0 when it does not know the sender). Also: an ARM op is confirmed by
an armed HEARTBEAT only. Lock-step, through real bytes."""

from __future__ import annotations

import pytest
from link_fakes import Pair

from stt_offboard.link.events import CommandAckEvent, CommandResult, MavResult

ACCEPTED = 0
MAV_CMD_REQUEST_MESSAGE = 512


def _ack(pair: Pair, target_system: int, target_component: int) -> bytes:
    v = pair.vehicle
    return v.enc(v.mav.command_ack_encode(MAV_CMD_REQUEST_MESSAGE, ACCEPTED, 0, 0,
                                          target_system, target_component))


def _ours(pair: Pair) -> tuple[int, int]:
    cfg = pair.session.config
    return int(cfg.src_system), int(cfg.src_component)


@pytest.mark.parametrize("target", ["other_component", "other_system", "other_both",
                                    "other_system_broadcast_component"])
def test_ack_for_someone_else_does_not_resolve_our_command(pair: Pair, target: str) -> None:
    sysid, compid = _ours(pair)
    tsys, tcomp = {
        "other_component": (sysid, (compid + 1) % 256),
        "other_system": ((sysid + 1) % 256, compid),
        "other_both": ((sysid + 1) % 256, (compid + 1) % 256),
        "other_system_broadcast_component": ((sysid + 1) % 256, 0),
    }[target]
    op = pair.session.request_message(148, pair.now_s)
    pair.session.data_to_send()
    events = pair.feed(_ack(pair, tsys, tcomp))
    assert not [e for e in events if isinstance(e, (CommandResult, CommandAckEvent))], events
    # ours is still pending: the right ACK resolves it on the first attempt
    pair.now_s = 0.1
    events = pair.feed(_ack(pair, sysid, compid))
    (r,) = [e for e in events if isinstance(e, CommandResult)]
    assert r.op_id == op and r.ok and r.result is MavResult.ACCEPTED and r.attempts == 1
    assert r.t_s == 0.1


@pytest.mark.parametrize("target", ["ours", "broadcast", "our_system_any_component"])
def test_ack_for_us_or_broadcast_resolves(pair: Pair, target: str) -> None:
    sysid, compid = _ours(pair)
    tsys, tcomp = {"ours": (sysid, compid), "broadcast": (0, 0),
                   "our_system_any_component": (sysid, 0)}[target]
    op = pair.session.request_message(148, pair.now_s)
    pair.session.data_to_send()
    events = pair.feed(_ack(pair, tsys, tcomp))
    (r,) = [e for e in events if isinstance(e, CommandResult)]
    assert r.op_id == op and r.ok


def test_arm_is_confirmed_by_an_armed_heartbeat_only(pair: Pair) -> None:
    """The other half of command matching: after PX4's ACCEPTED the ARM op waits for a
    HEARTBEAT that shows the vehicle armed; a disarmed one does not confirm it."""
    op = pair.session.arm(pair.now_s)
    pair.session.data_to_send()
    v = pair.vehicle
    assert not [e for e in pair.feed(v.ack(400, ACCEPTED)) if isinstance(e, CommandResult)]
    pair.now_s = 0.1
    assert not [e for e in pair.feed(v.heartbeat(armed=False)) if isinstance(e, CommandResult)]
    pair.now_s = 0.2
    (r,) = [e for e in pair.feed(v.heartbeat(armed=True)) if isinstance(e, CommandResult)]
    assert r.op_id == op and r.ok and r.t_s == 0.2
