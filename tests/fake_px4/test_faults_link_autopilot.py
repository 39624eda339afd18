"""The fake's duplicate / reorder datagram faults (server, over real UDP on 127.0.0.1, virtual
clock) and its reboot / takeoff_stall / command_refused autopilot faults (lock-step)."""

from __future__ import annotations

import asyncio
import itertools
from typing import Any

import pytest
from test_autopilot import ACCEPTED, DENIED, airborne_in_offboard

from stt_offboard.fake_px4.autopilot import FakePx4Config
from stt_offboard.fake_px4.faults import FaultSchedule, ScenarioError, parse_fault, parse_scenario
from stt_offboard.fake_px4.server import running_fake_px4
from stt_offboard.link import px4_modes as pm
from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.transport import UdpTransport, parse_address
from stt_offboard.runtime.clock import run

MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LAND, MAV_CMD_NAV_RTL = 22, 21, 20


def scenario(*faults: dict[str, Any], **extra: Any) -> Any:
    return parse_scenario({"faults": list(faults), **extra}, "test.yaml")


# ====================================================================== schedule / parsing
def test_link_effects_of_duplicate_reorder_and_reboot() -> None:
    s = FaultSchedule([
        parse_fault("t", "f0", {"kind": "duplicate", "at_s": 1, "duration_s": 1, "percent": 30,
                                "direction": "out"}),
        parse_fault("t", "f1", {"kind": "reorder", "at_s": 1, "duration_s": 1, "percent": 20,
                                "ms": 40}),
        parse_fault("t", "f2", {"kind": "reboot", "at_s": 5, "down_s": 2}),
    ])
    e = s.link_effects(1.5)
    assert (e.dup_in, e.dup_out) == (0.0, pytest.approx(0.3))
    assert (e.reorder_in, e.reorder_out) == (pytest.approx(0.2), pytest.approx(0.2))
    assert (e.reorder_in_s, e.reorder_out_s) == (pytest.approx(0.04), pytest.approx(0.04))
    assert s.link_effects(2.0) == s.link_effects(0.0)  # window [1, 2) over
    assert not s.link_effects(4.99).cut and s.link_effects(5.0).cut and s.link_effects(6.99).cut
    assert not s.link_effects(7.0).cut  # silent for down_s, then back
    assert parse_fault("t", "f", {"kind": "reboot", "at_s": 1}).args["down_s"] == 3.0


@pytest.mark.parametrize("raw, needle", [
    ({"kind": "duplicate", "at_s": 1}, "faults[0].percent: required"),
    ({"kind": "duplicate", "at_s": 1, "percent": 101}, "faults[0].percent: must be in [0, 100]"),
    ({"kind": "reorder", "at_s": 1, "percent": 10, "ms": -5}, "faults[0].ms: must be ≥ 0"),
    ({"kind": "reorder", "at_s": 1, "percent": 10, "direction": "up"}, "faults[0].direction"),
    ({"kind": "reboot", "at_s": 1, "down_s": 0}, "faults[0].down_s: must be > 0, got 0"),
    ({"kind": "command_refused", "at_s": 1}, "faults[0].command: required"),
    ({"kind": "command_refused", "at_s": 1, "command": "jump"},
     "faults[0].command: expected one of ('arm', 'takeoff', 'offboard', 'hold', 'land', "
     "'rtl'), got 'jump'"),
])
def test_new_fault_validation_names_key_and_value(raw: dict[str, Any], needle: str) -> None:
    with pytest.raises(ScenarioError) as e:
        scenario(raw)
    assert str(e.value).startswith("test.yaml: ") and needle in str(e.value), str(e.value)


# ====================================================================== datagram faults
def _flow(fault: dict[str, Any], n: int = 200) -> dict[str, Any]:
    """The fake streams to a listening client for 2 s (fault from boot), and the client sends
    ``n`` numbered datagrams to the fake; returns what each side saw, in arrival order."""
    out: dict[str, Any] = {}

    async def main() -> None:
        client = await UdpTransport(parse_address("udpin:127.0.0.1:0")).open()
        host, port = client.local_address
        codec = MavlinkCodec(255, 190)
        seqs: list[int] = []

        async def rx() -> None:
            while True:
                data = await client.recv()
                seqs.extend(m.get_seq() for m in codec.receive_datagram(data)
                            if hasattr(m, "get_seq"))

        async with running_fake_px4(FakePx4Config(seed=3), scenario(fault),
                                    peer=f"udpout:{host}:{port}") as server:
            assert server.fake is not None
            got: list[float] = []
            recv = server.fake.receive

            def receive(msg: Any, now_s: float) -> None:
                if getattr(msg, "get_type", lambda: "")() == "NAMED_VALUE_FLOAT":
                    got.append(float(msg.value))
                recv(msg, now_s)

            server.fake.receive = receive  # type: ignore[method-assign]
            task = asyncio.get_running_loop().create_task(rx())
            client.peer = server.local_address
            for i in range(n):
                client.send(codec.encode(codec.mav.named_value_float_encode(i, b"i", float(i))))
                await asyncio.sleep(0.005)
            await asyncio.sleep(1.0)
            task.cancel()
            out.update(got=got, seqs=seqs, stats=server.stats)
        client.close()

    run(main(), "fast")
    return out


