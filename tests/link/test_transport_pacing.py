"""UdpTransport's paced reading (``read_interval_s``) over real UDP on 127.0.0.1, on the
virtual clock (deterministic: a loopback ``sendto`` is in the receiver's buffer when it
returns). A read on the reader's own wake-up is stamped with its time; after it the socket is
left alone for the interval (the kernel holds what comes), then read again, and what that read
finds is stamped with when the socket was last read empty: no later than any of it arrived.
``read_now`` reads at once, paused or not. Stamps never decrease; close cancels the pause."""

from __future__ import annotations

import asyncio
import socket

import pytest

from stt_offboard.link.transport import UdpTransport, parse_address
from stt_offboard.runtime.clock import run

PACE_S = 0.004


@pytest.fixture(autouse=True, params=["recvmmsg", "recvfrom"])
def _read_call(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every test with both ways of reading the socket (link/recvmmsg.py)."""
    if request.param == "recvfrom":
        monkeypatch.setenv("STT_OFFBOARD_NO_RECVMMSG", "1")


async def _pair(pace_s: float) -> tuple[UdpTransport, socket.socket, tuple[str, int]]:
    rx = await UdpTransport(parse_address("udpin:127.0.0.1:0"), read_interval_s=pace_s).open()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    return rx, tx, rx.local_address


def test_paced_reads_hold_datagrams_and_stamp_a_lower_bound_of_arrival() -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        rx, tx, to = await _pair(PACE_S)
        try:
            tx.sendto(b"a", to)
            await rx.wait_data()
            t_first = loop.time()
            assert rx.take_datagrams(100) == (t_first, [b"a"])  # prompt: its read time
            assert rx.stats.rx_wakeups == 1
            await asyncio.sleep(0.001)
            tx.sendto(b"b", to)
            t_b = loop.time()
            await asyncio.sleep(0.001)
            tx.sendto(b"c", to)
            await asyncio.sleep(0)
            assert rx.oldest_t_s() is None  # paused: still in the kernel
            await rx.wait_data()
            assert loop.time() == pytest.approx(t_first + PACE_S)  # the pause's end
            t, got = rx.take_datagrams(100) or (None, [])
            assert got == [b"b", b"c"] and rx.stats.rx_wakeups == 2
            assert t == t_first <= t_b  # when the socket was last seen empty
            # read_now: at once, whether or not the reader is on
            await asyncio.sleep(0.0005)
            t_empty = loop.time() - 0.0005  # the pause-end read above drained the socket
            tx.sendto(b"d", to)
            rx.read_now()
            t_d, got = rx.take_datagrams(100) or (None, [])
            assert got == [b"d"] and t_d == pytest.approx(t_empty) and t_d >= t
            rx.read_now()  # nothing there: nothing queued, no stamp moves
            assert rx.take_datagrams(100) is None
        finally:
            tx.close()
            rx.close()
        assert rx._rearm_handle is None

    run(main(), "fast")


def test_a_stream_of_datagrams_is_read_in_few_gulps() -> None:
    async def main(pace_s: float) -> tuple[int, int, list[float]]:
        rx, tx, to = await _pair(pace_s)
        stamps: list[float] = []
        try:
            for _ in range(200):  # 1 datagram per 0.5 ms for 0.1 s
                tx.sendto(b"x" * 40, to)
                await asyncio.sleep(0.0005)
            await asyncio.sleep(2 * PACE_S)
            n = 0
            while (got := rx.take_datagrams(1000)) is not None:
                stamps.append(got[0])
                n += len(got[1])
            return n, rx.stats.rx_wakeups, stamps
        finally:
            tx.close()
            rx.close()

    n_paced, wakeups_paced, stamps = run(main(PACE_S), "fast")
    n_eager, wakeups_eager, _ = run(main(0.0), "fast")
    assert n_paced == n_eager == 200  # nothing lost
    assert wakeups_eager >= 190  # a read per datagram
    assert wakeups_paced <= 200 * 0.0005 / PACE_S + 3  # about one per pause
    assert stamps == sorted(stamps)


def test_close_during_a_pause_cancels_it() -> None:
    async def main() -> None:
        rx, tx, to = await _pair(PACE_S)
        tx.sendto(b"a", to)
        await rx.wait_data()
        assert rx._rearm_handle is not None
        rx.close()
        tx.close()
        assert rx._rearm_handle is None
        await asyncio.sleep(2 * PACE_S)  # the cancelled re-arm never touches the closed socket

    run(main(), "fast")


def test_the_interval_is_checked() -> None:
    for bad in (-0.001, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="read_interval_s"):
            UdpTransport(parse_address("udpin:127.0.0.1:0"), read_interval_s=bad)


def test_read_now_reads_until_the_socket_is_empty() -> None:
    """More than one read's worth waiting: read_now takes all of it, so the stamps after it
    start from this moment (the tick's time), not from an older empty socket."""
    async def main() -> None:
        loop = asyncio.get_running_loop()
        rx, tx, to = await _pair(PACE_S)
        try:
            tx.sendto(b"first", to)
            await rx.wait_data()  # a prompt read: the reader pauses
            rx.take_datagrams(10)
            for i in range(600):
                tx.sendto(i.to_bytes(2, "big"), to)
            await asyncio.sleep(0.001)
            rx.read_now()
            t_tick = loop.time()
            got: list[bytes] = []
            while (taken := rx.take_datagrams(1000)) is not None:
                got += taken[1]
            assert got == [i.to_bytes(2, "big") for i in range(600)]
            tx.sendto(b"later", to)
            rx.read_now()
            t_later, later = rx.take_datagrams(10) or (None, [])
            assert later == [b"later"] and t_later == t_tick  # the socket was empty then
        finally:
            tx.close()
            rx.close()

    run(main(), "fast")
