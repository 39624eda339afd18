"""MAVSDK (an independent MAVLink implementation) flies the fake PX4 over real UDP.

If MAVSDK needs something the fake does not provide, the fake is wrong, not this test.
"""

from __future__ import annotations

import asyncio

import mavsdk.asyncio  # noqa: F401  (declared test dependency: missing must fail, not skip)
import pytest

from stt_offboard.fake_px4.autopilot import FakePx4Config
from stt_offboard.fake_px4.server import running_fake_px4

pytestmark = pytest.mark.slow


async def _first(gen, pred, timeout_s: float):
    async with asyncio.timeout(timeout_s):
        async for value in gen:
            if pred(value):
                return value
    raise AssertionError("unreachable")


def test_mavsdk_arms_flies_acceleration_offboard_and_lands():
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import AccelerationNed, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    async def scenario() -> None:
        cfg = FakePx4Config(ekf_converge_s=1.0, params={"COM_DISARM_LAND": 1.0})
        async with running_fake_px4(cfg) as server:
            host, port = server.local_address
            config = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
            async with Mavsdk(config) as sdk:
                await sdk.add_any_connection(f"udpout://{host}:{port}")
                system = await sdk.first_autopilot(timeout_s=10.0)
                assert system is not None, "MAVSDK did not take the fake for an autopilot"
                telemetry = TelemetryAsync(system)
                action = ActionAsync(system)
                offboard = OffboardAsync(system)
                await _first(telemetry.subscribe_health(),
                             lambda hl: hl.is_armable and hl.is_local_position_ok, 15.0)
                async with asyncio.timeout(5.0):
                    await action.arm()
                await _first(telemetry.subscribe_armed(), bool, 5.0)
                pvs = telemetry.subscribe_position_velocity_ned
                start = await _first(pvs(), lambda _: True, 5.0)
                await offboard.set_acceleration_ned(AccelerationNed(0.0, 0.0, -1.5))
                async with asyncio.timeout(5.0):
                    await offboard.start()
                climbed = await _first(
                    telemetry.subscribe_position_velocity_ned(),
                    lambda pv: pv.position.down_m < start.position.down_m - 1.5, 10.0)
                await offboard.set_acceleration_ned(AccelerationNed(1.0, 0.0, -0.25))
                moved = await _first(
                    telemetry.subscribe_position_velocity_ned(),
                    lambda pv: pv.position.north_m > climbed.position.north_m + 1.0, 10.0)
                assert moved.velocity.north_m_s > 0.5
                async with asyncio.timeout(5.0):
                    await action.land()
                await _first(telemetry.subscribe_armed(), lambda armed: not armed, 30.0)
                assert server.fake is not None and server.fake.vehicle.on_ground

    asyncio.run(scenario())
