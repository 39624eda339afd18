"""link/recvmmsg.MultiReceiver against recvfrom as the oracle, over real UDP on 127.0.0.1:
the same datagrams in the same order with the same senders (as recvfrom names them), more than
one system call's worth in one read, a datagram longer than a slot dropped and counted, an
ICMP error raised as recvfrom raises it, and "empty" reported when the socket was drained."""

from __future__ import annotations

import random
import socket
import sys

import pytest

from stt_offboard.link import recvmmsg
from stt_offboard.link.recvmmsg import SLOT_BYTES, SLOTS, MultiReceiver

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="recvmmsg: Linux")


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    return s


def _recvfrom_all(s: socket.socket) -> tuple[list[bytes], list[tuple[object, int]]]:
    got, runs = [], []
    while True:
        try:
            d, addr = s.recvfrom(65536)
        except BlockingIOError:
            return got, runs
        got.append(d)
        if runs and runs[-1][0] == addr:
            runs[-1] = (addr, runs[-1][1] + 1)
        else:
            runs.append((addr, 1))


def test_same_datagrams_and_senders_as_recvfrom() -> None:
    rng = random.Random(3)
    a, b = _socket(), _socket()
    senders = [_socket() for _ in range(3)]
    plan = [(rng.randrange(3), bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300))))
            for _ in range(3 * SLOTS + 7)]
    for k, d in plan:
        senders[k].sendto(d, a.getsockname())
        senders[k].sendto(d, b.getsockname())
    multi = MultiReceiver.create(a)
    assert multi is not None
    got, runs, empty = multi.receive(10_000)
    want, want_runs = _recvfrom_all(b)
    assert got == want == [d for _, d in plan]
    assert runs == want_runs and empty
    assert multi.receive(10) == ([], [], True)
    for s in (a, b, *senders):
        s.close()


def test_a_read_stops_at_its_limit_and_says_not_empty() -> None:
    a, tx = _socket(), _socket()
    for i in range(100):
        tx.sendto(bytes([i]), a.getsockname())
    multi = MultiReceiver.create(a)
    assert multi is not None
    got, runs, empty = multi.receive(70)
    assert got == [bytes([i]) for i in range(70)] and not empty
    assert runs == [(tx.getsockname(), 70)]
    got, _, empty = multi.receive(70)
    assert got == [bytes([i]) for i in range(70, 100)] and empty
    a.close()
    tx.close()


def test_a_datagram_longer_than_a_slot_is_dropped_and_counted() -> None:
    a, tx = _socket(), _socket()
    tx.sendto(b"before", a.getsockname())
    tx.sendto(b"x" * (SLOT_BYTES + 1), a.getsockname())
    tx.sendto(b"y" * SLOT_BYTES, a.getsockname())  # exactly a slot: kept
    tx.sendto(b"after", a.getsockname())
    multi = MultiReceiver.create(a)
    assert multi is not None
    got, runs, _ = multi.receive(100)
    assert got == [b"before", b"y" * SLOT_BYTES, b"after"] and multi.truncated == 1
    assert runs == [(tx.getsockname(), 3)]
    a.close()
    tx.close()


def test_icmp_port_unreachable_raises_as_recvfrom_does() -> None:
    gone = _socket()
    port = gone.getsockname()[1]
    gone.close()
    a, b = _socket(), _socket()
    for s in (a, b):
        s.connect(("127.0.0.1", port))  # a connected UDP socket gets the ICMP error
        s.send(b"ping")
    with pytest.raises(ConnectionRefusedError):
        b.recvfrom(100)
    multi = MultiReceiver.create(a)
    assert multi is not None
    with pytest.raises(OSError) as e:
        multi.receive(10)
    assert isinstance(e.value, ConnectionRefusedError) or e.value.errno == 111
    assert multi.receive(10) == ([], [], True)  # reported once
    a.close()
    b.close()


def test_not_used_where_it_cannot_be(monkeypatch: pytest.MonkeyPatch) -> None:
    v6 = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
    assert MultiReceiver.create(v6) is None
    v6.close()
    s = _socket()
    monkeypatch.setenv("STT_OFFBOARD_NO_RECVMMSG", "1")
    assert MultiReceiver.create(s) is None
    monkeypatch.delenv("STT_OFFBOARD_NO_RECVMMSG")
    monkeypatch.setattr(recvmmsg, "_recvmmsg", False)  # a libc without it
    assert MultiReceiver.create(s) is None
    s.close()
