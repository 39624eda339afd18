"""Transports: address parsing (errors name the address) and real UDP/TCP/pty on 127.0.0.1."""

from __future__ import annotations

import asyncio
import os

import pytest

from stt_offboard.link.codec import MavlinkCodec
from stt_offboard.link.transport import (
    AddressError,
    LinkAddress,
    SerialTransport,
    TcpTransport,
    TransportClosed,
    UdpTransport,
    open_transport,
    parse_address,
)


def _use(read_call: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """The UDP tests run with both ways of reading the socket (link/recvmmsg.py)."""
    if read_call == "recvfrom":
        monkeypatch.setenv("STT_OFFBOARD_NO_RECVMMSG", "1")


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("udpin:0.0.0.0:14540", LinkAddress("udpin", "0.0.0.0", 14540)),
        ("udpout:127.0.0.1:14580", LinkAddress("udpout", "127.0.0.1", 14580)),
        ("udpin://0.0.0.0:14540", LinkAddress("udpin", "0.0.0.0", 14540)),
        ("tcp:localhost:5760", LinkAddress("tcp", "localhost", 5760)),
        ("udpin:[::1]:14540", LinkAddress("udpin", "::1", 14540)),
        ("serial:/dev/ttyACM0:921600", LinkAddress("serial", device="/dev/ttyACM0", baud=921600)),
        (
            "SERIAL:/dev/serial/by-id/usb-PX4:57600",
            LinkAddress("serial", device="/dev/serial/by-id/usb-PX4", baud=57600),
        ),
    ],
)
def test_parse_address(text: str, expected: LinkAddress) -> None:
    assert parse_address(text) == expected
    assert parse_address(str(expected)) == expected


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty"),
        ("14540", "missing scheme"),
        ("udp:127.0.0.1:14540", "unknown scheme 'udp'"),
        ("udpin:127.0.0.1", "HOST:PORT"),
        ("udpout:127.0.0.1:0", "port must be 1..65535, got '0'"),
        ("udpin:127.0.0.1:-1", "port must be 0..65535"),
        ("udpout:127.0.0.1:70000", "port must be 1..65535"),
        ("udpout:127.0.0.1:abc", "got 'abc'"),
        ("tcp::5760", "empty host"),
        ("tcp:bad host:5760", "invalid host"),
        ("serial:/dev/ttyACM0", "expected serial:DEVICE:BAUD"),
        ("serial:/dev/ttyACM0:0", "baud must be a positive integer"),
        ("serial:/dev/ttyACM0:fast", "got 'fast'"),
        ("serial::921600", "serial:DEVICE:BAUD"),
    ],
)
def test_parse_errors_name_the_address(text: str, match: str) -> None:
    with pytest.raises(AddressError, match=match) as info:
        parse_address(text)
    assert repr(text) in str(info.value)


@pytest.mark.parametrize("read_call", ["recvmmsg", "recvfrom"])
def test_udpin_udpout_pair_exchange_datagrams(
        read_call: str, monkeypatch: pytest.MonkeyPatch) -> None:
    _use(read_call, monkeypatch)

    async def main() -> None:
        server = await UdpTransport(parse_address("udpin:127.0.0.1:0")).open()
        port = server.local_address[1]
        client = await open_transport(f"udpout:127.0.0.1:{port}")
        assert isinstance(client, UdpTransport)
        try:
            server.send(b"nobody yet")  # udpin has no peer until someone speaks
            assert server.stats.tx_no_peer == 1
            vehicle, companion = MavlinkCodec(1, 1), MavlinkCodec(245, 191)
            client.send(vehicle.encode(vehicle.mav.heartbeat_encode(2, 12, 0, 0, 3)))
            async with asyncio.timeout(2):
                data = await server.recv()
            (hb,) = companion.receive_datagram(data)
            assert hb.get_type() == "HEARTBEAT" and hb.get_srcSystem() == 1
            assert server.peer == client.local_address or server.peer[1] == client.local_address[1]
            server.send(companion.encode(companion.mav.command_ack_encode(400, 0)))
            async with asyncio.timeout(2):
                reply = await client.recv()
            (ack,) = vehicle.receive_datagram(reply)
            assert (ack.get_type(), ack.command) == ("COMMAND_ACK", 400)
            assert server.stats.rx_chunks == 1 and client.stats.rx_chunks == 1
        finally:
            client.close()
            server.close()
        with pytest.raises(TransportClosed):
            await server.recv()

    asyncio.run(main())


