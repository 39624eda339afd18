"""Datagram-path faults over real UDP, and the CLI's argument handling."""

from __future__ import annotations

import asyncio
import itertools

import pytest

from stt_offboard.cli import build_parser
from stt_offboard.fake_px4.autopilot import FakePx4Config
from stt_offboard.fake_px4.faults import parse_scenario
from stt_offboard.fake_px4.server import running_fake_px4
from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.transport import open_transport


def test_link_cut_and_latency_on_the_datagram_path():
    sc = parse_scenario({"faults": [
        {"kind": "link_cut", "at_s": 1.0, "duration_s": 1.0},
        {"kind": "latency", "at_s": 2.5, "ms": 150, "direction": "both"},
    ]}, "udp.yaml")

    async def scenario() -> tuple[float, float, float]:
        async with running_fake_px4(FakePx4Config(ekf_converge_s=0.1), sc) as server:
            loop = asyncio.get_running_loop()
            boot = server.fake.boot_s
            host, port = server.local_address
            tr = await open_transport(f"udpout:{host}:{port}")
            codec = MavlinkCodec(255, 190)
            arrivals: list[float] = []
            rtts: list[float] = []
            try:
                tr.send(codec.encode(codec.mav.heartbeat_encode(18, 8, 0, 0, 0, 3)))
                sent_at: dict[int, float] = {}
                n = 0
                async with asyncio.timeout(10.0):
                    while loop.time() - boot < 3.6 and not rtts:
                        try:
                            async with asyncio.timeout(0.05):
                                data = await tr.recv()
                        except TimeoutError:
                            data = b""
                        now = loop.time()
                        for m in codec.receive_datagram(data):
                            if not hasattr(m, "get_type"):
                                continue
                            if m.get_type() == "LOCAL_POSITION_NED":
                                arrivals.append(now - boot)
                            if m.get_type() == "TIMESYNC" and m.ts1 in sent_at:
                                rtts.append(now - sent_at.pop(m.ts1))
                        if now - boot > 2.8 and not sent_at and not rtts:
                            n += 1
                            sent_at[n] = now
                            tr.send(codec.encode(codec.mav.timesync_encode(0, n)))
            finally:
                tr.close()
            gaps = [b - a for a, b in itertools.pairwise(arrivals)]
            in_cut = [t for t in arrivals if 1.05 < t < 1.95]
            return max(gaps), float(len(in_cut)), rtts[0] if rtts else -1.0

    max_gap, n_in_cut, rtt = asyncio.run(scenario())
    assert n_in_cut == 0 and max_gap >= 0.9  # nothing crossed the cut link
    assert rtt >= 0.29  # 150 ms each way


def test_cli_registers_and_validates(tmp_path):
    parser = build_parser()
    args = parser.parse_args(["fake-px4", "--param", "COM_OBL_RC_ACT=5"])
    assert args.listen == "udpin:127.0.0.1:14580" and args.peer == "udpout:127.0.0.1:14540"
    with pytest.raises(SystemExit, match="COM_OBL_RC_ACT=9"):
        args.func(parser.parse_args(["fake-px4", "--param", "COM_OBL_RC_ACT=9"]))
    with pytest.raises(SystemExit, match="unknown PX4 parameter 'NOPE'"):
        args.func(parser.parse_args(["fake-px4", "--param", "NOPE=1"]))
    bad = tmp_path / "bad.yaml"
    bad.write_text("faults: [{at_s: 1, kind: packet_loss, percent: 150}]\n")
    with pytest.raises(SystemExit, match=r"bad\.yaml: faults\[0\]\.percent"):
        args.func(parser.parse_args(["fake-px4", "--scenario", str(bad)]))
