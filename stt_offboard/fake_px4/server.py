"""The asyncio shell around :class:`FakePx4`: one UDP socket, a stepping task, link faults.

Like PX4 SITL's onboard link, the fake binds one local UDP port (PX4: 14580) and sends to a
remote port (PX4: 14540, where MAVSDK/our companion listens). Replies go to the last sender, so
a client that sends first (``udpout``) needs no port agreed in advance; tests use that with an
OS-chosen port.

The clock is the event loop's (monotonic). Packet loss, added latency and link cuts from the
scenario are applied here, on the datagram path, with a seeded RNG; everything else about the
fault is in the pure state machine.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field

from stt_offboard.fake_px4.autopilot import FakePx4, FakePx4Config
from stt_offboard.fake_px4.faults import LinkEffects, Scenario
from stt_offboard.fake_px4.obstacle_link import ObstacleLinkConfig, ObstaclePublisher
from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.signing import SigningConfig
from stt_offboard.link.transport import UdpTransport, parse_address

log = logging.getLogger(__name__)

DEFAULT_STEP_HZ = 250.0


@dataclass(slots=True)
class ServerStats:
    rx_datagrams: int = 0
    rx_dropped_loss: int = 0
    rx_dropped_cut: int = 0
    tx_datagrams: int = 0
    tx_dropped_loss: int = 0
    tx_dropped_cut: int = 0
    late_steps: int = 0
    rx_duplicated: int = 0  # delivered twice (fault duplicate)
    tx_duplicated: int = 0
    rx_reordered: int = 0  # held back so later datagrams overtook it (fault reorder)
    tx_reordered: int = 0
    by_reason: dict[str, int] = field(default_factory=dict)


class FakePx4Server:
    """Runs a :class:`FakePx4` on a UDP socket until :meth:`close`."""

    def __init__(
        self,
        listen: str = "udpin:127.0.0.1:14580",
        peer: str | None = "udpout:127.0.0.1:14540",
        config: FakePx4Config | None = None,
        scenario: Scenario | None = None,
        step_hz: float = DEFAULT_STEP_HZ,
        signing: SigningConfig | None = None,
        obstacle_link: ObstacleLinkConfig | None = None,
    ) -> None:
        """``signing``: MAVLink 2 signing as PX4 with a key installed (SETUP_SIGNING):
        frames signed, incoming checked per ``require_signed``. ``obstacle_link``: publish
        the obstacles from a separate socket (:mod:`~stt_offboard.fake_px4.obstacle_link`)."""
        self._listen = parse_address(listen)
        if self._listen.scheme != "udpin":
            raise ValueError(f"--listen must be udpin:HOST:PORT, got {listen!r}")
        self._peer = None
        if peer is not None:
            pa = parse_address(peer)
            if pa.scheme != "udpout":
                raise ValueError(f"--peer must be udpout:HOST:PORT, got {peer!r}")
            self._peer = (pa.host, pa.port)
        self.config = config or FakePx4Config()
        self.scenario = scenario or Scenario()
        self.step_period_s = 1.0 / step_hz
        self.codec = MavlinkCodec(self.config.sysid, self.config.compid, signing=signing)
        self.obstacle_publisher = (None if obstacle_link is None
                                   else ObstaclePublisher(obstacle_link))
        seed = self.config.seed if self.scenario.seed is None else self.scenario.seed
        self._rng = random.Random(seed)
        self.stats = ServerStats()
        self.fake: FakePx4 | None = None
        self._transport: UdpTransport | None = None
        self._tasks: list[asyncio.Task[None]] = []

    @property
    def local_address(self) -> tuple[str, int]:
        if self._transport is None:
            raise RuntimeError("fake PX4 server is not started")
        return self._transport.local_address

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._transport = await UdpTransport(self._listen).open()
        if self._peer is not None:
            self._transport.peer = self._peer
        if self.obstacle_publisher is not None:
            await self.obstacle_publisher.start()
        self.fake = FakePx4(self.config, self.scenario, boot_s=loop.time(), mav=self.codec.mav)
        self._tasks = [
            loop.create_task(self._rx_loop(), name="fake-px4-rx"),
            loop.create_task(self._step_loop(), name="fake-px4-step"),
        ]
        log.info("fake PX4 listening on %s, peer %s", self.local_address, self._peer)

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        self._tasks = []
        if self._transport is not None:
            self._transport.close()
        if self.obstacle_publisher is not None:
            await self.obstacle_publisher.close()

    def _effects(self) -> LinkEffects:
        assert self.fake is not None
        return self.fake.faults.link_effects(self.fake.t_boot_s(asyncio.get_running_loop().time()))

    def _forward(self, data: bytes, fn: Callable[[bytes], None], latency_s: float,
                 dup_p: float, reorder_p: float, reorder_s: float, side: str) -> None:
        """Pass one datagram on after latency, maybe twice (duplicate), maybe held back by
        reorder_s so later ones overtake it (reorder). The RNG is drawn only for an active
        effect, so a run without these faults keeps its seeded sequence."""
        copies = 1
        if dup_p > 0.0 and self._rng.random() < dup_p:
            copies = 2
            setattr(self.stats, f"{side}_duplicated", getattr(self.stats, f"{side}_duplicated") + 1)
        if reorder_p > 0.0 and self._rng.random() < reorder_p:
            latency_s += reorder_s
            setattr(self.stats, f"{side}_reordered", getattr(self.stats, f"{side}_reordered") + 1)
        for _ in range(copies):
            if latency_s > 0.0:
                asyncio.get_running_loop().call_later(latency_s, fn, data)
            else:
                fn(data)

    def _deliver(self, data: bytes) -> None:
        assert self.fake is not None
        now = asyncio.get_running_loop().time()
        for m in self.codec.receive_datagram(data):
            self.fake.receive(m, now)

    async def _rx_loop(self) -> None:
        assert self._transport is not None
        while True:
            data = await self._transport.recv()
            self.stats.rx_datagrams += 1
            fx = self._effects()
            if fx.cut:
                self.stats.rx_dropped_cut += 1
                continue
            if fx.loss_in > 0.0 and self._rng.random() < fx.loss_in:
                self.stats.rx_dropped_loss += 1
                continue
            self._forward(data, self._deliver, fx.latency_in_s, fx.dup_in, fx.reorder_in,
                          fx.reorder_in_s, "rx")

    def _send(self, data: bytes) -> None:
        if self._transport is not None:
            self._transport.send(data)

    async def _step_loop(self) -> None:
        assert self.fake is not None
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while True:
            now = loop.time()
            out = self.fake.step(now)
            fx = self._effects()
            for msg in out:
                if self.obstacle_publisher is not None and self.obstacle_publisher.takes(msg):
                    self.obstacle_publisher.publish(msg)  # the separate obstacle link
                    continue
                data = self.codec.encode(msg)
                if fx.cut:
                    self.stats.tx_dropped_cut += 1
                    continue
                if fx.loss_out > 0.0 and self._rng.random() < fx.loss_out:
                    self.stats.tx_dropped_loss += 1
                    continue
                self.stats.tx_datagrams += 1
                self._forward(data, self._send, fx.latency_out_s, fx.dup_out, fx.reorder_out,
                              fx.reorder_out_s, "tx")
            next_t += self.step_period_s
            delay = next_t - loop.time()
            if delay < 0.0:
                self.stats.late_steps += 1
                next_t = loop.time()
                delay = 0.0
            await asyncio.sleep(delay)


@contextlib.asynccontextmanager
async def running_fake_px4(
    config: FakePx4Config | None = None,
    scenario: Scenario | None = None,
    peer: str | None = None,
    listen: str = "udpin:127.0.0.1:0",
    step_hz: float = DEFAULT_STEP_HZ,
) -> AsyncIterator[FakePx4Server]:
    """Start a fake PX4 on 127.0.0.1 (OS-chosen port by default) for the duration of a block.

    ``server.local_address`` is where to send; without ``peer`` the fake answers whoever sent
    last (connect MAVSDK with ``udpout://127.0.0.1:PORT``, a pymavlink/our link with
    ``udpout:127.0.0.1:PORT``).
    """
    server = FakePx4Server(listen=listen, peer=peer, config=config, scenario=scenario,
                           step_hz=step_hz)
    await server.start()
    try:
        yield server
    finally:
        await server.close()
