"""The fast (virtual-time) event loop: skips idle time, keeps ordering, deterministic over UDP."""

from __future__ import annotations

import asyncio
import itertools
import os
import select
import signal
import socket
import time

import pytest

from stt_offboard.fake_px4.autopilot import FakePx4Config
from stt_offboard.fake_px4.server import running_fake_px4
from stt_offboard.link.events import Heartbeat
from stt_offboard.link.protocol import MavlinkSession
from stt_offboard.link.transport import open_transport
from stt_offboard.runtime.clock import (
    VIRTUAL_START_S,
    ClockStats,
    VirtualTimeEventLoop,
    clock_stats,
    new_event_loop,
    run,
)


def test_loopback_sendto_is_visible_to_a_zero_timeout_poll() -> None:
    """The assumption fast mode rests on: a loopback datagram is readable when sendto returns."""
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        a.bind(("127.0.0.1", 0))
        b.bind(("127.0.0.1", 0))
        b.setblocking(False)
        for i in range(1000):
            a.sendto(i.to_bytes(4, "little"), b.getsockname())
            readable, _, _ = select.select([b], [], [], 0.0)
            assert readable == [b], f"datagram {i} not readable right after sendto"
            assert b.recv(16) == i.to_bytes(4, "little")
    finally:
        a.close()
        b.close()


def test_sleep_10_s_advances_virtual_time_by_10_s() -> None:
    async def main() -> tuple[float, float]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await asyncio.sleep(10.0)
        return t0, loop.time()

    w0 = time.monotonic()
    t0, t1 = run(main(), "fast")
    wall = time.monotonic() - w0
    assert t0 == VIRTUAL_START_S
    assert t1 - t0 == pytest.approx(10.0, abs=1e-9)
    assert wall < 5.0  # sanity only: the claim is about virtual time


def test_realtime_loop_is_wall_clock() -> None:
    async def main() -> tuple[float, ClockStats | None]:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        await asyncio.sleep(0.05)
        return loop.time() - t0, clock_stats(loop)

    dt, stats = run(main(), "realtime")
    assert dt >= 0.05
    assert stats is not None and stats.speed == "realtime"
    assert stats.loop_s == pytest.approx(stats.wall_s, abs=0.02)


def test_stats_ratio_reports_virtual_per_wall_second() -> None:
    async def main() -> ClockStats | None:
        await asyncio.sleep(100.0)
        return clock_stats(asyncio.get_running_loop())

    stats = run(main(), "fast")
    assert stats is not None and stats.speed == "fast"
    assert VirtualTimeEventLoop.speed_name == "fast"
    assert stats.loop_s == pytest.approx(100.0)
    assert stats.ratio > 10.0
    assert "fast" in str(stats)


def test_call_later_order_is_preserved() -> None:
    async def main() -> list[tuple[str, float]]:
        loop = asyncio.get_running_loop()
        fired: list[tuple[str, float]] = []
        done = loop.create_future()
        delays = {"c": 3.0, "a": 1.0, "b": 2.0, "a2": 1.0, "z": 0.0}
        for name, d in delays.items():
            loop.call_later(d, lambda n=name: fired.append((n, loop.time() - VIRTUAL_START_S)))
        loop.call_later(3.5, done.set_result, None)
        await done
        return fired

    fired = run(main(), "fast")
    assert [n for n, _ in fired] == ["z", "a", "a2", "b", "c"]
    assert [t for _, t in fired] == pytest.approx([0.0, 1.0, 1.0, 2.0, 3.0], abs=1e-9)


def test_taskgroup_cancellation_works() -> None:
    async def main() -> tuple[float, list[str]]:
        loop = asyncio.get_running_loop()
        log: list[str] = []

        async def forever(name: str) -> None:
            try:
                while True:  # noqa: ASYNC110 (a periodic task, as the runtime's)
                    await asyncio.sleep(0.02)
            except asyncio.CancelledError:
                log.append(f"{name} cancelled at {loop.time() - VIRTUAL_START_S:.3f}")
                raise

        async def fail_after(s: float) -> None:
            await asyncio.sleep(s)
            raise RuntimeError("boom")

        with pytest.raises(ExceptionGroup) as info:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(forever("a"))
                tg.create_task(forever("b"))
                tg.create_task(fail_after(5.0))
        assert info.group_contains(RuntimeError)
        return loop.time() - VIRTUAL_START_S, sorted(log)

    t, log = run(main(), "fast")
    assert t == pytest.approx(5.0, abs=1e-6)
    assert log == ["a cancelled at 5.000", "b cancelled at 5.000"]


def test_timeout_fires_in_virtual_time() -> None:
    async def main() -> float:
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        with pytest.raises(TimeoutError):
            async with asyncio.timeout(2.5):
                await loop.create_future()  # never done
        return loop.time() - t0

    assert run(main(), "fast") == pytest.approx(2.5, abs=1e-9)