@pytest.mark.parametrize("read_call", ["recvmmsg", "recvfrom"])
def test_rx_queue_drops_oldest_when_consumer_stalls(
        read_call: str, monkeypatch: pytest.MonkeyPatch) -> None:
    _use(read_call, monkeypatch)

    async def main() -> None:
        server = await UdpTransport(parse_address("udpin:127.0.0.1:0"), rx_queue=4).open()
        client = await open_transport(f"udpout:127.0.0.1:{server.local_address[1]}")
        try:
            for i in range(10):
                client.send(bytes([i]))
            async with asyncio.timeout(2):
                while server.stats.rx_chunks < 10:  # noqa: ASYNC110 - no event to wait on: kernel delivery
                    await asyncio.sleep(0.005)
            got = [await server.recv() for _ in range(4)]
            assert got == [bytes([i]) for i in range(6, 10)]
            assert server.stats.rx_dropped == 6
        finally:
            client.close()
            server.close()

    asyncio.run(main())


@pytest.mark.parametrize("read_call", ["recvmmsg", "recvfrom"])
def test_udpin_counts_datagrams_per_sender_and_replies_to_the_last(
        read_call: str, monkeypatch: pytest.MonkeyPatch) -> None:
    _use(read_call, monkeypatch)

    """Two senders interleaved in one socket read: per-address counts, order kept, and a udpin
    reply goes to whoever sent last (the read batches datagrams and counts runs per address)."""
    async def main() -> None:
        server = await UdpTransport(parse_address("udpin:127.0.0.1:0")).open()
        port = server.local_address[1]
        a = await open_transport(f"udpout:127.0.0.1:{port}")
        b = await open_transport(f"udpout:127.0.0.1:{port}")
        try:
            sends = [(a, 0), (a, 1), (b, 2), (a, 3), (b, 4), (b, 5), (b, 6)]
            for link, i in sends:
                link.send(bytes([i]))
            async with asyncio.timeout(2):
                got = [await server.recv() for _ in sends]
            assert got == [bytes([i]) for _, i in sends]
            a_addr = ("127.0.0.1", a.local_address[1])
            b_addr = ("127.0.0.1", b.local_address[1])
            assert server.stats.peers == {a_addr: 3, b_addr: 4}
            assert server.peer == b_addr and server.stats.rx_chunks == 7
            assert server.stats.rx_bytes == 7
            server.send(b"hi")
            async with asyncio.timeout(2):
                assert await b.recv() == b"hi"
        finally:
            a.close()
            b.close()
            server.close()

    asyncio.run(main())


def test_bind_failure_names_the_address() -> None:
    async def main() -> None:
        a = await UdpTransport(parse_address("udpin:127.0.0.1:0")).open()
        try:
            port = a.local_address[1]
            with pytest.raises(OSError, match=f"udpin:127.0.0.1:{port}"):
                await UdpTransport(parse_address(f"udpin:127.0.0.1:{port}")).open()
        finally:
            a.close()

    asyncio.run(main())