def _inversions(xs: list[Any]) -> int:
    return sum(1 for a, b in itertools.pairwise(xs) if b < a)


def test_duplicate_delivers_datagrams_twice_both_ways() -> None:
    f = _flow({"kind": "duplicate", "at_s": 0, "percent": 50})
    got, st = f["got"], f["stats"]
    assert sorted(set(got)) == [float(i) for i in range(200)]  # nothing lost
    assert len(got) == 200 + st.rx_duplicated and 60 < st.rx_duplicated < 140
    assert _inversions(got) == 0  # doubled, not reordered
    seqs = f["seqs"]
    assert st.tx_duplicated > 0 and len(seqs) - len(set(seqs)) >= st.tx_duplicated - 5


def test_reorder_lets_later_datagrams_overtake_both_ways() -> None:
    f = _flow({"kind": "reorder", "at_s": 0, "percent": 20, "ms": 30})
    got, st = f["got"], f["stats"]
    assert sorted(got) == [float(i) for i in range(200)]  # every one, once
    assert 15 < st.rx_reordered < 70
    assert _inversions(got) >= st.rx_reordered // 2  # a held-back one arrives after later ones
    assert st.tx_reordered > 0 and _inversions(f["seqs"]) > 0


def test_no_datagram_fault_keeps_order_and_count() -> None:
    f = _flow({"kind": "latency", "at_s": 0, "ms": 30})
    assert f["got"] == [float(i) for i in range(200)]
    st = f["stats"]
    assert (st.rx_duplicated, st.tx_duplicated, st.rx_reordered, st.tx_reordered) == (0, 0, 0, 0)


# ====================================================================== autopilot faults
def test_reboot_in_the_air_comes_back_freshly_booted_on_the_ground(make_harness: Any) -> None:
    h = make_harness(FakePx4Config(), scenario({"kind": "reboot", "at_s": 9, "down_s": 2}))
    airborne_in_offboard(h)
    assert h.t < 9.0 and h.fake.armed
    h.run(9.05 - h.t)
    x, y = h.fake.position_ned_m[:2]
    assert not h.fake.armed and h.fake.position_ned_m[2] == pytest.approx(0.0)
    h.stream(None)
    h.run(11.0 - h.t)
    assert h.fake.counters["reboots"] == 0  # still booting
    h.run(0.1)
    assert h.fake.counters["reboots"] == 1
    assert h.fake.t_wire_s() == pytest.approx(0.1, abs=0.03) and h.fake.t_boot_s() > 11.0
    start = h.t
    h.run(1.0)
    hb = [m for t, m in h.of_type("HEARTBEAT", start - 0.1)]  # 1 Hz, the first one at boot
    assert hb and not hb[-1].base_mode & 128  # disarmed
    assert pm.Px4Mode.from_custom_mode(hb[-1].custom_mode) == pm.AUTO_LOITER
    assert h.last("SYSTEM_TIME").time_boot_ms < 1200  # the clock restarted near 0
    assert h.last("EXTENDED_SYS_STATE").landed_state == 1  # on the ground
    assert h.of_type("LOCAL_POSITION_NED", start) == []  # EKF converging again
    h.run(h.fake.cfg.ekf_converge_s - 0.8)
    lp = h.last("LOCAL_POSITION_NED")
    assert lp is not None and lp.time_boot_ms < (h.fake.cfg.ekf_converge_s + 0.4) * 1e3
    assert h.last("ODOMETRY").reset_counter == 0
    assert (lp.x, lp.y, lp.z) == pytest.approx((x, y, 0.0), abs=1e-3)  # where it fell
    assert h.fake.user_mode == pm.AUTO_LOITER and h.fake._last_setpoint_s is None


def test_takeoff_stall_hangs_below_0_3_m(make_harness: Any) -> None:
    h = make_harness(FakePx4Config(), scenario({"kind": "takeoff_stall", "at_s": 0}))
    h.boot_until_ready()
    assert h.arm() == ACCEPTED
    acks = h.command(MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), float("nan"), float("nan"),
                     float("nan"))
    assert [a.result for a in acks] == [ACCEPTED]
    top = 0.0
    for _ in range(100):  # 10 s: the nominal takeoff takes ~5 s
        h.run(0.1)
        top = max(top, -h.fake.position_ned_m[2])
    assert 0.1 < top < 0.35 and h.fake.nav_mode == pm.AUTO_TAKEOFF


def test_command_refused_denies_that_command_only(make_harness: Any) -> None:
    h = make_harness(FakePx4Config(), scenario(
        {"kind": "command_refused", "at_s": 0, "command": "hold"},
        {"kind": "command_refused", "at_s": 0, "command": "land"}))
    airborne_in_offboard(h)
    assert h.set_mode(pm.AUTO_LOITER) == [ACCEPTED, DENIED]  # receiver ACK, then Commander
    assert [a.result for a in h.command(MAV_CMD_NAV_LAND)] == [DENIED]
    assert h.set_mode(pm.AUTO_LAND) == [ACCEPTED, DENIED]
    assert h.fake.nav_mode == pm.OFFBOARD and h.fake.counters["cmd_refused"] == 3
    assert [a.result for a in h.command(MAV_CMD_NAV_RTL)] == [ACCEPTED]  # not refused
    h.run(0.1)
    assert h.fake.nav_mode == pm.AUTO_RTL