def test_signal_handler_works_on_fast_loop() -> None:
    async def main() -> float:
        loop = asyncio.get_running_loop()
        got = loop.create_future()
        loop.add_signal_handler(signal.SIGUSR1, got.set_result, "usr1")
        try:
            t0 = loop.time()
            loop.call_later(1.0, os.kill, os.getpid(), signal.SIGUSR1)
            async with asyncio.timeout(30.0):
                assert await got == "usr1"
            return loop.time() - t0
        finally:
            loop.remove_signal_handler(signal.SIGUSR1)

    assert run(main(), "fast") == pytest.approx(1.0, abs=1e-6)


def test_signal_handler_wakes_an_idle_fast_loop() -> None:
    """Nothing scheduled at all: the loop waits in wall time and the signal still gets in."""

    async def main() -> str:
        loop = asyncio.get_running_loop()
        got: asyncio.Future[str] = loop.create_future()
        loop.add_signal_handler(signal.SIGUSR2, got.set_result, "usr2")
        try:
            # raised from a thread so that the loop has no timer and sits in its idle wait
            loop.run_in_executor(None, lambda: (time.sleep(0.1), os.kill(os.getpid(),
                                                                          signal.SIGUSR2)))
            return await got
        finally:
            loop.remove_signal_handler(signal.SIGUSR2)

    assert run(main(), "fast") == "usr2"


def test_executor_job_takes_no_virtual_time() -> None:
    """Timers keep running but the clock does not race ahead while a thread works."""

    async def main() -> tuple[float, int]:
        loop = asyncio.get_running_loop()
        ticks = 0

        async def ticker() -> None:
            nonlocal ticks
            while True:
                await asyncio.sleep(0.004)
                ticks += 1

        task = asyncio.create_task(ticker())
        t0 = loop.time()
        await loop.run_in_executor(None, time.sleep, 0.2)
        dt = loop.time() - t0
        task.cancel()
        return dt, ticks

    dt, ticks = run(main(), "fast")
    assert dt < 0.004 + 1e-9
    assert ticks <= 1


def _ping_pong(n: int) -> list[float]:
    """n UDP round trips between two real sockets, 20 ms (virtual) sleep between them."""

    async def main() -> list[float]:
        loop = asyncio.get_running_loop()
        server = await open_transport("udpin:127.0.0.1:0")
        host, port = server.local_address
        client = await open_transport(f"udpout:{host}:{port}")  # getaddrinfo: an executor job
        stamps: list[float] = []

        async def echo() -> None:
            while True:
                data = await server.recv()
                server.send(data)

        try:
            async with asyncio.TaskGroup() as tg:
                echo_task = tg.create_task(echo())
                for i in range(n):
                    client.send(i.to_bytes(4, "little"))
                    assert await client.recv() == i.to_bytes(4, "little")
                    stamps.append(loop.time())
                    await asyncio.sleep(0.02)
                echo_task.cancel()
        finally:
            client.close()
            server.close()
        return stamps

    return run(main(), "fast")


def test_udp_ping_pong_is_deterministic_and_takes_no_virtual_time() -> None:
    first = _ping_pong(1000)
    second = _ping_pong(1000)
    assert first == second
    # a round trip on loopback costs no virtual time: only the sleeps move the clock
    rel = [t - first[0] for t in first]
    assert rel[-1] == pytest.approx(999 * 0.02, abs=1e-6)
    assert all(abs(b - a - 0.02) < 1e-9 for a, b in itertools.pairwise(rel))


def test_new_event_loop_rejects_unknown_speed() -> None:
    with pytest.raises(ValueError, match="speed"):
        new_event_loop("slow")  # type: ignore[arg-type]
    loop = new_event_loop("fast")
    try:
        assert isinstance(loop, VirtualTimeEventLoop)
    finally:
        loop.close()


def test_fake_px4_heartbeats_at_1_hz_in_virtual_time() -> None:
    """The 250 Hz fake PX4 and a MavlinkSession over real UDP on the fast loop for 30 s."""

    async def main() -> tuple[list[float], float]:
        loop = asyncio.get_running_loop()
        link = await open_transport("udpin:127.0.0.1:0")
        host, port = link.local_address
        session = MavlinkSession()
        beats: list[float] = []
        async with running_fake_px4(FakePx4Config(), peer=f"udpout:{host}:{port}"):
            t0 = loop.time()

            async def rx() -> None:
                while True:
                    chunk = await link.recv()
                    session.receive_data(chunk, loop.time(), datagram=True)
                    link.send(session.data_to_send())
                    beats.extend(ev.t_s - t0 for ev in session.events()
                                 if isinstance(ev, Heartbeat))

            async def tick() -> None:
                while True:
                    link.send(session.tick(loop.time()))
                    await asyncio.sleep(0.02)

            try:
                async with asyncio.timeout(30.0), asyncio.TaskGroup() as tg:
                    tg.create_task(rx())
                    tg.create_task(tick())
            except TimeoutError:
                pass
            link.close()
        return beats, loop.time() - t0

    w0 = time.monotonic()
    beats, elapsed = run(main(), "fast")
    wall = time.monotonic() - w0
    assert elapsed == pytest.approx(30.0, abs=0.01)
    assert len(beats) in (30, 31)
    gaps = [b - a for a, b in itertools.pairwise(beats)]
    assert all(g == pytest.approx(1.0, abs=0.005) for g in gaps), gaps
    assert wall < 30.0  # faster than real time (the claim is the virtual 1 Hz above)