def test_tcp_client_stream() -> None:
    async def main() -> None:
        received = asyncio.Queue[bytes]()

        async def handle(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            writer.write(b"\xfd" + b"hello")
            await writer.drain()
            received.put_nowait(await reader.readexactly(3))
            writer.close()

        server = await asyncio.start_server(handle, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        async with server:
            t = await open_transport(f"tcp:127.0.0.1:{port}")
            assert isinstance(t, TcpTransport) and not t.datagram
            t.send(b"abc")
            async with asyncio.timeout(2):
                assert await received.get() == b"abc"
                data = b""
                while len(data) < 6:
                    data += await t.recv()
                assert data == b"\xfdhello"
                with pytest.raises(TransportClosed):
                    await t.recv()  # peer closed
            t.close()

    asyncio.run(main())


@pytest.mark.skipif(os.name != "posix", reason="pty needs POSIX")
def test_serial_over_a_pty() -> None:
    async def main() -> None:
        master, slave = os.openpty()
        try:
            t = await open_transport(f"serial:{os.ttyname(slave)}:921600")
            assert isinstance(t, SerialTransport)
            os.write(master, b"\xfd\x01\x02")
            async with asyncio.timeout(2):
                assert await t.recv() == b"\xfd\x01\x02"
            t.send(b"xyz")
            loop = asyncio.get_running_loop()
            async with asyncio.timeout(2):
                out = await loop.run_in_executor(None, os.read, master, 16)
            assert out == b"xyz"
            t.close()
        finally:
            os.close(master)
            os.close(slave)

    asyncio.run(main())


@pytest.mark.parametrize("read_call", ["recvmmsg", "recvfrom"])
def test_session_over_real_udp_discovers_and_commands(
        read_call: str, monkeypatch: pytest.MonkeyPatch) -> None:
    _use(read_call, monkeypatch)

    """MavlinkSession on udpin, a vehicle codec on udpout, 127.0.0.1: discovery, a command
    round trip with PX4's double ACK, and the heartbeat confirmation."""
    from link_fakes import FakeVehicle

    from stt_offboard.link.events import CommandResult
    from stt_offboard.link.protocol import MavlinkSession
    from stt_offboard.link.px4_modes import AUTO_LOITER, OFFBOARD

    async def main() -> None:
        loop = asyncio.get_running_loop()
        link = await UdpTransport(parse_address("udpin:127.0.0.1:0")).open()
        px4 = await open_transport(f"udpout:127.0.0.1:{link.local_address[1]}")
        session, vehicle = MavlinkSession(), FakeVehicle()

        async def pump() -> list:
            data = await link.recv()
            session.receive_data(data, loop.time(), datagram=link.datagram)
            return list(session.events())

        try:
            async with asyncio.timeout(5):
                px4.send(vehicle.heartbeat(AUTO_LOITER))
                await pump()
                assert session.vehicle_known
                session.set_mode(OFFBOARD, loop.time())
                link.send(session.data_to_send())
                (cmd,) = [
                    m for m in vehicle.read(await px4.recv()) if m.get_type() == "COMMAND_LONG"
                ]
                assert (cmd.command, cmd.param2) == (176, 6.0)
                px4.send(vehicle.ack(176, 0))
                px4.send(vehicle.ack(176, 0))
                px4.send(vehicle.heartbeat(OFFBOARD))
                results: list = []
                while not results:
                    results = [e for e in await pump() if isinstance(e, CommandResult)]
                assert results[0].ok and session.state.mode == OFFBOARD
        finally:
            px4.close()
            link.close()

    asyncio.run(main())


def test_udpout_resolves_host_name_once() -> None:
    async def main() -> None:
        server = await UdpTransport(parse_address("udpin:127.0.0.1:0")).open()
        client = await open_transport(f"udpout:localhost:{server.local_address[1]}")
        try:
            assert isinstance(client, UdpTransport)
            assert client.peer[0] in ("127.0.0.1", "::1")  # an address, not the name
            if client.peer[0] == "127.0.0.1":
                client.send(b"hi")
                async with asyncio.timeout(2):
                    assert await server.recv() == b"hi"
        finally:
            client.close()
            server.close()

    asyncio.run(main())
