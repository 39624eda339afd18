"""A separate obstacle link for the fake PX4: a perception computer on its own socket.

The fake's obstacle stream (timing, slicing, STT_OBSTACLE encoding: ``FakePx4._telemetry``)
is not copied here: :class:`~stt_offboard.fake_px4.server.FakePx4Server` hands every
STT_OBSTACLE the fake emits to :meth:`ObstaclePublisher.publish`, which frames it with this
link's own ids and signing and sends it from this socket instead of the autopilot's. Like the
fake's autopilot socket it binds ``udpin`` and answers the last sender, so the app's obstacle
link connects ``udpout`` to it and its first HEARTBEAT tells us where to send. Link faults of
the scenario (cuts, loss) apply to the autopilot link only; obstacle faults
(``obstacle_stream_stop``) still apply, upstream in the fake.
"""

from __future__ import annotations

import asyncio
import contextlib
from dataclasses import dataclass
from typing import Any

from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.signing import SigningConfig
from stt_offboard.link.transport import UdpTransport, parse_address

__all__ = ["MAV_COMP_ID_OBSTACLE_AVOIDANCE", "ObstacleLinkConfig", "ObstaclePublisher"]

MAV_COMP_ID_OBSTACLE_AVOIDANCE = 196


@dataclass(frozen=True, slots=True)
class ObstacleLinkConfig:
    listen: str = "udpin:127.0.0.1:0"
    sysid: int = 1
    compid: int = MAV_COMP_ID_OBSTACLE_AVOIDANCE
    signing: SigningConfig | None = None


class ObstaclePublisher:
    """Sends the fake's obstacle messages on their own UDP socket (see the module docstring)."""

    def __init__(self, config: ObstacleLinkConfig) -> None:
        addr = parse_address(config.listen)
        if addr.scheme != "udpin":
            raise ValueError(f"obstacle link must listen on udpin:HOST:PORT, got "
                             f"{config.listen!r}")
        self.config = config
        self._addr = addr
        self.codec = MavlinkCodec(config.sysid, config.compid, signing=config.signing)
        self._transport: UdpTransport | None = None
        self._task: asyncio.Task[None] | None = None
        self.sent = 0
        self.rx_datagrams = 0

    @staticmethod
    def takes(msg: Any) -> bool:
        """Whether ``msg`` belongs on the obstacle link (STT_OBSTACLE)."""
        return bool(getattr(msg, "get_type", lambda: "")() == "STT_OBSTACLE")

    @property
    def local_address(self) -> tuple[str, int]:
        if self._transport is None:
            raise RuntimeError("obstacle publisher is not started")
        return self._transport.local_address

    async def start(self) -> None:
        self._transport = await UdpTransport(self._addr).open()
        self._task = asyncio.get_running_loop().create_task(self._rx_loop(),
                                                             name="fake-obstacle-rx")

    async def _rx_loop(self) -> None:
        """Drain what the app sends (its HEARTBEATs): the transport learns the peer from it."""
        assert self._transport is not None
        while True:
            await self._transport.recv()
            self.rx_datagrams += 1

    def publish(self, msg: Any) -> None:
        if self._transport is not None:
            self._transport.send(self.codec.encode(msg))
            self.sent += 1

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        if self._transport is not None:
            self._transport.close()
