"""The fake over real UDP on 127.0.0.1 with the project's link codec and transport."""

from __future__ import annotations

import asyncio

import pytest

from stt_offboard.fake_px4.autopilot import FakePx4Config
from stt_offboard.fake_px4.params import int_to_wire
from stt_offboard.fake_px4.server import running_fake_px4
from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.px4_modes import OFFBOARD, Px4Mode
from stt_offboard.link.transport import open_transport


class Client:
    def __init__(self, transport) -> None:
        self.tr = transport
        self.codec = MavlinkCodec(255, 190)
        self.mav = self.codec.mav

    def send(self, msg) -> None:
        self.tr.send(self.codec.encode(msg))

    async def wait(self, pred, timeout_s: float = 3.0):
        async with asyncio.timeout(timeout_s):
            while True:
                for m in self.codec.receive_datagram(await self.tr.recv()):
                    if hasattr(m, "get_type") and pred(m):
                        return m

    def setpoint(self, afz: float, afx: float = 0.0) -> None:
        self.send(self.mav.set_position_target_local_ned_encode(
            0, 1, 1, 1, 3135, 0, 0, 0, 0, 0, 0, afx, 0, afz, 0, 0))


@pytest.mark.slow
def test_discovery_arm_offboard_accel_flight_loss_and_params():
    async def scenario() -> None:
        cfg = FakePx4Config.idealised(ekf_converge_s=0.5, params={"COM_OBL_RC_ACT": 5})
        async with running_fake_px4(cfg) as server:
            host, port = server.local_address
            c = Client(await open_transport(f"udpout:{host}:{port}"))
            try:
                c.send(c.mav.heartbeat_encode(18, 8, 0, 0, 0, 3))
                hb = await c.wait(lambda m: m.get_type() == "HEARTBEAT")
                assert (hb.get_srcSystem(), hb.get_srcComponent(), hb.autopilot) == (1, 1, 12)
                await c.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED")  # EKF ready
                c.send(c.mav.param_request_read_encode(1, 1, b"COM_OBL_RC_ACT", -1))
                pv = await c.wait(lambda m: m.get_type() == "PARAM_VALUE")
                assert pv.param_value == int_to_wire(5)

                async def stream(afz: float, afx: float, seconds: float) -> None:
                    for _ in range(int(seconds * 20)):
                        c.setpoint(afz, afx)
                        await asyncio.sleep(0.05)

                await stream(-1.5, 0.0, 0.3)
                p1 = 1.0, float(OFFBOARD.main), 0.0
                c.send(c.mav.command_long_encode(1, 1, 176, 0, *p1, 0, 0, 0, 0))
                c.send(c.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
                ack = await c.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 400)
                assert ack.result == 0
                await stream(-1.5, 0.5, 2.0)
                lpn = await c.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -0.5)
                assert lpn.x > 0.2 and lpn.vx > 0 and lpn.vz < 0  # climbed and went north
                # stop streaming: COM_OF_LOSS_T later PX4 leaves OFFBOARD for Hold (param 5)
                hb = await c.wait(lambda m: m.get_type() == "HEARTBEAT" and
                                  Px4Mode.from_custom_mode(m.custom_mode) != OFFBOARD, 4.0)
                assert Px4Mode.from_custom_mode(hb.custom_mode).name == "AUTO.LOITER"
            finally:
                c.tr.close()

    asyncio.run(scenario())
